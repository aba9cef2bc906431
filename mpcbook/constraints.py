"""Road and obstacle constraints of Sec. II-B, eq. (4)-(8).

Conventions (all positions in m, angles in rad):

* The **lateral error** (eq. 4) is positive to the *left* of the reference direction
  ``psi_ref``. The road band (eq. 5) is ``-R_1 <= e_lat <= R_2``: ``R_1`` is the width on
  the right, ``R_2`` on the left (the paper: 1 m and 4 m).
* Eq. (5) is already linear in ``(X, Y)`` once the reference point and ``psi_ref`` are
  fixed; eq. (6) writes the same band as two half-spaces (:func:`road_halfspaces`).
  Both are exact for a straight reference segment and an approximation on curves
  (docs/paper-notes.md, road-constraints).
* The vehicle is a point (its CoG) in both obstacle constraints (docs/paper-notes.md, point-vehicle);
  ``radius`` below is the obstacle radius plus any safety margin.

The tangent half-space of eq. (8)
---------------------------------
The paper describes it only through a missing figure: "if a reference point falls
inside the obstacle within the horizon, a tangent ... is calculated at the
intersection point". Our reading (:func:`tangent_halfspace`), drawn in chapter 3:

1. The safe side is the **free side of the road** beside the obstacle, the side with
   the wider gap between the disc and the road edge (:func:`free_side`); in the
   paper's scenario, the left (4 m) side. It is decided once per obstacle from the
   reference point nearest to its centre, so every predicted step agrees.
2. For a predicted step with reference point ``r_i`` and heading ``psi_ref_i``, take the
   **lateral line** through ``r_i`` (perpendicular to the road direction). The
   tangent touches the circle where that line crosses it on the free side: with
   ``s`` the signed distance of ``r_i`` along the road from the centre, the touch
   point is ``T = c + s t + sqrt(radius^2 - s^2) n`` (``t`` the road direction, ``n`` the
   normal towards the free side).
3. The half-space is ``nu . (X, Y) >= nu . c + radius`` with ``nu = (T - c) / radius``,
   i.e. ``a_3 X + b_3 Y >= c_3`` of eq. (8). It contains no point of the open disc
   and touches the circle at exactly ``T``.
4. Near the front and back of the circle (``|s|`` close to ``radius``) the tangent would
   turn across the road and say "stay behind the obstacle". The tilt of ``nu`` away
   from ``n`` is therefore limited to ``max_tilt`` (60 degrees by default): for
   ``|s| > radius sin(max_tilt)`` the touch point is held at that angle. The same rule
   gives the half-space for a step whose reference point is not inside the disc but
   which a controller activates anyway (for example because the predicted car, which
   lags or leads its reference, comes close).

Moving obstacles
----------------
An obstacle may move at a constant world-frame velocity ``(vx, vy)`` from ``t = 0``: its
centre at time ``t`` is ``(x + vx t, y + vy t)`` (:meth:`Obstacle.center_at`). A controller
predicting it over the horizon that starts at sample ``k`` uses the centres at
``t = (k + i) ts``, ``i = 0..N`` (:meth:`Obstacle.centers_over_horizon`), and the rows of
:func:`tangent_halfspaces` take one centre per step.

**Where the car meets it.** The reference is timed: row ``k`` is where the car should be at
``t = k ts``. The car therefore meets the obstacle at the row ``k*`` that minimises
``|r_k - c(k ts)|`` (:func:`meeting_point`), and the free side and the gaps beside the disc
(:func:`side_gaps`, :func:`free_side`, and the blocked-road test of :mod:`mpcbook.blockage`)
are those at ``r_{k*}`` against the centre ``c(k* ts)``. For a static obstacle ``k*`` is the
reference point nearest to its centre, the rule above. For a car that drives away faster
than the reference, ``k* = 0``: the closest the reference ever comes is at the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .arrays import NUMPY, namespace

__all__ = [
    "Obstacle",
    "meeting_point",
    "lateral_error",
    "road_halfspaces",
    "in_road_band",
    "obstacle_clearance",
    "free_side",
    "side_gaps",
    "tangent_halfspace",
    "tangent_halfspaces",
    "tangent_rows",
    "TangentHalfspace",
]


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle (Sec. II-B, eq. 7), static or moving at a constant velocity.

    Attributes
    ----------
    x, y : float
        Centre ``(X_obs, Y_obs)`` at ``t = 0``, m.
    radius : float
        Radius ``r``, m (> 0).
    vx, vy : float
        Velocity of the centre in the world frame, m/s (0: static, the paper's case).
    """

    x: float
    y: float
    radius: float
    vx: float = 0.0
    vy: float = 0.0

    @property
    def center(self) -> np.ndarray:
        """Centre at ``t = 0`` as an array ``[X_obs, Y_obs]``, m."""
        return np.array([self.x, self.y])

    @property
    def moving(self) -> bool:
        """Whether the velocity is not zero."""
        return self.vx != 0.0 or self.vy != 0.0

    @property
    def velocity(self) -> np.ndarray:
        """``[vx, vy]``, m/s."""
        return np.array([self.vx, self.vy])

    def center_at(self, t: float | np.ndarray) -> np.ndarray:
        """Centre at time ``t`` (s): ``(x + vx t, y + vy t)``, m.

        Returns
        -------
        numpy.ndarray
            Shape (2,) for a scalar ``t``, (n, 2) for an array of n times.
        """
        t = np.asarray(t, dtype=float)
        return np.stack([self.x + self.vx * t, self.y + self.vy * t], axis=-1)

    def centers_over_horizon(self, k: int, horizon: int, ts: float) -> np.ndarray:
        """Centres at the predicted steps of the horizon that starts at sample ``k``, m.

        Row ``i`` is the centre at ``t = (k + i) ts``, ``i = 0..N`` (``N = horizon``), i.e. where
        the obstacle is when the predicted state ``z_{i|k}`` is.

        Returns
        -------
        numpy.ndarray, shape (N + 1, 2)
        """
        return self.center_at((k + np.arange(horizon + 1)) * ts)

    def to_dict(self) -> dict:
        """Plain-JSON form ``{"x", "y", "radius", "vx", "vy"}``."""
        return {"x": float(self.x), "y": float(self.y), "radius": float(self.radius),
                "vx": float(self.vx), "vy": float(self.vy)}

    @classmethod
    def from_dict(cls, d: dict) -> Obstacle:
        """The inverse of :meth:`to_dict` (``vx``, ``vy`` default to 0, as in older ``result.json``)."""
        return cls(float(d["x"]), float(d["y"]), float(d["radius"]), float(d.get("vx", 0.0)),
                   float(d.get("vy", 0.0)))


