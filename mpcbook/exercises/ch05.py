"""Checks for chapter 5, the LPVMPC of Problem 2 (eq. 14a-e) and Algorithm 1.

* :func:`check_shifted_schedule`: Algorithm 1's schedule for the next sample from a plan.
* :func:`check_lean_objective`: the linear term and constant that make (14a) a quadratic
  form of the decision variables (the lean form CVXPY canonicalises to the hand-sized QP).
* :func:`check_rate_rows`: the input-rate limits of Sec. IV as sparse rows ``l <= D u <= h``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..controllers.algorithm1 import schedule_from_plan, shifted_plan
from ._checks import (
    CheckResult,
    ExerciseFailure,
    as_array,
    assert_close,
    call_student,
    random_inputs,
    random_states,
    seeded_rng,
)

__all__ = ["check_shifted_schedule", "check_lean_objective", "check_rate_rows"]

_P_NAMES = ("vx", "vy", "delta", "psi")


def _expected_schedule(states: np.ndarray, inputs: np.ndarray, vx_min: float) -> np.ndarray:
    return schedule_from_plan(*shifted_plan(states, inputs), vx_min)


def check_shifted_schedule(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(states, inputs, vx_min) -> p`` (shape (N, 4)).

    ``states`` (N + 1, 6) and ``inputs`` (N, 2) are the plan ``z_{i|k}``, ``u_{i|k}`` solved
    at sample ``k``; the answer is the schedule ``p_{i|k+1} = (vx, vy, delta, psi)`` for
    ``i = 0..N-1`` at the next sample: the plan shifted by one step (``p_{i|k+1}`` comes from
    ``z_{i+1|k}`` and ``u_{i+1|k}``), the last input repeated for ``i = N - 1``, and the
    speed clipped to ``>= vx_min`` (docs/paper-notes.md, one-over-vx). Tolerance 1e-12.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        N = int(rng.integers(2, 12))
        states = random_states(rng, N + 1, vx=(-2.0, 20.0) if case % 3 == 0 else (2.0, 20.0), position=60.0)
        inputs = random_inputs(rng, N)
        vx_min = float(rng.uniform(0.5, 3.0))
        what = "shifted_schedule(states, inputs, vx_min)"
        got = as_array(call_student(student_function, states.copy(), inputs.copy(), vx_min, what=what), (N, 4),
                       what, hint="one row (vx, vy, delta, psi) per step i = 0..N-1")
        expected = _expected_schedule(states, inputs, vx_min)
        if np.allclose(got, expected, rtol=0.0, atol=1e-12):
            continue
        unshifted = schedule_from_plan(states, inputs, vx_min)
        no_clip = _expected_schedule(states, inputs, -np.inf)
        delta_from_state = expected.copy()
        delta_from_state[:, 2] = states[1:, 5]
        hints = [
            (unshifted, "the schedule is not shifted: at sample k + 1 step i uses the plan's step i + 1 "
                        "(Algorithm 1, line 8: p_{i|k+1} = p_{i+1|k})"),
            (no_clip, "the speed is not clipped: a plan can predict vx below vx_min, and eq. (12) divides "
                      "by the scheduled vx (docs/paper-notes.md, one-over-vx)"),
            (delta_from_state, "delta is an input, not a state: take it from inputs[:, 0]"),
        ]
        for value, hint in hints:
            if np.allclose(got, value, rtol=0.0, atol=1e-12):
                raise ExerciseFailure(f"{what} (case {case}, N = {N}): {hint}.")
        if np.allclose(got[:-1], expected[:-1], atol=1e-12):
            raise ExerciseFailure(f"{what} (case {case}, N = {N}): only the last row is wrong. The plan has no "
                                  "step N + 1: repeat the last input u_{N-1|k} with the last state z_{N|k}.")
        assert_close(got, expected, what=what, case=f"case {case}, N = {N}", rtol=0.0, atol=1e-12,
                     col_names=_P_NAMES,
                     hint="row i is (vx, vy, delta, psi) of z_{i+1|k} and u_{i+1|k} (the last input repeated).")
    return CheckResult("check_shifted_schedule", cases, seed)


def check_lean_objective(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(z_ref, W) -> (q, c)``: ``||z - z_ref||_W^2 = z' W z + q' z + c``.

    ``z_ref`` is a vector (n,), ``W`` a diagonal weight (n, n). The lean form of (14a)
    keeps ``z' W z`` as a quadratic form of the decision variable and moves the
    reference into the linear term ``q`` (a vector of shape (n,)) and the constant ``c``
    (which CVXPY, and the solver, never see). Verified on random ``z``; tolerance 1e-9.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        n = int(rng.integers(1, 9))
        z_ref = rng.normal(0.0, 20.0, n)
        W = np.diag(rng.uniform(0.1, 10.0, n))
        what = "lean_objective(z_ref, W)"
        got = call_student(student_function, z_ref.copy(), W.copy(), what=what)
        if not isinstance(got, (tuple, list)) or len(got) != 2:
            raise ExerciseFailure(f"{what} must return a pair (q, c)")
        q = as_array(got[0], (n,), "q", hint="the linear term is a vector with one entry per variable")
        c = float(as_array(got[1], (), "c"))
        for _ in range(5):
            z = rng.normal(0.0, 20.0, n)
            target = float((z - z_ref) @ W @ (z - z_ref))
            value = float(z @ W @ z + q @ z + c)
            if abs(value - target) <= 1e-9 * (1.0 + abs(target)):
                continue
            if np.allclose(q, -W @ z_ref):
                hint = "q misses the factor 2: (z - r)' W (z - r) = z' W z - 2 r' W z + r' W r"
            elif np.allclose(q, 2.0 * W @ z_ref):
                hint = "q has the wrong sign: the cross term is -2 r' W z"
            elif np.allclose(q, -2.0 * W @ z_ref):
                hint = "q is right; the constant c should be r' W r"
            else:
                hint = "expand (z - r)' W (z - r) = z' W z - 2 r' W z + r' W r"
            raise ExerciseFailure(f"{what} (case {case}, n = {n}): z' W z + q' z + c = {value:.8g} but "
                                  f"||z - z_ref||_W^2 = {target:.8g}: {hint}.")
    return CheckResult("check_lean_objective", cases, seed)


def _rate_rows(N: int, u_prev: np.ndarray, rate: np.ndarray):
    D = np.eye(2 * N)
    for i in range(1, N):
        D[2 * i:2 * i + 2, 2 * (i - 1):2 * i] = -np.eye(2)
    lo = -np.tile(rate, N)
    hi = np.tile(rate, N)
    lo[:2] += u_prev
    hi[:2] += u_prev
    return D, lo, hi


def check_rate_rows(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(N, u_prev, rate) -> (D, lo, hi)``, the rate limits of Sec. IV.

    With ``u = [delta_0, a_0, delta_1, a_1, ...]`` (length 2N), ``lo <= D u <= hi`` must hold
    exactly when ``|u_0 - u_prev| <= rate`` and ``|u_i - u_{i-1}| <= rate`` (entry-wise,
    ``rate = [ddelta_max, da_max]``) for ``i = 1..N-1``: one row per input and step (2N
    rows), the way the hand-built QP writes them. Any row order and positive row scaling
    is accepted; the check tests points just inside and just outside every limit.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        N = int(rng.integers(1, 10))
        u_prev = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-5.0, 1.5)])
        rate = np.array([rng.uniform(0.1, 0.8), rng.uniform(0.5, 2.0)])
        what = "rate_rows(N, u_prev, rate)"
        got = call_student(student_function, N, u_prev.copy(), rate.copy(), what=what)
        if not isinstance(got, (tuple, list)) or len(got) != 3:
            raise ExerciseFailure(f"{what} must return (D, lo, hi)")
        D = as_array(got[0], (2 * N, 2 * N), "D", hint="one row per input and step: 2N rows, 2N columns")
        lo = as_array(got[1], (2 * N,), "lo")
        hi = as_array(got[2], (2 * N,), "hi")
        for trial in range(20):
            # a random admissible sequence, then one rate pushed just inside or just outside its limit
            steps = rng.uniform(-1.0, 1.0, (N, 2)) * rate * 0.9
            k, j = int(rng.integers(0, N)), int(rng.integers(0, 2))
            outside = trial % 2 == 1
            steps[k, j] = np.sign(rng.normal()) * rate[j] * (1.01 if outside else 0.999)
            u = (u_prev + np.cumsum(steps, axis=0)).ravel()
            holds = bool(np.all(D @ u >= lo - 1e-12) and np.all(D @ u <= hi + 1e-12))
            if holds == (not outside):
                continue
            which = ("the first input against u_prev" if k == 0 else f"step {k} against step {k - 1}")
            name = ("delta", "a")[j]
            if outside:
                raise ExerciseFailure(
                    f"{what} (case {case}, N = {N}): a sequence whose {name} changes by {steps[k, j]:+.4g} "
                    f"({which}), beyond the limit {rate[j]:.4g}, satisfies lo <= D u <= hi. "
                    + ("The first row must compare u_0 with u_prev: put u_prev into lo and hi of rows 0 and 1."
                       if k == 0 else "Row 2i + j must be u_i[j] - u_{i-1}[j]: D needs -1 one block left of "
                                      "the diagonal."))
            Du = D @ u
            row = int(np.argmax((Du < lo - 1e-12) | (Du > hi + 1e-12)))
            hint = ("The first two rows must compare u_0 with u_prev: put u_prev into lo and hi of rows 0 and 1"
                    " (u_prev is data, not a variable)." if row < 2 else
                    "Row 2i + j must be u_i[j] - u_{i-1}[j]: D needs -1 one block left of the diagonal."
                    if N > 1 and np.allclose(np.diag(D, -2), 0.0) else
                    "Each row bounds one difference u_i - u_{i-1} by -rate and +rate.")
            raise ExerciseFailure(
                f"{what} (case {case}, N = {N}): an admissible sequence (every change inside its limit, e.g. "
                f"{name} changes by {steps[k, j]:+.4g} at {which}, limit {rate[j]:.4g}) violates row {row} of "
                f"lo <= D u <= hi ({lo[row]:.4g} <= {Du[row]:.4g} <= {hi[row]:.4g} is false). {hint}")
    return CheckResult("check_rate_rows", cases, seed)
