"""Algorithm 1's pieces (mpcbook.controllers.algorithm1) on their own: schedules, shifts, margins, rollouts."""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest

from mpcbook.arrays import CASADI, NUMPY
from mpcbook.constraints import Obstacle
from mpcbook.controllers.algorithm1 import (
    _linearized_circle,
    _road_direction,
    chord_margin,
    initial_schedule,
    reference_schedule,
    rollout,
    schedule_from_plan,
    shifted_plan,
)
from mpcbook.controllers.base import ControlProblem
from mpcbook.model import euler_step, plant_step
from mpcbook.params import MPCParams, VehicleParams
from mpcbook.reference import kinematic_reference

rng = np.random.default_rng(11)
STATES = np.column_stack([rng.uniform(-9, 9, (6, 2)), [0.4, 3.0, 12.0, 0.9, 20.0, 7.0], rng.uniform(-1, 1, 6),
                          rng.uniform(-3, 3, 6), rng.uniform(-1, 1, 6)])  # N + 1 = 6 states, some below vx_min
INPUTS = np.column_stack([rng.uniform(-0.5, 0.5, 5), rng.uniform(-5, 2, 5)])


def test_the_shifted_plan_drops_the_first_entry_and_repeats_the_last():
    states, inputs = shifted_plan(STATES, INPUTS)
    np.testing.assert_array_equal(states, np.vstack([STATES[1:], STATES[-1]]))
    np.testing.assert_array_equal(inputs, np.vstack([INPUTS[1:], INPUTS[-1]]))


def test_the_schedule_of_a_plan_is_its_first_n_states_and_steering_with_the_speed_clipped():
    p = schedule_from_plan(STATES, INPUTS, 1.0)
    expected = np.column_stack([np.maximum(STATES[:5, 2], 1.0), STATES[:5, 3], INPUTS[:, 0], STATES[:5, 4]])
    np.testing.assert_array_equal(p, expected)
    assert p.shape == (5, 4) and p[0, 0] == 1.0 and p[3, 0] == 1.0 and p[2, 0] == 12.0


def test_the_initial_schedule_freezes_the_first_state():
    z, u = STATES[0], INPUTS[0]
    p = initial_schedule(z, u, 4, 0.3)
    np.testing.assert_array_equal(p, np.tile([max(z[2], 0.3), z[3], u[0], z[4]], (4, 1)))


def test_the_reference_schedule_starts_at_the_measurement():
    z_ref = STATES  # as a reference window of N + 1 = 6 rows
    z, u_prev = np.array([1.0, 2.0, 0.2, 0.3, 0.4, 0.5]), np.array([0.07, -1.0])
    p = reference_schedule(z, u_prev, z_ref, 0.5)
    expected = np.column_stack([np.maximum(np.r_[z[2], z_ref[1:5, 2]], 0.5), np.r_[z[3], z_ref[1:5, 3]],
                                np.full(5, 0.07), np.r_[z[4], z_ref[1:5, 4]]])
    np.testing.assert_array_equal(p, expected)


@pytest.mark.parametrize("L", [0.0, 0.6, 1.4])
def test_the_chord_margin_keeps_the_chord_outside_the_disc(L):
    r = 1.3
    m = chord_margin(r, L)
    assert m == pytest.approx(math.sqrt(r**2 + L**2 / 4) - r, rel=1e-15, abs=1e-16)
    # two points at distance r + m, L apart: the chord's midpoint is at distance r exactly
    assert math.sqrt((r + m) ** 2 - L**2 / 4) == pytest.approx(r, rel=1e-12)
    np.testing.assert_allclose(chord_margin(r, [L, 2 * L]), [m, chord_margin(r, 2 * L)], rtol=1e-15)
    x = ca.SX.sym("L")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        symbolic = chord_margin(r, x)
    assert float(ca.Function("m", [x], [symbolic])(L)) == pytest.approx(m, rel=1e-14, abs=1e-16)


@pytest.mark.parametrize("xp", [NUMPY, CASADI])
def test_the_linearised_circle_is_a_cut_through_the_schedule(xp):
    """At a schedule d from the centre, the row n . p >= c cuts at (|d|^2 + R^2) / (2 |d|) along n."""
    cx, cy, R, L = 3.0, -2.0, 1.5, 0.8
    for dx, dy in [(2.0, 0.5), (1.0, -1.1), (-0.3, 1.6)]:
        for chords in (False, True):
            a, b, c = (float(v) for v in _linearized_circle(dx, dy, cx, cy, R, L, chords, xp))
            d = math.hypot(dx, dy)
            R2 = R**2 + (L**2 / 4 if chords else 0.0)
            assert (a, b) == pytest.approx((dx / d, dy / d), rel=1e-14)
            assert c == pytest.approx(a * cx + b * cy + (d**2 + R2) / (2 * d), rel=1e-14)
    a, b, c = (float(v) for v in _linearized_circle(0.0, 0.0, cx, cy, R, L, False, xp))  # on the centre
    assert np.isfinite([a, b, c]).all()


def _problem(discretization):
    x = np.linspace(0.0, 40.0, 81)
    return ControlProblem(reference=kinematic_reference(x, 0.1 * x, 0.05), width_right=2.0, width_left=2.0,
                          mpc=MPCParams(discretization=discretization, vx_min=2.0),
                          vehicle=VehicleParams(m=1500.0))


@pytest.mark.parametrize("discretization", ["euler", "zoh"])
def test_a_rollout_is_the_prediction_models_nonlinear_step_with_the_speed_kept_at_vx_min(discretization):
    problem = _problem(discretization)
    z0 = np.array([0.0, 0.0, 1.0, 0.1, 0.05, 0.0])  # below vx_min = 2 m/s
    inputs = np.array([[0.05, 1.0], [0.02, -0.5], [0.0, 0.3]])
    out = rollout(z0, inputs, problem)
    assert out.shape == (4, 6)
    np.testing.assert_array_equal(out[0], z0)
    z = z0
    for i, u in enumerate(inputs):
        z = z.copy()
        z[2] = max(z[2], 2.0)
        z = euler_step(z, u, 0.05, problem.vehicle) if discretization == "euler" else plant_step(z, u, 0.05,
                                                                                                 problem.vehicle)
        np.testing.assert_array_equal(out[i + 1], z)


def test_the_road_direction_where_the_car_meets_the_obstacle():
    x = np.linspace(0.0, 40.0, 81)
    reference = kinematic_reference(x, 0.05 * x**2 / 4, 0.05)  # a curving road
    ob = Obstacle(20.0, 5.2, 1.0)
    i = int(np.argmin(np.hypot(reference[:, 0] - 20.0, reference[:, 1] - 5.2)))
    np.testing.assert_allclose(_road_direction(ob, reference, 0.05),
                               [math.cos(reference[i, 4]), math.sin(reference[i, 4])], rtol=0, atol=1e-15)
