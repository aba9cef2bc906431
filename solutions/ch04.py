"""Reference solutions of chapter 4's exercises (tested in tests/test_exercises_ch04.py)."""

from __future__ import annotations

import math

import numpy as np


def nmpc_cost(Z: np.ndarray, U: np.ndarray, Z_ref: np.ndarray, Q: np.ndarray, R: np.ndarray,
              P: np.ndarray) -> float:
    """Eq. (11a): stage terms for i = 0..N-1 (states and inputs) plus the terminal term."""
    E = Z - Z_ref
    N = len(U)
    stage = np.einsum("ij,jk,ik->", E[:N], Q, E[:N]) + np.einsum("ij,jk,ik->", U, R, U)
    return float(stage + E[N] @ P @ E[N])


def chord_radius(r: float, L: float) -> float:
    """Both ends at ``sqrt(r^2 + (L/2)^2)``: the worst chord's midpoint is then at exactly ``r``."""
    return math.sqrt(r**2 + (L / 2) ** 2)


def admissible_input(u: np.ndarray, u_prev: np.ndarray, mpc) -> np.ndarray:
    """Clip to the intersection of Table II's box and the rate box around ``u_prev``."""
    lo = np.maximum(mpc.input_lower, u_prev - mpc.input_rate)
    hi = np.minimum(mpc.input_upper, u_prev + mpc.input_rate)
    return np.clip(u, lo, hi)
