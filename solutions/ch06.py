"""Reference solutions of chapter 6's exercises (tested in tests/test_exercises_ch06.py)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from mpcbook.model import dynamics


def min_clearance(states: np.ndarray, inputs: np.ndarray, ts: float, obstacle) -> float:
    """Distance from the centre to the continuous path minus the radius: each interval is
    re-integrated with solve_ivp under its held input and sampled densely."""
    c = np.array([obstacle.x, obstacle.y])
    pts = [states[:1, :2]]
    for k, u in enumerate(inputs):
        sol = solve_ivp(lambda t, z, u=u: dynamics(z, u), (0.0, ts), states[k], method="DOP853",
                        rtol=1e-10, atol=1e-10, dense_output=True)
        pts.append(sol.sol(np.linspace(0.0, ts, 65)[1:]).T[:, :2])
    P = np.vstack(pts)
    a, d = P[:-1], np.diff(P, axis=0)
    t = np.clip(np.einsum("ij,ij->i", c - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
    return float(np.min(np.hypot(*(a + t[:, None] * d - c).T)) - obstacle.radius)


def road_violation(states: np.ndarray, reference: np.ndarray, R1: float, R2: float) -> float:
    """How far eq. (4) at the samples leaves [-R1, R2]."""
    psi = reference[:, 4]
    e = -np.sin(psi) * (states[:, 0] - reference[:, 0]) + np.cos(psi) * (states[:, 1] - reference[:, 1])
    return float(max(0.0, np.max(e - R2), np.max(-R1 - e)))


def solve_time_table(nmpc_times: np.ndarray, lpvmpc_times: np.ndarray):
    """(average, maximum, minimum) of each, and the NMPC / LPVMPC ratio of the averages."""
    def row(t):
        return np.array([np.mean(t), np.max(t), np.min(t)])
    return row(nmpc_times), row(lpvmpc_times), float(np.mean(nmpc_times) / np.mean(lpvmpc_times))
