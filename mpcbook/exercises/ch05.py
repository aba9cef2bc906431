"""Checks for chapter 5, the LPVMPC of Problem 2 (eq. 14a-e) and Algorithm 1.

* :func:`check_shifted_schedule`: Algorithm 1's schedule for the next sample from a plan.
* :func:`check_lean_objective`: the linear term and constant that make (14a) a quadratic
  form of the decision variables (the lean form CVXPY canonicalises to the hand-sized QP).
* :func:`check_rate_rows`: the input-rate limits of Sec. IV as rows ``lo <= D u <= hi``.
* :func:`check_condensed_prediction`: the stacked prediction of eq. (13) and (14b),
  ``z_{1..N} = Phi z_0 + Gamma u + w``, with which the condensed backend eliminates the states.

Where the expected values come from: the schedule check draws the schedule first and builds
a plan that must produce it (so the check holds the expected answer without computing it
from a plan); the lean objective is tested by its defining identity at random points, and a
wrong linear term is recovered entry by entry from that identity; the rate rows by the
sequences they must accept and reject, for one, two and three inputs; the condensed prediction
by a plain rollout ``z_{i+1} = A_i z_i + B_i u_i + c_i`` from random ``z_0`` and ``u``, and, to
say which block is wrong, by rollouts of unit vectors (superposition), never by a product formula.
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

__all__ = ["check_shifted_schedule", "check_lean_objective", "check_rate_rows", "check_condensed_prediction"]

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
    # the package condenses in CondensedQP (its DAQP backend builds one): the whole module is off
    Exercise("5.4", "the condensed prediction", "my_condensed_prediction", "check_condensed_prediction", points=3,
             forbidden=("mpcbook.controllers.backends.condensed.CondensedQP",
                        "mpcbook.controllers.backends.condensed")),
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


def _rollout(A: np.ndarray, B: np.ndarray, c: np.ndarray, z0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``z_1 .. z_N`` of ``z_{i+1} = A_i z_i + B_i u_i + c_i``, stacked; columns of ``z0`` and ``u`` run side by side.

    ``A`` (N, n, n), ``B`` (N, n, m), ``c`` (N, n); ``z0`` (n, k) and ``u`` (N, m, k) hold ``k``
    initial states and input sequences; the result has shape (N n, k).
    """
    z, out = z0, []
    for i in range(len(A)):
        z = A[i] @ z + B[i] @ u[i] + c[i][:, None]
        out.append(z)
    return np.vstack(out)