def lateral_error(X: Any, Y: Any, X_ref: Any, Y_ref: Any, psi_ref: Any) -> Any:
    """Lateral error of the CoG from the reference point, eq. (4), m (positive to the left).

    ``e_lat = -sin(psi_ref) (X - X_ref) + cos(psi_ref) (Y - Y_ref)``. Works on NumPy
    arrays (element-wise) and on CasADi symbols.
    """
    xp = namespace(psi_ref)  # the heading is the only argument of an operation
    return -xp.sin(psi_ref) * (X - X_ref) + xp.cos(psi_ref) * (Y - Y_ref)


def road_halfspaces(X_ref: float, Y_ref: float, psi_ref: float, width_right: float,
                    width_left: float) -> tuple[np.ndarray, np.ndarray]:
    r"""The road band of eq. (5) as the two half-spaces of eq. (6), ``G [X, Y] <= h``.

    Parameters
    ----------
    X_ref, Y_ref, psi_ref : float
        Reference point (m) and heading (rad) of the predicted step.
    width_right, width_left : float
        ``R_1`` and ``R_2`` of eq. (5), m.

    Returns
    -------
    G : numpy.ndarray, shape (2, 2)
        Rows ``[a_1, b_1]`` and ``[-a_2, -b_2]`` of eq. (6).
    h : numpy.ndarray, shape (2,)
        ``[c_1, -c_2]`` of eq. (6).

    Notes
    -----
    With the left normal :math:`n = (-\sin\psi_r, \cos\psi_r)`, eq. (5) reads
    :math:`-R_1 \le n\cdot(p - r) \le R_2`, so :math:`(a_1, b_1) = (a_2, b_2) = n`,
    :math:`c_1 = n\cdot r + R_2` and :math:`c_2 = n\cdot r - R_1`.
    """
    n = np.array([-math.sin(psi_ref), math.cos(psi_ref)])
    nr = n[0] * X_ref + n[1] * Y_ref
    G = np.array([n, -n])
    h = np.array([nr + width_left, -(nr - width_right)])
    return G, h


def in_road_band(X: np.ndarray, Y: np.ndarray, X_ref: np.ndarray, Y_ref: np.ndarray,
                 psi_ref: np.ndarray, width_right: float, width_left: float) -> np.ndarray:
    """Whether eq. (5) holds, element-wise."""
    e = lateral_error(X, Y, X_ref, Y_ref, psi_ref)
    return (e >= -width_right) & (e <= width_left)


