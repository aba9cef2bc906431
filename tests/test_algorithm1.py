"""Algorithm 1's pieces (mpcbook.controllers.algorithm1) on their own: schedules, shifts, margins, rollouts."""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
from casadi_helpers import casadi_only, value_at

from mpcbook.arrays import CASADI, NUMPY
from mpcbook.constraints import Obstacle
from mpcbook.controllers.algorithm1 import (
    Algorithm1,
    _at,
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
    with casadi_only():
        symbolic = chord_margin(r, x)
    assert value_at(symbolic, x, L) == pytest.approx(m, rel=1e-14, abs=1e-16)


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


def _winding(**changes):
    x = np.linspace(0.0, 80.0, 161)
    return ControlProblem(reference=kinematic_reference(x, 2.0 * np.sin(x / 8.0), 0.05), width_right=2.0,
                          width_left=3.0, obstacles=(Obstacle(4.0, 1.2, 0.5),), mpc=MPCParams(**changes),
                          vehicle=VehicleParams(m=1500.0, C_af=120_000.0))


#: A straight road along X at 10 m/s, 0.5 m a sample (ts = 0.05 s), 120 m long.
STRAIGHT = kinematic_reference(np.linspace(0.0, 120.0, 241), np.zeros(241), 0.05)


def _straight(*obstacles, width_right=3.0, width_left=3.0, **changes):
    """:data:`STRAIGHT` with these obstacles, road widths (m) and ``MPCParams(**changes)``."""
    return ControlProblem(reference=STRAIGHT, width_right=width_right, width_left=width_left, obstacles=obstacles,
                          mpc=MPCParams(**changes))


Z_OFF = np.array([0.0, -0.6, 12.0, 0.2, 0.1, 0.05])
U_OFF = np.array([0.01, 0.2])


@pytest.mark.parametrize("embedding", ["secant", "ltv"])
def test_the_numpy_path_under_zoh_is_the_prediction_model_of_its_schedule(embedding):
    """The QP's model is prediction_models' ZOH model at the schedule it reports, affine term included."""
    from mpcbook.prediction import prediction_models

    problem = _winding(discretization="zoh", embedding=embedding)
    alg = Algorithm1(problem)
    assert alg.kernel is None  # ZOH: the NumPy path
    qp = alg.data(0, Z_OFF, U_OFF)
    N = problem.mpc.horizon
    p = qp.schedule
    states = np.column_stack([np.zeros((N, 2)), p[:, 0], p[:, 1], p[:, 3], np.full(N, Z_OFF[5])])
    inputs = np.column_stack([p[:, 2], np.full(N, U_OFF[1])])
    m = prediction_models(embedding, states, inputs, problem.mpc.ts, anchors=qp.z_ref[:N, 4],
                          params=problem.vehicle, method="zoh", vx_min=problem.mpc.vx_min)
    np.testing.assert_allclose(qp.A, m.A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(qp.B, m.B, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(qp.c, m.c, rtol=1e-12, atol=1e-12)
    assert qp.c.shape == (N, 6) and np.abs(qp.c).max() > 1e-3  # an affine model: the term matters
    assert qp.obs_active.dtype == bool and qp.obs_active.any()
    # the trust region's centre is the schedule, then the plan's last state
    np.testing.assert_array_equal(qp.trust_states[:N], p[:, [0, 1, 3]])
    np.testing.assert_array_equal(qp.trust_inputs, p[:, 2])
    assert qp.trust_states.shape == (N + 1, 3)
    np.testing.assert_array_equal(qp.trust_states[N], Z_OFF[[2, 3, 4]])  # the held measurement's vx, vy, psi


def test_the_trust_region_violation_is_the_largest_excess_over_its_radii():
    problem = _winding(trust_region=0.05, trust_region_speed=0.5)
    alg = Algorithm1(problem)
    N = problem.mpc.horizon
    rng_ = np.random.default_rng(4)
    trust_states = rng_.normal(size=(N + 1, 3))
    trust_inputs = rng_.normal(size=N)
    qp = SimpleNamespace(trust_states=trust_states, trust_inputs=trust_inputs)
    states = rng_.normal(size=(N + 1, 6)) * 5.0
    states[:, [2, 3, 4]] = trust_states  # on the centre
    inputs = np.column_stack([trust_inputs, rng_.normal(size=N) * 9.0])  # the acceleration is free
    assert alg.trust_region_violation(qp, states, inputs) == 0.0
    within = states.copy()
    within[3, 2] += 0.4  # inside the 0.5 m/s radius
    assert alg.trust_region_violation(qp, within, inputs) == 0.0
    speed = states.copy()
    speed[2, 3] -= 0.8  # vy 0.3 m/s past its radius
    assert alg.trust_region_violation(qp, speed, inputs) == pytest.approx(0.3, rel=1e-12)
    heading = states.copy()
    heading[N - 1, 4] += 0.25  # psi 0.2 rad past
    assert alg.trust_region_violation(qp, heading, inputs) == pytest.approx(0.2, rel=1e-12)
    steer = inputs.copy()
    steer[1, 0] += 0.12  # delta 0.07 rad past
    assert alg.trust_region_violation(qp, states, steer) == pytest.approx(0.07, rel=1e-12)
    ends = states.copy()
    ends[0, 2] += 9.0  # the first and the last state are not in the trust region
    ends[N, 2] += 9.0
    assert alg.trust_region_violation(qp, ends, inputs) == 0.0
    off = Algorithm1(_winding())
    assert off.trust_region_violation(qp, speed, steer) == 0.0  # no trust region, no violation


def test_the_fallback_rolls_out_the_given_car_with_the_chosen_discretisation():
    from scipy.linalg import expm

    from mpcbook.lpv import continuous_matrices

    for discretization in ("euler", "zoh"):
        problem = _winding(discretization=discretization)
        alg = Algorithm1(problem)
        u, states, inputs = alg.fallback(Z_OFF, U_OFF)
        ts = problem.mpc.ts
        for i in range(problem.mpc.horizon):
            z = states[i]
            p = [max(z[2], problem.mpc.vx_min), z[3], inputs[i, 0], z[4]]
            Ac, Bc = continuous_matrices(p, problem.vehicle)
            if discretization == "euler":
                expected = z + ts * (Ac @ z + Bc @ inputs[i])
            else:
                M = np.zeros((8, 8))
                M[:6, :6], M[:6, 6:] = Ac, Bc
                E = expm(ts * M)
                expected = E[:6, :6] @ z + E[:6, 6:] @ inputs[i]
            np.testing.assert_allclose(states[i + 1], expected, rtol=1e-12, atol=1e-12)


def test_the_fallback_uses_the_plan_only_when_its_first_input_is_finite():
    from mpcbook.controllers.base import fallback_input

    problem = _winding()
    alg = Algorithm1(problem)
    N = problem.mpc.horizon
    plan_u = np.tile([0.02, 0.5], (N + 1, 1))
    plan_u[1, 0] = np.nan  # the shifted plan's first input is not finite; its second is
    alg.accept(np.tile(Z_OFF, (N + 1, 1)), plan_u[:N])
    u, _, _ = alg.fallback(Z_OFF, U_OFF)
    np.testing.assert_allclose(u, fallback_input(U_OFF, problem.mpc), rtol=0, atol=1e-15)


def test_the_schedule_change_is_the_largest_difference_from_the_qps_schedule():
    from mpcbook.controllers.algorithm1 import schedule_change

    schedule = schedule_from_plan(STATES, INPUTS, 1.0)
    moved = STATES.copy()
    moved[2, 3] += 0.25
    qp = SimpleNamespace(schedule=schedule)
    assert schedule_change(STATES, INPUTS, qp, 1.0) == 0.0
    assert schedule_change(moved, INPUTS, qp, 1.0) == pytest.approx(0.25, rel=1e-12)


def test_the_linearised_circle_near_the_centre_and_without_chords():
    a, b, c = _linearized_circle(0.3, 0.4, 0.0, 0.0, 1.0, 0.0, False, NUMPY)  # |d| = 0.5 < 1
    assert (a, b) == pytest.approx((0.6, 0.8), rel=1e-14) and c == pytest.approx(0.5 * (0.5 + 1.0 / 0.5), rel=1e-14)
    assert np.isfinite(c)  # no travel, no chords: no 0 / 0


def test_the_first_step_matrix_takes_entry_zero_of_each_vector():
    from mpcbook.controllers.algorithm1 import _step_matrix

    M = _step_matrix({(0, 0): np.array([1.0, 2.0, 3.0]), (1, 0): 5.0}, (2, 2))
    np.testing.assert_array_equal(M, [[1.0, 0.0], [5.0, 0.0]])


def test_the_road_direction_of_a_moving_obstacle_is_taken_where_the_car_meets_it():
    x = np.linspace(0.0, 40.0, 81)
    reference = kinematic_reference(x, 0.05 * x**2 / 4, 0.05)
    k = 40
    moving = Obstacle(reference[k, 0] - 3.0 * k * 0.05, reference[k, 1], 1.0, vx=3.0)  # there at t = k ts
    from mpcbook.constraints import meeting_point

    i, _ = meeting_point(moving, reference, 0.05)
    assert i == k
    np.testing.assert_allclose(_road_direction(moving, reference, 0.05),
                               [math.cos(reference[k, 4]), math.sin(reference[k, 4])], rtol=0, atol=1e-15)


def test_the_pieces_read_any_real_numbers_as_floats():
    from fractions import Fraction

    F = np.vectorize(lambda v: Fraction(v).limit_denominator(10**6), otypes=[object])
    states, inputs, z_ref = F(STATES), F(INPUTS), F(STATES)
    Sf, If = states.astype(float), inputs.astype(float)
    for got, want in ((schedule_from_plan(states, inputs, 1.0), schedule_from_plan(Sf, If, 1.0)),
                      (initial_schedule(states[0], inputs[0], 5, 1.0), initial_schedule(Sf[0], If[0], 5, 1.0)),
                      (reference_schedule(states[0], inputs[0], z_ref, 1.0),
                       reference_schedule(Sf[0], If[0], z_ref.astype(float), 1.0))):
        assert got.dtype == np.float64 and np.array_equal(got, want)
    problem = _problem("euler")
    z0 = F(np.array([0.0, 0.0, 10.0, 0.1, 0.05, 0.0]))
    out = rollout(z0, inputs[:3], problem)
    assert out.dtype == np.float64 and np.array_equal(out, rollout(z0.astype(float), If[:3], problem))
    alg = Algorithm1(_winding())
    u, fallback_states, _ = alg.fallback(F(Z_OFF), U_OFF)
    assert fallback_states.dtype == np.float64 and np.array_equal(fallback_states[0], Z_OFF.astype(float))
    lengths = F(np.abs(STATES[:, 2]))
    for given in (lengths, lengths.astype(float).astype(np.float32)):
        got = chord_margin(0.5, given)
        assert got.dtype == np.float64 and np.array_equal(got, chord_margin(0.5, given.astype(float)))


def test_the_trust_region_violation_of_a_one_step_horizon_is_the_steering_excess():
    """N = 1: no predicted state lies inside the trust region (states 1..N-1 is empty), only the input."""
    alg = Algorithm1(_winding(horizon=1, trust_region=0.05, trust_region_speed=0.5))
    qp = SimpleNamespace(trust_states=np.zeros((2, 3)), trust_inputs=np.array([0.1]))
    states = np.zeros((2, 6))
    assert alg.trust_region_violation(qp, states, np.array([[0.1, 3.0]])) == 0.0
    assert alg.trust_region_violation(qp, states, np.array([[0.2, 3.0]])) == pytest.approx(0.05, rel=1e-12)


def _entries(rng_, shape, n_steps):
    """Random model entries as Algorithm 1 keeps them: some vectors over the steps, some constants."""
    out = {}
    for index in np.ndindex(*shape):
        if rng_.random() < 0.6:
            out[index if len(shape) > 1 else index[0]] = (rng_.uniform(-2, 2, n_steps) if rng_.random() < 0.7
                                                          else float(rng_.uniform(-2, 2)))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_first_predicted_position_is_one_step_of_the_model_from_the_measurement(seed):
    """The path margin's ``(X_1, Y_1)``: under ZOH the exact discretisation of the continuous entries
    (SciPy's expm of the augmented matrix, affine term included), else the discrete entries' sum."""
    from scipy.linalg import expm

    from mpcbook.controllers.algorithm1 import _step_matrix

    g = np.random.default_rng(seed)
    alg = Algorithm1(_winding(discretization="zoh"))
    ts, n_steps = alg.problem.mpc.ts, 3
    A, B = _entries(g, (6, 6), n_steps), _entries(g, (6, 2), n_steps)
    c = {r: g.uniform(-3, 3, n_steps) for r in range(6) if r != 1}  # a row without an affine term
    z = g.uniform(-2, 2, 6)
    ubar = [g.uniform(-0.5, 0.5, n_steps), g.uniform(-3, 3, n_steps)]
    u0 = np.array([ubar[0][0], ubar[1][0]])
    A0, B0 = _step_matrix(A, (6, 6)), _step_matrix(B, (6, 2))
    c0 = np.array([c[r][0] if r in c else 0.0 for r in range(6)])
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:8], M[:6, 8] = A0, B0, c0
    z1 = expm(ts * M)[:6] @ np.r_[z, u0, 1.0]
    X, Y = alg._first_position(A, B, c, z, ubar, discrete=False)
    np.testing.assert_allclose([X, Y], z1[:2], rtol=1e-12, atol=1e-12)
    assert abs(X - Y) > 1e-3  # the two coordinates are different rows
    X, Y = alg._first_position(A, B, c, z, ubar, discrete=True)
    np.testing.assert_allclose([X, Y], (A0 @ z + B0 @ u0 + c0)[:2], rtol=1e-13, atol=1e-13)


def test_a_plan_of_integers_is_kept_as_floats_shifted_by_one_sample():
    """``accept`` stores the plan shifted (Algorithm 1, line 8) as floats, whatever the arrays it is handed."""
    problem = _winding()
    alg = Algorithm1(problem)
    N = problem.mpc.horizon
    states = np.arange(6 * (N + 1)).reshape(N + 1, 6)  # integers
    inputs = np.arange(2 * N).reshape(N, 2)
    alg.accept(states, inputs)
    assert alg.plan_states.dtype == alg.plan_inputs.dtype == np.float64 and alg.failures_in_a_row == 0
    np.testing.assert_array_equal(alg.plan_states, np.vstack([states[1:], states[-1:]]))
    np.testing.assert_array_equal(alg.plan_inputs, np.vstack([inputs[1:], inputs[-1:]]))


def test_an_entry_over_the_steps_is_read_at_its_step_and_a_constant_is_itself():
    """``_at(value, i)``: entry ``i`` of a vector over the steps (an array, a CasADi column or row, two steps
    long too); a number or a 1 x 1 matrix is a constant and stays itself."""
    assert _at(np.array([1.0, 2.0, 3.0]), 2) == 3.0
    assert float(_at(ca.DM([[3.0, 4.0]]), 1)) == 4.0  # a row over two steps
    assert float(_at(ca.DM([3.0, 4.0]), 1)) == 4.0
    assert _at(2.5, 3) == 2.5
    one = ca.DM(7.0)
    assert _at(one, 1) is one and _at(np.array([[7.0]]), 4).shape == (1, 1)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_scheduled_positions_activate_rows_only_when_they_are_a_plan(compiled):
    """Rule 2 reads the scheduled positions of a plan. At ``k = 0`` without a plan they are the measurement,
    held, which is no plan: no row. A plan handed to ``data`` (iterated scheduling) is one, also before the
    first step."""
    problem = _straight(Obstacle(8.0, 2.0, 0.5))  # 2 m from the reference: rule 1 never fires
    N = problem.mpc.horizon
    z = np.array([8.0, 1.0, 10.0, 0.0, 0.0, 0.0])  # 0.5 m from the disc: inside the 1 m band
    assert not Algorithm1(problem, compiled=compiled).data(0, z, np.zeros(2)).obs_active.any()
    plan = Algorithm1(problem, compiled=compiled).data(0, z, np.zeros(2), states=np.tile(z, (N + 1, 1)),
                                                       inputs=np.zeros((N, 2)))
    assert plan.obs_active.all()


@pytest.mark.parametrize("compiled", [False, True])
def test_a_plan_without_a_used_schedule_is_scheduled_without_relaxation(compiled):
    """The relaxation averages with the schedule the previous QP used; when no QP recorded one (a plan handed
    to ``accept`` directly, or a first step solved on the reference, the policy's retry), the schedule is
    the plan's own."""
    problem = _winding(schedule_relaxation=0.5, horizon=5)
    states, inputs = STATES.copy(), INPUTS.copy()
    states[:, 2] += 8.0  # above vx_min: no clip
    expected = schedule_from_plan(*shifted_plan(states, inputs), problem.mpc.vx_min)
    alg = Algorithm1(problem, compiled=compiled)
    alg.accept(states, inputs)
    np.testing.assert_allclose(alg.data(1, states[1], inputs[0]).schedule, expected, rtol=1e-13, atol=1e-13)
    retried = Algorithm1(problem, compiled=compiled)
    retried.data(0, states[0], U_OFF, reference=True)
    assert retried.used_schedule is None
    retried.accept(states, inputs)
    np.testing.assert_allclose(retried.data(1, states[1], inputs[0]).schedule, expected, rtol=1e-13, atol=1e-13)
    # with a used schedule the relaxation does average
    alg.data(0, states[0], U_OFF)
    used = alg.used_schedule.copy()
    alg.accept(states, inputs)
    np.testing.assert_allclose(alg.data(1, states[1], inputs[0]).schedule,
                               0.5 * np.vstack([used[1:], used[-1:]]) + 0.5 * expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("compiled", [False, True])
def test_a_retry_and_a_first_step_on_the_reference_are_scheduled_on_the_reference(compiled):
    """``reference=True`` (the policy's retry) and ``initial_schedule = "reference"`` at ``k = 0`` schedule the QP
    on :func:`reference_schedule` of the sample's window, whatever the plan; otherwise the plan's schedule."""
    problem = _winding(horizon=5)
    N, vx_min = problem.mpc.horizon, problem.mpc.vx_min
    alg = Algorithm1(problem, compiled=compiled)
    states, inputs = STATES.copy(), INPUTS.copy()
    states[:, 2] += 8.0
    alg.accept(states, inputs)
    z, u = states[1], inputs[0]
    on_reference = reference_schedule(z, u, problem.window(3), vx_min)
    assert np.abs(on_reference - schedule_from_plan(*shifted_plan(states, inputs), vx_min)).max() > 0.1
    np.testing.assert_allclose(alg.data(3, z, u, reference=True).schedule, on_reference, rtol=1e-13, atol=1e-13)
    first = Algorithm1(_winding(horizon=5, initial_schedule="reference"), compiled=compiled)
    np.testing.assert_allclose(first.data(0, Z_OFF, U_OFF).schedule,
                               reference_schedule(Z_OFF, U_OFF, problem.window(0), vx_min), rtol=1e-13, atol=1e-13)
    frozen = Algorithm1(problem, compiled=compiled).data(0, Z_OFF, U_OFF).schedule
    np.testing.assert_allclose(frozen, initial_schedule(Z_OFF, U_OFF, N, vx_min), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("compiled", [False, True])
def test_only_algorithm_1s_own_schedule_is_the_relaxations_memory(compiled):
    """``used_schedule`` is the schedule of the sample's first QP: neither a re-schedule from a plan (iterated
    scheduling) nor a retry on the reference replaces it."""
    problem = _winding(horizon=5)
    alg = Algorithm1(problem, compiled=compiled)
    own = alg.data(0, Z_OFF, U_OFF).schedule
    np.testing.assert_array_equal(alg.used_schedule, own)
    states, inputs = STATES.copy(), INPUTS.copy()
    states[:, 2] += 8.0
    rescheduled = alg.data(0, Z_OFF, U_OFF, states=states, inputs=inputs).schedule
    retried = alg.data(0, Z_OFF, U_OFF, states=states, inputs=inputs, reference=True).schedule
    alg.data(0, Z_OFF, U_OFF, reference=True)
    assert np.abs(rescheduled - own).max() > 0.1 and np.abs(retried - own).max() > 0.1
    np.testing.assert_array_equal(alg.used_schedule, own)


def _evaluated(value, symbol, at):
    """A field of :class:`Numbers` built on one symbol, evaluated at ``at`` (vectors over the steps as 1-D)."""
    if isinstance(value, dict):
        return {key: _evaluated(v, symbol, at) for key, v in value.items()}
    if isinstance(value, tuple | list):
        return type(value)(_evaluated(v, symbol, at) for v in value)
    if isinstance(value, ca.SX | ca.MX | ca.DM):
        out = np.array(ca.Function("f", [symbol], [ca.SX(value)])(at), dtype=float)
        return out.ravel() if out.size > 1 else float(out.ravel()[0])
    return value


@pytest.mark.parametrize("symbolic", ["z", "plan_states", "z_ref"])
def test_the_numbers_of_a_sample_take_casadis_operations_for_one_symbol_among_numbers(symbolic):
    """Any of the measurement, the plan and the reference window alone a CasADi symbol (the others NumPy):
    CasADi's operations throughout (warnings as errors), and the same QP as NumPy's at the symbol's value."""
    from test_kernel import assert_same_qp

    alg = Algorithm1(_winding(horizon=5, path_margin=True), compiled=False)
    states = STATES.copy()
    states[:, 2] += 8.0
    states[:, :2] = alg.problem.window(2)[:, :2] + 0.3  # near the reference, so rows are active
    args = {"z": Z_OFF + np.r_[alg.problem.window(2)[0, :2], np.zeros(4)], "u_prev": U_OFF,
            "z_ref": alg.problem.window(2), "plan_states": states, "plan_inputs": INPUTS.copy(),
            "used": np.zeros((5, 4)), "w": 0.0, "use_reference": False, "has_plan": True, "t": 0.1,
            "scene": alg.scene}
    want = alg.stage_qp(alg.numbers(**args))
    assert want.obs_active.any()
    value = args[symbolic]
    symbol = ca.SX.sym(symbolic, *value.shape)
    with casadi_only():
        n = alg.numbers(**{**args, symbolic: symbol})
    at = value.reshape(value.shape[0], -1)
    got = alg.stage_qp(type(n)(**{f: _evaluated(getattr(n, f), symbol, at) for f in n.__dataclass_fields__}))
    assert_same_qp(got, want, tol=1e-13)


@pytest.mark.parametrize("single", ["z", "u_prev", "states", "inputs"])
def test_a_sample_handed_single_precision_arrays_is_computed_in_double(single):
    """``data`` converts the measurement, the previous input and a plan to float64 first: a float32 argument
    gives the QP of its float64 value, bit for bit (the LTV embedding's entries and the path margin, evaluated
    in NumPy, would otherwise be rounded to single precision)."""
    from test_kernel import FIELDS

    problem = _winding(horizon=5, embedding="ltv", path_margin=True)
    k = 6  # the reference passes the obstacle: rule 1 fires without a plan
    states = STATES.copy()
    states[:, 2] += 8.0
    states[:, :2] = problem.window(k)[:, :2] + 0.3  # near the obstacle too
    values = {"z": Z_OFF, "u_prev": U_OFF, "states": states, "inputs": INPUTS}
    values = {name: value.astype(np.float32).astype(float) for name, value in values.items()}  # float32 values
    cases = [values] if single in ("states", "inputs") else [values, {"z": values["z"], "u_prev": values["u_prev"]}]
    for args in cases:  # a re-schedule from the plan; the first step, on the held measurement
        want = Algorithm1(problem, compiled=False).data(k, **args)
        assert want.obs_active.any()
        got = Algorithm1(problem, compiled=False).data(k, **{**args, single: args[single].astype(np.float32)})
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


def test_an_unknown_kind_of_obstacle_row_is_named_in_one_line():
    with pytest.raises(ValueError) as err:
        Algorithm1(_winding(), obstacle_rows="circle")
    assert str(err.value) == "obstacle_rows: must be 'tangent' or 'linearized', got 'circle'"


def test_the_scene_is_the_road_the_box_and_each_obstacles_data_in_the_documented_order():
    """``scene``: ``R_1, R_2``, the position box, then per obstacle ``x, y, vx, vy, r, side, blocked, t_x, t_y``.
    A straight road along X (2 m right, 3 m left, 0.25 m safety margin): the side is the wider gap, the road is
    blocked only when both gaps are negative (a gap of exactly 0 leaves the road open), and ``t`` is the road's
    direction at a blocking obstacle, zero otherwise."""
    road = _straight(Obstacle(20.0, -0.5, 0.5), Obstacle(40.0, -0.5, 0.5, vx=3.0, vy=0.3), Obstacle(60.0, 0.0, 2.75),
                     Obstacle(80.0, 0.5, 2.75), width_right=2.0, safety_margin=0.25)
    problem = ControlProblem(**{**road.__dict__, "position_bounds": (-5.0, 200.0, -10.0, 10.0)})
    alg = Algorithm1(problem)
    # gaps (left, right): (2.75, 0.75); the second starts right of the reference (its free side would be
    # the left) but has drifted to y = 1.21 where the car meets it: (1.04, 2.46); (0, -1); (-0.5, -0.5)
    expected = [2.0, 3.0, -5.0, 200.0, -10.0, 10.0,
                20.0, -0.5, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0,
                40.0, -0.5, 3.0, 0.3, 0.5, -1.0, 0.0, 0.0, 0.0,
                60.0, 0.0, 0.0, 0.0, 2.75, 1.0, 0.0, 0.0, 0.0,
                80.0, 0.5, 0.0, 0.0, 2.75, 1.0, 1.0, 1.0, 0.0]
    assert alg.scene.dtype == np.float64
    np.testing.assert_array_equal(alg.scene, expected)
    assert alg.sides == (1, -1, 1, 1)
    assert [d is None for d in alg.blocked] == [True, True, True, False]


@pytest.mark.parametrize("compiled", [False, True])
def test_the_path_margin_of_a_straight_cruise_is_zero(compiled):
    """Driving straight at constant speed the path is its chord (no acceleration, no lateral acceleration):
    the path margin moves no row, the last step's included, and every number stays finite."""
    N = MPCParams().horizon
    obstacle = Obstacle(float(_straight().window(0)[N, 0]), 0.0, 0.5)  # on the last predicted step's reference point
    rows = [Algorithm1(_straight(obstacle, path_margin=margin), compiled=compiled).data(0, STRAIGHT[0], np.zeros(2))
            for margin in (True, False)]
    moved, plain = rows
    assert moved.obs_active[0, -1]
    for name in ("obs_a", "obs_b", "obs_c"):
        assert np.all(np.isfinite(getattr(moved, name)))
        np.testing.assert_array_equal(getattr(moved, name), getattr(plain, name))


@pytest.mark.parametrize("sampling_margin", [True, False])
@pytest.mark.parametrize("velocity", [(0.0, 0.0), (2.0, -0.5)])
@pytest.mark.parametrize("compiled", [False, True])
def test_the_linearised_circle_rows_are_eq_7_cut_at_the_scheduled_positions(sampling_margin, velocity, compiled):
    """The rows of the real-time iteration, written out one step at a time: for step ``i`` the circle of
    eq. (7) around the centre at ``t_k + i ts``, radius ``r + safety`` plus the path's deviation from its
    chord within the sample (``ts^2 / 2`` times the planar acceleration, the larger of the two intervals
    around the step) and, with the sampling margin, the chord ``L^2 / 4`` of one sample of travel relative
    to the obstacle, cut by its tangent plane at the scheduled position; active by rule 1 or rule 2."""
    from mpcbook.model import dynamics

    problem = _winding(horizon=5, safety_margin=0.2, sampling_margin=sampling_margin, embedding="ltv")
    problem = ControlProblem(**{**problem.__dict__, "obstacles": (Obstacle(4.0, 1.2, 0.5, *velocity),)})
    alg = Algorithm1(problem, compiled=compiled, obstacle_rows="linearized")
    mpc, N, ts, car = problem.mpc, 5, problem.mpc.ts, problem.vehicle
    ob, r = problem.obstacles[0], 0.5 + 0.2
    k = 4
    window = problem.window(k)
    g = np.random.default_rng(5)
    states = window.copy()
    states[:, :2] += g.uniform(-0.6, 0.6, (N + 1, 2))
    states[:, 3] = g.uniform(-0.5, 0.5, N + 1)
    states[:, 5] = g.uniform(-0.4, 0.4, N + 1)
    inputs = np.column_stack([g.uniform(-0.1, 0.1, N), g.uniform(-3.0, 2.0, N)])
    qp = alg.data(k, states[0], inputs[0], states=states, inputs=inputs)
    p = qp.schedule  # (vx, vy, delta, psi), steps 0..N-1
    np.testing.assert_allclose(p, schedule_from_plan(states, inputs, mpc.vx_min), rtol=1e-15)
    dev = []
    for j in range(N):
        zbar = np.array([states[j, 0], states[j, 1], p[j, 0], p[j, 1], p[j, 3], states[j, 5]])
        f = dynamics(zbar, np.array([p[j, 2], inputs[j, 1]]), car)
        dev.append(0.5 * ts**2 * math.hypot(inputs[j, 1], f[3] + zbar[5] * zbar[2]))
    dev.append(0.0)
    checked = 0
    for i in range(1, N + 1):
        centre = ob.center_at((k + i) * ts)
        vx, psi = p[min(i, N - 1), 0], p[min(i, N - 1), 3]
        L = math.hypot(vx * math.cos(psi) - ob.vx, vx * math.sin(psi) - ob.vy) * ts
        chord = math.sqrt(r**2 + L**2 / 4) - r if sampling_margin else 0.0
        active = (math.dist(window[i, :2], centre) < r
                  or math.dist(states[i, :2], centre) <= r + chord + mpc.activation_band + L)
        assert qp.obs_active[0, i - 1] == active, i
        if not active:
            continue
        R = r + (max(dev[i - 1], dev[i]) if sampling_margin else 0.0)
        R2 = R**2 + (L**2 / 4 if sampling_margin else 0.0)
        d = states[i, :2] - centre
        n = d / np.linalg.norm(d)
        c = n @ centre + (d @ d + R2) / (2 * np.linalg.norm(d))
        a, b = qp.obs_a[0, i - 1], qp.obs_b[0, i - 1]
        np.testing.assert_allclose([a, b], n, rtol=1e-12, atol=1e-12)
        assert qp.obs_c[0, i - 1] + a * qp.origin[0] + b * qp.origin[1] == pytest.approx(c, rel=1e-12, abs=1e-12)
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("compiled", [False, True])
def test_rule_2_includes_a_scheduled_position_exactly_on_its_band(compiled):
    """Rule 2 fires when the scheduled position is within ``r + margin + band + vx ts`` of the centre, the
    bound included. Binary-exact numbers: 0.5 + 0.25 + 1.0 + 10 * 0.05 = 2.25 m, sampling margin off."""
    problem = _straight(Obstacle(20.0, 2.5, 0.5),  # 2.5 m off the reference: no rule 1
                        safety_margin=0.25, sampling_margin=False, activation_band=1.0)
    N = problem.mpc.horizon
    plan = np.tile([20.0, 0.25, 10.0, 0.0, 0.0, 0.0], (N + 1, 1))  # 2.25 m below the centre
    on = Algorithm1(problem, compiled=compiled).data(0, plan[0], np.zeros(2), states=plan, inputs=np.zeros((N, 2)))
    assert on.obs_active.all()
    plan[:, 1] = 2.5 - np.nextafter(2.25, 3.0)  # one rounding step further
    off = Algorithm1(problem, compiled=compiled).data(0, plan[0], np.zeros(2), states=plan, inputs=np.zeros((N, 2)))
    assert not off.obs_active.any()


@pytest.mark.parametrize("compiled", [False, True])
def test_a_linearised_circle_of_a_straight_cruise_without_the_sampling_margin_has_the_discs_radius(compiled):
    """Without the sampling margin the real-time iteration's circle is the enlarged disc itself; driving straight
    at constant speed (no in-sample deviation at all) every number stays finite."""
    obstacle = Obstacle(3.0, 0.5, 0.5)  # the reference enters the enlarged disc at steps 5-7
    problem = _straight(obstacle, sampling_margin=False, safety_margin=0.25)
    N = problem.mpc.horizon
    plan = np.tile(STRAIGHT[0], (N + 1, 1))  # held at the start, 3 m behind the disc
    qp = Algorithm1(problem, compiled=compiled, obstacle_rows="linearized").data(0, STRAIGHT[0], np.zeros(2),
                                                                                 states=plan, inputs=np.zeros((N, 2)))
    assert qp.obs_active.any()
    for name in ("obs_a", "obs_b", "obs_c"):
        assert np.all(np.isfinite(getattr(qp, name)))
    d = STRAIGHT[0, :2] - obstacle.center
    R = 0.5 + 0.25
    c = d @ obstacle.center / np.linalg.norm(d) + (d @ d + R**2) / (2 * np.linalg.norm(d))
    world = qp.obs_c[qp.obs_active] + qp.obs_a[qp.obs_active] * qp.origin[0] + qp.obs_b[qp.obs_active] * qp.origin[1]
    np.testing.assert_allclose(world, c, rtol=1e-13)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_path_margin_moves_the_first_row_only_as_far_as_the_first_predicted_position_allows(compiled):
    """Step 1's position is fixed by the measurement, so its row is moved out by the path's deviation only as far
    as that position stays inside: by ``clip(a X_1 + b Y_1 - c, 0, shift)``. The measurement is moved along the
    row's normal so that the first position lies far inside, half the shift inside, and outside."""
    k = 7  # the reference's step 1 is in the enlarged disc
    problem = _winding(horizon=5, path_margin=True)
    plain_problem = _winding(horizon=5, path_margin=False)
    u_prev = np.array([0.05, 1.5])  # accelerating and steering: the path leaves its chord
    z = np.r_[problem.window(k)[0, :2], 11.0, 0.3, problem.window(k)[0, 4], 0.2]

    def first_row(problem, z):
        qp = Algorithm1(problem, compiled=compiled).data(k, z, u_prev)
        assert qp.obs_active[0, 0]
        a, b = qp.obs_a[0, 0], qp.obs_b[0, 0]
        c = qp.obs_c[0, 0] + a * qp.origin[0] + b * qp.origin[1]  # in the map's frame
        u0 = np.array([qp.schedule[0, 2], u_prev[1]])  # the schedule's first input
        X1, Y1 = (qp.A[0] @ qp.z0 + qp.B[0] @ u0 + qp.c[0])[:2] + qp.origin  # step 1, from the measurement
        return np.array([a, b]), c, a * X1 + b * Y1

    n, c_plain, inside = first_row(plain_problem, z)
    z_far = z.copy()
    z_far[:2] += (5.0 - (inside - c_plain)) * n  # the first position 5 m inside its half-space
    n_far, c_far, _ = first_row(problem, z_far)
    full = c_far - first_row(plain_problem, z_far)[1]  # the whole shift
    assert 1e-4 < full < 0.05
    for target, expected in ((0.5 * full, 0.5 * full), (-0.2, 0.0)):
        moved_z = z.copy()
        moved_z[:2] += (target - (inside - c_plain)) * n
        _, c, _ = first_row(problem, moved_z)
        _, c0, slack = first_row(plain_problem, moved_z)
        assert slack - c0 == pytest.approx(target, abs=1e-9)
        assert c - c0 == pytest.approx(expected, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_qp_is_centred_on_the_measured_position(compiled):
    """Positions in the QP are relative to the measured one (the module notes of ``qp``): the origin is the
    measured ``(X, Y)``, the first state's position is zero, and a finite position box, the reference and
    the road rows are moved with it."""
    base = _winding(horizon=5)
    problem = ControlProblem(**{**base.__dict__, "position_bounds": (-4.0, 90.0, -6.0, 7.0)})
    z = np.array([3.25, -1.5, 11.0, 0.2, 0.1, 0.05])
    qp = Algorithm1(problem, compiled=compiled).data(2, z, U_OFF)
    np.testing.assert_array_equal(qp.origin, [3.25, -1.5])
    np.testing.assert_array_equal(qp.z0, [0.0, 0.0, 11.0, 0.2, 0.1, 0.05])
    np.testing.assert_array_equal(qp.box, [-4.0 - 3.25, 90.0 - 3.25, -6.0 + 1.5, 7.0 + 1.5])
    window = problem.window(2)
    np.testing.assert_allclose(qp.z_ref[:, :2], window[:, :2] - z[:2], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(qp.z_ref[:, 2:], window[:, 2:])
    shift = qp.road_normal @ z[:2]
    plain = Algorithm1(_winding(horizon=5), compiled=compiled).data(2, np.r_[0.0, 0.0, z[2:]], U_OFF)
    np.testing.assert_allclose(qp.road_upper, plain.road_upper - shift, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(qp.road_lower, plain.road_lower - shift, rtol=1e-13, atol=1e-13)


def test_the_reference_schedule_of_a_stopped_reference_keeps_the_previous_steering():
    """A reference that stops (a road retimed to a stop before a blockage) has ``vx_ref = 0``: the schedule's
    steering is still ``delta_{k-1}`` on every step and every number is finite."""
    z_ref = STATES.copy()
    z_ref[:, 2] = 0.0
    p = reference_schedule(Z_OFF, U_OFF, z_ref, 0.5)
    assert np.all(np.isfinite(p))
    np.testing.assert_array_equal(p[:, 2], np.full(5, U_OFF[0]))
    np.testing.assert_array_equal(p[1:, 0], np.full(4, 0.5))  # clipped to vx_min


def test_a_moving_obstacle_that_blocks_the_road_is_stopped_behind_where_the_car_meets_it():
    """The rear tangent of a blocking obstacle faces the road's direction where the car meets it, which for a
    moving obstacle is not the reference point nearest to where it starts."""
    x = np.linspace(0.0, 40.0, 81)
    reference = kinematic_reference(x, 0.05 * x**2 / 4, 0.05)
    k = 40
    wide = Obstacle(reference[k, 0] - 3.0 * k * 0.05, reference[k, 1], 3.5, vx=3.0)  # there at t = k ts
    problem = ControlProblem(reference=reference, width_right=2.0, width_left=2.0, obstacles=(wide,),
                             mpc=MPCParams())
    alg = Algorithm1(problem)
    np.testing.assert_allclose(alg.blocked[0], [math.cos(reference[k, 4]), math.sin(reference[k, 4])],
                               rtol=0, atol=1e-15)
    start = int(np.argmin(np.hypot(reference[:, 0] - wide.x, reference[:, 1] - wide.y)))
    assert abs(reference[start, 4] - reference[k, 4]) > 0.1  # the road turns between the two points
    np.testing.assert_array_equal(alg.scene[6 + 7:6 + 9], alg.blocked[0])


def test_the_failures_in_a_row_count_from_zero_after_a_reset():
    """``fallback`` counts the failures in a row from 0 after ``reset``: the first has no plan (brake), the
    next ``N - 1`` use the plan the fallback stored, and failure ``N + 1`` brakes again (the plan is used up)."""
    from mpcbook.controllers.base import admissible_input, fallback_input

    problem = _winding(horizon=5)
    mpc, N = problem.mpc, 5
    alg = Algorithm1(problem)
    alg.accept(STATES, INPUTS)
    alg.reset()
    assert alg.failures_in_a_row == 0 and alg.plan_states is None
    z, u_prev = Z_OFF, U_OFF
    for failure in range(1, N + 2):
        planned = None if alg.plan_inputs is None else alg.plan_inputs[0].copy()
        u, _, _ = alg.fallback(z, u_prev)
        assert alg.failures_in_a_row == failure
        if failure in (1, N + 1):
            np.testing.assert_array_equal(u, fallback_input(u_prev, mpc))
        else:
            np.testing.assert_array_equal(u, admissible_input(planned, u_prev, mpc))
        u_prev = u