def _true_blocks(A: np.ndarray, B: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Phi, Gamma, w)`` by superposition: rollouts of the unit initial states, unit inputs and of ``c`` alone."""
    N, n, m = B.shape
    zero_c = np.zeros_like(c)
    Phi = _rollout(A, B, zero_c, np.eye(n), np.zeros((N, m, n)))
    units = np.eye(N * m).reshape(N, m, N * m)  # column j * m + l: input l of step j set to 1
    Gamma = _rollout(A, B, zero_c, np.zeros((n, N * m)), units)
    w = _rollout(A, B, c, np.zeros((n, 1)), np.zeros((N, m, 1)))[:, 0]
    return Phi, Gamma, w


def _same(got: np.ndarray, want: np.ndarray) -> bool:
    return bool(np.allclose(got, want, rtol=1e-9, atol=1e-9 * (1.0 + float(np.abs(want).max(initial=0.0)))))


def _diagnose_phi(Phi: np.ndarray, true: np.ndarray, A: np.ndarray, n: int) -> str:
    N = len(A)
    behind = np.vstack([np.eye(n), true[:-n]])  # the blocks of z_0 .. z_{N-1}
    if _same(Phi, behind):
        return ("Phi is one step behind: its block 0 is the identity (z_0 itself). The stack starts at z_1: block i "
                "is how z_0 moves z_{i+1}, through the i + 1 steps 0..i.")
    # the same products multiplied in the opposite order (A_0 A_1 .. A_i), by the rollout of the transposes
    transposed = np.transpose(A, (0, 2, 1))
    reversed_order = _rollout(transposed, np.zeros((N, n, 1)), np.zeros((N, n)), np.eye(n), np.zeros((N, 1, n)))
    reversed_order = np.vstack([reversed_order[n * i:n * (i + 1)].T for i in range(N)])
    if N > 1 and _same(Phi, reversed_order) and not _same(Phi, true):
        return ("Phi multiplies the A_i in the wrong order: the step taken last acts last, so its matrix stands "
                "leftmost in the product.")
    i = next(i for i in range(N) if not _same(Phi[n * i:n * (i + 1)], true[n * i:n * (i + 1)]))
    return (f"block {i} of Phi (rows {n * i}..{n * (i + 1) - 1}, the rows of z_{i + 1}) is wrong"
            + (" (the blocks before it are right)" if i else "") + ": it is what z_0 becomes after the steps "
            f"0..{i} with no input and no affine term.")


def _diagnose_gamma(Gamma: np.ndarray, true: np.ndarray, A: np.ndarray, B: np.ndarray) -> str:
    N, n, m = B.shape

    def block(M: np.ndarray, i: int, j: int) -> np.ndarray:
        return M[n * i:n * (i + 1), m * j:m * (j + 1)]

    upper = [(i, j) for i in range(N) for j in range(i + 1, N) if np.abs(block(Gamma, i, j)).max() > 1e-12]
    if upper:
        i, j = upper[0]
        return (f"Gamma is not block lower-triangular: block ({i}, {j}) (the effect of u_{j} on z_{i + 1}) is "
                f"non-zero, but u_{j} is applied at step {j}, after z_{i + 1} is reached; z_{i + 1} depends on "
                + (f"u_0 .. u_{i} only." if i else "u_0 only."))
    diag = [i for i in range(N) if np.abs(block(Gamma, i, i)).max() <= 1e-12 < np.abs(B[i]).max()]
    if diag:
        return (f"block ({diag[0]}, {diag[0]}) of Gamma is zero: u_{diag[0]} already moves z_{diag[0] + 1}, in "
                "the very step it is applied (eq. (14b)).")
    for i in range(N):
        for j in range(i + 1):
            got, want = block(Gamma, i, j), block(true, i, j)
            if _same(got, want):
                continue
            where = f"block ({i}, {j}) of Gamma (rows of z_{i + 1}, columns of u_{j})"
            if i > j and _same(got, block(true, i - 1, j)):
                return (f"{where} is one step short: it is the effect of u_{j} on z_{i}, not on z_{i + 1}. Count "
                        f"the steps u_{j} passes through after it is applied.")
            if i > j and _same(got, B[j]):
                return (f"{where} is B_{j} alone: u_{j} enters z_{j + 1}, and every step after that carries it "
                        f"on like a state.")
            # u_j entering one step early (at z_j instead of z_{j+1}): B_j u_j carried through A_j .. A_i
            early = _rollout(A[j:], np.zeros((N - j, n, 1)), np.zeros((N - j, n)), B[j], np.zeros((N - j, 1, m)))
            if _same(got, early[n * (i - j):n * (i - j + 1)]):
                return (f"{where} has one step too many: it carries u_{j} through A_{j} as well, but A_{j} acts "
                        f"on z_{j}, before u_{j} has entered.")
            return (f"{where} is wrong (the blocks before it, row after row, are right): it is how a unit "
                    f"change of u_{j} moves z_{i + 1} when everything else is zero; follow it from the step it "
                    f"enters.")
    return ""


def _diagnose_w(w: np.ndarray, true: np.ndarray, c: np.ndarray) -> str:
    N, n = c.shape
    if np.abs(w).max(initial=0.0) <= 1e-12:
        return ("the vector w is zero: the affine terms c_i are missing. They vanish for the paper's embedding "
                "(eq. (13)) but not for the secant and LTV models, and they never cancel.")
    if _same(w, np.cumsum(c, axis=0).ravel()):
        return ("block i of w is c_0 + .. + c_i: a c_j added at step j is carried on by the later steps like a "
                "state, not just summed.")
    if _same(w, c.ravel()):
        return "block i of w is c_i alone: the c_j of the earlier steps are still in z_{i+1}."
    if _same(w, np.concatenate([np.zeros(n), true[:-n]])):
        return "the vector w is one step behind: its block i is the affine part of z_i; the stack starts at z_1."
    i = next(i for i in range(N) if not _same(w[n * i:n * (i + 1)], true[n * i:n * (i + 1)]))
    before = " (the blocks before it are right)" if i else ""
    return f"block {i} of w (the affine part of z_{i + 1}) is wrong{before}: it is z_{i + 1} with z_0 = 0 and no input."


@exercise_check
def check_condensed_prediction(student_function: Callable, seed: int = 0, cases: int = 30) -> CheckResult:
    """Check ``student_function(A, B, c, z0) -> (Phi, Gamma, w)``, the stacked prediction of (14b).

    ``A`` (N, n, n), ``B`` (N, n, m) and ``c`` (N, n) are the matrices and affine terms of the
    steps ``i = 0..N-1``, ``z0`` (n,) the initial state. With ``z = [z_1; ..; z_N]`` (length
    ``N n``) and ``u = [u_0; ..; u_{N-1}]`` (length ``N m``) stacked, the answer satisfies
    ``z = Phi z0 + Gamma u + w`` for every ``u``: ``Phi`` (N n, n), ``Gamma`` (N n, N m), ``w`` (N n,).
    Verified against rollouts ``z_{i+1} = A_i z_i + B_i u_i + c_i`` from random ``z0`` and ``u``
    (time-varying ``A_i``, ``n`` from 1 to 7, ``m`` from 1 to 3); tolerance 1e-9 relative.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        N = int(rng.integers(1, 9)) if case else 4
        n, m = (int(rng.integers(1, 8)), int(rng.integers(1, 4))) if case else (3, 2)
        A = np.eye(n) + rng.normal(0.0, 0.35 / np.sqrt(n), (N, n, n))
        B = rng.normal(0.0, 1.0, (N, n, m))
        c = rng.normal(0.0, 1.0, (N, n))
        z0 = rng.normal(0.0, 2.0, n)
        what = f"condensed_prediction(A, B, c, z0) with N = {N}, n = {n}, m = {m}"
        got = call_student(student_function, A.copy(), B.copy(), c.copy(), z0.copy(), what=what)
        if not isinstance(got, (tuple, list)) or len(got) != 3:
            raise ExerciseFailure(f"{what} must return (Phi, Gamma, w), got {type(got).__name__}")
        stack = "one block of n rows per predicted state z_1 .. z_N"
        Phi = as_array(got[0], (N * n, n), "Phi", hint=stack)
        Gamma = as_array(got[1], (N * n, N * m), "Gamma", hint=f"{stack}, one block of m columns per input u_0 .. "
                         "u_{N-1}")
        w = as_array(got[2], (N * n,), "w", hint=stack)
        trials = 4
        Z0 = rng.normal(0.0, 2.0, (n, trials))
        U = rng.normal(0.0, 1.0, (N, m, trials))
        expected = _rollout(A, B, c, Z0, U)
        predicted = Phi @ Z0 + Gamma @ U.reshape(N * m, trials) + w[:, None]
        if _same(predicted, expected):
            continue
        true_Phi, true_Gamma, true_w = _true_blocks(A, B, c)
        if not _same(Phi, true_Phi):
            hint = _diagnose_phi(Phi, true_Phi, A, n)
        elif not _same(Gamma, true_Gamma):
            hint = _diagnose_gamma(Gamma, true_Gamma, A, B)
        else:
            hint = _diagnose_w(w, true_w, c)
        worst = int(np.argmax(np.abs(predicted - expected).max(axis=1)))
        raise ExerciseFailure(f"{what} (case {case}): for a random z0 and u, Phi z0 + Gamma u + w gives "
                              f"{predicted[worst, 0]:.6g} in row {worst} (entry {worst % n} of z_{worst // n + 1}), "
                              f"the rollout z_(i+1) = A_i z_i + B_i u_i + c_i gives {expected[worst, 0]:.6g}. "
                              f"{_sentence(hint)}")
    return CheckResult("check_condensed_prediction", cases, seed)
