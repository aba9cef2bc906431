"""Chapter 5's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.controllers import make_controller
from mpcbook.controllers.algorithm1 import schedule_from_plan, shifted_plan
from mpcbook.controllers.backends.condensed import CondensedQP
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_condensed_prediction,
    check_lean_objective,
    check_rate_rows,
    check_shifted_schedule,
    run_check,
)
from mpcbook.lpv import scheduling
from mpcbook.scenario import load_scenario

solution = load_solutions("ch05")


def test_checks_are_listed():
    assert CHECKS["ch05"] == ("check_shifted_schedule", "check_lean_objective", "check_rate_rows",
                              "check_condensed_prediction")


@pytest.mark.parametrize("check, answer", [
    (check_shifted_schedule, solution.shifted_schedule),
    (check_lean_objective, solution.lean_objective),
    (check_rate_rows, solution.rate_rows),
    (check_condensed_prediction, solution.condensed_prediction),
])
@pytest.mark.parametrize("seed", [0, 7, 23])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


def _schedule_by_lpv(states, inputs, vx_min):
    u_next = np.vstack([inputs[1:], inputs[-1:]])
    p = np.array([scheduling(z, u) for z, u in zip(states[1:], u_next, strict=True)])
    p[:, 0] = np.maximum(p[:, 0], vx_min)
    return p


@pytest.mark.parametrize("borrowed, name", [
    (lambda s, u, v: schedule_from_plan(*shifted_plan(s, u), v), "mpcbook.controllers.algorithm1.shifted_plan"),
    (lambda s, u, v: schedule_from_plan(s[1:], np.vstack([u[1:], u[-1:]]), v),
     "mpcbook.controllers.algorithm1.schedule_from_plan"),
    (_schedule_by_lpv, "mpcbook.lpv.scheduling"),
])
def test_schedules_from_the_package_are_refused(borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 5\.1 asks you to write this yourself: your function called "
                                            rf"{name}"):
        check_shifted_schedule(borrowed)


def test_the_checks_schedules_agree_with_algorithm_1():
    """The check builds each plan from the schedule it must give; the package's Algorithm 1 gives it back."""
    from mpcbook.exercises.ch05 import _plan_for

    rng = np.random.default_rng(11)
    for N in (1, 2, 5, 11):
        for slow in (False, True):
            states, inputs, expected = _plan_for(rng, N, 1.5, slow)
            assert np.array_equal(schedule_from_plan(*shifted_plan(states, inputs), 1.5), expected)


def test_rate_rows_hold_for_the_controllers_plans():
    """Every plan of a short LPVMPC run satisfies the solution's rows (u_prev: the input applied before)."""
    scenario = load_scenario("paper-rt")
    problem = scenario.control_problem()
    controller = make_controller("lpvmpc", problem)
    z, u_prev = scenario.initial_state.copy(), np.zeros(2)
    for k in range(4):
        step = controller.step(k, z, u_prev)
        D, lo, hi = solution.rate_rows(problem.mpc.horizon, u_prev, problem.mpc.input_rate)
        Du = D @ np.asarray(step.predicted_inputs).ravel()
        assert np.all(Du >= lo - 1e-6) and np.all(Du <= hi + 1e-6)
        z, u_prev = step.predicted_states[1], step.u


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
    (_no_shift, "every row is the schedule of the same step of the old plan"),
    (_no_clip, "the vx column is not clipped: row"),
    (_delta_from_omega, "the delta column holds the plan's yaw rates"),
    (_last_row_zero, "only the last row is wrong"),
])
def test_wrong_schedules_are_named(wrong, message):
    with pytest.raises(ExerciseFailure, match=message):
        check_shifted_schedule(wrong)


@pytest.mark.parametrize("wrong, message", [
    (lambda r, W: (-W @ r, float(r @ W @ r)), "q is half of the linear term in every entry"),
    (lambda r, W: (2 * W @ r, float(r @ W @ r)), "q has the wrong sign in every entry"),
    (lambda r, W: (-2 * W @ r, 0.0), r"q is right and c is off by -\d"),
    (lambda r, W: (r, 1.0), r"entry \d of q is .* off by"),
])
def test_wrong_lean_objectives_name_the_term_without_the_formula(wrong, message):
    with pytest.raises(ExerciseFailure, match=message) as err:
        check_lean_objective(wrong)
    assert "- 2 r' W z" not in str(err.value) and "r' W r" not in str(err.value)


def _rates_without_u_prev(N, u_prev, rate):
    return solution.rate_rows(N, np.zeros_like(u_prev), rate)


