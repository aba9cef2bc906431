"""A blocked road ahead: detect it from the map and brake before it.

With the paper's horizon (N = 8 samples, 0.4 s) a controller sees an obstacle at most
about 6 m ahead at 50 km/h; from 13 m/s a full stop at the Table II limit of 6 m/s^2
takes about 14 m. When an obstacle leaves no room on either side of the road
(:func:`mpcbook.constraints.side_gaps` both negative), no controller with that horizon can
avoid it by the time it appears in the horizon. The map, however, is known.

What mpcbook chooses (``[controller] brake_for_blockage = true``, the default): the
reference is **re-timed** before the run. Its points stay on the same polyline, but their
spacing follows the speed profile

.. math::  v(s) = \\min\\left(v_{ref}(s),\\ v_b(s_{stop} - s)\\right),

with ``v_b(d)`` the largest speed from which samples that each lose ``b t_s`` (spacing = speed
times ``t_s``) reach ``v_stop`` within the distance ``d``, ``(v_b^2 - v_{stop}^2) / (2 b) + t_s
(v_b + v_{stop}) / 2 = d`` (the continuous ``sqrt(v_stop^2 + 2 b d)`` brakes harder than ``b``
between samples, by ``b t_s / (2 v)`` relative). It brakes at ``b = 0.5 |a_min|`` to a stop,
``v_stop = 0``, at ``s_stop``, a gap ``stop_gap`` before the blocking disc (radius plus safety
margin), measured along the road. The reference **ends** there and its last row stands (zero
speed and yaw rate); the run keeps every requested step, the car standing at the stopping
point, on the road and clear of the obstacle. For that run the lowest speed ``vx_min`` is 0 (the
low-speed model of :func:`mpcbook.model.slip_angles` keeps eq. (3) and eq. (12) finite at
``vx = 0``, and the plant's brakes hold a standing car). A scenario file that sets ``vx_min``
itself keeps it: the reference then brakes to ``vx_min`` and ends at the stopping point, and so
does the run. Both controllers simply track the new reference; the braking starts as soon as the
remaining distance requires it, i.e. within braking distance, long before the horizon reaches
the obstacle.

With ``brake_for_blockage = false`` the paper's behaviour is kept: the blockage is seen too
late, the steps become infeasible, the controllers' fallbacks brake, and
``result.json`` records the collision honestly.

**A moving obstacle** blocks the road when it leaves no gap where the car meets it
(:func:`mpcbook.constraints.meeting_point`: the reference row closest to the obstacle's centre
at that row's time). The stopping point is then placed before the **closest** point along the
road that its centre reaches while the reference runs (for a car driving away, where it starts;
for an oncoming one, usually behind the start: nothing can be planned, and the run reports
what happens). The stopped car is therefore never in the way of a blocker that drives away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constraints import Obstacle, meeting_point, side_gaps

__all__ = ["Blockage", "find_blockages", "retime_to_stop", "plan_stop"]


@dataclass(frozen=True)
class Blockage:
    """An obstacle that leaves no room on either side of the road.

    Attributes
    ----------
    obstacle : Obstacle
        The blocking circle.
    index : int
        Reference point nearest to its centre.
    arc_length : float
        Arc length along the reference polyline of the centre's projection on the road
        direction at that point, m (for a moving obstacle, of its centre when the car meets it).
    gaps : tuple of float
        Free width ``(left, right)`` beside the (enlarged) disc, m; both negative.
    closest_arc_length : float
        The smallest arc length the centre reaches while the reference runs, m (``arc_length``
        for a static obstacle); the stopping point lies before it.
    """

    obstacle: Obstacle
    index: int
    arc_length: float
    gaps: tuple[float, float]
    closest_arc_length: float


def _arc_length(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def _along_road(points: np.ndarray, reference: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest reference row of each point and the arc length of its projection on that row's direction, m."""
    d = np.hypot(reference[None, :, 0] - points[:, None, 0], reference[None, :, 1] - points[:, None, 1])
    i = np.argmin(d, axis=1)
    t = np.column_stack([np.cos(reference[i, 4]), np.sin(reference[i, 4])])
    return i, s[i] + np.einsum("ij,ij->i", t, points - reference[i, :2])


