"""Chapter 5's exercise checks: the reference solutions pass, wrong answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.controllers.algorithm1 import Algorithm1, schedule_from_plan, shifted_plan
from mpcbook.controllers.backends.osqp_sparse import SparseQP
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    check_lean_objective,
    check_rate_rows,
    check_shifted_schedule,
    run_check,
)
from mpcbook.exercises.solutions import ch05 as solution
from mpcbook.scenario import load_scenario


def test_checks_are_listed():
    assert CHECKS["ch05"] == ("check_shifted_schedule", "check_lean_objective", "check_rate_rows")


@pytest.mark.parametrize("check, answer", [
    (check_shifted_schedule, solution.shifted_schedule),
    (check_lean_objective, solution.lean_objective),
    (check_rate_rows, solution.rate_rows),
])
@pytest.mark.parametrize("seed", [0, 7])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


def test_package_schedule_passes():
    assert check_shifted_schedule(lambda s, u, v: schedule_from_plan(*shifted_plan(s, u), v)).passed


def test_rate_rows_match_the_hand_built_qp():
    """The solution's rows are the rate block the hand-built sparse QP assembles."""
    problem = load_scenario("paper-rt").control_problem()
    qp = SparseQP(Algorithm1(problem).layout)
    N = problem.mpc.horizon
    rows = slice(qp.r_rate, qp.r_rate + 2 * N)
    cols = slice(6 * (N + 1), 6 * (N + 1) + 2 * N)  # u_0 .. u_{N-1} follow z_0 .. z_N
    A = qp.A_pattern.copy()
    A.data = np.empty_like(qp._values)
    A.data[qp.order] = qp._values  # the constant entries (the rate block has no parameters)
    D, lo, hi = solution.rate_rows(N, np.zeros(2), problem.mpc.input_rate)
    assert np.array_equal(A.toarray()[rows, cols], D)
    assert np.array_equal(qp.l[rows], lo) and np.array_equal(qp.u[rows], hi)


def _no_shift(states, inputs, vx_min):
    N = len(inputs)
    return np.column_stack([np.maximum(states[:N, 2], vx_min), states[:N, 3], inputs[:, 0], states[:N, 4]])


def _no_clip(states, inputs, vx_min):
    return solution.shifted_schedule(states, inputs, -np.inf)


def _delta_from_omega(states, inputs, vx_min):
    p = solution.shifted_schedule(states, inputs, vx_min)
    p[:, 2] = states[1:, 5]
    return p


def _last_row_zero(states, inputs, vx_min):
    p = solution.shifted_schedule(states, inputs, vx_min)
    p[-1, 2] = 0.0
    return p


@pytest.mark.parametrize("wrong, message", [
    (_no_shift, "not shifted"),
    (_no_clip, "not clipped"),
    (_delta_from_omega, "delta is an input"),
    (_last_row_zero, "only the last row is wrong"),
])
def test_wrong_schedules_are_named(wrong, message):
    with pytest.raises(ExerciseFailure, match=message):
        check_shifted_schedule(wrong)


@pytest.mark.parametrize("wrong, message", [
    (lambda r, W: (-W @ r, float(r @ W @ r)), "misses the factor 2"),
    (lambda r, W: (2 * W @ r, float(r @ W @ r)), "wrong sign"),
    (lambda r, W: (-2 * W @ r, 0.0), "constant c should be"),
    (lambda r, W: (r, 1.0), "expand"),
])
def test_wrong_lean_objectives_are_named(wrong, message):
    with pytest.raises(ExerciseFailure, match=message):
        check_lean_objective(wrong)


def _rates_without_u_prev(N, u_prev, rate):
    D, lo, hi = solution.rate_rows(N, np.zeros(2), rate)
    return D, lo, hi


def _rates_identity(N, u_prev, rate):
    D, lo, hi = solution.rate_rows(N, u_prev, rate)
    return np.eye(2 * N), lo, hi


def test_wrong_rate_rows_are_named():
    with pytest.raises(ExerciseFailure, match="compare u_0 with u_prev"):
        check_rate_rows(_rates_without_u_prev)
    with pytest.raises(ExerciseFailure, match="-1 one block left"):
        check_rate_rows(_rates_identity)
    with pytest.raises(ExerciseFailure, match="must return"):
        check_rate_rows(lambda N, u, r: np.eye(2 * N))


def test_stub_is_not_attempted(capsys):
    def stub(*args):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_rate_rows(stub)
    assert run_check(check_lean_objective, stub) is None
    assert "Not attempted yet" in capsys.readouterr().out
