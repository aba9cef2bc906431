"""Checks for chapter 2, the LPV embedding (eq. 12) and its discretisation (eq. 13).

* :func:`check_lpv_matrices`: the paper's ``A_c(p)`` (6 x 6) and ``B_c(p)`` (6 x 2).
* :func:`check_discrete_matrices`: Euler (eq. 13) and zero-order-hold discretisations.
* :func:`check_heading_coupled_embedding`: a *second* exact embedding that keeps a
  heading-to-position coupling (the paper's choice has none).

Each answer takes the vehicle parameters as its last argument; the checks try Table I and
seeded other cars. Where the expected values come from: exactness is the identity
``A_c(p) z + B_c(p) u == f(z, u)`` against the package's eq. (3); the paper's particular
entries (the embedding is not unique) are stored values (:mod:`._data`); the
discretisations are SciPy's :func:`scipy.signal.cont2discrete` of the paper's matrices.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.signal import cont2discrete

from ..lpv import continuous_matrices, scheduling
from ..model import dynamics
from ..params import VehicleParams
from ._checks import (
    DERIVATIVE_NAMES,
    INPUT_NAMES,
    STATE_NAMES,
    CheckResult,
    ExerciseFailure,
    as_array,
    assert_close,
    call_student,
    cars_for_cases,
    describe,
    random_inputs,
    random_states,
    seeded_rng,
    state_case,
    vehicle_text,
)
from ._data import stored_cases
from ._registry import Exercise, exercise_check

__all__ = ["check_lpv_matrices", "check_discrete_matrices", "check_heading_coupled_embedding"]

#: Chapter 2's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("2.1", "the paper's matrices", "my_lpv_matrices", "check_lpv_matrices", points=2,
             forbidden=("mpcbook.lpv", "mpcbook.prediction")),
    Exercise("2.2", "discretisation", "my_discrete_matrices", "check_discrete_matrices", points=2,
             forbidden=("mpcbook.lpv.discrete_matrices", "mpcbook.prediction", "mpcbook.controllers",
                        "mpcbook.analysis.discretization")),
    Exercise("2.3", "a second embedding", "my_coupled_matrices", "check_heading_coupled_embedding", points=3,
             forbidden=("mpcbook.prediction", "mpcbook.controllers")),
)

_SCHEDULING_NAMES = ("vx", "vy", "delta", "psi")
_B_SHAPE = ("B_c maps the two inputs u = [delta, a] into the six state derivatives, so it is 6 x 2 (the "
            "paper's text says 2 x 2, a typo; docs/paper-notes.md, bc-shape).")



def _matrices(student_function: Callable, p: np.ndarray, car: VehicleParams,
              what: str) -> tuple[np.ndarray, np.ndarray]:
    got = call_student(student_function, p.copy(), car, what=what)
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        raise ExerciseFailure(f"{what} must return two arrays (A_c, B_c), got {type(got).__name__}")
    return as_array(got[0], (6, 6), f"A_c from {what}"), as_array(got[1], (6, 2), f"B_c from {what}", hint=_B_SHAPE)


def _inexact_row(A: np.ndarray, B: np.ndarray, z: np.ndarray, u: np.ndarray, car: VehicleParams) -> str:
    """``""`` when ``A z + B u == f(z, u)`` to 1e-9 relative (eq. 12 is exact), else what is wrong."""
    f = dynamics(z, u, car)
    scale = np.abs(A) @ np.abs(z) + np.abs(B) @ np.abs(u) + 1.0
    lhs = A @ z + B @ u
    if np.all(np.abs(lhs - f) <= 1e-9 * scale):
        return ""
    j = int(np.argmax(np.abs(lhs - f) / scale))
    return (f"(A_c z + B_c u)[{j}] ({DERIVATIVE_NAMES[j]}) is {lhs[j]:.6g} but eq. (3) gives {f[j]:.6g} (off by "
            f"{lhs[j] - f[j]:+.3g})")


def _not_exact(what: str, row: str, case: str) -> ExerciseFailure:
    return ExerciseFailure(f"{what} is not an exact embedding: {row} for {case}. Every row of A_c z + B_c u must "
                           "reproduce the same row of eq. (3) exactly.")



def _state_for(p: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A state and input whose schedule is ``p`` (X, Y, omega and a drawn at random)."""
    vx, vy, delta, psi = p
    X, Y, omega, a = rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-2, 2), rng.uniform(-6, 2)
    return np.array([X, Y, vx, vy, psi, omega]), np.array([delta, a])


