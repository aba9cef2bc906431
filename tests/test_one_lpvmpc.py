"""One LPVMPC: one class for every option set, the same controller everywhere, failures handled per step."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from mpcbook.controllers import make_controller
from mpcbook.controllers.base import ControlProblem, admissible_input, fallback_input
from mpcbook.controllers.lpvmpc import LPVMPC
from mpcbook.controllers.qp import QPSolution
from mpcbook.model import euler_step
from mpcbook.params import MPCParams
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop

OPTION_SETS = [{}, {"embedding": "secant"}, {"embedding": "ltv"}, {"embedding": "paper", "path_margin": False},
               {"scheduling_iterations": 2}, {"trust_region": 0.1}]


@pytest.mark.parametrize("changes", OPTION_SETS, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()) or "defaults")
@pytest.mark.parametrize("solver", [None, "clarabel", "osqp-sparse"])
def test_make_controller_returns_the_one_lpvmpc_for_every_option_set(changes, solver):
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(dataclasses.replace(sc.mpc, **changes))
    ctrl = make_controller("lpvmpc", problem, solver=solver)
    assert type(ctrl) is LPVMPC
    assert ctrl.solver == (solver or "osqp") and ctrl.problem.mpc == problem.mpc


@pytest.mark.slow
def test_the_lpvmpc_built_in_python_is_the_one_mpcbook_simulate_runs(tmp_path):
    """`run_closed_loop(problem, LPVMPC(problem), ...)` equals `mpcbook simulate` on paper-obstacle to 1e-9."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem()
    res = run_closed_loop(problem, LPVMPC(problem), sc.initial_state, sc.steps, scenario=sc.name)
    proc = subprocess.run([sys.executable, "-m", "mpcbook.cli", "simulate", "paper-obstacle", "--controller", "lpvmpc",
                           "--out", str(tmp_path), "--quiet"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    cli = json.loads((tmp_path / "result.json").read_text())
    assert len(cli["states"]) == len(res.states) == sc.steps + 1
    assert np.abs(np.asarray(cli["states"]) - res.states).max() <= 1e-9
    assert np.abs(np.asarray(cli["inputs"]) - res.inputs).max() <= 1e-9
    assert cli["summary"]["min_clearance_m"] == pytest.approx(res.summary["min_clearance_m"], abs=1e-9)
    assert cli["settings"]["path_margin"] is True and cli["settings"]["embedding"] == "paper"


def straight_problem(**changes):
    x = np.linspace(0.0, 60.0, 101)
    return ControlProblem(reference=kinematic_reference(x, 0.2 * x, 0.05), width_right=2.0, width_left=3.0,
                          mpc=MPCParams(**changes))


def failing(ctrl):
    """Make every QP of the controller fail: its backend and the backup report solver_error."""
    def fail(qp):
        return QPSolution("solver_error", None, None, {"solver_status": "injected", "solver_time_s": 1e-4})

    ctrl.policy.backend.solve = fail
    ctrl.policy._make_backup = lambda: type("Backup", (), {"name": "backup", "solve": staticmethod(fail)})()


def test_the_previous_plan_is_used_for_n_failures_then_the_car_brakes():
    """After a failure the next input is the shifted plan's; once N samples in a row failed it is used up."""
    problem = straight_problem()
    mpc, N = problem.mpc, problem.mpc.horizon
    ctrl = LPVMPC(problem)
    z = np.array([0.0, 0.0, 12.0, 0.0, math.atan(0.2), 0.0])
    plan_u = np.column_stack([np.linspace(0.02, 0.09, N), np.full(N, 1.0)])  # accelerating, steering left
    plan_z = np.tile(z, (N + 1, 1))
    ctrl.algorithm.accept(plan_z, plan_u)  # a previous plan, shifted: its inputs u_{1..N-1}, u_{N-1} repeated
    failing(ctrl)
    u_prev = plan_u[0].copy()
    applied = []
    for k in range(1, N + 3):
        out = ctrl.step(k, z, u_prev)
        assert out.status == "solver_error" and out.info["fallback"]
        assert out.info["solver_time_s"] == pytest.approx(2e-4)  # the primary and the backup, both counted
        applied.append(out.u)
        u_prev = out.u
    shifted = np.concatenate([plan_u[1:], plan_u[-1:]])
    u_prev = plan_u[0]
    for i in range(N):  # failures 1..N: the plan's next inputs, made admissible
        want = admissible_input(shifted[i], u_prev, mpc)
        np.testing.assert_allclose(applied[i], want, rtol=0, atol=1e-15)
        u_prev = applied[i]
    # failure N + 1: the plan is used up: keep the steering, brake as hard as the rate limit allows
    np.testing.assert_allclose(applied[N], fallback_input(applied[N - 1], mpc), rtol=0, atol=1e-15)
    assert applied[N][1] == pytest.approx(applied[N - 1][1] - mpc.da_max)
    assert applied[N - 1][1] == pytest.approx(1.0)  # (the plan still accelerated one sample before)


def test_the_fallback_plan_is_rolled_out_from_the_measured_state():
    """The stored plan after a failure starts at the measurement and follows eq. (11b) self-scheduled."""
    problem = straight_problem()
    N = problem.mpc.horizon
    ctrl = LPVMPC(problem)
    z = np.array([0.0, 0.0, 12.0, 0.0, math.atan(0.2), 0.0])
    first = ctrl.step(0, z, np.zeros(2))
    assert first.status == "optimal"
    failing(ctrl)
    measured = first.predicted_states[1] + np.array([0.3, -0.2, 0.5, 0.1, 0.02, 0.01])  # the car is elsewhere
    out = ctrl.step(1, measured, first.u)
    Z, U = out.predicted_states, out.predicted_inputs
    np.testing.assert_array_equal(Z[0], measured)
    for i in range(N):  # the paper's Euler prediction, scheduled on itself, is the Euler step of eq. (3)
        np.testing.assert_allclose(Z[i + 1], euler_step(Z[i], U[i], problem.mpc.ts), rtol=1e-12, atol=1e-12)
    # and the next sample's schedule starts from that rollout, not from the stale plan
    np.testing.assert_allclose(ctrl.algorithm.plan_states[0], Z[1], rtol=0, atol=0)


def test_a_non_finite_plan_input_is_not_applied():
    problem = straight_problem()
    ctrl = LPVMPC(problem)
    z = np.array([0.0, 0.0, 12.0, 0.0, math.atan(0.2), 0.0])
    N = problem.mpc.horizon
    ctrl.algorithm.accept(np.tile(z, (N + 1, 1)), np.full((N, 2), np.nan))
    failing(ctrl)
    out = ctrl.step(1, z, np.array([0.05, 0.5]))
    np.testing.assert_allclose(out.u, fallback_input(np.array([0.05, 0.5]), problem.mpc))


@pytest.mark.parametrize("solver", ["osqp", "osqp-sparse"])
def test_a_backend_exception_is_recorded_and_the_loop_goes_on(solver):
    problem = straight_problem()
    ctrl = LPVMPC(problem, solver=solver)

    def boom(qp):
        raise RuntimeError("injected")

    ctrl.policy.backend.solve = boom
    z = np.array([0.0, 0.0, 12.0, 0.0, math.atan(0.2), 0.0])
    out = ctrl.step(0, z, np.zeros(2))
    assert out.status == "solver_error" and "injected" in out.info["error"] and out.info["fallback"]
    np.testing.assert_allclose(out.u, fallback_input(np.zeros(2), problem.mpc))