def _rates_identity(N, u_prev, rate):
    _, lo, hi = solution.rate_rows(N, u_prev, rate)
    return np.eye(len(rate) * N), lo, hi


def _rates_plus_sign(N, u_prev, rate):
    m = len(rate)
    D, lo, hi = solution.rate_rows(N, u_prev, rate)
    return np.eye(m * N) + np.eye(m * N, k=-m), lo, hi


def _rates_flipped_first_rows(N, u_prev, rate):
    m = len(rate)
    D, lo, hi = solution.rate_rows(N, u_prev, rate)
    D[:m] *= -1.0  # -u_0 bounded around +u_prev
    return D, lo, hi


def _rates_for_two_inputs_only(N, u_prev, rate):
    return solution.rate_rows(N, np.resize(u_prev, 2), np.resize(rate, 2))


@pytest.mark.parametrize("wrong, message", [
    (_rates_without_u_prev, "limits .* at step 0 around 0, without u_prev"),
    (_rates_flipped_first_rows, r"its bounds are centred on .* the sign of the row and of u_prev in its bounds "
                                "disagree"),
    (_rates_identity, r"Row \d+ bounds .* at step \d by itself: a rate limit bounds the change"),
    (_rates_plus_sign, r"Row \d+ has \+1 for .* and \+1 at step \d: it adds the two"),
    (_rates_for_two_inputs_only, r"D has shape \(\d+, \d+\), expected"),
])
def test_wrong_rate_rows_name_the_row(wrong, message):
    with pytest.raises(ExerciseFailure, match=message):
        check_rate_rows(wrong)


def test_rate_rows_messages_tell_sign_from_missing_u_prev():
    messages = []
    for wrong in (_rates_without_u_prev, _rates_flipped_first_rows):
        with pytest.raises(ExerciseFailure) as err:
            check_rate_rows(wrong)
        messages.append(str(err.value).split(". ", 1)[1])
    assert messages[0] != messages[1]


def test_rate_rows_in_another_order_and_scale_pass():
    def shuffled(N, u_prev, rate):
        D, lo, hi = solution.rate_rows(N, u_prev, rate)
        order = np.arange(len(lo))[::-1]
        return 2.0 * D[order], 2.0 * lo[order], 2.0 * hi[order]

    assert check_rate_rows(shuffled).passed


def test_wrong_return_is_explained():
    with pytest.raises(ExerciseFailure, match="must return"):
        check_rate_rows(lambda N, u, r: np.eye(len(r) * N))


def test_stub_is_not_attempted(capsys):
    def stub(*args):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_rate_rows(stub)
    assert run_check(check_lean_objective, stub) is None
    assert "Not attempted yet" in capsys.readouterr().out


def _condensed_with(change):
    """The reference answer with one block changed by ``change(A, B, c, Phi, Gamma, w)``."""
    def answer(A, B, c, z0):
        return change(A, B, c, *solution.condensed_prediction(A, B, c, z0))
    return answer


def _gamma_full(A, B, c, Phi, Gamma, w):
    N, n, m = B.shape
    for i in range(N):
        for j in range(i + 1, N):
            Gamma[n * i:n * (i + 1), m * j:m * (j + 1)] = B[j]  # u_j acting on z_{i+1} before it is applied
    return Phi, Gamma, w


def _phi_from_z0(A, B, c, Phi, Gamma, w):
    n = A.shape[1]
    return np.vstack([np.eye(n), Phi[:-n]]), Gamma, w  # z_0 .. z_{N-1}: one power short


def _gamma_one_power_short(A, B, c, Phi, Gamma, w):
    N, n, m = B.shape
    Gamma = np.zeros_like(Gamma)
    for j in range(N):
        x = B[j]
        Gamma[n * j:n * (j + 1), m * j:m * (j + 1)] = x
        for i in range(j + 1, N):
            Gamma[n * i:n * (i + 1), m * j:m * (j + 1)] = x  # the power of block (i - 1, j)
            x = A[i] @ x
    return Phi, Gamma, w


def _gamma_one_power_too_many(A, B, c, Phi, Gamma, w):
    N, n, m = B.shape
    Gamma = np.zeros_like(Gamma)
    for j in range(N):
        x = B[j]
        for i in range(j, N):
            x = A[i] @ x  # A_j applied to u_j as well
            Gamma[n * i:n * (i + 1), m * j:m * (j + 1)] = x
    return Phi, Gamma, w


def _gamma_zero_diagonal(A, B, c, Phi, Gamma, w):
    N, n, m = B.shape
    for i in range(N):
        Gamma[n * i:n * (i + 1), m * i:m * (i + 1)] = 0.0
    return Phi, Gamma, w


