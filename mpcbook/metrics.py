"""Figures of merit of a closed-loop run (CONTRACT.md ``summary``).

Everything here is computed from the raw ``states`` and ``inputs`` alone, so that an
outside check can re-derive it:

* the plant path **between** samples is re-integrated from each ``states[k]`` under the
  held ``inputs[k]`` (:func:`dense_path`), and the clearance is the distance from the
  obstacle centre to that path, taken segment by segment, minus the radius;
* the road violation is how far the lateral error of eq. (4) of each sample, measured
  against the reference row of the same sample, leaves ``[-R_1, R_2]``; the summary
  also reports the same on the dense path against the nearest point of the
  reference polyline (``max_road_violation_path_m``);
* the RMS position error is over the samples.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .constraints import Obstacle, lateral_error
from .model import plant_substeps, rk4_step
from .params import VehicleParams

__all__ = ["dense_path", "path_clearance", "road_violation", "polyline_violation",
           "rms_position_error", "solve_time_stats", "steering_quality", "summarize"]

OK_STATUSES = ("optimal", "optimal_inaccurate")


@lru_cache(maxsize=8)
def _rk4_dense(n_sub: int, params: VehicleParams) -> ca.Function:
    z = ca.SX.sym("z", 6)
    u = ca.SX.sym("u", 2)
    ts = ca.SX.sym("ts")
    step = ca.Function("rk4", [z, u, ts], [rk4_step(z, u, ts / n_sub, params)])
    out = [z]
    for _ in range(n_sub):
        out.append(step(out[-1], u, ts))
    return ca.Function("dense", [z, u, ts], [ca.horzcat(*out)])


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
        The dense path, samples included.
    """
    p = params or VehicleParams()
    rows = []
    for k in range(len(inputs)):
        n = max(points, plant_substeps(float(states[k, 2]), ts, p))
        n = 1 << (n - 1).bit_length()
        n = min(n, 1024)
        seg = np.asarray(_rk4_dense(n, p)(states[k], inputs[k], ts)).T
        rows.append(seg[:-1])
    rows.append(states[-1:])
    return np.vstack(rows)


def _segment_distance(P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from point ``c`` to each segment ``P[j] -> P[j+1]``."""
    a, b = P[:-1], P[1:]
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", c - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    proj = a + t[:, None] * d
    return np.hypot(*(proj - c).T)


def path_clearance(path_xy: np.ndarray, obstacles: tuple[Obstacle, ...] | list[Obstacle]) -> list[float]:
    """Smallest distance from each obstacle's centre to the path minus its radius, m."""
    if len(path_xy) == 1:
        return [float(np.hypot(*(path_xy[0] - o.center)) - o.radius) for o in obstacles]
    return [float(_segment_distance(path_xy, o.center).min() - o.radius) for o in obstacles]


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


def polyline_violation(path_xy: np.ndarray, road_xy: np.ndarray, width_right: float,
                       width_left: float) -> float:
    """How far a path leaves the band around the reference polyline (signed distance), m.

    Exact: each point's nearest segment is searched among the ``K`` segments whose midpoints
    are nearest (a k-d tree); a point for which those ``K`` cannot contain it (the ``K``-th
    midpoint is farther than the nearest midpoint plus half the longest segment) is checked
    against every segment.
    """
    from scipy.spatial import cKDTree

    a, b = road_xy[:-1], road_xy[1:]
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    half = 0.5 * float(np.sqrt(L2.max()))
    K = min(16, len(a))
    dist_mid, idx = cKDTree(0.5 * (a + b)).query(path_xy, k=K)
    idx = idx.reshape(len(path_xy), K)
    dist_mid = dist_mid.reshape(len(path_xy), K)
    signed = _signed_nearest(path_xy, a, d, L2, idx)
    unsure = np.flatnonzero(dist_mid[:, -1] <= dist_mid[:, 0] + half) if K < len(a) else np.array([], int)
    for chunk in np.array_split(unsure, max(1, len(unsure) // 500)):
        if chunk.size:
            every = np.broadcast_to(np.arange(len(a)), (chunk.size, len(a)))
            signed[chunk] = _signed_nearest(path_xy[chunk], a, d, L2, every)
    worst = max(float(np.max(signed - width_left)), float(np.max(-width_right - signed)))
    return max(0.0, worst)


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


def summarize(states: np.ndarray, inputs: np.ndarray, reference: np.ndarray, statuses: list[str],
              solve_times: list[float], ts: float, obstacles, width_right: float, width_left: float,
              road_xy: np.ndarray | None = None, params: VehicleParams | None = None,
              limits: dict | None = None) -> dict:
    """The ``summary`` block of ``result.json`` (CONTRACT.md), plus a few extra figures."""
    states = np.asarray(states, dtype=float)
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 2)
    path = dense_path(states, inputs, ts, params) if len(inputs) else states
    clearances = path_clearance(path[:, :2], list(obstacles))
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
        summary["max_road_violation_path_m"] = polyline_violation(path[:, :2], road_xy, width_right,
                                                                  width_left)
    if limits is not None:
        summary["steering"] = steering_quality(inputs, **limits)
    return summary
