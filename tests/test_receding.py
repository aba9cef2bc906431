"""The LPVMPC's receding-horizon policy (mpcbook.controllers.receding), one step at a time.

Every test drives a real :class:`LPVMPC` (Algorithm 1, OSQP) through a backend wrapper that
records each QP and its solution, gives each call known solver times and iteration counts, and
can replace chosen calls' results (an infeasible QP, a solver error, a non-finite plan, an
exception). The expected values are computed from the recorded QPs with Algorithm 1's own
pieces, on a twin controller that was never stepped.
"""

from __future__ import annotations

import numpy as np
import pytest

from mpcbook.constraints import Obstacle
from mpcbook.controllers.algorithm1 import rollout, schedule_change
from mpcbook.controllers.base import ControlProblem, admissible_input, fallback_input
from mpcbook.controllers.lpvmpc import LPVMPC
from mpcbook.controllers.qp import QPSolution
from mpcbook.params import MPCParams
from mpcbook.reference import kinematic_reference

Z0 = np.array([0.0, -0.6, 12.0, 0.2, 0.1, 0.05])  # off the reference: every QP has work to do
U0 = np.array([0.01, 0.2])


def problem(**changes) -> ControlProblem:
    """A winding road with a disc 4 m ahead, inside the first horizon."""
    x = np.linspace(0.0, 80.0, 161)
    return ControlProblem(reference=kinematic_reference(x, 2.0 * np.sin(x / 8.0), 0.05), width_right=2.0,
                          width_left=3.0, obstacles=(Obstacle(4.0, 1.2, 0.5),), mpc=MPCParams(**changes))


class Recording:
    """A backend around a real one: records ``(qp, solution)``, sets known times, replaces chosen results."""

    def __init__(self, inner, script: dict | None = None, name: str = "recording", offset: int = 0) -> None:
        self.inner, self.script, self.name, self.offset = inner, script or {}, name, offset
        self.calls: list[tuple] = []

    def solve(self, qp):
        i = len(self.calls)
        action = self.script.get(i)
        if isinstance(action, Exception):
            self.calls.append((qp, None))
            raise action
        solution = self.inner.solve(qp) if action != "skip" else QPSolution("solver_error", None, None, {})
        if callable(action):
            solution = action(solution)
        solution.info["solver_time_s"] = 1e-3 * (i + 1 + self.offset)  # known values: their sums are checked
        solution.info["iterations"] = 10 + i + self.offset
        self.calls.append((qp, solution))
        return solution


def controller(script=None, backup_script=None, **changes):
    ctrl = LPVMPC(problem(**changes), solver="osqp-sparse")  # the policy is the same around every backend
    primary = Recording(ctrl.backend, script)
    ctrl.policy.backend = primary
    backup = None
    if backup_script is not None:
        backup = Recording(ctrl.backend, backup_script, name="spare", offset=100)
        ctrl.policy._make_backup = lambda: backup
    else:
        ctrl.policy._make_backup = None
    return ctrl, primary, backup


def infeasible(solution):
    return QPSolution("infeasible", None, None, {"solver_status": "primal infeasible"})


def solver_error(solution):
    return QPSolution("solver_error", None, None, {"solver_status": "max iterations"})


def not_finite(solution):
    states = solution.states.copy()
    states[3, 2] = np.nan
    return QPSolution(solution.status, states, solution.inputs, dict(solution.info))


def test_before_a_step_there_is_no_qp_and_one_step_reports_it():
    ctrl, primary, _ = controller()
    assert ctrl.last_qp is None and ctrl.policy.last_qp is None
    out = ctrl.step(0, Z0, U0)
    (qp, solution), = primary.calls
    assert out.status == "optimal" and ctrl.last_qp is qp
    info = out.info
    assert info["fallback"] is False and info["recovered"] is False and info["backup_solver"] is None
    assert info["scheduling_iterations"] == 1 and info["scheduling_converged"] is False
    assert info["scheduling_change"] is None and info["scheduling_history"] == []
    assert info["embedding"] == "paper" and info["solver_time_s"] == 1e-3 and info["qp_iterations_total"] == 10
    assert info["active_obstacle_rows"] == int(qp.obs_active.sum()) > 0
    np.testing.assert_array_equal(out.predicted_states, qp.to_world(solution.states))
    np.testing.assert_array_equal(out.u, admissible_input(solution.inputs[0], U0, ctrl.problem.mpc))
    assert "trust_region_violation" not in info