def obstacle_clearance(X: Any, Y: Any, obstacle: Obstacle, margin: float = 0.0,
                       t: float | np.ndarray | None = None) -> Any:
    """Distance from the CoG to the obstacle's centre minus its radius (and margin), m.

    Eq. (7) holds when this is ``>= 0``. For a moving obstacle ``t`` (s, a scalar or one time
    per point) gives the centre :meth:`Obstacle.center_at`; it is required then.
    """
    if not obstacle.moving:
        return np.hypot(np.asarray(X) - obstacle.x, np.asarray(Y) - obstacle.y) - (obstacle.radius + margin)
    if t is None:
        raise ValueError("obstacle_clearance: a moving obstacle needs the time t of each point")
    c = obstacle.center_at(t)
    return np.hypot(np.asarray(X) - c[..., 0], np.asarray(Y) - c[..., 1]) - (obstacle.radius + margin)


def _nearest_reference(reference: np.ndarray, point: np.ndarray) -> int:
    return int(np.argmin(np.hypot(reference[:, 0] - point[0], reference[:, 1] - point[1])))


def meeting_point(obstacle: Obstacle, reference: np.ndarray, ts: float | None = None) -> tuple[int, np.ndarray]:
    """Where the car meets the obstacle: the reference row ``k*`` and the centre then (module notes).

    Parameters
    ----------
    obstacle : Obstacle
        Static or moving.
    reference : numpy.ndarray, shape (n, 6)
        The timed reference: row ``k`` is where the car should be at ``t = k ts``.
    ts : float, optional
        Sample time of the reference rows, s. Required when the obstacle moves.

    Returns
    -------
    index : int
        ``k* = argmin_k |r_k - c(k ts)|`` (the reference point nearest to the centre when static).
    center : numpy.ndarray, shape (2,)
        ``c(k* ts)``, m.
    """
    if not obstacle.moving:
        return _nearest_reference(reference, obstacle.center), obstacle.center
    if ts is None or not ts > 0:
        raise ValueError(f"a moving obstacle (vx = {obstacle.vx:g}, vy = {obstacle.vy:g} m/s) needs the "
                         f"reference's sample time ts > 0 to find where the car meets it, got ts = {ts!r}")
    centers = obstacle.center_at(np.arange(len(reference)) * ts)
    k = int(np.argmin(np.hypot(reference[:, 0] - centers[:, 0], reference[:, 1] - centers[:, 1])))
    return k, centers[k]


def side_gaps(obstacle: Obstacle, reference: np.ndarray, width_right: float,
              width_left: float, margin: float = 0.0, ts: float | None = None) -> tuple[float, float]:
    """Free width between the (enlarged) disc and each road edge, m: ``(left, right)``.

    Measured along the normal of the reference point where the car meets the obstacle
    (:func:`meeting_point`; for a static obstacle the point nearest to its centre), against
    the centre at that time. A negative gap means the disc reaches past that edge. Both
    negative: the road is blocked. ``ts`` (s) is required when the obstacle moves.
    """
    i, c = meeting_point(obstacle, reference, ts)
    e_c = float(lateral_error(c[0], c[1], reference[i, 0], reference[i, 1], reference[i, 4]))
    r = obstacle.radius + margin
    return width_left - (e_c + r), width_right - (r - e_c)


def free_side(obstacle: Obstacle, reference: np.ndarray, width_right: float,
              width_left: float, margin: float = 0.0, ts: float | None = None) -> int:
    """The side on which to pass: ``+1`` left, ``-1`` right (the wider free gap where the car meets it;
    ties: left). ``ts`` (s) is required when the obstacle moves (:func:`side_gaps`)."""
    left, right = side_gaps(obstacle, reference, width_right, width_left, margin, ts)
    return 1 if left >= right else -1


@dataclass(frozen=True)
class TangentHalfspace:
    """``a X + b Y >= c`` of eq. (8), with the point ``touch`` where it meets the circle."""

    a: float
    b: float
    c: float
    touch: tuple[float, float]

    def value(self, X: Any, Y: Any) -> Any:
        """``a X + b Y - c``: non-negative on the safe side, m."""
        return self.a * X + self.b * Y - self.c


