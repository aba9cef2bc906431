"""The real-time iteration: one Gauss-Newton QP per sample on Problem 1.

Iterated at one sample it is Gauss-Newton SQP, so it must converge to IPOPT's solution of the
same Problem 1; run once per sample along the closed loop it must drive like IPOPT's NMPC.
"""

import numpy as np
import pytest

from mpcbook.controllers import make_controller
from mpcbook.controllers.qp import QPSolution
from mpcbook.controllers.rti import RTI
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop


def _problem(name):
    sc = load_scenario(name)
    return sc, sc.control_problem(sc.mpc)


def test_make_controller_builds_the_rti_for_the_nmpc_only():
    _, problem = _problem("paper-rt")
    rti = make_controller("nmpc", problem, solver="rti")
    assert type(rti) is RTI and (rti.name, rti.solver) == ("nmpc", "rti")
    with pytest.raises(ValueError, match=r"solver: must be one of .* for the lpvmpc, got 'rti'"):
        make_controller("lpvmpc", problem, solver="rti")


@pytest.mark.parametrize("name, k", [("paper-rt", 0), ("paper-obstacle", 60)])
def test_iterated_at_one_sample_it_is_sqp_and_converges_to_ipopts_solution(name, k):
    """Re-linearising at its own solution (no shift), the QP's fixed point is Problem 1's KKT point."""
    sc, problem = _problem(name)
    run = run_closed_loop(problem, make_controller("nmpc", problem), sc.initial_state, k + 1)
    z, u_prev = run.states[k], (run.inputs[k - 1] if k else np.zeros(2))
    ipopt = make_controller("nmpc", problem).step(k, z, u_prev)
    assert ipopt.status == "optimal"
    rti = make_controller("nmpc", problem, solver="rti")
    errors = []
    for _ in range(8):
        step = rti.step(k, z, u_prev)
        assert step.status == "optimal"
        errors.append(np.abs(step.predicted_inputs - ipopt.predicted_inputs).max())
        rti.algorithm.plan_states = step.predicted_states.copy()  # the next QP linearises here, unshifted
        rti.algorithm.plan_inputs = step.predicted_inputs.copy()
    if name == "paper-obstacle":
        assert rti.last_qp.obs_active.any()  # the linearised circle is in the QP being converged
    assert errors[0] > 1e-3  # the first QP (from the reference window) is not yet the answer
    assert errors[-1] < 1e-6  # IPOPT's own tolerance is 1e-8 on the KKT conditions
    assert errors[4] < 1e-3 * errors[0]  # Newton-like: three orders of magnitude in four iterations
    assert np.abs(step.predicted_states - ipopt.predicted_states).max() < 1e-6


@pytest.mark.slow
def test_closed_loop_drives_like_ipopts_nmpc():
    """One QP per sample: the path within 2 cm of IPOPT's on paper-rt, RMS error within 5 % on both."""
    for name in ("paper-rt", "paper-obstacle"):
        sc, problem = _problem(name)
        ipopt = run_closed_loop(problem, make_controller("nmpc", problem), sc.initial_state, sc.steps)
        rti = run_closed_loop(problem, make_controller("nmpc", problem, solver="rti"), sc.initial_state, sc.steps)
        assert set(rti.status) == {"optimal"} and rti.summary["failures"] == 0, name
        assert rti.summary["max_road_violation_m"] <= 1e-3
        ratio = rti.summary["rms_position_error_m"] / ipopt.summary["rms_position_error_m"]
        assert abs(ratio - 1.0) <= 0.05, (name, ratio)
        gap = np.max(np.hypot(*(rti.states[:, :2] - ipopt.states[:, :2]).T))
        if name == "paper-rt":
            assert gap <= 0.02, gap
        else:
            assert not rti.summary["collision"] and rti.summary["min_clearance_m"] >= 0.0


def test_a_failing_qp_is_recorded_and_the_loop_goes_on(monkeypatch):
    sc, problem = _problem("paper-obstacle")
    rti = make_controller("nmpc", problem, solver="rti")
    first = rti.step(0, sc.initial_state, np.zeros(2))
    assert first.status == "optimal"

    def boom(qp):  # what a backend returns when its solver raises or stalls
        return QPSolution("solver_error", None, None, {"error": "injected failure"})

    monkeypatch.setattr(rti.backend, "solve", boom)
    rescued = rti.step(1, first.predicted_states[1], first.u)  # the Clarabel backup solves the same QP
    assert rescued.status == "optimal" and "backup_solver" in rescued.info
    monkeypatch.setattr(rti.policy, "_backup", None)
    monkeypatch.setattr(rti.policy, "_make_backup", None)
    failed = rti.step(2, rescued.predicted_states[1], rescued.u)
    assert failed.status == "solver_error" and "injected" in failed.info["error"]
    m = problem.mpc
    assert np.all(np.abs(failed.u - rescued.u) <= m.input_rate + 1e-12)
    assert np.all((failed.u >= m.input_lower) & (failed.u <= m.input_upper))
    monkeypatch.undo()
    again = rti.step(3, failed.predicted_states[1], failed.u)
    assert again.status == "optimal"