def test_integer_measurements_give_the_same_step():
    a, _, _ = controller()
    b, _, _ = controller()
    ints = a.step(0, [0, 0, 12, 0, 0, 0], [0, 0])
    floats = b.step(0, np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), np.zeros(2))
    np.testing.assert_array_equal(ints.u, floats.u)
    np.testing.assert_array_equal(ints.predicted_states, floats.predicted_states)


def test_iterated_scheduling_rebuilds_each_qp_from_the_last_plan():
    """Three QPs, each scheduled on the previous plan (no shift, no relaxation); the changes are recorded."""
    ctrl, primary, _ = controller(scheduling_iterations=3, scheduling_tolerance=1e-12)
    twin = LPVMPC(ctrl.problem, solver="osqp-sparse")
    out = ctrl.step(0, Z0, U0)
    assert len(primary.calls) == 3 and out.status == "optimal"
    changes = []
    for (qp, solution), (next_qp, _) in zip(primary.calls, primary.calls[1:], strict=False):
        plan = qp.to_world(solution.states)
        expected = twin.algorithm.data(0, Z0, U0, states=plan, inputs=solution.inputs)
        np.testing.assert_array_equal(next_qp.schedule, expected.schedule)
        np.testing.assert_array_equal(next_qp.A, expected.A)
        changes.append(schedule_change(plan, solution.inputs, qp, ctrl.problem.mpc.vx_min))
    last_qp, last = primary.calls[-1]
    changes.append(schedule_change(last_qp.to_world(last.states), last.inputs, last_qp, ctrl.problem.mpc.vx_min))
    info = out.info
    assert info["scheduling_iterations"] == 3 and info["scheduling_converged"] is False
    assert info["scheduling_history"] == changes and info["scheduling_change"] == changes[-1] > 0
    assert info["solver_time_s"] == pytest.approx(6e-3, rel=1e-12) and info["qp_iterations_total"] == 33
    assert ctrl.last_qp is last_qp  # the plan applied is the last QP's
    np.testing.assert_array_equal(out.predicted_states, last_qp.to_world(last.states))
    assert ctrl.algorithm.used_schedule is last_qp.schedule


def test_iterated_scheduling_stops_when_the_change_reaches_the_tolerance():
    probe, calls, _ = controller(scheduling_iterations=4, scheduling_tolerance=1e-12)
    first = probe.step(0, Z0, U0).info["scheduling_history"][0]
    ctrl, primary, _ = controller(scheduling_iterations=4, scheduling_tolerance=first)  # exactly the first change
    info = ctrl.step(0, Z0, U0).info
    assert len(primary.calls) == 1 and info["scheduling_converged"] is True
    assert info["scheduling_iterations"] == 1 and info["scheduling_history"] == [first] == [info["scheduling_change"]]


def test_a_rollout_schedule_comes_from_the_nonlinear_model():
    ctrl, primary, _ = controller(scheduling_iterations=2, scheduling_tolerance=1e-12, schedule_source="rollout")
    twin = LPVMPC(ctrl.problem, solver="osqp-sparse")
    ctrl.step(0, Z0, U0)
    (qp, solution), (second, _) = primary.calls
    plan = rollout(Z0, solution.inputs, ctrl.problem)
    assert np.abs(plan - qp.to_world(solution.states)).max() > 1e-6  # the two schedules differ here
    np.testing.assert_array_equal(second.schedule, twin.algorithm.data(0, Z0, U0, states=plan,
                                                                       inputs=solution.inputs).schedule)


@pytest.mark.parametrize("failure", ["exception", "not finite", "solver error"])
def test_a_later_iteration_that_fails_keeps_the_last_solved_plan(failure):
    action = {"exception": RuntimeError("injected"), "not finite": not_finite, "solver error": solver_error}[failure]
    ctrl, primary, _ = controller({1: action}, scheduling_iterations=3, scheduling_tolerance=1e-12)
    out = ctrl.step(0, Z0, U0)
    qp, solution = primary.calls[0]
    assert len(primary.calls) == 2 and out.status == "optimal" and out.info["fallback"] is False
    assert out.info["scheduling_failed_iteration"] == 2 and out.info["scheduling_iterations"] == 2
    assert ctrl.last_qp is qp
    np.testing.assert_array_equal(out.predicted_states, qp.to_world(solution.states))


