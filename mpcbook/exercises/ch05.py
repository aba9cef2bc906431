"""Checks for chapter 5, the LPVMPC of Problem 2 (eq. 14a-e) and Algorithm 1.

* :func:`check_shifted_schedule`: Algorithm 1's schedule for the next sample from a plan.
* :func:`check_lean_objective`: the linear term and constant that make (14a) a quadratic
  form of the decision variables (the lean form CVXPY canonicalises to the hand-sized QP).
* :func:`check_rate_rows`: the input-rate limits of Sec. IV as rows ``lo <= D u <= hi``.

Where the expected values come from: the schedule check draws the schedule first and builds
a plan that must produce it (so the check holds the expected answer without computing it
from a plan); the lean objective is tested by its defining identity at random points, and a
wrong linear term is recovered entry by entry from that identity; the rate rows by the
sequences they must accept and reject, for one, two and three inputs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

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
from ._registry import Exercise, exercise_check

__all__ = ["check_shifted_schedule", "check_lean_objective", "check_rate_rows"]

#: Chapter 5's exercises; ``forbidden`` names the package code each answer may not call.
#: (Algorithm 1's schedule functions are named one by one: they are the answer of 5.1.)
EXERCISES = (
    Exercise("5.1", "Algorithm 1's shift", "my_shifted_schedule", "check_shifted_schedule", points=2,
             forbidden=("mpcbook.controllers.algorithm1.schedule_from_plan",
                        "mpcbook.controllers.algorithm1.shifted_plan",
                        "mpcbook.controllers.algorithm1.initial_schedule",
                        "mpcbook.lpv.scheduling")),
    Exercise("5.2", "the lean objective", "my_lean_objective", "check_lean_objective", points=2,
             forbidden=("mpcbook.controllers",)),
    Exercise("5.3", "the rate limits as rows", "my_rate_rows", "check_rate_rows", points=3,
             forbidden=("mpcbook.controllers",)),
)

_P_NAMES = ("vx", "vy", "delta", "psi")


def _plan_for(rng: np.random.Generator, N: int, vx_min: float,
              slow: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plan ``(states, inputs)`` and the schedule it must give at the next sample, drawn schedule first.

    The check draws the next sample's rows ``(vx, vy, delta, psi)`` and writes them into the
    plan where Algorithm 1 reads them: step ``i + 1`` of the plan's states, and its input
    ``i + 1`` (the last input standing in for the missing input ``N``). With ``slow`` some of
    the plan's speeds are below ``vx_min``; those rows must schedule ``vx_min``.
    """
    states = random_states(rng, N + 1, vx=(2.0, 20.0), position=60.0)
    inputs = random_inputs(rng, N)
    expected = np.column_stack([rng.uniform(vx_min, 20.0, N), rng.uniform(-3, 3, N), rng.uniform(-0.5, 0.5, N),
                                rng.uniform(-3, 3, N)])
    planned_vx = expected[:, 0].copy()
    if slow:
        low = rng.random(N) < 0.4
        planned_vx[low] = rng.uniform(-2.0, vx_min, int(low.sum()))
        expected[low, 0] = vx_min
    states[1:, 2], states[1:, 3], states[1:, 4] = planned_vx, expected[:, 1], expected[:, 3]
    inputs[1:, 0] = expected[:-1, 2]
    expected[-1, 2] = inputs[-1, 0]
    return states, inputs, expected


