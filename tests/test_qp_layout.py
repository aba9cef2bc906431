"""Problem 2's fixed layout (QPLayout) and one sample's numbers (StageQP), field by field."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbook.constraints import Obstacle
from mpcbook.controllers.base import ControlProblem
from mpcbook.controllers.kernel import stage_fields
from mpcbook.controllers.qp import QPLayout, StageQP, slip_speeds
from mpcbook.params import MPCParams, VehicleParams
from mpcbook.reference import kinematic_reference

SETTINGS = dict(horizon=5, Q=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0), P=(7.0, 8.0, 9.0, 10.0, 11.0, 12.0), R=(0.3, 0.4),
                slack_weight_l1=3.0, slack_weight_l2=40.0, vx_min=2.0, vx_max=30.0, vy_max=3.0, psi_max=1.0,
                omega_max=2.5, heading_bound="absolute", trust_region=0.05, trust_region_speed=0.7,
                trust_region_mode="hard", trust_region_weight=9.0, slip_limit=0.04, delta_max=0.5, a_min=-4.0,
                a_max=1.5, ddelta_max=0.1, da_max=0.9)


TWO_DISCS = (Obstacle(20.0, 0.5, 1.0), Obstacle(40.0, -0.5, 1.0))


def _problem(obstacles=TWO_DISCS, vehicle=None, **changes):
    x = np.linspace(0.0, 60.0, 121)
    return ControlProblem(reference=kinematic_reference(x, 0.0 * x, 0.05), width_right=2.0, width_left=3.0,
                          obstacles=obstacles, mpc=MPCParams(**{**SETTINGS, **changes}),
                          vehicle=vehicle or VehicleParams(l_f=1.2, l_r=1.5, v_low=1.5),
                          position_bounds=(-np.inf, 100.0, -5.0, np.inf))


def test_the_layout_carries_every_setting_of_the_problem():
    L = QPLayout.from_problem(_problem())
    assert L.horizon == 5 and L.n_obs == 2 and L.soft is True
    W = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]] * 5 + [[7.0, 8.0, 9.0, 10.0, 11.0, 12.0]])
    np.testing.assert_array_equal(L.W, W)
    np.testing.assert_array_equal(L.Rw, [[0.3, 0.4]] * 5)
    assert (L.slack_l1, L.slack_l2) == (3.0, 40.0)
    np.testing.assert_array_equal(L.motion_lower, [2.0, -3.0, -1.0, -2.5])
    np.testing.assert_array_equal(L.motion_upper, [30.0, 3.0, 1.0, 2.5])
    assert L.heading_relative is False and L.box_finite == (False, True, True, False)
    np.testing.assert_array_equal(L.input_lower, [-0.5, -4.0])
    np.testing.assert_array_equal(L.input_upper, [0.5, 1.5])
    np.testing.assert_array_equal(L.input_rate, [0.1, 0.9])
    assert (L.trust_region, L.trust_speed, L.trust_soft, L.trust_weight) == (0.05, 0.7, False, 9.0)
    assert (L.slip_limit, L.l_f, L.l_r, L.v_low) == (0.04, 1.2, 1.5, 1.5)
    assert L.has_trust_region and L.has_slip_limit
    np.testing.assert_array_equal(L.trust_radius, [0.7, 0.7, 0.05])
    assert L.slip_floor == 2.0  # vx_min above v_low


def test_the_layout_defaults_and_switches():
    L = QPLayout.from_problem(_problem(heading_bound="relative", trust_region=0.0, trust_region_mode="soft",
                                       slip_limit=0.0, vx_min=1.0))
    assert L.heading_relative is True and not L.has_trust_region and not L.has_slip_limit and L.trust_soft is True
    assert L.slip_floor == 1.5  # v_low above vx_min
    assert QPLayout.from_problem(_problem(obstacles=())).soft is False  # soft rows need an obstacle
    assert QPLayout.from_problem(_problem(obstacle_constraint="hard")).soft is False


def _stage(N=5, n_obs=2, seed=3):
    rng = np.random.default_rng(seed)
    fields = stage_fields(N, n_obs)
    flat = rng.normal(size=sum(f.size for f in fields.values()))
    return flat, fields


def test_a_flat_qp_views_its_vector_and_reads_active_rows_as_booleans():
    flat, fields = _stage()
    qp = StageQP.from_flat(flat, fields)
    for name, f in fields.items():
        value = getattr(qp, name)
        if name == "obs_active":
            np.testing.assert_array_equal(value, f.view(flat) > 0.5)
            assert value.dtype == bool
        else:
            assert np.shares_memory(value, flat) and value.shape == f.shape
            np.testing.assert_array_equal(value, f.view(flat))
    assert qp.z0 is qp.z0  # kept after the first access
    assert qp.block("z0") is qp.z0 and qp.block("no such block") is None
    with pytest.raises(AttributeError):
        _ = qp.no_such_field
    assert getattr(qp, "no_such_field", "default") == "default"


def test_a_plain_qp_has_no_blocks():
    flat, fields = _stage()
    flat_qp = StageQP.from_flat(flat, fields)
    plain = StageQP(**{name: np.array(getattr(flat_qp, name)) for name in fields})
    assert plain.block("z0") is None and plain.flat is None
    with pytest.raises(AttributeError):
        _ = plain.no_such_field


def test_world_coordinates_objective_constant_and_heading_offset():
    flat, fields = _stage()
    qp = StageQP.from_flat(flat, fields)
    states = np.arange(36.0).reshape(6, 6)
    world = qp.to_world(states)
    expected = states.copy()
    expected[:, 0] += qp.origin[0]
    expected[:, 1] += qp.origin[1]
    np.testing.assert_array_equal(world, expected)
    assert states[0, 0] == 0.0  # a copy: the argument is unchanged
    absolute = QPLayout.from_problem(_problem())
    relative = QPLayout.from_problem(_problem(heading_bound="relative"))
    constant = sum(absolute.W[i, j] * qp.z_ref[i, j] ** 2 for i in range(6) for j in range(6))
    assert qp.objective_constant(absolute) == pytest.approx(constant, rel=1e-14)
    np.testing.assert_array_equal(qp.heading_offset(relative), qp.z_ref[1:, 4])
    np.testing.assert_array_equal(qp.heading_offset(absolute), np.zeros(5))


def test_slip_speeds_are_the_scheduled_speeds_at_least_vx_min():
    trust = np.array([[0.5, 9.0, 9.0], [3.0, 9.0, 9.0], [1.0, -9.0, 9.0]])
    np.testing.assert_array_equal(slip_speeds(trust, 1.0), [1.0, 3.0, 1.0])


def test_world_coordinates_of_integer_states_and_the_missing_field_named():
    flat, fields = _stage()
    qp = StageQP.from_flat(flat, fields)
    world = qp.to_world(np.zeros((3, 6), dtype=int))
    assert world.dtype == np.float64 and world[0, 0] == qp.origin[0] and world[2, 1] == qp.origin[1]
    with pytest.raises(AttributeError, match="^no_such_field$"):
        _ = qp.no_such_field
