"""Figures of merit of a closed-loop run (``summary`` of ``result.json``, docs/file-formats.md).

Everything here is computed from the raw ``states`` and ``inputs`` alone, so that an
outside check can re-derive it:

* the plant path **between** samples is re-integrated from each ``states[k]`` under the
  held ``inputs[k]`` (:func:`dense_path`, its times :func:`dense_times`), and the clearance
  is the distance from the obstacle centre to that path, taken segment by segment, minus
  the radius. A moving obstacle's centre moves linearly between two dense points as the car
  does, so its clearance is the distance from the origin to the path *relative* to the
  moving centre, ``p(t) - c(t)``, again segment by segment;
* the road violation is how far the lateral error of eq. (4) of each sample, measured
  against the reference row of the same sample, leaves ``[-R_1, R_2]``; the summary
  also reports the same on the dense path against the nearest point of the
  reference polyline (``max_road_violation_path_m``);
* the RMS position error is over the samples.
"""

from __future__ import annotations

import math

import numpy as np

from .constraints import Obstacle, lateral_error
from .model import integrator, plant_substeps, slip_angles, tyre_forces
from .params import VehicleParams

__all__ = ["dense_path", "dense_times", "path_clearance", "road_violation", "polyline_violation",
           "rms_position_error", "solve_time_stats", "steering_quality", "summarize", "PathMetrics",
           "tyre_usage", "model_validity", "GRAVITY"]

OK_STATUSES = ("optimal", "optimal_inaccurate")
#: Standard gravity, m/s^2 (the friction limit ``mu g``).
GRAVITY = 9.80665


def _substeps(states: np.ndarray, n_inputs: int, ts: float, p: VehicleParams, points: int,
              start: int = 0) -> list[int]:
    """Sub-intervals of samples ``start..n_inputs-1`` of the dense path.

    Each a power of two, at least ``points``, at most 1024.
    """
    out = []
    for k in range(start, n_inputs):
        n = max(points, plant_substeps(float(states[k, 2]), ts, p))
        out.append(min(1 << (n - 1).bit_length(), 1024))
    return out