@exercise_check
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
        vx_min = float(rng.uniform(0.5, 3.0))
        states, inputs, expected = _plan_for(rng, N, vx_min, slow=case % 3 == 0)
        what = "shifted_schedule(states, inputs, vx_min)"
        got = as_array(call_student(student_function, states.copy(), inputs.copy(), vx_min, what=what), (N, 4),
                       what, hint="one row (vx, vy, delta, psi) per step i = 0..N-1")
        if np.allclose(got, expected, rtol=0.0, atol=1e-12):
            continue
        where = f"{what} (case {case}, N = {N})"
        same_step = np.column_stack([np.maximum(states[:N, 2], vx_min), states[:N, 3], inputs[:, 0], states[:N, 4]])
        if np.allclose(got, same_step, rtol=0.0, atol=1e-12):
            raise ExerciseFailure(f"{where}: every row is the schedule of the same step of the old plan. At sample "
                                  "k + 1, step i uses the plan's step i + 1 (Algorithm 1, line 8: p_{i|k+1} = "
                                  "p_{i+1|k}).")
        raw = states[1:, 2]
        if np.allclose(got[:, 0], raw, rtol=0.0, atol=1e-12) and np.any(raw < vx_min):
            row = int(np.argmax(raw < vx_min))
            raise ExerciseFailure(f"{where}: the vx column is not clipped: row {row} schedules {got[row, 0]:.4g} "
                                  f"m/s, below vx_min = {vx_min:.4g} m/s. Eq. (12) divides by the scheduled vx "
                                  "(docs/paper-notes.md, one-over-vx).")
        if np.allclose(got[:, 2], states[1:, 5], rtol=0.0, atol=1e-12):
            raise ExerciseFailure(f"{where}: the delta column holds the plan's yaw rates omega; delta is an input: "
                                  "take it from inputs[:, 0].")
        if np.allclose(got[:-1], expected[:-1], rtol=0.0, atol=1e-12):
            raise ExerciseFailure(f"{where}: only the last row is wrong. The plan has no step N + 1: that row takes "
                                  "the last state z_{N|k} with the last input u_{N-1|k} repeated.")
        assert_close(got, expected, what=what, case=f"case {case}, N = {N}", rtol=0.0, atol=1e-12,
                     col_names=_P_NAMES, hint="Row i is (vx, vy, delta, psi) of z_{i+1|k} and u_{i+1|k} (the last "
                     "input repeated).")
    return CheckResult("check_shifted_schedule", cases, seed)


def _linear_error(q: np.ndarray, c: float, z_ref: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, float]:
    """How far ``z' W z + q' z + c`` is from ``||z - z_ref||_W^2``: its linear part (per entry) and its constant.

    The difference is affine in ``z``; its value at 0 and at the unit vectors recover both.
    """
    def gap(z: np.ndarray) -> float:
        return float(z @ W @ z + q @ z + c - (z - z_ref) @ W @ (z - z_ref))

    at_zero = gap(np.zeros_like(z_ref))
    return np.array([gap(e) - at_zero for e in np.eye(z_ref.size)]), at_zero


