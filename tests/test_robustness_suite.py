"""Both controllers on roads, obstacles and speeds beyond the paper's.

Every scenario in ``tests/scenarios`` must be completed by both controllers with no
collision on the continuous plant path and the road held to 1e-3 m; the blocked road
is braked for; with braking off, the run still completes and reports what happened.
"""

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from mpcbook.controllers import make_controller
from mpcbook.model import plant_dynamics
from mpcbook.scenario import load_scenario, parse_scenario
from mpcbook.simulate import run_closed_loop

SUITE = Path(__file__).parent / "scenarios"
PASSABLE = sorted(p.stem for p in SUITE.glob("*.toml"))


def _run(scenario, controller, steps=None, **changes):
    mpc = scenario.mpc.with_(**changes) if changes else scenario.mpc
    problem = scenario.control_problem(mpc)
    ctrl = make_controller(controller, problem)
    return run_closed_loop(problem, ctrl, scenario.initial_state, steps or scenario.steps, scenario=scenario.name)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lpvmpc", "nmpc"])
@pytest.mark.parametrize("name", PASSABLE)
def test_suite_scenario_is_driven_safely(name, controller):
    sc = load_scenario(SUITE / f"{name}.toml")
    res = _run(sc, controller)
    s = res.summary
    assert s["steps"] == sc.steps and not res.terminated and not res.interrupted
    assert s["collision"] is False and s["min_clearance_m"] >= 0.0, s
    assert all(c >= 0.0 for c in s["clearance_per_obstacle_m"])
    assert s["max_road_violation_m"] <= 1e-3, s
    assert np.all(np.isfinite(res.states)) and np.all(np.isfinite(res.inputs))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lpvmpc", "nmpc"])
def test_blocked_road_without_braking_plan_completes_honestly(tmp_path, controller):
    """The paper's behaviour: seen too late. The run completes, stays on the road, brakes,
    and result.json says what happened, with no NaN anywhere."""
    doc = tomllib.loads((SUITE / "blocked-road.toml").read_text())
    doc.setdefault("controller", {})["brake_for_blockage"] = False
    sc = parse_scenario(doc, "blocked-road.toml")
    assert sc.note is None
    res = _run(sc, controller)
    s = res.summary
    # every step is recorded: the run goes to the end of the road or says why it stopped
    K = len(res.inputs)
    assert s["steps"] == K == len(res.status) == len(res.states) - 1 > 0
    assert K == sc.steps or (res.terminated and K < sc.steps)
    # no panic swerve off the road: the lateral error of eq. (4) of each sample, recomputed here
    ref = res.reference
    e = -np.sin(ref[:, 4]) * (res.states[:, 0] - ref[:, 0]) + np.cos(ref[:, 4]) * (res.states[:, 1] - ref[:, 1])
    assert np.all(e <= sc.width_left + 1e-3) and np.all(e >= -sc.width_right - 1e-3)
    # it braked hard once it saw the blockage: the speed fell by several m/s
    assert res.states[:, 2].min() < res.states[0, 2] - 5.0
    # honest report: the clearance of the plant path, integrated here independently between the samples
    ob = sc.obstacles[0]
    clearance = _path_clearance_by_ode(res.states, res.inputs, sc.mpc.ts, ob)
    assert s["min_clearance_m"] == pytest.approx(clearance, abs=1e-4)
    assert s["collision"] == (clearance < 0)
    failures = sum(status not in ("optimal", "optimal_inaccurate") for status in res.status)
    assert s["failures"] == failures
    text = json.dumps(res.to_dict(), allow_nan=False)
    assert "NaN" not in text
    if clearance < 0:
        assert failures > 0 or controller == "lpvmpc"  # the soft LPVMPC pays slack instead


def _path_clearance_by_ode(states, inputs, ts, ob):
    """Distance from the obstacle centre to the plant path minus its radius, m, re-integrated densely."""
    best = np.hypot(*(states[0, :2] - ob.center))
    for k, u in enumerate(inputs):
        sol = solve_ivp(lambda t, x, u=u: plant_dynamics(x, u), (0, ts), states[k], method="DOP853", rtol=1e-10,
                        atol=1e-10, dense_output=True)
        grid = np.linspace(0, ts, 101)
        xy = sol.sol(grid).T[:, :2]
        d = np.hypot(xy[:, 0] - ob.x, xy[:, 1] - ob.y)
        j = int(np.argmin(d))
        # the sampled minimum, refined between its neighbours (a path through the centre reaches 0 exactly)
        near = minimize_scalar(lambda t, sol=sol: float(np.hypot(*(sol.sol(t)[:2] - ob.center))),
                               bounds=(grid[max(j - 1, 0)], grid[min(j + 1, 100)]), method="bounded",
                               options={"xatol": 1e-12})
        best = min(best, float(d[j]), float(near.fun))
    return best - ob.radius


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lpvmpc", "nmpc"])
def test_blocked_road_with_braking_plan_stops_before_the_obstacle_and_stands(controller):
    """Every requested step runs; the car brakes from 13 m/s to a stop before the disc and stands there."""
    sc = load_scenario(SUITE / "blocked-road.toml")
    res = _run(sc, controller)
    s = res.summary
    assert len(res.inputs) == s["steps"] == sc.steps and not res.terminated
    assert not s["collision"] and s["min_clearance_m"] >= 1.0
    ob = sc.obstacles[0]
    assert _path_clearance_by_ode(res.states, res.inputs, sc.mpc.ts, ob) == pytest.approx(s["min_clearance_m"],
                                                                                         abs=1e-4)
    assert s["failures"] == 0 and s["max_road_violation_m"] <= 1e-3
    vx = res.states[:, 2]
    assert vx[-1] < 0.3 and vx.min() >= 0.0
    standing = vx < 0.3
    first = int(np.argmax(standing))
    assert np.all(standing[first:]) and sc.steps - first >= 10  # it stays stopped for the rest of the run
    assert np.hypot(*(res.states[-1, :2] - res.states[first, :2])) < 0.3  # and stands, before the disc


obstacles = st.lists(st.tuples(st.floats(15.0, 45.0), st.floats(-3.0, 3.0), st.floats(0.2, 2.5)),
                     min_size=1, max_size=2)


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(obstacles, st.sampled_from(["lpvmpc", "nmpc"]), st.floats(0.0, 0.004))
def test_closed_loop_never_raises_or_writes_nan(obs, controller, curvature):
    s = 0.6 * np.arange(110)
    y = curvature * s**2
    doc = {"name": "fuzz", "road": {"x": s.tolist(), "y": y.tolist(), "width_right": 1.5, "width_left": 2.5},
           "obstacle": [{"x": x, "y": curvature * x**2 + e, "radius": r} for x, e, r in obs],
           "initial": {"state": [0.0, 0.0, 12.0, 0.0, 0.0, 0.0]}}
    sc = parse_scenario(doc, "fuzz.toml")
    res = _run(sc, controller, steps=min(sc.steps, 70))
    d = res.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert "NaN" not in text and len(d["states"]) == d["summary"]["steps"] + 1
    assert all(st in ("optimal", "optimal_inaccurate", "infeasible", "solver_error", "fallback")
               for st in d["status"])
    assert all(math.isfinite(v) for row in d["inputs"] for v in row)
