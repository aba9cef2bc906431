"""A blocked road: detection and the braking reference (mpcbook.blockage)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from mpcbook.blockage import find_blockages, retime_to_stop
from mpcbook.constraints import Obstacle
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import load_scenario, parse_scenario

SUITE = Path(__file__).parent / "scenarios"


def test_only_an_obstacle_leaving_no_gap_blocks_the_road():
    s = 0.6 * np.arange(100)
    ref = kinematic_reference(s, 0 * s, 0.05)
    blocks = find_blockages(ref, [Obstacle(20.0, 0.3, 2.5), Obstacle(40.0, 0.0, 0.8), Obstacle(50, 0, 2.0)],
                            1.0, 1.0)
    assert [b.obstacle.x for b in blocks] == [20.0, 50.0]
    assert blocks[0].arc_length == pytest.approx(20.0, abs=1e-9)
    assert blocks[0].gaps[0] < 0 and blocks[0].gaps[1] < 0
    assert find_blockages(ref, [Obstacle(20.0, 0.0, 0.5)], 1.0, 1.0, margin=0.6) != []


def test_retimed_reference_brakes_smoothly_to_the_stop_point():
    ts, v0 = 0.05, 13.0
    s = v0 * ts * np.arange(200)
    y = 0.02 * s
    x2, y2 = retime_to_stop(s, y, ts, s_stop=50.0, v_stop=1.0, decel=3.0)
    # same polyline (the line y = 0.02 x), ends at the stopping point
    np.testing.assert_allclose(y2, 0.02 * x2, atol=1e-12)
    arc = np.hypot(x2, y2)
    assert arc[-1] == pytest.approx(50.0, abs=1e-9)
    v = np.diff(arc) / ts
    assert v.max() <= v0 * np.hypot(1, 0.02) + 1e-9  # never faster than the original reference
    assert np.all(v > 0.2)  # no coincident points
    dv = np.diff(v[:-1]) / ts  # the last interval is the partial one that ends at the stop point
    assert dv.min() >= -3.0 - 1e-9  # the planned deceleration, sample to sample, is respected
    assert np.sum(dv < -3.0 + 1e-6) > 30  # and used: it brakes at exactly 3 m/s^2 from 13 m/s down
    assert v[-2] == pytest.approx(1.0, abs=3.0 * ts + 1e-9)  # arrives within one sample's braking of v_stop


def test_retimed_reference_brakes_to_a_stop():
    ts = 0.05
    s = 13.0 * ts * np.arange(200)
    x2, _ = retime_to_stop(s, 0 * s, ts, s_stop=50.0, v_stop=0.0, decel=3.0)
    v = np.diff(x2) / ts
    assert x2[-1] == pytest.approx(50.0, abs=1e-12) and np.all(np.diff(x2) >= 1e-3)  # ends there, no coincident points
    assert np.diff(v[:-1]).min() / ts >= -3.0 - 1e-9  # the deceleration is respected
    assert v[-1] <= 3.0 * ts + 1e-9  # the last interval moves at most one sample's braking: it arrives standing


def test_blocked_scenario_is_retimed_to_a_stop_and_says_so():
    doc = tomllib.loads((SUITE / "blocked-road.toml").read_text())
    sc = parse_scenario(doc, "blocked-road.toml")
    assert sc.note and "blocks the whole road" in sc.note and "brakes to a stop" in sc.note
    ob = sc.obstacles[0]
    end = np.array([sc.road_x[-1], sc.road_y[-1]])
    assert np.hypot(*(end - ob.center)) == pytest.approx(ob.radius + 1.5, abs=1e-6)
    n_road = len(doc["road"]["x"])
    # every requested step runs: the reference stands at its last point for the samples it no longer covers
    assert sc.steps == n_road - sc.mpc.horizon - 1 and sc.max_steps == n_road - 1
    assert sc.standing_steps == n_road - len(sc.road_x) > 0 and sc.mpc.vx_min == 0.0
    ref = sc.control_problem().reference
    assert np.array_equal(ref[-1, [2, 3, 5]], np.zeros(3)) and np.all(ref[:-1, 2] > 0)
    # a file that sets its lowest speed keeps it: the reference brakes to it and ends, and so does the run
    doc["controller"] = {"vx_min": 1.0}
    kept = parse_scenario(doc, "blocked-road.toml")
    assert kept.mpc.vx_min == 1.0 and kept.standing_steps == 0 and "brakes to vx_min = 1 m/s" in kept.note
    assert kept.steps == len(kept.road_x) - kept.mpc.horizon - 1 < sc.steps
    assert load_scenario(SUITE / "two-obstacles.toml").note is None  # passable: nothing changes