@exercise_check
def check_lean_objective(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(z_ref, W) -> (q, c)``: ``||z - z_ref||_W^2 = z' W z + q' z + c`` for every ``z``.

    ``z_ref`` is a NumPy array of shape (n,), ``W`` a diagonal weight of shape (n, n); ``q``
    is an array of shape (n,) and ``c`` a float. The lean form of (14a) keeps ``z' W z`` as a
    quadratic form of the decision variable and moves the reference into the linear term
    ``q`` and the constant ``c`` (which CVXPY, and the solver, never see). Verified at random
    ``z``; tolerance 1e-9 relative.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        n = int(rng.integers(1, 9))
        z_ref = rng.normal(0.0, 20.0, n)
        W = np.diag(rng.uniform(0.1, 10.0, n))
        what = "lean_objective(z_ref, W)"
        got = call_student(student_function, z_ref.copy(), W.copy(), what=what)
        if not isinstance(got, (tuple, list)) or len(got) != 2:
            raise ExerciseFailure(f"{what} must return a pair (q, c), got {type(got).__name__}")
        q = as_array(got[0], (n,), "q", hint="the linear term is a vector with one entry per variable")
        c = float(as_array(got[1], (), "c"))
        for _ in range(5):
            z = rng.normal(0.0, 20.0, n)
            target = float((z - z_ref) @ W @ (z - z_ref))
            value = float(z @ W @ z + q @ z + c)
            if abs(value - target) <= 1e-9 * (1.0 + abs(target)):
                continue
            wrong_q, wrong_c = _linear_error(q, c, z_ref, W)
            q_right = q - wrong_q  # the linear term the identity needs
            scale = 1e-9 * (1.0 + np.abs(q_right))
            if np.all(np.abs(wrong_q) <= scale):
                hint = (f"q is right and c is off by {wrong_c:+.6g}: c is what ||z - z_ref||_W^2 is at z = 0.")
            elif np.allclose(q, q_right / 2.0, rtol=1e-9):
                hint = ("q is half of the linear term in every entry: expanding (z - z_ref)' W (z - z_ref) gives "
                        "two equal cross terms, z' W z_ref and z_ref' W z, and both are linear in z.")
            elif np.allclose(q, -q_right, rtol=1e-9):
                hint = "q has the wrong sign in every entry: the cross terms come with a minus sign."
            else:
                j = int(np.argmax(np.abs(wrong_q) / scale))
                hint = (f"entry {j} of q is {q[j]:.6g}, off by {wrong_q[j]:+.6g} (from the identity at z = 0 and "
                        f"z = e_{j}); collect every term of the expansion that is linear in z.")
            raise ExerciseFailure(f"{what} (case {case}, n = {n}): z' W z + q' z + c = {value:.8g} but "
                                  f"||z - z_ref||_W^2 = {target:.8g}: {hint}")
    return CheckResult("check_lean_objective", cases, seed)


def _entries(D: np.ndarray, row: int, m: int) -> list[tuple[int, int, float]]:
    """The non-zero entries of a row of ``D`` as (step, input, value)."""
    return [(int(c) // m, int(c) % m, float(D[row, c])) for c in np.nonzero(np.abs(D[row]) > 1e-12)[0]]


def _name(j: int, m: int) -> str:
    return ("delta", "a")[j] if m == 2 else f"input {j}"


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def _diagnose_limit(D: np.ndarray, lo: np.ndarray, hi: np.ndarray, m: int, k: int, j: int,
                    u_prev: np.ndarray, rate: np.ndarray) -> str:
    """Which row or entry is wrong for the limit on input ``j`` at step ``k`` (``""`` if none stands out)."""
    name, col = _name(j, m), m * k + j
    rows = [int(r) for r in np.nonzero(np.abs(D[:, col]) > 1e-12)[0]]
    if k == 0:
        for r in rows:
            if len(_entries(D, r, m)) != 1:
                continue
            a, centre = D[r, col], (lo[r] + hi[r]) / 2.0
            if abs(u_prev[j]) > 1e-9 and np.isclose(centre, -a * u_prev[j], rtol=1e-9):
                return (f"row {r} limits {name} at step 0 with coefficient {a:+.3g}, but its bounds are centred on "
                        f"{centre:.4g} = {-a:+.3g} u_prev: the sign of the row and of u_prev in its bounds disagree.")
            if abs(u_prev[j]) > 1e-9 and np.isclose(centre, 0.0, atol=1e-9):
                return (f"row {r} limits {name} at step 0 around 0, without u_prev: the first change is measured "
                        "from the input applied before, u_prev, which is data, not a variable, so it belongs in lo "
                        "and hi of that row.")
        return (f"no row limits the change of {name} from u_prev to step 0 correctly: it needs a row with {name} "
                "at step 0 alone, whose bounds are u_prev -+ rate.")
    coupled = [r for r in rows if abs(D[r, col - m]) > 1e-12]
    if not coupled:
        alone = [r for r in rows if len(_entries(D, r, m)) == 1]
        which = f"row {alone[0]} bounds {name} at step {k} by itself" if alone else \
            f"no row links {name} at steps {k - 1} and {k}"
        return (f"{which}: a rate limit bounds the change from step {k - 1} to step {k}, so its row needs an entry "
                f"for {name} at step {k - 1} as well.")
    r = coupled[0]
    now, before = D[r, col], D[r, col - m]
    if np.sign(now) == np.sign(before):
        return (f"row {r} has {now:+.3g} for {name} at step {k} and {before:+.3g} at step {k - 1}: it adds the two; "
                "a rate limit bounds their difference, so the two entries need opposite signs.")
    if not np.isclose(abs(now), abs(before), rtol=1e-9):
        return (f"row {r} weighs {name} at step {k} by {now:+.3g} and at step {k - 1} by {before:+.3g}: for a "
                "difference the two entries must be equal in size.")
    if not np.isclose((lo[r] + hi[r]) / 2.0, 0.0, atol=1e-9 * (1 + abs(lo[r]) + abs(hi[r]))):
        return f"the bounds of row {r}, [{lo[r]:.4g}, {hi[r]:.4g}], are not centred on 0: no change must be allowed."
    allowed = (hi[r] - lo[r]) / 2.0 / abs(now)
    if not np.isclose(allowed, rate[j], rtol=1e-9):
        return f"row {r} allows a change of {name} of {allowed:.4g} per step; the limit is {rate[j]:.4g}."
    return ""


@exercise_check
def check_rate_rows(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(N, u_prev, rate) -> (D, lo, hi)``, the rate limits of Sec. IV.

    ``N`` is an int; ``u_prev`` and ``rate`` are NumPy arrays of shape (m,) (the car has
    ``m = 2``, ``rate = [ddelta_max, da_max]``; the check also tries ``m = 1`` and ``m = 3``).
    With ``u = [u_0, u_1, ..., u_{N-1}]`` stacked (length ``mN``), ``D`` is ``mN x mN`` and
    ``lo``, ``hi`` have length ``mN``; ``lo <= D u <= hi`` must hold exactly when
    ``|u_0 - u_prev| <= rate`` and ``|u_i - u_{i-1}| <= rate`` entry-wise for ``i = 1..N-1``.
    Any row order and positive row scaling is accepted; the check tests sequences just inside
    and just outside every limit.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        N, m = int(rng.integers(1, 10)), (2, 2, 1, 3)[case % 4]
        u_prev = rng.uniform(-2.0, 2.0, m)
        rate = rng.uniform(0.1, 2.0, m)
        what = f"rate_rows(N = {N}, u_prev, rate) with {m} input{'s' if m > 1 else ''}"
        got = call_student(student_function, N, u_prev.copy(), rate.copy(), what=what)
        if not isinstance(got, (tuple, list)) or len(got) != 3:
            raise ExerciseFailure(f"{what} must return (D, lo, hi), got {type(got).__name__}")
        shape_hint = f"one row per input and step: {m * N} rows and {m * N} columns"
        D = as_array(got[0], (m * N, m * N), "D", hint=shape_hint)
        lo, hi = as_array(got[1], (m * N,), "lo", hint=shape_hint), as_array(got[2], (m * N,), "hi", hint=shape_hint)
        for trial in range(20):
            # an admissible sequence, then one change pushed just inside or just outside its limit
            steps = rng.uniform(-1.0, 1.0, (N, m)) * rate * 0.9
            k, j = int(rng.integers(0, N)), int(rng.integers(0, m))
            outside = trial % 2 == 1
            steps[k, j] = np.sign(rng.normal()) * rate[j] * (1.01 if outside else 0.999)
            u = (u_prev + np.cumsum(steps, axis=0)).ravel()
            Du = D @ u
            broken = (Du < lo - 1e-12) | (Du > hi + 1e-12)
            if bool(np.any(broken)) == outside:
                continue
            name = _name(j, m)
            which = "from u_prev to step 0" if k == 0 else f"from step {k - 1} to step {k}"
            if outside:
                diagnosis = _diagnose_limit(D, lo, hi, m, k, j, u_prev, rate)
                raise ExerciseFailure(f"{what} (case {case}): a sequence whose {name} changes by {steps[k, j]:+.4g} "
                                      f"{which}, beyond the limit {rate[j]:.4g}, satisfies lo <= D u <= hi. "
                                      f"{_sentence(diagnosis)}")
            row = int(np.argmax(broken))
            limits = {(s, i) for s, i, _ in _entries(D, row, m)}
            diagnosis = _sentence(next((d for s, i in sorted(limits, reverse=True)
                                        if (d := _diagnose_limit(D, lo, hi, m, s, i, u_prev, rate))), ""))
            raise ExerciseFailure(f"{what} (case {case}): an admissible sequence (every change within its limit, "
                                  f"e.g. {name} changes by {steps[k, j]:+.4g} {which}, limit {rate[j]:.4g}) violates "
                                  f"row {row}: {lo[row]:.4g} <= {Du[row]:.4g} <= {hi[row]:.4g} is false. {diagnosis}")
    return CheckResult("check_rate_rows", cases, seed)
