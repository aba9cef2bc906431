"""The generated circuit and the long-run scenario circuit-lap (shortened here; the full lap is in mpcbook bench)."""

import json

import numpy as np

from mpcbook.constraints import lateral_error
from mpcbook.controllers import make_controller
from mpcbook.metrics import summarize
from mpcbook.reference import CIRCUIT, circuit_road
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop


def test_the_circuit_closes_and_its_lap_is_3250_samples():
    x, y = circuit_road(n_points=8000)
    step = np.hypot(np.diff(x), np.diff(y)) / CIRCUIT["ts"]  # speed of the reference, m/s
    assert 5.9 < step.min() and step.max() < 15.01  # (the closing correction moves points by millimetres)
    # one lap later the reference is back at the start (the lap closes), heading along X
    back = np.argmin(np.hypot(x[2000:5000] - x[0], y[2000:5000] - y[0])) + 2000
    assert abs(back - 3250) <= 15 and np.hypot(x[back] - x[0], y[back] - y[0]) < 0.6
    assert abs(np.arctan2(y[back + 1] - y[back], x[back + 1] - x[back])) < 0.01


def test_circuit_lap_obstacles_sit_on_the_road_and_a_shortened_lap_runs_clean(tmp_path):
    sc = load_scenario("circuit-lap")
    assert sc.steps == 3250 and len(sc.obstacles) == 3
    ref = sc.reference
    for ob in sc.obstacles:
        i = np.argmin(np.hypot(ref[:, 0] - ob.x, ref[:, 1] - ob.y))
        off = lateral_error(ob.x, ob.y, ref[i, 0], ref[i, 1], ref[i, 4])
        assert 0.4 < abs(off) < 0.8  # beside the centre line: passable on the wider side
    # the first 700 steps (the opening bend and the first obstacle) on the condensed LPVMPC, checkpointed
    problem = sc.control_problem()
    res = run_closed_loop(problem, make_controller("lpvmpc", problem, solver="daqp"), sc.initial_state, 700,
                          scenario=sc.name, checkpoint=tmp_path / "result.json")
    s = res.summary
    assert s["steps"] == 700 and s["failures"] == 0 and not s["collision"] and s["max_road_violation_m"] <= 1e-3
    assert np.hypot(res.states[:, 0] - sc.obstacles[0].x, res.states[:, 1] - sc.obstacles[0].y).min() < 3.0
    # the incrementally kept summary equals the summary of the whole run computed at once
    m = problem.mpc
    whole = summarize(res.states, res.inputs, res.reference, res.status, res.solve_time_s, m.ts, problem.obstacles,
                      problem.width_right, problem.width_left, road_xy=problem.reference[:, :2], params=problem.vehicle,
                      limits={"delta_max": m.delta_max, "a_bounds": (m.a_min, m.a_max),
                              "rate": (m.ddelta_max, m.da_max)})
    assert whole == s
    assert json.loads((tmp_path / "result.json").read_text())["summary"]["steps"] == 700
