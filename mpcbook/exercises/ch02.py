"""Checks for chapter 2, the LPV embedding (eq. 12) and its discretisation (eq. 13).

* :func:`check_lpv_matrices`: the paper's ``A_c(p)`` (6 x 6) and ``B_c(p)`` (6 x 2).
* :func:`check_discrete_matrices`: Euler (eq. 13) and zero-order-hold discretisations.
* :func:`check_heading_coupled_embedding`: a *second* exact embedding that keeps a
  heading-to-position coupling (the paper's choice has none).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..lpv import continuous_matrices, discrete_matrices, scheduling
from ..model import dynamics
from ._checks import (
    DERIVATIVE_NAMES,
    INPUT_NAMES,
    STATE_NAMES,
    CheckResult,
    ExerciseFailure,
    as_array,
    assert_close,
    call_student,
    describe,
    random_inputs,
    random_states,
    seeded_rng,
)

__all__ = ["check_lpv_matrices", "check_discrete_matrices", "check_heading_coupled_embedding"]

_SCHEDULING_NAMES = ("vx", "vy", "delta", "psi")
_B_HINT = ("B_c maps the two inputs u = [delta, a] into the six state derivatives, so it is "
           "6 x 2 (the paper's text says 2 x 2, a typo; docs/paper-notes.md, bc-shape).")


def _matrices(student_function: Callable, p: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    got = call_student(student_function, p.copy(), what=what)
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        raise ExerciseFailure(f"{what} must return two arrays (A_c, B_c), got {type(got).__name__}")
    A = as_array(got[0], (6, 6), f"A_c from {what}")
    B = as_array(got[1], (6, 2), f"B_c from {what}", hint=_B_HINT)
    return A, B


def _identity(A: np.ndarray, B: np.ndarray, z: np.ndarray, u: np.ndarray, case: str, what: str) -> None:
    """``A z + B u == f(z, u)`` to 1e-9 relative (the embedding is exact, docs/paper-notes.md, exact-embedding)."""
    f = dynamics(z, u)
    scale = np.abs(A) @ np.abs(z) + np.abs(B) @ np.abs(u) + 1.0
    lhs = A @ z + B @ u
    bad = np.abs(lhs - f) > 1e-9 * scale
    if np.any(bad):
        j = int(np.argmax(np.abs(lhs - f) / scale))
        raise ExerciseFailure(
            f"{what} is not an exact embedding: (A_c z + B_c u)[{j}] ({DERIVATIVE_NAMES[j]}) is {lhs[j]:.6g} but "
            f"eq. (3) gives {f[j]:.6g} (off by {lhs[j] - f[j]:+.3g}) for {case}. Every row of "
            "A_c z + B_c u must reproduce the same row of eq. (3) exactly.")


def _cases(seed: int, cases: int) -> tuple[np.ndarray, np.ndarray]:
    rng = seeded_rng(seed)
    return random_states(rng, cases), random_inputs(rng, cases)


def _case(z: np.ndarray, u: np.ndarray, i: int) -> str:
    return f"case {i}: z = [{describe(z, STATE_NAMES)}], u = [{describe(u, INPUT_NAMES)}]"


def check_lpv_matrices(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(p) -> (A_c, B_c)`` against the paper's eq. (12), Table I.

    ``p = (vx, vy, delta, psi)`` (m/s, m/s, rad, rad). The answer must (1) have shapes
    6 x 6 and 6 x 2, (2) be exact: ``A_c(p) z + B_c(p) u == f(z, u)`` with ``p`` scheduled
    from the same ``z, u``, and (3) be the paper's choice entry by entry (the embedding
    is not unique, so an exact but different one is told so).
    """
    Z, U = _cases(seed, cases)
    for i, (z, u) in enumerate(zip(Z, U, strict=True)):
        p = scheduling(z, u)
        A, B = _matrices(student_function, p, f"lpv_matrices(p = [{describe(p, _SCHEDULING_NAMES)}])")
        _identity(A, B, z, u, _case(z, u, i), "Your (A_c, B_c)")
        A_ref, B_ref = continuous_matrices(p)
        other = ("Your matrices are an exact embedding but not the paper's: the embedding is not unique "
                 "(chapter 2); the exercise asks for eq. (12).")
        assert_close(A, A_ref, what="A_c(p)", row_names=DERIVATIVE_NAMES, col_names=STATE_NAMES,
                     case=f"p = [{describe(p, _SCHEDULING_NAMES)}]", hint=other)
        assert_close(B, B_ref, what="B_c(p)", row_names=DERIVATIVE_NAMES, col_names=INPUT_NAMES,
                     case=f"p = [{describe(p, _SCHEDULING_NAMES)}]", hint=other)
    return CheckResult("check_lpv_matrices", cases, seed)


