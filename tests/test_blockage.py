"""A blocked road: detection and the braking reference (mpcbook.blockage)."""

from pathlib import Path

import numpy as np
import pytest

from mpcbook.blockage import find_blockages, retime_to_stop
from mpcbook.constraints import Obstacle
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import load_scenario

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


def test_blocked_scenario_is_retimed_and_says_so():
    sc = load_scenario(SUITE / "blocked-road.toml")
    assert sc.note and "blocks the whole road" in sc.note
    ob = sc.obstacles[0]
    end = np.array([sc.road_x[-1], sc.road_y[-1]])
    assert np.hypot(*(end - ob.center)) == pytest.approx(ob.radius + 1.5, abs=1e-6)
    assert sc.steps == len(sc.road_x) - sc.mpc.horizon - 1
    assert load_scenario(SUITE / "two-obstacles.toml").note is None  # passable: nothing changes
