"""Reference solutions of chapter 2's exercises (tested in tests/test_exercises_ch02.py)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from mpcbook.params import VehicleParams


def lpv_matrices(p: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ``A_c(p)``, ``B_c(p)`` of eq. (12) written out, ``p = (vx, vy, delta, psi)``."""
    vx, vy, delta, psi = p
    P = params
    bf, br, gf, gr = P.beta_f, P.beta_r, P.gamma_f, P.gamma_r
    a44 = -(bf * np.cos(delta) + br) / vx
    a46 = -vx - (bf * np.cos(delta) * P.l_f - br * P.l_r) / vx
    a64 = (gr - gf) / vx
    a66 = -(gf * P.l_f + gr * P.l_r) / vx
    A = np.zeros((6, 6))
    A[0, 2], A[0, 3] = np.cos(psi), -np.sin(psi)
    A[1, 2], A[1, 3] = np.sin(psi), np.cos(psi)
    A[2, 5] = vy
    A[3, 3], A[3, 5] = a44, a46
    A[4, 5] = 1.0
    A[5, 3], A[5, 5] = a64, a66
    B = np.zeros((6, 2))  # 6 x 2: columns u = [delta, a]
    B[3, 0], B[5, 0], B[2, 1] = bf * np.cos(delta), gf, 1.0
    return A, B


def discrete_matrices(p: np.ndarray, ts: float, method: str, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Euler (eq. 13) or zero-order-hold discretisation of :func:`lpv_matrices`."""
    A_c, B_c = lpv_matrices(p, params)
    if method == "euler":
        return np.eye(6) + ts * A_c, ts * B_c
    M = np.zeros((8, 8))
    M[:6, :6], M[:6, 6:] = A_c, B_c
    E = expm(M * ts)
    return E[:6, :6], E[:6, 6:]


def coupled_matrices(p: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """A second exact embedding: ``vx sin(psi) = (vx sin(psi) / psi) psi`` in eq. (3b), and
    ``-vy sin(psi) = (-vy sin(psi) / psi) psi`` in eq. (3a).

    ``np.sinc`` is the normalised sinc, ``np.sinc(x) = sin(pi x) / (pi x)``, so
    ``np.sinc(psi / pi) = sin(psi) / psi``, which is 1 (not NaN) at ``psi = 0``.
    """
    vx, vy, _, psi = p
    A, B = lpv_matrices(p, params)
    sinc = np.sinc(psi / np.pi)
    A[0, 3], A[0, 4] = 0.0, -vy * sinc  # X_dot = vx cos(psi) + (-vy sin(psi)/psi) psi
    A[1, 2], A[1, 4] = 0.0, vx * sinc  # Y_dot = (vx sin(psi)/psi) psi + vy cos(psi)
    return A, B