def tangent_halfspace(obstacle: Obstacle, X_ref: float, Y_ref: float, psi_ref: float,
                      side: int, margin: float = 0.0,
                      max_tilt: float = math.radians(60.0)) -> TangentHalfspace:
    """The tangent half-space of eq. (8) for one predicted step (see the module notes).

    Parameters
    ----------
    obstacle : Obstacle
        The circle of eq. (7).
    X_ref, Y_ref, psi_ref : float
        Reference point (m) and heading (rad) of the predicted step.
    side : {+1, -1}
        Free side of the road (:func:`free_side`): +1 left, -1 right.
    margin : float
        Added to the radius, m.
    max_tilt : float
        Largest angle between the half-space normal and the road normal, rad.

    Returns
    -------
    TangentHalfspace
        ``a_3 X + b_3 Y >= c_3`` with ``(a_3, b_3)`` a unit vector, and the touch point
        (:func:`tangent_rows` for one step).
    """
    r = obstacle.radius + margin
    ref = np.array([[X_ref], [Y_ref], [psi_ref]], dtype=float)  # one step, as arrays of one
    a, b, c = tangent_rows(obstacle.x, obstacle.y, r, ref[0], ref[1], ref[2], side, max_tilt)
    return TangentHalfspace(a=float(a[0]), b=float(b[0]), c=float(c[0]),
                            touch=(float(obstacle.x + r * a[0]), float(obstacle.y + r * b[0])))


def tangent_halfspaces(obstacle: Obstacle, X_ref: np.ndarray, Y_ref: np.ndarray, psi_ref: np.ndarray,
                       side: int, margin: np.ndarray | float = 0.0,
                       max_tilt: float = math.radians(60.0),
                       centers: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`tangent_halfspace` for a whole horizon at once (eq. 8, one row per step).

    Parameters
    ----------
    obstacle : Obstacle
        The circle of eq. (7).
    X_ref, Y_ref, psi_ref : numpy.ndarray, shape (n,)
        Reference points (m) and headings (rad) of the predicted steps.
    side : {+1, -1}
        Free side of the road (:func:`free_side`).
    margin : float or numpy.ndarray, shape (n,)
        Added to the radius, m (per step when an array).
    max_tilt : float
        Largest angle between the half-space normal and the road normal, rad.
    centers : numpy.ndarray, shape (n, 2), optional
        The obstacle's centre at each step, m (a moving obstacle's predicted positions,
        :meth:`Obstacle.centers_over_horizon`); default: ``(obstacle.x, obstacle.y)`` for every step.

    Returns
    -------
    a, b, c : numpy.ndarray, shape (n,)
        Rows ``a X + b Y >= c`` with ``(a, b)`` unit vectors.
    """
    cx, cy = (obstacle.x, obstacle.y) if centers is None else (centers[:, 0], centers[:, 1])
    return tangent_rows(cx, cy, obstacle.radius + np.asarray(margin, dtype=float), X_ref, Y_ref, psi_ref, side,
                        max_tilt)


def tangent_rows(x_obs: Any, y_obs: Any, radius: Any, X_ref: Any, Y_ref: Any, psi_ref: Any, side: int,
                 max_tilt: float = math.radians(60.0)) -> tuple[Any, Any, Any]:
    """The rows ``a X + b Y >= c`` of eq. (8): the one place the tangent construction is written.

    Every array argument may be a number, a NumPy array over the predicted steps or a CasADi
    symbol (:mod:`mpcbook.arrays`); the obstacle centre ``(x_obs, y_obs)`` and the (enlarged)
    ``radius`` may vary per step. With ``t`` the road direction at the reference point, ``n``
    the normal towards the free ``side`` and ``s`` the along-road offset of the reference point
    from the centre, the normal is ``nu = cos(phi) n + sin(phi) t`` with
    ``sin(phi) = clip(s / r, -sin(max_tilt), sin(max_tilt))`` (module notes).

    Returns
    -------
    a, b, c : like the inputs
        ``(a, b)`` unit vectors; ``c = nu . centre + r``.
    """
    xp = namespace(x_obs, y_obs, radius, X_ref, Y_ref, psi_ref, side)
    if xp is NUMPY and side not in (1, -1):
        raise ValueError("side must be +1 (left) or -1 (right)")
    cos_t, sin_t = xp.cos(psi_ref), xp.sin(psi_ref)  # road direction t
    s = cos_t * (X_ref - x_obs) + sin_t * (Y_ref - y_obs)  # along-road offset from the centre
    limit = math.sin(max_tilt)
    sin_phi = xp.clip(s / radius, -limit, limit)
    cos_phi = xp.sqrt(1.0 - sin_phi**2)
    a = -side * cos_phi * sin_t + sin_phi * cos_t  # nu = cos(phi) n + sin(phi) t
    b = side * cos_phi * cos_t + sin_phi * sin_t
    return a, b, a * x_obs + b * y_obs + radius
