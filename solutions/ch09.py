"""Reference solutions of chapter 9's exercises (tested in tests/test_exercises_ch09.py)."""

from __future__ import annotations

import numpy as np


def meeting_point(obstacle, reference: np.ndarray, ts: float):
    """The row k minimising |r_k - c(k ts)|, and c(k ts)."""
    t = ts * np.arange(len(reference))
    cx, cy = obstacle.x + obstacle.vx * t, obstacle.y + obstacle.vy * t
    k = int(np.argmin(np.hypot(reference[:, 0] - cx, reference[:, 1] - cy)))
    return k, np.array([cx[k], cy[k]])


def moving_clearance(path_xy: np.ndarray, times: np.ndarray, obstacle) -> float:
    """Distance from the origin to the piecewise-linear relative path p(t) - c(t), minus the radius."""
    q = path_xy - np.column_stack([obstacle.x + obstacle.vx * times, obstacle.y + obstacle.vy * times])
    a, d = q[:-1], np.diff(q, axis=0)
    L2 = np.einsum("ij,ij->i", d, d)
    s = np.clip(-np.einsum("ij,ij->i", a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    return float(np.min(np.hypot(*(a + s[:, None] * d).T)) - obstacle.radius)
