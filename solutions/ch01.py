"""Reference solutions of chapter 1's exercises (tested in tests/test_exercises_ch01.py)."""

from __future__ import annotations

import numpy as np

from mpcbook.params import VehicleParams


def slip_angles(z: np.ndarray, u: np.ndarray, params: VehicleParams) -> tuple[float, float]:
    """Front and rear slip angles (Sec. II-A), rad."""
    _, _, vx, vy, _, omega = z
    delta = u[0]
    alpha_f = delta - (vy + params.l_f * omega) / vx
    alpha_r = (params.l_r * omega - vy) / vx
    return alpha_f, alpha_r


def dynamics(z: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Eq. (3) written out for the car ``params``."""
    _, _, vx, vy, psi, omega = z
    delta, a = u
    alpha_f, alpha_r = slip_angles(z, u, params)
    F_yf, F_yr = params.C_af * alpha_f, params.C_ar * alpha_r
    return np.array([
        vx * np.cos(psi) - vy * np.sin(psi),  # (3a)
        vx * np.sin(psi) + vy * np.cos(psi),  # (3b)
        omega * vy + a,  # (3c)
        -omega * vx + 2.0 / params.m * (F_yf * np.cos(delta) + F_yr),  # (3d)
        omega,  # (3e)
        2.0 / params.I_z * (params.l_f * F_yf - params.l_r * F_yr),  # (3f)
    ])


def euler_amplification(vx: float, ts: float, params: VehicleParams) -> float:
    """Largest ``|1 + ts lambda|`` over the lateral modes at speed ``vx`` (m/s), step ``ts`` (s).

    Builds the lateral block of eq. (12) at ``delta = 0``; eigenvalues by ``numpy.linalg.eigvals``.
    """
    bf, br, gf, gr = params.beta_f, params.beta_r, params.gamma_f, params.gamma_r
    A = np.array([[-(bf + br) / vx, -vx - (bf * params.l_f - br * params.l_r) / vx],
                  [(gr - gf) / vx, -(gf * params.l_f + gr * params.l_r) / vx]])
    return float(np.max(np.abs(1.0 + ts * np.linalg.eigvals(A))))