def check_discrete_matrices(student_function: Callable, seed: int = 0, cases: int = 50) -> CheckResult:
    """Check ``student_function(p, ts, method) -> (A, B)`` for ``method`` "euler" and "zoh".

    "euler" is eq. (13), ``A = I + ts A_c``, ``B = ts B_c``; "zoh" is the exact
    discretisation for a held input and frozen schedule (matrix exponential of the
    augmented matrix). Sample times are seeded in [0.01, 0.2] s; tolerance 1e-8 relative.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    sample_times = rng.uniform(0.01, 0.2, cases)
    for i, (z, u, ts) in enumerate(zip(Z, U, sample_times, strict=True)):
        p = scheduling(z, u)
        for method in ("euler", "zoh"):
            what = f"discrete_matrices(p, ts={ts:.4g}, method={method!r})"
            got = call_student(student_function, p.copy(), float(ts), method, what=what)
            if not isinstance(got, (tuple, list)) or len(got) != 2:
                raise ExerciseFailure(f"{what} must return two arrays (A, B)")
            A_ref, B_ref = discrete_matrices(p, float(ts), method=method)
            hint = ""
            if method == "zoh":
                A_eu, _ = discrete_matrices(p, float(ts), method="euler")
                if np.allclose(np.asarray(got[0], dtype=float), A_eu, rtol=1e-9, atol=1e-12):
                    hint = "This is the Euler matrix; 'zoh' needs expm([[A_c, B_c], [0, 0]] ts)."
                else:
                    hint = "'zoh': expm of the 8 x 8 matrix [[A_c, B_c], [0, 0]] times ts, then its blocks."
            case = f"case {i}: p = [{describe(p, _SCHEDULING_NAMES)}], ts = {ts:.4g} s"
            assert_close(got[0], A_ref, what=f"A ({method})", rtol=1e-8, atol=1e-11, row_names=STATE_NAMES,
                         col_names=STATE_NAMES, case=case, hint=hint)
            assert_close(got[1], B_ref, what=f"B ({method})", rtol=1e-8, atol=1e-11, row_names=STATE_NAMES,
                         col_names=INPUT_NAMES, case=case, hint=hint or _B_HINT)
    return CheckResult("check_discrete_matrices", 2 * cases, seed)


def check_heading_coupled_embedding(student_function: Callable, seed: int = 0,
                                    cases: int = 200) -> CheckResult:
    """Check ``student_function(p) -> (A_c, B_c)``: exact, and with heading-to-position coupling.

    The answer must satisfy ``A_c(p) z + B_c(p) u == f(z, u)`` on seeded cases (including
    ``psi = 0`` exactly, where ``sin(psi) / psi`` needs care) and, unlike eq. (12), have a
    non-zero ``psi`` column in the ``X_dot`` or ``Y_dot`` row whenever ``sin(psi) != 0``.
    """
    Z, U = _cases(seed, cases)
    Z[: cases // 10, 4] = 0.0  # psi = 0 exactly: sin(psi)/psi must not give NaN
    for i, (z, u) in enumerate(zip(Z, U, strict=True)):
        p = scheduling(z, u)
        what = f"embedding(p = [{describe(p, _SCHEDULING_NAMES)}])"
        A, B = _matrices(student_function, p, what)
        _identity(A, B, z, u, _case(z, u, i), "Your (A_c, B_c)")
        coupled = (abs(z[2]) + abs(z[3])) * abs(np.sin(z[4])) > 1e-6
        if coupled and np.all(np.abs(A[0:2, 4]) < 1e-12):
            raise ExerciseFailure(
                f"Your embedding is exact but, like the paper's, has A_c[0, 4] = A_c[1, 4] = 0 ({_case(z, u, i)}): "
                "a change of heading psi does not move X or Y in the prediction. Put part of "
                "sin(psi) into the psi column, e.g. vx sin(psi) = (vx sin(psi) / psi) psi.")
    return CheckResult("check_heading_coupled_embedding", cases, seed)