@exercise_check
def check_lpv_matrices(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(p, params) -> (A_c, B_c)`` against the paper's eq. (12).

    ``p = (vx, vy, delta, psi)`` (m/s, m/s, rad, rad), ``params`` a
    :class:`~mpcbook.params.VehicleParams`. The answer must (1) have shapes 6 x 6 and 6 x 2,
    (2) be the paper's choice entry by entry at the stored schedules (the embedding is not
    unique, so an exact but different one is told so) and (3) be exact,
    ``A_c(p) z + B_c(p) u == f(z, u)``, on ``cases`` seeded states with ``p`` scheduled from
    the same ``z, u``. Relative tolerance 1e-9.
    """
    rng = seeded_rng(seed)
    stored = stored_cases("lpv_matrices")
    for i, row in enumerate(stored):
        p, car = np.array(row["p"]), VehicleParams(**row["params"])
        where = f"p = [{describe(p, _SCHEDULING_NAMES)}] and {vehicle_text(car)} (stored case {i})"
        A, B = _matrices(student_function, p, car, f"lpv_matrices(p = [{describe(p, _SCHEDULING_NAMES)}], params)")
        z, u = _state_for(p, rng)
        inexact = _inexact_row(A, B, z, u, car)
        other = ("" if inexact else "Your matrices are an exact embedding but not the paper's: the embedding is not "
                 "unique (chapter 2 shows the paper's rule); the exercise asks for eq. (12).")
        assert_close(A, row["A_c"], what="A_c(p)", row_names=DERIVATIVE_NAMES, col_names=STATE_NAMES, case=where,
                     hint=other)
        assert_close(B, row["B_c"], what="B_c(p)", row_names=DERIVATIVE_NAMES, col_names=INPUT_NAMES, case=where,
                     hint=other)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    for i, (z, u, car) in enumerate(zip(Z, U, cars_for_cases(rng, cases), strict=True)):
        p = scheduling(z, u)
        A, B = _matrices(student_function, p, car, f"lpv_matrices(p = [{describe(p, _SCHEDULING_NAMES)}], params)")
        if row := _inexact_row(A, B, z, u, car):
            raise _not_exact("Your (A_c, B_c)", row, state_case(z, u, car, i))
    return CheckResult("check_lpv_matrices", len(stored) + cases, seed)


def _discrete(A_c: np.ndarray, B_c: np.ndarray, ts: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """SciPy's discretisation of ``(A_c, B_c)`` held over ``ts``: ``"euler"`` or ``"zoh"``."""
    A, B, *_ = cont2discrete((A_c, B_c, np.eye(6), np.zeros((6, 2))), ts, method=method)
    return A, B


def _discrete_hint(A: np.ndarray, B: np.ndarray, A_c: np.ndarray, B_c: np.ndarray, ts: float,
                   method: str) -> tuple[str, str]:
    """Hints for A and for B: which term is wrong, then where it comes from."""
    def same(x, y):
        return np.allclose(x, y, rtol=1e-9, atol=1e-12)

    A_eu, B_eu = np.eye(6) + ts * A_c, ts * B_c
    if method == "euler":
        hint_a = ("A is I + A_c: the sample time ts is missing." if same(A, np.eye(6) + A_c) else
                  "A is ts A_c: the identity is missing (one Euler step keeps z and adds ts times its derivative)."
                  if same(A, ts * A_c) else "")
        hint_b = "B is B_c itself: the sample time ts is missing." if same(B, B_c) else ""
        return hint_a, hint_b
    if same(A, A_eu):
        return ("This is the Euler matrix; 'zoh' is exact for an input held over the sample: the matrix "
                "exponential of [[A_c, B_c], [0, 0]] ts."), ""
    hint_b = ("B is Euler's ts B_c; the zero-order hold's B comes from the same matrix exponential as its A "
              "(the upper-right block)." if same(B, B_eu) else
              "The zero-order hold's B is the upper-right 6 x 2 block of expm([[A_c, B_c], [0, 0]] ts).")
    return "The zero-order hold's A is the upper-left 6 x 6 block of expm([[A_c, B_c], [0, 0]] ts).", hint_b


