"""Reference solutions of chapter 5's exercises (tested in tests/test_exercises_ch05.py)."""

from __future__ import annotations

import numpy as np


def shifted_schedule(states: np.ndarray, inputs: np.ndarray, vx_min: float) -> np.ndarray:
    """Algorithm 1, line 8: step i of the next sample takes the plan's step i + 1 (last input repeated)."""
    N = len(inputs)
    z_next = states[1:N + 1]  # z_{1|k} .. z_{N|k}
    u_next = np.vstack([inputs[1:], inputs[-1:]])  # u_{1|k} .. u_{N-1|k}, u_{N-1|k}
    return np.column_stack([np.maximum(z_next[:, 2], vx_min), z_next[:, 3], u_next[:, 0], z_next[:, 4]])


def lean_objective(z_ref: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, float]:
    """(z - r)' W (z - r) = z' W z - 2 (W r)' z + r' W r."""
    return -2.0 * W @ z_ref, float(z_ref @ W @ z_ref)


def rate_rows(N: int, u_prev: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row block i reads u_i - u_{i-1} (u_{-1} = u_prev moved into the bounds); m = len(rate) inputs."""
    m = len(rate)
    D = np.eye(m * N) - np.eye(m * N, k=-m)
    lo = -np.tile(rate, N)
    hi = np.tile(rate, N)
    lo[:m] += u_prev
    hi[:m] += u_prev
    return D, lo, hi


def condensed_prediction(A: np.ndarray, B: np.ndarray, c: np.ndarray,
                         z0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z_{1..N} = Phi z0 + Gamma u + w: block row i is z_{i+1} = A_i z_i + B_i u_i + c_i applied to block row i - 1."""
    N, n, m = B.shape
    Phi, Gamma, w = np.zeros((N * n, n)), np.zeros((N * n, N * m)), np.zeros(N * n)
    prev_Phi, prev_Gamma, prev_w = np.eye(n), np.zeros((n, N * m)), np.zeros(n)  # z_0 = z0
    for i in range(N):
        rows = slice(n * i, n * (i + 1))
        Phi[rows] = A[i] @ prev_Phi
        Gamma[rows] = A[i] @ prev_Gamma
        Gamma[rows, m * i:m * (i + 1)] += B[i]
        w[rows] = A[i] @ prev_w + c[i]
        prev_Phi, prev_Gamma, prev_w = Phi[rows], Gamma[rows], w[rows]
    return Phi, Gamma, w
