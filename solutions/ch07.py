"""Reference solutions of chapter 7's exercises (tested in tests/test_exercises_ch07.py)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from mpcbook.lpv import continuous_matrices
from mpcbook.params import VehicleParams


def critical_euler_speed(ts: float, params: VehicleParams) -> float:
    """Lowest root of ``rho(I + ts A_lat(vx)) - 1`` with Brent's method, m/s."""

    def excess(vx: float) -> float:
        A_c, _ = continuous_matrices((vx, 0.0, 0.0, 0.0), params)
        A_lat = A_c[np.ix_([3, 5], [3, 5])]  # (vy, omega) block
        return float(np.max(np.abs(np.linalg.eigvals(np.eye(2) + ts * A_lat)))) - 1.0

    grid = np.geomspace(0.01, 100.0, 400)
    values = [excess(v) for v in grid]
    for lo, hi, f_lo, f_hi in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if f_lo >= 0.0 > f_hi:
            return brentq(excess, lo, hi, xtol=1e-12)
    raise ValueError("no crossing found")


def finite_horizon_gain(A, B, Q, R, P, N) -> np.ndarray:
    """``K_0`` by backward Riccati recursion from ``P_N = P``."""
    Pi = np.asarray(P, dtype=float)
    K = None
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ Pi @ B, B.T @ Pi @ A)
        Pi = Q + A.T @ Pi @ (A - B @ K)
    return K


def understeer_gradient(params: VehicleParams) -> float:
    """``K_us = m / (2 L) (l_r / C_af - l_f / C_ar)``, rad per (m/s^2)."""
    L = params.l_f + params.l_r
    return params.m / (2.0 * L) * (params.l_r / params.C_af - params.l_f / params.C_ar)
