"""Checks for chapter 8, beyond the paper: other embeddings, the LTV model, the closed-loop cost.

* :func:`check_secant_embedding`: an exact *affine* embedding ``(A_c, B_c, c_c)`` whose
  heading reaches the position and which does not depend on how the map is rotated.
* :func:`check_ltv_model`: the Jacobian linearisation of eq. (3) with its affine term.
* :func:`check_closed_loop_cost`: Problem 1's objective (eq. 11a) summed along a closed loop.

The model exercises take the vehicle parameters as their last argument; the checks try
Table I and seeded other cars. Where the expected values come from: the secant embedding by
its properties (exact at the schedule, a heading column, turning with the map); the LTV
model from CasADi's automatic derivatives of the package's eq. (3)
(:func:`mpcbook.analysis.casadi_jacobians`); the closed-loop cost as one block-diagonal
quadratic form (:mod:`._quadratic`), probed term by term when it disagrees.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..analysis import OperatingPoint, casadi_jacobians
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
    vehicle_text,
)
from ._quadratic import first_wrong_term, quadratic_cost
from ._registry import Exercise, exercise_check

__all__ = ["check_secant_embedding", "check_ltv_model", "check_closed_loop_cost"]

#: Chapter 8's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("8.1", "a rotation-invariant embedding", "my_secant_embedding", "check_secant_embedding", points=3,
             forbidden=("mpcbook.prediction", "mpcbook.controllers")),
    Exercise("8.2", "the LTV model", "my_ltv_model", "check_ltv_model", points=3,
             forbidden=("mpcbook.model", "mpcbook.prediction", "mpcbook.analysis.linearization",
                        "mpcbook.controllers")),
    Exercise("8.3", "the closed-loop cost", "my_closed_loop_cost", "check_closed_loop_cost", points=2,
             forbidden=("mpcbook.comparison",)),
)





def _model(student_function: Callable, what: str, *args) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    got = call_student(student_function, *[np.copy(a) if isinstance(a, np.ndarray) else a for a in args],
                       what=what)
    if not isinstance(got, (tuple, list)) or len(got) != 3:
        raise ExerciseFailure(f"{what} must return three arrays (A_c, B_c, c_c), got {type(got).__name__}")
    return (as_array(got[0], (6, 6), f"A_c from {what}"), as_array(got[1], (6, 2), f"B_c from {what}"),
            as_array(got[2], (6,), f"c_c from {what}"))


def _case(z, u, car: VehicleParams, anchor=None) -> str:
    text = f"z_bar = [{describe(z, STATE_NAMES)}], u_bar = [{describe(u, INPUT_NAMES)}]"
    return text + (f", psi_anchor = {anchor:.4g}" if anchor is not None else "") + f", {vehicle_text(car)}"


def _rotate(z: np.ndarray, theta: float) -> np.ndarray:
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    out = z.copy()
    out[:2] = R @ z[:2]
    out[4] = z[4] + theta
    return out


@exercise_check
def check_secant_embedding(student_function: Callable, seed: int = 0, cases: int = 100) -> CheckResult:
    """Check ``student_function(z_bar, u_bar, psi_anchor, params) -> (A_c, B_c, c_c)``.

    Required: (1) exact at the schedule, ``A_c z_bar + B_c u_bar + c_c == f(z_bar, u_bar)``
    (1e-9 relative), including ``psi_bar = psi_anchor`` exactly; (2) a heading column in the
    ``X_dot``/``Y_dot`` rows (the paper's eq. (12) has none); (3) invariant under a rotation
    of the map: rotating positions, heading and anchor by the same angle rotates the predicted
    ``(X_dot, Y_dot)`` at any nearby state and leaves the other rows unchanged.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases, vx=(2.0, 35.0)), random_inputs(rng, cases)
    anchors = Z[:, 4] + rng.uniform(-0.4, 0.4, cases)
    anchors[: cases // 10] = Z[: cases // 10, 4]  # the schedule on the anchor: e = 0 must not divide by 0
    for i, car in enumerate(cars_for_cases(rng, cases)):
        z, u, anchor = Z[i], U[i], float(anchors[i])
        case = f"case {i}: {_case(z, u, car, anchor)}"
        A, B, c = _model(student_function, f"secant_embedding(case {i})", z, u, anchor, car)
        lhs, f = A @ z + B @ u + c, dynamics(z, u, car)
        scale = np.abs(A) @ np.abs(z) + np.abs(B) @ np.abs(u) + np.abs(c) + 1.0
        bad = np.abs(lhs - f) > 1e-9 * scale
        if np.any(bad):
            j = int(np.argmax(np.abs(lhs - f) / scale))
            raise ExerciseFailure(f"not exact at the schedule: (A_c z_bar + B_c u_bar + c_c)[{j}] "
                                  f"({DERIVATIVE_NAMES[j]}) is {lhs[j]:.6g} but eq. (3) gives {f[j]:.6g} for {case}.")
        if np.all(np.abs(A[0:2, 4]) < 1e-12):
            raise ExerciseFailure(f"A_c[0, 4] = A_c[1, 4] = 0 for {case}: like eq. (12), a change of "
                                  "heading does not move the position. Put sin(psi - psi_anchor) into the "
                                  "psi column.")
        theta = float(rng.uniform(-np.pi, np.pi))
        dz = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.2, 0.2, 2)])
        Ar, Br, cr = _model(student_function, f"secant_embedding(case {i}, map rotated by {theta:.3g} rad)",
                            _rotate(z, theta), u, anchor + theta, car)
        R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        rot = np.eye(6)
        rot[:2, :2] = R
        zr = _rotate(z, theta) + rot @ dz
        expected = rot @ (A @ (z + dz) + B @ u + c)
        assert_close(Ar @ zr + Br @ u + cr, expected, what="the prediction in the rotated map", rtol=1e-8,
                     atol=1e-8, row_names=DERIVATIVE_NAMES, case=f"{case}, rotation {theta:.3g} rad",
                     hint="The model must depend on psi - psi_anchor only (not on psi itself), so that "
                          "turning the map turns the prediction with it. The 'sinc' embedding of chapter 2 "
                          "(the secant from heading 0) fails exactly here.")
    return CheckResult("check_secant_embedding", cases, seed)