def find_blockages(reference: np.ndarray, obstacles, width_right: float, width_left: float,
                   margin: float = 0.0, ts: float | None = None) -> list[Blockage]:
    """Obstacles whose enlarged disc leaves no free gap on either side, ordered along the road.

    ``ts`` (s), the sample time of the reference rows, is required when an obstacle moves (the
    gaps are those where the car meets it, module notes).
    """
    s = _arc_length(reference[:, :2])
    out = []
    for ob in obstacles:
        left, right = side_gaps(ob, reference, width_right, width_left, margin, ts)
        if left < 0 and right < 0:
            i, c = meeting_point(ob, reference, ts)
            t = np.array([np.cos(reference[i, 4]), np.sin(reference[i, 4])])
            along = float(s[i] + t @ (c - reference[i, :2]))
            closest = along
            if ob.moving:
                closest = float(np.min(_along_road(ob.center_at(np.arange(len(reference)) * ts), reference, s)[1]))
            out.append(Blockage(ob, i, along, (left, right), closest))
    return sorted(out, key=lambda b: b.closest_arc_length)


def retime_to_stop(x: np.ndarray, y: np.ndarray, ts: float, s_stop: float, v_stop: float,
                   decel: float) -> tuple[np.ndarray, np.ndarray]:
    """Re-space road points so the reference brakes to ``v_stop`` at arc length ``s_stop`` and ends there.

    Parameters
    ----------
    x, y : numpy.ndarray
        Reference points, one per sample (their spacing is the reference speed times ``ts``), m.
    ts : float
        Sample time, s.
    s_stop : float
        Arc length where the reference ends, m (> 0).
    v_stop : float
        Speed at the stopping point, m/s (>= 0; 0 is a stop).
    decel : float
        Deceleration of the braking profile, m/s^2 (> 0).

    Returns
    -------
    x, y : numpy.ndarray
        New points on the same polyline, one per sample.
    """
    xy = np.column_stack([x, y])
    s = _arc_length(xy)
    v_ref = np.concatenate([np.diff(s) / ts, [np.diff(s)[-1] / ts]])
    s_stop = float(np.clip(s_stop, 0.0, s[-1]))
    pts = [0.0]
    bt = decel * ts  # speed lost per sample when braking
    while pts[-1] < s_stop - 1e-9:
        here = pts[-1]
        # the largest speed from which samples slowing by bt each (spacing = speed * ts) reach v_stop
        # within the distance left: (v^2 - v_stop^2) / (2 decel) + ts (v + v_stop) / 2 <= s_stop - here.
        # (The continuous sqrt(v_stop^2 + 2 decel d) would brake harder than decel between samples.)
        left = max(s_stop - here, 0.0)
        v_cap = 0.5 * (-bt + np.sqrt(bt**2 + 4.0 * (v_stop**2 - bt * v_stop + 2.0 * decel * left)))
        v = max(min(float(np.interp(here, s, v_ref)), v_cap), v_stop)
        pts.append(min(here + v * ts, s_stop))
    if len(pts) > 2 and pts[-1] - pts[-2] < max(0.25 * v_stop * ts, 1e-3):  # no near-coincident last point
        pts.pop(-2)
    S = np.array(pts)
    return np.interp(S, s, x), np.interp(S, s, y)


def plan_stop(x: np.ndarray, y: np.ndarray, reference: np.ndarray, obstacles, width_right: float,
              width_left: float, mpc, stop_gap: float = 1.5) -> tuple[np.ndarray, np.ndarray, Blockage | None]:
    """The re-timed road points for the first blockage (unchanged points and ``None`` if there is none)."""
    blocks = find_blockages(reference, obstacles, width_right, width_left, mpc.safety_margin, ts=mpc.ts)
    if not blocks:
        return x, y, None
    b = blocks[0]
    s_stop = b.closest_arc_length - (b.obstacle.radius + mpc.safety_margin) - stop_gap
    if s_stop <= 0.0:
        return x, y, b  # blocked at the start: nothing to plan, the run reports what happens
    nx, ny = retime_to_stop(x, y, mpc.ts, s_stop, mpc.vx_min, 0.5 * abs(mpc.a_min))
    return nx, ny, b