def _dense_rows(states: np.ndarray, inputs: np.ndarray, ts: float, p: VehicleParams, points: int,
                start: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per sample ``k >= start``: its dense points (the interval's end left out: it is ``states[k + 1]``) and times."""
    rows, times = [], []
    for k, n in enumerate(_substeps(states, len(inputs), ts, p, points, start), start):
        rows.append(integrator(n, p, dense=True)(states[k], inputs[k], ts)[:-1])
        times.append(k * ts + ts * np.arange(n) / n)
    return rows, times


def dense_path(states: np.ndarray, inputs: np.ndarray, ts: float,
               params: VehicleParams | None = None, points: int = 32) -> np.ndarray:
    """Plant states between the samples, re-integrated from each sample under its held input.

    Parameters
    ----------
    states : numpy.ndarray, shape (K + 1, 6)
    inputs : numpy.ndarray, shape (K, 2)
    ts : float
        Sample time, s.
    params : VehicleParams, optional
        Table I when ``None``.
    points : int
        Sub-intervals per sample, at least; per sample at least as many as the plant's own RK4
        sub-steps at that speed (:func:`mpcbook.model.plant_substeps`), rounded up to a power of
        two, at most 1024.

    Returns
    -------
    numpy.ndarray, shape (M, 6)
        The dense path, samples included; its times are :func:`dense_times`.
    """
    rows, _ = _dense_rows(states, inputs, ts, params or VehicleParams(), points)
    return np.vstack([*rows, states[-1:]])


def dense_times(states: np.ndarray, inputs: np.ndarray, ts: float,
                params: VehicleParams | None = None, points: int = 32) -> np.ndarray:
    """Times of the rows of :func:`dense_path` (same arguments), s: ``k ts + j ts / n_k``, then ``K ts``.

    Returns
    -------
    numpy.ndarray, shape (M,)
    """
    p = params or VehicleParams()
    parts = [k * ts + ts * np.arange(n) / n for k, n in enumerate(_substeps(states, len(inputs), ts, p, points))]
    return np.concatenate([*parts, [len(inputs) * ts]])


def _segment_distance(P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from point ``c`` (or, row by row, from the points ``c``) to each segment ``P[j] -> P[j+1]``."""
    a, b = P[:-1], P[1:]
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", c - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    proj = a + t[:, None] * d
    return np.hypot(*(proj - c).T)


def path_clearance(path_xy: np.ndarray, obstacles: tuple[Obstacle, ...] | list[Obstacle],
                   times: np.ndarray | None = None, segments: np.ndarray | None = None) -> list[float]:
    """Smallest distance from each obstacle's centre to the path minus its radius, m.

    Parameters
    ----------
    path_xy : numpy.ndarray, shape (M, 2)
        Positions, m (a dense path: the segments between them are taken as straight).
    obstacles : sequence of Obstacle
    times : numpy.ndarray, shape (M,), optional
        Time of each position, s; required when an obstacle moves (its centre then moves
        linearly along each segment, and the distance is taken on the relative path).
    segments : numpy.ndarray of bool, shape (M - 1,), optional
        Which consecutive pairs are segments of the path (default: all); pieces of a path
        given one after the other leave out the pairs that join two pieces.
    """
    out = []
    for o in obstacles:
        P, c = path_xy, o.center
        if o.moving:
            if times is None:
                raise ValueError("path_clearance: a moving obstacle needs the time of each path point")
            P, c = path_xy - o.center_at(times), np.zeros(2)
        if len(P) == 1:
            d = np.hypot(*(P[0] - c))
        else:
            dist = _segment_distance(P, c)
            d = (dist if segments is None else dist[segments]).min()
        out.append(float(d - o.radius))
    return out


def road_violation(states: np.ndarray, reference: np.ndarray, width_right: float,
                   width_left: float) -> float:
    """How far eq. (4) at the samples leaves ``[-R_1, R_2]`` (0 when never), m."""
    n = min(len(states), len(reference))
    e = lateral_error(states[:n, 0], states[:n, 1], reference[:n, 0], reference[:n, 1], reference[:n, 4])
    return float(max(0.0, np.max(e - width_left), np.max(-width_right - e)))


def _signed_nearest(points: np.ndarray, a: np.ndarray, d: np.ndarray, L2: np.ndarray,
                    candidates: np.ndarray) -> np.ndarray:
    """Signed distance (positive to the left) from each point to its nearest candidate segment."""
    A, D = a[candidates], d[candidates]  # (m, K, 2)
    rel = points[:, None, :] - A
    t = np.clip(np.einsum("mkj,mkj->mk", rel, D) / L2[candidates], 0.0, 1.0)
    gap = rel - t[..., None] * D
    dist = np.hypot(gap[..., 0], gap[..., 1])
    j = np.argmin(dist, axis=1)
    rows = np.arange(len(points))
    cross = D[rows, j, 0] * rel[rows, j, 1] - D[rows, j, 1] * rel[rows, j, 0]
    return np.sign(cross) * dist[rows, j]


class _Polyline:
    """Signed distances (positive to the left) from points to a polyline, through a k-d tree built once.

    Exact: each point's nearest segment is searched among the ``K`` segments whose midpoints are
    nearest; a point for which those ``K`` cannot contain it (the ``K``-th midpoint is farther than
    the nearest midpoint plus half the longest segment) is checked against every segment. Each
    point's distance is computed on its own, so points given in batches get the same values.
    """

    def __init__(self, road_xy: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        road_xy = np.asarray(road_xy, dtype=float)
        self.a, b = road_xy[:-1], road_xy[1:]
        self.d = b - self.a
        self.L2 = np.einsum("ij,ij->i", self.d, self.d)
        self.half = 0.5 * float(np.sqrt(self.L2.max()))
        self.K = min(16, len(self.a))
        self.tree = cKDTree(0.5 * (self.a + b))

    def signed(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of each point to its nearest segment, m."""
        a, d, L2, K = self.a, self.d, self.L2, self.K
        dist_mid, idx = self.tree.query(points, k=K)
        idx = idx.reshape(len(points), K)
        dist_mid = dist_mid.reshape(len(points), K)
        signed = _signed_nearest(points, a, d, L2, idx)
        unsure = np.flatnonzero(dist_mid[:, -1] <= dist_mid[:, 0] + self.half) if K < len(a) else np.array([], int)
        for chunk in np.array_split(unsure, max(1, len(unsure) // 500)):
            if chunk.size:
                every = np.broadcast_to(np.arange(len(a)), (chunk.size, len(a)))
                signed[chunk] = _signed_nearest(points[chunk], a, d, L2, every)
        return signed

    def excess(self, points: np.ndarray, width_right: float, width_left: float) -> float:
        """The largest distance by which a point leaves the band ``[-R_1, R_2]`` (negative: inside), m."""
        signed = self.signed(np.asarray(points, dtype=float).reshape(-1, 2))
        return max(float(np.max(signed - width_left)), float(np.max(-width_right - signed)))


def polyline_violation(path_xy: np.ndarray, road_xy: np.ndarray, width_right: float,
                       width_left: float) -> float:
    """How far a path leaves the band around the reference polyline (signed distance), m.

    Exact: each point's nearest segment is searched among the ``K`` segments whose midpoints
    are nearest (a k-d tree); a point for which those ``K`` cannot contain it (the ``K``-th
    midpoint is farther than the nearest midpoint plus half the longest segment) is checked
    against every segment.
    """
    return max(0.0, _Polyline(road_xy).excess(path_xy, width_right, width_left))


def rms_position_error(states: np.ndarray, reference: np.ndarray) -> float:
    """RMS of ``|(X, Y) - (X_ref, Y_ref)|`` over the samples, m."""
    n = min(len(states), len(reference))
    return float(np.sqrt(np.mean(np.sum((states[:n, :2] - reference[:n, :2]) ** 2, axis=1))))


def solve_time_stats(times: np.ndarray | list[float]) -> dict:
    """Mean, median, min and max of the per-step solve times, s."""
    t = np.asarray(times, dtype=float)
    if t.size == 0:
        return {"mean": 0.0, "median": 0.0, "min": 0.0, "max": 0.0}
    return {"mean": float(t.mean()), "median": float(np.median(t)), "min": float(t.min()),
            "max": float(t.max())}


def steering_quality(inputs: np.ndarray, delta_max: float, a_bounds: tuple[float, float],
                     rate: tuple[float, float], tol: float = 1e-6) -> dict:
    """Peak ``|delta|`` (rad), sign changes of the steering rate, and how often the limits bind.

    Sign changes count only steering rates above 1e-4 rad per sample (numerical wobble is not
    steering); a limit counts as reached within ``tol`` of it: ``|delta|`` of ``delta_max``, ``a`` of
    ``a_bounds``, and per step the change of ``delta`` or of ``a`` of ``rate`` (rad, m/s^2 per sample).
    """
    u = np.asarray(inputs, dtype=float).reshape(-1, 2)
    if len(u) == 0:
        return {"peak_abs_delta_rad": 0.0, "steering_rate_sign_changes": 0,
                "delta_limit_steps": 0, "accel_limit_steps": 0, "rate_limit_steps": 0}
    d_rate = np.diff(u[:, 0])
    signs = np.sign(d_rate[np.abs(d_rate) > 1e-4])
    return {
        "peak_abs_delta_rad": float(np.max(np.abs(u[:, 0]))),
        "steering_rate_sign_changes": int(np.sum(signs[1:] != signs[:-1])) if len(signs) > 1 else 0,
        "delta_limit_steps": int(np.sum(np.abs(u[:, 0]) >= delta_max - tol)),
        "accel_limit_steps": int(np.sum((u[:, 1] <= a_bounds[0] + tol) | (u[:, 1] >= a_bounds[1] - tol))),
        "rate_limit_steps": int(np.sum((np.abs(np.diff(u[:, 0])) >= rate[0] - tol)
                                       | (np.abs(np.diff(u[:, 1])) >= rate[1] - tol))),
    }


class PathMetrics:
    """The dense-path figures of a run that grows step by step, each sample's interval integrated once.

    :func:`summarize` is this object fed a whole run at once; the closed loop
    (:func:`mpcbook.simulate.run_closed_loop`) feeds it the new samples whenever it writes a
    checkpoint, so a long run's summaries cost what its new samples cost, not what the whole run
    does. Every figure is a minimum or maximum over the intervals (or over points), each computed on
    its own, so fed in batches or at once the figures are the same to the last bit.

    Parameters
    ----------
    ts : float
        Sample time, s.
    obstacles : sequence of Obstacle
    road_xy : numpy.ndarray, shape (n, 2), optional
        The reference polyline, for ``max_road_violation_path_m``.
    width_right, width_left : float
        ``R_1``, ``R_2``, m.
    params : VehicleParams, optional
        Table I when ``None``.
    points : int
        Sub-intervals per sample of the dense path (:func:`dense_path`).

    Attributes
    ----------
    samples : int
        Intervals integrated so far.
    """

    def __init__(self, ts: float, obstacles, road_xy: np.ndarray | None = None, width_right: float = 0.0,
                 width_left: float = 0.0, params: VehicleParams | None = None, points: int = 32) -> None:
        self.ts, self.obstacles = ts, list(obstacles)
        self.width_right, self.width_left = width_right, width_left
        self.params, self.points = params or VehicleParams(), points
        self.polyline = None if road_xy is None else _Polyline(road_xy)
        self.samples = 0
        self._clearance = [math.inf] * len(self.obstacles)
        self._excess = -math.inf

    def extend(self, states: np.ndarray, inputs: np.ndarray) -> None:
        """Integrate the intervals not seen yet: ``states`` (K + 1, 6) and ``inputs`` (K, 2) are the run so far."""
        states = np.asarray(states, dtype=float)
        inputs = np.asarray(inputs, dtype=float).reshape(-1, 2)
        if len(inputs) <= self.samples:
            return
        rows, times = _dense_rows(states, inputs, self.ts, self.params, self.points, self.samples)
        ends = states[self.samples + 1:len(inputs) + 1]
        if self.obstacles:
            # each interval's points and the next sample: the segments of the dense path it contributes
            P = np.vstack([np.vstack([r, e[None]]) for r, e in zip(rows, ends, strict=True)])
            T = np.concatenate([np.append(t, (k + 1) * self.ts) for k, t in enumerate(times, self.samples)])
            inner = np.concatenate([np.append(np.ones(len(r), bool), False) for r in rows])[:-1]  # not end -> next
            for j, clear in enumerate(path_clearance(P[:, :2], self.obstacles, T, segments=inner)):
                self._clearance[j] = min(self._clearance[j], clear)
        if self.polyline is not None:
            # The distance to the polyline is 1-Lipschitz, and a point leaves the band by at most its
            # distance minus the narrower width: an interval whose points all lie within r of a sample at
            # distance d, with d + r below that width, cannot leave the band and is not searched.
            # max(0, .) of what is searched is then the figure of all points, exactly.
            starts = states[self.samples:len(inputs), :2]
            d = np.abs(self.polyline.signed(starts))
            reach = np.array([np.sqrt(np.max(np.sum((r[:, :2] - q) ** 2, axis=1))) for r, q in zip(rows, starts,
                                                                                                    strict=True)])
            near = d + reach >= min(self.width_right, self.width_left)
            if np.any(near):
                pts = np.vstack([r for r, keep in zip(rows, near, strict=True) if keep])[:, :2]
                self._excess = max(self._excess, self.polyline.excess(pts, self.width_right, self.width_left))
        self.samples = len(inputs)

    def clearances(self, states: np.ndarray) -> list[float]:
        """Clearance of each obstacle on the dense path so far, m (:func:`path_clearance`)."""
        if self.samples == 0:
            return path_clearance(np.asarray(states, float)[:1, :2], self.obstacles, np.zeros(1))
        return list(self._clearance)

    def road_violation_path(self, states: np.ndarray) -> float:
        """``max_road_violation_path_m`` so far (:func:`polyline_violation` of the dense path, the last sample
        included; intervals that provably stay inside the band are not searched), m."""
        last = self.polyline.excess(np.asarray(states, float)[-1:, :2], self.width_right, self.width_left)
        return max(0.0, self._excess, last)


def tyre_usage(states: np.ndarray, inputs: np.ndarray,
               params: VehicleParams | None = None) -> dict[str, np.ndarray]:
    """Per step: the slip angles and the lateral acceleration of eq. (3) at the sample, under the step's input.

    Parameters
    ----------
    states : numpy.ndarray, shape (K + 1, 6)
        Sampled plant states (the last one has no input and is left out).
    inputs : numpy.ndarray, shape (K, 2)
        Applied inputs ``[delta, a]``, rad and m/s^2.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    dict
        ``slip_front_rad``, ``slip_rear_rad`` (:func:`mpcbook.model.slip_angles`) and
        ``lateral_accel_mps2``, the body-frame lateral acceleration ``vy_dot + omega vx =
        2 (F_yf cos(delta) + F_yr) / m`` (eq. 3d), m/s^2; arrays of shape (K,).
    """
    p = params or VehicleParams()
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 2)
    z = np.asarray(states, dtype=float)[: len(inputs)].T
    u = inputs.T
    alpha_f, alpha_r = slip_angles(z, u, p)
    F_yf, F_yr = tyre_forces(z, u, p)
    return {"slip_front_rad": np.asarray(alpha_f, float), "slip_rear_rad": np.asarray(alpha_r, float),
            "lateral_accel_mps2": np.asarray(2.0 / p.m * (F_yf * np.cos(u[0]) + F_yr), float)}


def model_validity(states: np.ndarray, inputs: np.ndarray, params: VehicleParams | None = None) -> dict:
    """Whether a run stays where the linear tyre of eq. (3) is a fair model (``summary.model_validity``).

    A step is *beyond* the model when a slip angle exceeds the tyre's linear range
    (``VehicleParams.slip_linear``) or the lateral acceleration exceeds the friction limit ``mu g``
    (``VehicleParams.mu``); the run is ``valid`` when no step is. Figures of :func:`tyre_usage`.

    Returns
    -------
    dict
        ``valid`` (bool), ``max_abs_slip_front_rad``, ``max_abs_slip_rear_rad`` (rad),
        ``max_lateral_accel_mps2`` (m/s^2, absolute), ``slip_limit_rad`` and ``friction_limit_mps2``
        (the limits used) and ``steps_beyond`` (int).
    """
    p = params or VehicleParams()
    use = tyre_usage(states, inputs, p)
    af, ar, ay = (np.abs(use[k]) for k in ("slip_front_rad", "slip_rear_rad", "lateral_accel_mps2"))
    limit = p.mu * GRAVITY
    beyond = (af > p.slip_linear) | (ar > p.slip_linear) | (ay > limit)

    def peak(v: np.ndarray) -> float:
        return float(v.max()) if v.size else 0.0

    return {"valid": not bool(beyond.any()), "max_abs_slip_front_rad": peak(af), "max_abs_slip_rear_rad": peak(ar),
            "max_lateral_accel_mps2": peak(ay), "slip_limit_rad": float(p.slip_linear),
            "friction_limit_mps2": float(limit), "steps_beyond": int(beyond.sum())}


def summarize(states: np.ndarray, inputs: np.ndarray, reference: np.ndarray, statuses: list[str],
              solve_times: list[float], ts: float, obstacles, width_right: float, width_left: float,
              road_xy: np.ndarray | None = None, params: VehicleParams | None = None,
              limits: dict | None = None, path: PathMetrics | None = None) -> dict:
    """The ``summary`` block of ``result.json`` (docs/file-formats.md), plus a few extra figures.

    ``path`` carries the dense-path figures of the samples integrated before (the closed loop's
    running :class:`PathMetrics`); without it they are computed here for the whole run.
    """
    states = np.asarray(states, dtype=float)
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 2)
    if path is None:
        path = PathMetrics(ts, obstacles, road_xy, width_right, width_left, params)
    path.extend(states, inputs)
    clearances = path.clearances(states)
    min_clear = min(clearances) if clearances else None
    summary = {
        "steps": int(len(inputs)),
        "failures": int(sum(s not in OK_STATUSES for s in statuses)),
        "collision": bool(min_clear is not None and min_clear < 0.0),
        "min_clearance_m": None if min_clear is None else float(min_clear),
        "max_road_violation_m": road_violation(states, reference, width_right, width_left),
        "rms_position_error_m": rms_position_error(states, reference),
        "solve_time_s": solve_time_stats(solve_times),
        "clearance_per_obstacle_m": [float(c) for c in clearances],
        "status_counts": {s: int(sum(x == s for x in statuses)) for s in sorted(set(statuses))},
    }
    if road_xy is not None:
        summary["max_road_violation_path_m"] = path.road_violation_path(states)
    if limits is not None:
        summary["steering"] = steering_quality(inputs, **limits)
    summary["model_validity"] = model_validity(states, inputs, params)
    return summary
