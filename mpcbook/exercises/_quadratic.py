"""Objectives of the form of eq. (11a): a check's expected value and a diagnosis of which term is wrong.

``J = sum_{i<N} (e_i' Q e_i + u_i' R u_i) + e_N' P e_N`` with ``e_i = z_i - z_ref_i`` is one
quadratic form ``v' W v`` of the stacked ``v = [e_0, ..., e_N, u_0, ..., u_{N-1}]`` with the
block-diagonal ``W = blkdiag(Q, ..., Q, P, R, ..., R)``; the checks compute it that way.
When an answer disagrees, :func:`first_wrong_term` probes it (one entry of ``e_i`` or ``u_i``
set, everything else at the reference) and names the first term whose weight is wrong.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import block_diag

from ..params import INPUT_NAMES, STATE_NAMES

__all__ = ["quadratic_cost", "first_wrong_term"]


def quadratic_cost(E: np.ndarray, U: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray) -> float:
    """``v' W v`` for ``E`` (N + 1, n) and ``U`` (N, m) with the block-diagonal weights of eq. (11a)."""
    N = U.shape[0]
    W = block_diag(*([Q] * N + [P] + [R] * N))
    v = np.concatenate([E.ravel(), U.ravel()])
    return float(v @ W @ v)


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * (1.0 + abs(b))


def first_wrong_term(J: Callable[[np.ndarray, np.ndarray], float], N: int, Q: np.ndarray, R: np.ndarray,
                     P: np.ndarray, last: str = "N") -> str:
    """Which term of the student's objective ``J(E, U)`` is wrong, in words (``""`` if no probe finds one).

    ``last`` is how the statement calls the final index (``"N"`` for a plan, ``"K"`` for a run).
    """
    n, m = Q.shape[0], R.shape[0]
    E0, U0 = np.zeros((N + 1, n)), np.zeros((N, m))
    if not _close(J(E0, U0), 0.0):
        return ("J is not 0 for a plan that follows the reference exactly with zero inputs: there must be no "
                "constant term.")
    probe_e = E0.copy()
    probe_e[0, 0] = 1.0
    one, two = J(probe_e, U0), J(2.0 * probe_e, U0)
    if _close(two, 2.0 * one) and not _close(one, 0.0):
        return "J doubles when the error doubles: the norms are not squared (x' W x, not sqrt(x' W x))."
    for i in range(N + 1):
        weight, label = (P, f"the terminal term (i = {last}, weight P)") if i == N else \
            (Q, f"the state term of step i = {i} (weight Q)")
        for j in range(n):
            probe = E0.copy()
            probe[i, j] = 1.0
            got, expected = J(probe, U0), float(weight[j, j])
            if not _close(got, expected):
                if i == N and _close(got, float(Q[j, j])):
                    reason = "it uses Q instead of P"
                elif i == N and _close(got, float(Q[j, j] + P[j, j])):
                    reason = f"the stage sum runs to i = {last} as well (the last error is counted with Q and P)"
                elif _close(got, 0.0):
                    reason = ("it is missing: the sum starts at i = 0" if i == 0 else "it is missing")
                else:
                    reason = f"with e_{i}[{STATE_NAMES[j]}] = 1 and everything else zero J is {got:.6g}"
                return f"{label} is wrong: {reason} (expected {expected:.6g} from that probe)."
    for i in range(N):
        for j in range(m):
            probe = U0.copy()
            probe[i, j] = 1.0
            got, expected = J(E0, probe), float(R[j, j])
            if not _close(got, expected):
                reason = "it is missing" if _close(got, 0.0) else \
                    f"with u_{i}[{INPUT_NAMES[j]}] = 1 and everything else zero J is {got:.6g}"
                return f"the input term of step i = {i} (weight R) is wrong: {reason} (expected {expected:.6g})."
    for weight, rows, label in ((Q, 0, "Q"), (P, N, "P")):
        for j in range(n):
            for k in range(j + 1, n):
                if weight[j, k] != 0.0:
                    probe = E0.copy()
                    probe[rows, [j, k]] = 1.0
                    expected = float(weight[j, j] + weight[k, k] + 2.0 * weight[j, k])
                    if not _close(J(probe, U0), expected):
                        return (f"the off-diagonal entries of {label} are missing: {label} is a full matrix, so the "
                                f"term is e' {label} e, not the squares weighted by its diagonal.")
    return ""
