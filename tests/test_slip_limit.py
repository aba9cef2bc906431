"""MPCParams.slip_limit: the slip-angle bound of both controllers (0 = off, the paper)."""

import numpy as np
import pytest

from mpcbook.controllers import make_controller
from mpcbook.scenario import load_scenario

L_F, L_R = 1.04, 1.4  # Table I, m


def _plan_slips(states, inputs):
    """Front slip at stages 0..N-1 and rear slip at states 1..N of a plan (Sec. II-A, the plan's own vx), rad."""
    front = inputs[:, 0] - (states[:-1, 3] + L_F * states[:-1, 5]) / states[:-1, 2]
    rear = (L_R * states[1:, 5] - states[1:, 3]) / states[1:, 2]
    return front, rear


@pytest.mark.slow
@pytest.mark.parametrize("limit", [0.0, 0.025])
def test_nmpc_plans_keep_the_slip_bound_and_it_binds_in_the_swerve(limit):
    """On predicted-state feedback through the paper's swerve: every plan within the bound, the bound reached."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(slip_limit=limit, horizon=16))
    ctrl = make_controller("nmpc", problem)
    z, u, peak, solved = sc.initial_state, np.zeros(2), 0.0, 0
    for k in range(75):
        out = ctrl.step(k, z, u)
        z, u = out.predicted_states[1], out.u
        if out.status != "optimal":  # (a fallback's plan is not Problem 1's solution)
            continue
        solved += 1
        front, rear = _plan_slips(out.predicted_states, out.predicted_inputs)
        worst = max(np.abs(front).max(), np.abs(rear).max())
        if limit:
            assert worst <= limit + 1e-6
        peak = max(peak, worst)
    assert solved >= 70
    if limit:
        assert peak >= limit - 1e-6  # binding
    else:  # the paper's controller (no bound) swerves far beyond it
        assert peak > 4 * 0.025


def test_slip_rows_exist_only_when_asked():
    """The default (0) builds the paper's problems: no slip group in the NMPC, no slip rows in the LPVMPC."""
    sc = load_scenario("paper-obstacle")
    for limit, present in ((0.0, False), (0.05, True)):
        problem = sc.control_problem(sc.mpc.with_(slip_limit=limit))
        nmpc = make_controller("nmpc", problem)
        nmpc.step(0, sc.initial_state, np.zeros(2))
        groups = {name: size for name, _, size, _ in nmpc._groups}
        assert ("slip_front" in groups and "slip_rear" in groups) is present
        if present:
            assert groups["slip_front"] == groups["slip_rear"] == problem.mpc.horizon
        lpv = make_controller("lpvmpc", problem, solver="daqp")
        assert lpv.algorithm.layout.has_slip_limit is present