def test_a_first_plan_that_is_not_finite_is_a_solver_error():
    ctrl, primary, _ = controller({0: not_finite})
    out = ctrl.step(0, Z0, U0)
    assert out.status == "solver_error" and out.info["fallback"] is True
    assert out.info["error"] == "solution is not finite" and out.info["solver_status"] == "solved"
    np.testing.assert_allclose(out.u, fallback_input(U0, ctrl.problem.mpc), rtol=0, atol=1e-15)


def test_an_exception_in_the_first_qp_is_a_solver_error_with_its_message():
    ctrl, primary, _ = controller({0: RuntimeError("injected failure")})
    out = ctrl.step(0, Z0, U0)
    assert out.status == "solver_error" and out.info["error"] == "injected failure" and out.info["fallback"] is True
    assert out.info["solver_time_s"] == 0.0 and out.info["qp_iterations_total"] == 0


@pytest.mark.parametrize("retry", [True, False])
def test_an_infeasible_qp_is_retried_on_the_reference_schedule(retry):
    ctrl, primary, _ = controller({0: infeasible}, reference_retry=retry)
    twin = LPVMPC(ctrl.problem, solver="osqp-sparse")
    out = ctrl.step(0, Z0, U0)
    if not retry:  # the paper: no retry, the step falls back
        assert len(primary.calls) == 1 and out.status == "infeasible" and out.info["fallback"] is True
        return
    (first, _), (second, solution) = primary.calls
    expected = twin.algorithm.data(0, Z0, U0, reference=True)
    np.testing.assert_array_equal(second.schedule, expected.schedule)
    assert out.status == "optimal" and out.info["recovered"] is True and ctrl.last_qp is second
    assert out.info["solver_time_s"] == pytest.approx(3e-3, rel=1e-12) and out.info["qp_iterations_total"] == 21
    np.testing.assert_array_equal(out.predicted_states, second.to_world(solution.states))


def test_a_retry_that_fails_too_is_infeasible_and_not_recovered():
    ctrl, primary, _ = controller({0: infeasible, 1: infeasible})
    out = ctrl.step(0, Z0, U0)
    assert len(primary.calls) == 2 and out.status == "infeasible"
    assert out.info["fallback"] is True and out.info.get("recovered", False) is False


def test_a_solver_error_goes_to_the_backup_and_both_are_counted():
    ctrl, primary, backup = controller({0: solver_error}, backup_script={})
    out = ctrl.step(0, Z0, U0)
    (qp, _), = primary.calls
    (backup_qp, solution), = backup.calls
    assert backup_qp is qp and out.status == "optimal" and out.info["backup_solver"] == "spare"
    assert out.info["solver_time_s"] == pytest.approx(1e-3 + 0.101, rel=1e-12)
    assert out.info["qp_iterations_total"] == 10 + 110
    np.testing.assert_array_equal(out.predicted_states, qp.to_world(solution.states))


def test_a_failed_backup_leaves_the_solver_error():
    ctrl, primary, backup = controller({0: solver_error}, backup_script={0: solver_error})
    out = ctrl.step(0, Z0, U0)
    assert out.status == "solver_error" and len(backup.calls) == 1 and out.info["backup_solver"] is None
    assert out.info["qp_iterations_total"] == 120 and out.info["fallback"] is True


@pytest.mark.parametrize("bad", ["state", "input"])
def test_a_non_finite_measurement_falls_back_from_a_finite_state(bad):
    ctrl, primary, _ = controller()
    twin = LPVMPC(ctrl.problem, solver="osqp-sparse")
    z, u_prev = Z0.copy(), U0.copy()
    if bad == "state":
        z[3] = np.nan
    else:
        u_prev[1] = np.inf
    out = ctrl.step(0, z, u_prev)
    assert primary.calls == [] and out.status == "fallback" and out.info["fallback"] is True
    assert out.info["error"] == "measured state or previous input is not finite"
    z_safe = np.where(np.isfinite(z), z, 0.0)
    u_safe = u_prev if bad == "state" else np.zeros(2)
    u, states, inputs = twin.algorithm.fallback(z_safe, u_safe)
    np.testing.assert_array_equal(out.u, u)
    np.testing.assert_array_equal(out.predicted_states, states)
    np.testing.assert_array_equal(out.predicted_states[0], z_safe)
    assert out.u.shape == (2,)