@exercise_check
def check_ltv_model(student_function: Callable, seed: int = 0, cases: int = 100) -> CheckResult:
    """Check ``student_function(z_bar, u_bar, params) -> (A_c, B_c, c_c)``: ``df/dz``, ``df/du`` and
    ``c_c = f(z_bar, u_bar) - A_c z_bar - B_c u_bar`` at seeded points, Table I and other cars (1e-8 relative)."""
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases, vx=(1.0, 35.0)), random_inputs(rng, cases)
    for i, car in enumerate(cars_for_cases(rng, cases)):
        z, u = Z[i], U[i]
        case = f"case {i}: {_case(z, u, car)}"
        A, B, c = _model(student_function, f"ltv_model(case {i})", z, u, car)
        A_ref, B_ref = casadi_jacobians(OperatingPoint(z, u), car)  # automatic derivatives of eq. (3)
        c_ref = dynamics(z, u, car) - A_ref @ z - B_ref @ u
        hint = ""
        if np.allclose(A[0:2, 4], 0.0):
            hint = ("A_c[0, 4] and A_c[1, 4] (X_dot and Y_dot by psi) are 0, but X_dot and Y_dot depend on psi: the "
                    "Jacobian has a heading column.")
        assert_close(A, A_ref, what="A_c = df/dz", rtol=1e-8, atol=1e-9, row_names=DERIVATIVE_NAMES,
                     col_names=STATE_NAMES,
                     case=case, hint=hint or "Differentiate each row of eq. (3) with respect to each state; "
                     "the slip angles depend on vx, vy and omega.")
        assert_close(B, B_ref, what="B_c = df/du", rtol=1e-8, atol=1e-9, row_names=DERIVATIVE_NAMES,
                     col_names=INPUT_NAMES,
                     case=case, hint="d(vy_dot)/d(delta) differentiates F_yf cos(delta): both factors depend "
                     "on delta.")
        assert_close(c, c_ref, what="c_c", rtol=1e-8, atol=1e-8, row_names=DERIVATIVE_NAMES, case=case,
                     hint="c_c makes the model exact at the point: A_c z_bar + B_c u_bar + c_c = f(z_bar, u_bar).")
    return CheckResult("check_ltv_model", cases, seed)


@exercise_check
def check_closed_loop_cost(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(states, inputs, reference, Q, R, P) -> J_cl`` on seeded runs.

    ``states`` and ``reference`` have ``K + 1`` rows (shape (K + 1, 6)), ``inputs`` ``K``
    (shape (K, 2)); ``Q``, ``R``, ``P`` are the diagonals of the weights (shapes (6,), (2,),
    (6,)). Tolerance 1e-10 relative.
    """
    rng = seeded_rng(seed)
    for i in range(cases):
        K = int(rng.integers(1, 40))
        states = random_states(rng, K + 1, position=50.0)
        reference = states + rng.normal(scale=0.5, size=states.shape)
        inputs = random_inputs(rng, K)
        Q, R, P = rng.uniform(0.1, 10.0, 6), rng.uniform(0.01, 1.0, 2), rng.uniform(11.0, 20.0, 6)
        what = f"closed_loop_cost(case {i}: K = {K} steps)"

        def J(E: np.ndarray, U: np.ndarray, Q=Q, R=R, P=P, reference=reference, what=what) -> float:
            return float(as_array(call_student(student_function, reference + E, U.copy(), reference.copy(),
                                               Q.copy(), R.copy(), P.copy(), what=what), (), what))

        got = J(states - reference, inputs)
        expected = quadratic_cost(states - reference, inputs, np.diag(Q), np.diag(R), np.diag(P))
        if abs(got - expected) <= 1e-10 * (1.0 + abs(expected)):
            continue
        reason = first_wrong_term(J, K, np.diag(Q), np.diag(R), np.diag(P), last="K")
        msg = f"{what} is {got:.10g}, expected {expected:.10g}"
        formula = "Sum ||z_k - z_ref_k||_Q^2 + ||u_k||_R^2 for k = 0..K-1, plus ||z_K - z_ref_K||_P^2."
        raise ExerciseFailure(f"{msg}: {reason} {formula}" if reason else f"{msg}. {formula}")
    return CheckResult("check_closed_loop_cost", cases, seed)