def _phi_reversed(A, B, c, Phi, Gamma, w):
    M, blocks = np.eye(A.shape[1]), []
    for Ai in A:
        M = M @ Ai  # A_0 A_1 .. A_i
        blocks.append(M)
    return np.vstack(blocks), Gamma, w


@pytest.mark.parametrize("wrong, message", [
    (lambda A, B, c, Phi, Gamma, w: (Phi, Gamma, 0.0 * w), "The vector w is zero: the affine terms c_i are missing"),
    (lambda A, B, c, Phi, Gamma, w: (Phi, Gamma, np.cumsum(c, axis=0).ravel()), r"Block i of w is c_0 \+ .. \+ c_i"),
    (lambda A, B, c, Phi, Gamma, w: (Phi, Gamma, c.ravel()), "Block i of w is c_i alone"),
    (_gamma_full, r"Gamma is not block lower-triangular: block \(0, 1\)"),
    (_phi_from_z0, "Phi is one step behind: its block 0 is the identity"),
    (_gamma_one_power_short, r"Block \(1, 0\) of Gamma \(rows of z_2, columns of u_0\) is one step short"),
    (_gamma_one_power_too_many, r"Block \(0, 0\) of Gamma .* has one step too many"),
    (_gamma_zero_diagonal, r"Block \(0, 0\) of Gamma is zero"),
    (_phi_reversed, "Phi multiplies the A_i in the wrong order"),
])
def test_wrong_condensed_predictions_name_the_block(wrong, message):
    with pytest.raises(ExerciseFailure, match=message) as err:
        check_condensed_prediction(_condensed_with(wrong))
    assert "A_i .. A_{j+1} B_j" not in str(err.value)  # the hint names the block, not its formula


def test_condensed_prediction_blocks_are_named_when_nothing_else_fits():
    def phi_last_block_wrong(A, B, c, Phi, Gamma, w):
        Phi[-1, 0] += 1.0
        return Phi, Gamma, w

    with pytest.raises(ExerciseFailure, match=r"Block 3 of Phi \(rows 9..11, the rows of z_4\) is wrong \(the blocks "
                                              r"before it are right\)"):
        check_condensed_prediction(_condensed_with(phi_last_block_wrong))


def test_condensed_prediction_shapes_are_explained():
    with pytest.raises(ExerciseFailure, match=r"Gamma has shape \(4, 3, 4, 2\), expected \(12, 8\)"):
        check_condensed_prediction(_condensed_with(lambda A, B, c, Phi, Gamma, w:
                                                   (Phi, Gamma.reshape(4, 3, 4, 2), w)))


def _condense_by_the_package(A, B, c, z0):
    CondensedQP(make_controller("lpvmpc", load_scenario("paper-rt").control_problem()).algorithm.layout)
    raise AssertionError("not reached")  # the guard stops the answer at the package's condensing


def _condense_by_the_backend(A, B, c, z0):
    make_controller("lpvmpc", load_scenario("paper-rt").control_problem(), solver="daqp")
    raise AssertionError("not reached")


@pytest.mark.parametrize("borrowed, name", [
    (_condense_by_the_package, r"CondensedQP\.__init__"),
    (_condense_by_the_backend, r"CondensedDAQPBackend\.__init__"),
])
def test_condensed_prediction_from_the_package_is_refused(borrowed, name):
    with pytest.raises(ForbiddenCall, match=r"Exercise 5\.4 asks you to write this yourself: your function called "
                                            rf"mpcbook\.controllers\.backends\.condensed\.{name}"):
        check_condensed_prediction(borrowed)


def test_the_solution_matches_the_controllers_condensing():
    """The reference answer's Gamma and w reproduce the condensed backend's plan from its own inputs."""
    scenario = load_scenario("paper-rt")
    controller = make_controller("lpvmpc", scenario.control_problem(), solver="daqp")
    z, u_prev = scenario.initial_state.copy(), np.zeros(2)
    for k in range(3):
        step = controller.step(k, z, u_prev)
        qp = controller.last_qp
        Phi, Gamma, w = solution.condensed_prediction(qp.A, qp.B, qp.c, qp.z0)
        plan = Phi @ qp.z0 + Gamma @ np.asarray(step.predicted_inputs).ravel() + w
        assert np.allclose(qp.to_world(np.vstack([qp.z0, plan.reshape(-1, 6)])), step.predicted_states, atol=1e-8)
        z, u_prev = step.predicted_states[1], step.u