def test_the_trust_region_violation_is_reported_from_the_applied_plan():
    ctrl, primary, _ = controller(trust_region=0.02, trust_region_mode="soft")
    out = ctrl.step(0, Z0, U0)
    (qp, solution), = primary.calls
    expected = ctrl.algorithm.trust_region_violation(qp, solution.states, solution.inputs)
    assert out.info["trust_region_violation"] == expected


def test_a_solved_step_stores_the_plan_for_the_next_schedule():
    ctrl, primary, _ = controller()
    out = ctrl.step(0, Z0, U0)
    qp, solution = primary.calls[0]
    twin = LPVMPC(ctrl.problem, solver="osqp-sparse")
    twin.algorithm.accept(qp.to_world(solution.states), solution.inputs)
    np.testing.assert_array_equal(ctrl.algorithm.plan_states, twin.algorithm.plan_states)
    np.testing.assert_array_equal(ctrl.algorithm.plan_inputs, twin.algorithm.plan_inputs)
    second = ctrl.step(1, out.predicted_states[1], out.u)
    assert second.status == "optimal" and len(primary.calls) == 2


def test_the_embedding_is_reported():
    ctrl, _, _ = controller(embedding="secant")
    assert ctrl.step(0, Z0, U0).info["embedding"] == "secant"


def test_reset_forgets_the_plan():
    ctrl, _, _ = controller()
    ctrl.step(0, Z0, U0)
    assert ctrl.algorithm.plan_states is not None
    ctrl.reset()
    assert ctrl.algorithm.plan_states is None
    fresh, _, _ = controller()
    np.testing.assert_array_equal(ctrl.step(0, Z0, U0).u, fresh.step(0, Z0, U0).u)



def test_a_plan_is_applied_only_when_its_status_says_solved():
    """A backend that returns states with an unsolved status (a certificate, say) is not followed."""
    def infeasible_with_states(solution):
        return QPSolution("infeasible", solution.states, solution.inputs, {"solver_status": "primal infeasible"})

    ctrl, primary, _ = controller(dict.fromkeys(range(4), infeasible_with_states), scheduling_iterations=2,
                                  scheduling_tolerance=1e-12)
    out = ctrl.step(0, Z0, U0)
    assert len(primary.calls) == 2  # the QP and its reference retry: neither plan is iterated on
    assert out.status == "infeasible" and out.info["fallback"] is True
    np.testing.assert_allclose(out.u, fallback_input(U0, ctrl.problem.mpc), rtol=0, atol=1e-15)


def test_a_solution_without_times_counts_nothing():
    ctrl, primary, _ = controller()
    inner = primary.inner

    class Silent:
        name = "silent"

        def solve(self, qp):
            solution = inner.solve(qp)
            solution.info.pop("solver_time_s", None)
            solution.info["iterations"] = None
            return solution

    ctrl.policy.backend = Silent()
    info = ctrl.step(0, Z0, U0).info
    assert info["solver_time_s"] == 0.0 and info["qp_iterations_total"] == 0


def test_after_a_failed_step_the_last_qp_is_the_one_tried():
    ctrl, primary, _ = controller({0: solver_error})
    out = ctrl.step(0, Z0, U0)
    assert out.status == "solver_error" and ctrl.last_qp is primary.calls[0][0]


def test_the_retry_iterates_its_schedule_from_the_measurement():
    """The reference retry runs the iterated scheduling too: its second QP is rolled out from z_k."""
    ctrl, primary, _ = controller({0: infeasible}, scheduling_iterations=2, scheduling_tolerance=1e-12,
                                  schedule_source="rollout")
    twin = LPVMPC(ctrl.problem, solver="osqp-sparse")
    out = ctrl.step(0, Z0, U0)
    (_, _), (retry_qp, retry), (second, _) = primary.calls
    np.testing.assert_array_equal(retry_qp.schedule, twin.algorithm.data(0, Z0, U0, reference=True).schedule)
    plan = rollout(Z0, retry.inputs, ctrl.problem)
    np.testing.assert_array_equal(second.schedule, twin.algorithm.data(0, Z0, U0, states=plan,
                                                                       inputs=retry.inputs).schedule)
    assert out.info["recovered"] is True and out.info["scheduling_iterations"] == 2