@exercise_check
def check_discrete_matrices(student_function: Callable, seed: int = 0, cases: int = 50) -> CheckResult:
    """Check ``student_function(p, ts, method, params) -> (A, B)`` for ``method`` "euler" and "zoh".

    "euler" is eq. (13), ``A = I + ts A_c``, ``B = ts B_c``; "zoh" is the exact
    discretisation for a held input and frozen schedule. ``A_c, B_c`` are the paper's
    matrices (eq. 12) for the car ``params``. Sample times are seeded in [0.01, 0.2] s;
    tolerance 1e-8 relative.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    sample_times = rng.uniform(0.01, 0.2, cases)
    for i, (z, u, ts, car) in enumerate(zip(Z, U, sample_times, cars_for_cases(rng, cases), strict=True)):
        p = scheduling(z, u)
        A_c, B_c = continuous_matrices(p, car)
        for method in ("euler", "zoh"):
            what = f"discrete_matrices(p, ts={ts:.4g}, method={method!r}, params)"
            got = call_student(student_function, p.copy(), float(ts), method, car, what=what)
            if not isinstance(got, (tuple, list)) or len(got) != 2:
                raise ExerciseFailure(f"{what} must return two arrays (A, B), got {type(got).__name__}")
            A = as_array(got[0], (6, 6), f"A from {what}")
            B = as_array(got[1], (6, 2), f"B from {what}", hint=_B_SHAPE)
            A_ref, B_ref = _discrete(A_c, B_c, float(ts), method)
            hint_a, hint_b = _discrete_hint(A, B, A_c, B_c, float(ts), method)
            case = f"case {i}: p = [{describe(p, _SCHEDULING_NAMES)}], ts = {ts:.4g} s, {vehicle_text(car)}"
            assert_close(A, A_ref, what=f"A ({method})", rtol=1e-8, atol=1e-11, row_names=STATE_NAMES,
                         col_names=STATE_NAMES, case=case, hint=hint_a)
            assert_close(B, B_ref, what=f"B ({method})", rtol=1e-8, atol=1e-11, row_names=STATE_NAMES,
                         col_names=INPUT_NAMES, case=case, hint=hint_b)
    return CheckResult("check_discrete_matrices", 2 * cases, seed)


@exercise_check
def check_heading_coupled_embedding(student_function: Callable, seed: int = 0,
                                    cases: int = 200) -> CheckResult:
    """Check ``student_function(p, params) -> (A_c, B_c)``: exact, and with heading-to-position coupling.

    The answer must satisfy ``A_c(p) z + B_c(p) u == f(z, u)`` on seeded cases (including
    ``psi = 0`` exactly, where ``sin(psi) / psi`` needs care) and, unlike eq. (12), have a
    non-zero ``psi`` column in the ``X_dot`` or ``Y_dot`` row whenever ``sin(psi) != 0``.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    Z[: cases // 10, 4] = 0.0  # psi = 0 exactly: sin(psi)/psi must not give NaN
    for i, (z, u, car) in enumerate(zip(Z, U, cars_for_cases(rng, cases), strict=True)):
        p = scheduling(z, u)
        A, B = _matrices(student_function, p, car, f"embedding(p = [{describe(p, _SCHEDULING_NAMES)}], params)")
        if row := _inexact_row(A, B, z, u, car):
            raise _not_exact("Your (A_c, B_c)", row, state_case(z, u, car, i))
        coupled = (abs(z[2]) + abs(z[3])) * abs(np.sin(z[4])) > 1e-6
        if coupled and np.all(np.abs(A[0:2, 4]) < 1e-12):
            raise ExerciseFailure(
                f"Your embedding is exact but, like the paper's, has A_c[0, 4] = A_c[1, 4] = 0 "
                f"({state_case(z, u, car, i)}): a change of heading psi does not move X or Y in the prediction. Put "
                "part of sin(psi) into the psi column, e.g. vx sin(psi) = (vx sin(psi) / psi) psi.")
    return CheckResult("check_heading_coupled_embedding", cases, seed)
