"""The model of eq. (3) and its exact LPV embedding, eq. (12)-(13)."""

import math

import casadi as ca
import numpy as np
import pytest
from casadi_helpers import casadi_only, value_at
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from mpcbook.lpv import continuous_matrices, discrete_matrices, discretize, scheduling
from mpcbook.model import (
    dynamics,
    euler_step,
    integrator,
    lateral_stiffness,
    low_speed,
    plant_dynamics,
    plant_step,
    plant_substeps,
    rhs,
    rk4_step,
    simulate_inputs,
    slip_angles,
    tyre_forces,
)
from mpcbook.params import VehicleParams

finite = dict(allow_nan=False, allow_infinity=False)
states = st.tuples(
    st.floats(-200, 200, **finite), st.floats(-200, 200, **finite),
    st.floats(1.0, 40.0, **finite), st.floats(-10, 10, **finite),
    st.floats(-2 * np.pi, 2 * np.pi, **finite), st.floats(-5, 5, **finite),
)
inputs = st.tuples(st.floats(-0.6, 0.6, **finite), st.floats(-6, 2, **finite))


@settings(max_examples=2000, deadline=None)
@given(states, inputs)
def test_embedding_is_exact(z, u):
    """docs/paper-notes.md, exact-embedding: A_c(p) z + B_c(p) u == f(z, u), not a linearisation."""
    z, u = np.array(z), np.array(u)
    A_c, B_c = continuous_matrices(scheduling(z, u))
    f = dynamics(z, u)
    lhs = A_c @ z + B_c @ u
    scale = np.abs(A_c) @ np.abs(z) + np.abs(B_c) @ np.abs(u) + 1.0
    assert np.all(np.abs(lhs - f) <= 1e-12 * scale)


def test_shapes_and_input_order():
    """docs/paper-notes.md, bc-shape: B_c is 6 x 2, columns [delta, a]."""
    A_c, B_c = continuous_matrices([10.0, 0.0, 0.0, 0.0])
    assert A_c.shape == (6, 6) and B_c.shape == (6, 2)
    p = VehicleParams()
    assert B_c[2, 1] == 1.0 and B_c[2, 0] == 0.0  # a drives vx_dot
    assert B_c[3, 0] == pytest.approx(2 * p.C_af / p.m)  # delta drives vy_dot
    assert B_c[5, 0] == pytest.approx(2 * p.l_f * p.C_af / p.I_z)  # and omega_dot


@pytest.mark.parametrize("vx", [0.0, 0.3, 0.999])
def test_below_v_low_the_embedding_stays_exact_and_finite(vx):
    """The low-speed model: eq. (12)'s identity holds below v_low too, at vx = 0 included, with every
    1/vx taken against v_low and the steering scaled by vx / v_low (written out here)."""
    rng = np.random.default_rng(7)
    P = VehicleParams()
    for _ in range(20):
        z = np.array([*rng.uniform(-5, 5, 2), vx, *rng.uniform(-0.5, 0.5, 3)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-6, 2)])
        A_c, B_c = continuous_matrices(scheduling(z, u))
        assert np.all(np.isfinite(A_c)) and np.all(np.isfinite(B_c))
        np.testing.assert_allclose(A_c @ z + B_c @ u, dynamics(z, u), rtol=1e-13, atol=1e-12)
        af = (vx * u[0] - (z[3] + P.l_f * z[5])) / P.v_low
        ar = (P.l_r * z[5] - z[3]) / P.v_low
        assert slip_angles(z, u) == pytest.approx((af, ar), rel=1e-13, abs=1e-15)
    assert continuous_matrices([0.0, 0.0, 0.3, 0.0])[1][[3, 5], 0] == pytest.approx([0.0, 0.0], abs=0)


def test_a_standing_car_neither_drifts_nor_yaws_and_a_slow_one_rolls_kinematically():
    """At vx = 0 with the wheels turned, no tyre force; at 0.5 m/s the lateral states settle on the kinematic
    bicycle's yaw rate vx delta / (l_f + l_r) and vy = l_r omega (small angles)."""
    P = VehicleParams()
    z = np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.0])
    assert np.array_equal(dynamics(z, np.array([0.4, 0.0])), np.zeros(6))
    delta, v = 0.05, 0.5
    z = plant_step(np.array([0.0, 0.0, v, 0.0, 0.0, 0.0]), np.array([delta, 0.0]), 0.5)
    omega_kin = v * delta / (P.l_f + P.l_r)
    assert z[5] == pytest.approx(omega_kin, rel=2e-3) and z[3] == pytest.approx(P.l_r * z[5], rel=2e-2)


def test_above_v_low_the_model_is_the_papers_to_the_last_bit():
    """slip_angles, eq. (3) and eq. (12) against the paper's formulas written out, with ==, for vx >= v_low."""
    rng = np.random.default_rng(3)
    P = VehicleParams()
    for vx in [1.0, *rng.uniform(1.0, 40.0, 50)]:
        vy, om, delta = rng.uniform(-1, 1, 3)
        z, u = np.array([0.0, 0.0, vx, vy, 0.2, om]), np.array([delta, 0.5])
        assert slip_angles(z, u) == (delta - (vy + P.l_f * om) / vx, (P.l_r * om - vy) / vx)
        A_c, B_c = continuous_matrices([vx, vy, delta, 0.2])
        cd = math.cos(delta)
        assert A_c[3, 3] == -(P.beta_f * cd + P.beta_r) / vx
        assert A_c[5, 5] == -(P.gamma_f * P.l_f + P.gamma_r * P.l_r) / vx
        assert B_c[3, 0] == P.beta_f * cd and B_c[5, 0] == P.gamma_f


def test_casadi_and_numpy_agree_and_jacobian_matches_finite_differences():
    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    f = ca.Function("f", [zs, us], [dynamics(zs, us)])
    J = ca.Function("J", [zs, us], [ca.jacobian(dynamics(zs, us), ca.vertcat(zs, us))])
    rng = np.random.default_rng(1)
    for _ in range(50):
        z = np.array([*rng.uniform(-50, 50, 2), rng.uniform(2, 30), *rng.uniform(-1, 1, 3)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-6, 2)])
        np.testing.assert_allclose(np.array(f(z, u)).ravel(), dynamics(z, u), rtol=1e-14,
                                   atol=1e-12)
        x = np.concatenate([z, u])
        h = 1e-6
        fd = np.column_stack([
            (dynamics((x + h * e)[:6], (x + h * e)[6:]) - dynamics((x - h * e)[:6], (x - h * e)[6:]))
            / (2 * h) for e in np.eye(8)
        ])
        np.testing.assert_allclose(np.array(J(z, u)), fd, rtol=1e-6, atol=1e-5)


def test_euler_discretisation_is_identity_plus_ts_Ac():
    p = [12.0, 0.4, 0.1, 0.3]
    A_c, B_c = continuous_matrices(p)
    A, B = discrete_matrices(p, 0.05, method="euler")
    np.testing.assert_array_equal(A, np.eye(6) + 0.05 * A_c)
    np.testing.assert_array_equal(B, 0.05 * B_c)


def test_zoh_discretisation_matches_augmented_expm():
    p = [7.0, -0.2, -0.3, 1.0]
    A_c, B_c = continuous_matrices(p)
    M = np.zeros((8, 8))
    M[:6, :6], M[:6, 6:] = A_c, B_c
    E = expm(0.05 * M)
    A, B = discrete_matrices(p, 0.05, method="zoh")
    np.testing.assert_allclose(A, E[:6, :6], rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(B, E[:6, 6:], rtol=1e-13, atol=1e-14)
    # and it is the exact flow of the frozen linear system under a held input
    z0, u = np.array([0, 0, 7.0, -0.2, 1.0, 0.05]), np.array([-0.3, 1.0])
    sol = solve_ivp(lambda t, z: A_c @ z + B_c @ u, (0, 0.05), z0, rtol=1e-12, atol=1e-12,
                    method="DOP853")
    np.testing.assert_allclose(A @ z0 + B @ u, sol.y[:, -1], atol=1e-9)


def test_euler_step_is_one_forward_euler_step():
    z, u = np.array([0, 0, 10.0, 0.1, 0.2, 0.05]), np.array([0.1, 0.5])
    np.testing.assert_array_equal(euler_step(z, u, 0.05), z + 0.05 * dynamics(z, u))


def _slalom_inputs(n=300, ts=0.05):
    t = np.arange(n) * ts
    return np.column_stack([0.15 * np.sin(1.3 * t) * (t > 0.5), 1.0 * np.cos(0.4 * t)])


def test_plant_matches_solve_ivp_over_a_scenario():
    """The accurate plant under held inputs, against DOP853 at tight tolerances."""
    ts, U = 0.05, _slalom_inputs()
    z0 = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    states = simulate_inputs(z0, U, ts)
    z, ref = z0.copy(), [z0]
    for u in U:
        sol = solve_ivp(lambda t, x, u=u: dynamics(x, u), (0, ts), z, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        z = sol.y[:, -1]
        ref.append(z)
    ref = np.array(ref)
    assert np.abs(states[:, :2] - ref[:, :2]).max() < 1e-6
    assert np.abs(states - ref).max() < 1e-6


@pytest.mark.parametrize("vx", [1.0, 3.0, 8.0])
def test_plant_stays_accurate_at_low_speed_where_euler_fails(vx):
    """docs/paper-notes.md, euler-low-speed: Euler at ts = 0.05 s diverges at low speed, the plant does not."""
    z0 = np.array([0.0, 0.0, vx, 0.5, 0.0, 0.5])
    u = np.array([0.0, 0.0])
    sol = solve_ivp(lambda t, x: dynamics(x, u), (0, 0.5), z0, method="DOP853", rtol=1e-12,
                    atol=1e-12)
    z_plant = simulate_inputs(z0, np.zeros((10, 2)), 0.05)[-1]
    z_euler = simulate_inputs(z0, np.zeros((10, 2)), 0.05, method="euler")[-1]
    assert np.abs(z_plant - sol.y[:, -1]).max() < 1e-6
    assert np.abs(z_euler[3:] - sol.y[3:, -1]).max() > 1e-2  # Euler is visibly wrong


def test_plant_step_returns_finite_state():
    z = plant_step(np.array([0, 0, 10.0, 0, 0, 0]), np.array([0.3, -6.0]), 0.05)
    assert np.all(np.isfinite(z))


@pytest.mark.parametrize("params", [VehicleParams(), VehicleParams(l_f=0.3, l_r=0.4, I_z=300.0, m=400.0),
                                    VehicleParams(C_af=80_000.0, C_ar=60_000.0, l_f=1.6, l_r=0.9)])
@pytest.mark.parametrize("vx", [0.05, 0.5, 3.0, 10.0, 40.0])
def test_lateral_stiffness_bounds_the_lateral_block_of_eq_12(params, vx):
    """The plant's sub-step rule rests on this bound: at least the sum of the absolute entries of the
    (vy, omega) block of A_c at delta = 0 (so at least its spectral radius), and not loose by more
    than the 2 |beta_f l_f - beta_r l_r| / vx that the triangle inequality in a46 can give away."""
    A_c, _ = continuous_matrices([vx, 0.0, 0.0, 0.0], params)
    block = A_c[np.ix_([3, 5], [3, 5])]
    bound = lateral_stiffness(vx, params)
    assert bound >= np.abs(block).sum() * (1 - 1e-12)
    assert bound >= np.max(np.abs(np.linalg.eigvals(block)))
    assert bound <= np.abs(block).sum() + 2 * abs(params.beta_f * params.l_f - params.beta_r * params.l_r) / vx + 1e-9


@pytest.mark.parametrize("vx", [-3.0, -0.2, 0.0, 0.4, 0.999])
def test_lateral_stiffness_bounds_the_low_speed_models_block(vx):
    """Below v_low (and for a car rolling backwards) the block is the low-speed model's: still bounded."""
    A_c, _ = continuous_matrices([vx, 0.0, 0.0, 0.0])
    block = A_c[np.ix_([3, 5], [3, 5])]
    bound = lateral_stiffness(vx)
    assert math.isfinite(bound) and bound >= np.abs(block).sum() * (1 - 1e-12)
    assert bound >= np.max(np.abs(np.linalg.eigvals(block)))


@pytest.mark.parametrize("vx, ts", [(0.2, 0.05), (1.0, 0.05), (5.0, 0.05), (14.0, 0.05), (30.0, 0.05), (30.0, 0.002)])
def test_plant_substeps_keep_h_lambda_small_and_at_least_eight(vx, ts):
    n = plant_substeps(vx, ts)
    assert n >= 8 and (ts / n) * lateral_stiffness(vx) <= 0.05 + 1e-12
    assert n == 8 or (ts / (n - 1)) * lateral_stiffness(vx) > 0.05  # the fewest that do
    assert plant_substeps(vx, ts, h_lambda=0.1) <= n and plant_substeps(vx, 2 * ts) >= n


def test_scheduling_of_one_state_and_of_a_batch():
    z, u = np.array([1, 2, 3, 4, 5, 6]), np.array([7, 8])  # integers: the schedule is float all the same
    p = scheduling(z, u)
    assert p.dtype == np.float64 and p.tolist() == [3.0, 4.0, 7.0, 5.0]  # (vx, vy, delta, psi)
    Z, U = np.arange(18.0).reshape(3, 6), np.arange(6.0).reshape(3, 2)
    P = scheduling(Z, U)
    assert P.shape == (3, 4)
    np.testing.assert_array_equal(P, np.column_stack([Z[:, 2], Z[:, 3], U[:, 0], Z[:, 4]]))
    assert scheduling(z.tolist(), u.tolist()).tolist() == [3.0, 4.0, 7.0, 5.0]


@pytest.mark.parametrize("vx", [float("nan"), float("inf")])
def test_unusable_scheduled_speed_is_named(vx):
    message = r"^p\[0\] \(vx\): the scheduled speed must be finite, got (nan|inf) m/s$"
    with pytest.raises(ValueError, match=message):
        continuous_matrices([vx, 0.0, 0.0, 0.0])


def test_negative_speed_is_a_valid_schedule_and_the_parameters_are_used():
    A_c, _ = continuous_matrices([-5.0, 0.0, 0.0, 0.0])
    A_0, _ = continuous_matrices([0.0, 0.0, 0.0, 0.0])
    # the low-speed model takes the slip against v_low: the lateral damping keeps its sign
    assert A_c[3, 3] == A_0[3, 3] == -(VehicleParams().beta_f + VehicleParams().beta_r) / VehicleParams().v_low
    light = VehicleParams(m=1000.0)
    _, B_light = continuous_matrices([10.0, 0.0, 0.2, 0.0], light)
    assert B_light[3, 0] == pytest.approx(2 * light.C_af / 1000.0 * math.cos(0.2), rel=1e-15)


def test_a_stack_of_schedules_gives_each_rows_matrices_and_euler_is_the_default():
    rng = np.random.default_rng(11)
    P = np.column_stack([rng.uniform(0.0, 30.0, 7), rng.uniform(-2, 2, 7), rng.uniform(-0.5, 0.5, 7),
                         rng.uniform(-3, 3, 7)])
    A, B = continuous_matrices(P)
    assert A.shape == (7, 6, 6) and B.shape == (7, 6, 2)
    for i in range(7):
        A_i, B_i = continuous_matrices(P[i])
        assert np.array_equal(A[i], A_i) and np.array_equal(B[i], B_i)
    Ad, Bd = discrete_matrices(P[2], 0.05)  # the default: eq. (13), forward Euler
    assert np.array_equal(Ad, np.eye(6) + 0.05 * A[2]) and np.array_equal(Bd, 0.05 * B[2])
    Ad, Bd, c = discretize(A[2], B[2], 0.05)
    assert np.array_equal(Ad, np.eye(6) + 0.05 * A[2]) and np.array_equal(c, np.zeros(6))
    assert scheduling([0, 0, 10, 0, 0, 0], [0, 0]).dtype == np.float64  # integer input, a float schedule
    with pytest.raises(ValueError, match=r"^p: the schedule must end in 4 entries \(vx, vy, delta, psi\), got shape"):
        continuous_matrices(np.zeros((4, 3)))


@pytest.mark.parametrize("which", range(4))
def test_lpv_entries_take_any_one_argument_as_a_symbol(which):
    """Eq. (12) with one scheduled signal symbolic and the others numbers (as the kernels build it): the same
    entries, evaluated, as with numbers only."""
    from mpcbook.lpv import lpv_entries

    p = [12.0, 0.3, 0.1, 0.7]
    sym = ca.SX.sym("p")
    args = [sym if i == which else v for i, v in enumerate(p)]
    with casadi_only():
        A_sym, B_sym = lpv_entries(*args)
    A_num, B_num = lpv_entries(*p)
    for sym_entries, num_entries in ((A_sym, A_num), (B_sym, B_num)):
        assert sym_entries.keys() == num_entries.keys()
        for key, value in sym_entries.items():
            assert value_at(value, sym, p[which]) == pytest.approx(float(num_entries[key]), rel=1e-15, abs=1e-15), key


def test_unknown_discretisation_is_named():
    with pytest.raises(ValueError, match=r"^method: must be one of 'euler', 'zoh', got 'rk4'$"):
        discrete_matrices([10.0, 0.0, 0.0, 0.0], 0.05, method="rk4")
    with pytest.raises(ValueError, match=r"^method must be 'rk4' or 'euler', not 'zoh'$"):
        simulate_inputs(np.array([0, 0, 10.0, 0, 0, 0]), np.zeros((1, 2)), 0.05, method="zoh")


def test_discrete_matrices_use_the_vehicle_parameters():
    p, params = [12.0, 0.1, 0.05, 0.2], VehicleParams(C_af=100_000.0, I_z=2000.0)
    for method in ("euler", "zoh"):
        A, B = discrete_matrices(p, 0.05, params, method=method)
        _, B0 = discrete_matrices(p, 0.05, method=method)
        A_c, B_c = continuous_matrices(p, params)
        assert A.shape == (6, 6) and B.shape == (6, 2)
        assert np.abs(B - B0).max() > 1e-3  # another front tyre, another input matrix
        # both are first-order accurate in ts: A = I + ts A_c + O(ts^2)
        np.testing.assert_allclose(A, np.eye(6) + 0.05 * A_c, atol=0.05**2 * np.abs(A_c @ A_c).max())


OTHER_CAR = VehicleParams(C_af=90_000.0, C_ar=120_000.0, l_f=1.2, l_r=1.5, I_z=2200.0, m=1500.0)


def _eq3_by_hand(z, u, P):
    """Eq. (3) written out again, independently of mpcbook.model, for any vehicle."""
    X, Y, vx, vy, psi, om = z
    delta, a = u
    D = max(vx, P.v_low)  # the low-speed model below v_low
    Fyf = P.C_af * (vx * delta - (vy + P.l_f * om)) / D
    Fyr = P.C_ar * (P.l_r * om - vy) / D
    return np.array([vx * math.cos(psi) - vy * math.sin(psi), vx * math.sin(psi) + vy * math.cos(psi),
                     om * vy + a, -om * vx + 2 / P.m * (Fyf * math.cos(delta) + Fyr), om,
                     2 / P.I_z * (P.l_f * Fyf - P.l_r * Fyr)])


def test_every_integrator_uses_the_given_vehicle():
    z, u = np.array([1.0, 2.0, 11.0, 0.4, 0.3, 0.2]), np.array([0.1, -1.0])
    f = _eq3_by_hand(z, u, OTHER_CAR)
    np.testing.assert_allclose(dynamics(z, u, OTHER_CAR), f, rtol=1e-13, atol=1e-12)
    alpha_f, alpha_r = slip_angles(z, u, OTHER_CAR)
    assert alpha_f == pytest.approx(0.1 - (0.4 + 1.2 * 0.2) / 11.0) and alpha_r == pytest.approx((1.5 * 0.2 - 0.4) / 11)
    assert tyre_forces(z, u, OTHER_CAR) == pytest.approx((90_000.0 * alpha_f, 120_000.0 * alpha_r))
    np.testing.assert_allclose(euler_step(z, u, 0.05, OTHER_CAR), z + 0.05 * f, rtol=1e-13, atol=1e-12)
    k1 = f
    k2 = _eq3_by_hand(z + 0.01 * k1, u, OTHER_CAR)
    k3 = _eq3_by_hand(z + 0.01 * k2, u, OTHER_CAR)
    k4 = _eq3_by_hand(z + 0.02 * k3, u, OTHER_CAR)
    np.testing.assert_allclose(rk4_step(z, u, 0.02, OTHER_CAR), z + 0.02 / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
                               rtol=1e-13, atol=1e-12)
    U = np.tile(u, (4, 1))
    exact = [z]
    for _ in range(4):
        exact.append(solve_ivp(lambda t, x: _eq3_by_hand(x, u, OTHER_CAR), (0, 0.05), exact[-1], method="DOP853",
                               rtol=1e-12, atol=1e-12).y[:, -1])
    np.testing.assert_allclose(simulate_inputs(z, U, 0.05, OTHER_CAR), exact, atol=1e-8)
    np.testing.assert_allclose(plant_step(z, u, 0.05, OTHER_CAR), exact[1], atol=1e-8)
    euler = [z]
    for _ in range(4):
        euler.append(euler[-1] + 0.05 * _eq3_by_hand(euler[-1], u, OTHER_CAR))
    np.testing.assert_allclose(simulate_inputs(z, U, 0.05, OTHER_CAR, method="euler"), euler, rtol=1e-12, atol=1e-11)
    # integer data are read as floats
    np.testing.assert_allclose(simulate_inputs(np.array([0, 0, 10, 0, 0, 0]), np.array([[0, 1]]), 0.05, method="euler"),
                               [[0, 0, 10, 0, 0, 0], [0.5, 0, 10.05, 0, 0, 0]], rtol=1e-15)
    assert plant_substeps(3.0, 0.05, OTHER_CAR) == max(8, math.ceil(lateral_stiffness(3.0, OTHER_CAR)))


# a sample time at which 14 m/s needs 65 sub-steps: one more than a power of two, rounded up to 128
TS_65 = 64.5 * 0.05 / lateral_stiffness(14.0, OTHER_CAR)


@pytest.mark.parametrize("vx, ts", [(0.12, 0.05), (0.9, 0.05), (6.0, 0.05), (14.0, 0.05), (30.0, 0.05),
                                    (14.0, TS_65)])
def test_plant_step_is_the_documented_number_of_rk4_steps(vx, ts):
    """plant_substeps rounded up to a power of two, of equal length: checked against RK4 written here."""
    z, u = np.array([0.0, 0.0, vx, 0.05, 0.0, 0.1]), np.array([0.02, 0.0])
    n = 1 << (plant_substeps(vx, ts, OTHER_CAR) - 1).bit_length()
    h, x = ts / n, z.copy()
    for _ in range(n):
        k1 = _eq3_by_hand(x, u, OTHER_CAR)
        k2 = _eq3_by_hand(x + h / 2 * k1, u, OTHER_CAR)
        k3 = _eq3_by_hand(x + h / 2 * k2, u, OTHER_CAR)
        k4 = _eq3_by_hand(x + h * k3, u, OTHER_CAR)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(plant_step(z, u, ts, OTHER_CAR), x, rtol=1e-12, atol=1e-13)


def test_casadi_dm_and_mixed_arguments():
    z, u = np.array([0.0, 0.0, 9.0, 0.2, 0.1, 0.05]), np.array([0.05, 0.5])
    dm = dynamics(ca.DM(z), ca.DM(u))
    assert isinstance(dm, ca.DM)
    np.testing.assert_allclose(np.array(dm).ravel(), dynamics(z, u), rtol=1e-14)
    us = ca.SX.sym("u", 2)  # a numeric state with a symbolic input gives a symbol
    f = ca.Function("f", [us], [dynamics(z, us)])
    np.testing.assert_allclose(np.array(f(u)).ravel(), dynamics(z, u), rtol=1e-14)
    assert isinstance(dynamics(z, u), np.ndarray)


def test_the_schedule_of_integers_or_fractions_is_float():
    from fractions import Fraction

    p = scheduling([0, 0, Fraction(25, 2), Fraction(1, 3), 1, 0], [Fraction(1, 20), 2])
    assert p.dtype == np.float64 and np.array_equal(p, [12.5, 1 / 3, 0.05, 1.0])


@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_discretize_without_an_affine_term_gives_zeros_of_every_row(method):
    """Without ``c_c`` a stacked model gets a zero affine term per row, shape (N, 6)."""
    A = np.stack([continuous_matrices([v, 0.2, 0.05, 0.3])[0] for v in (5.0, 12.0, 30.0)])
    B = np.stack([continuous_matrices([v, 0.2, 0.05, 0.3])[1] for v in (5.0, 12.0, 30.0)])
    Ad, Bd, c = discretize(A, B, 0.05, method)
    assert c.shape == (3, 6) and not c.any()
    for i in range(3):
        Ai, Bi, ci = discretize(A[i], B[i], 0.05, method)
        assert np.allclose(Ad[i], Ai, rtol=1e-14, atol=1e-15) and ci.shape == (6,) and not ci.any()


STIFF_CAR = VehicleParams(C_af=900_000.0, C_ar=1_100_000.0, m=900.0, I_z=1200.0, v_low=2.0)


def _held(vx: float, a: float) -> float:
    """The plant's braking law written out: a brake fades linearly to nothing over the last 0.05 m/s."""
    return a * min(1.0, max(vx, 0.0) / 0.05) if a < 0 else a


@pytest.mark.parametrize("vx", [-0.02, 0.0, 0.01, 0.03, 0.049, 0.2, 1.5, 12.0])
@pytest.mark.parametrize("a", [-5.0, -0.5, 0.0, 1.5])
def test_the_plant_brakes_hold_a_standing_car(vx, a):
    """plant_dynamics is eq. (3) with the faded brake, numerically and symbolically, for the given car."""
    z, u = np.array([1.0, -2.0, vx, 0.3, 0.4, -0.2]), np.array([0.05, a])
    expected = dynamics(z, np.array([0.05, _held(vx, a)]), STIFF_CAR)
    assert np.array_equal(plant_dynamics(z, u, STIFF_CAR), expected)
    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    for args, inputs in (((zs, us), [z, u]), ((ca.DM(z), us), [u]), ((zs, u), [z])):
        with casadi_only():
            out = plant_dynamics(*args, STIFF_CAR)
        symbols = [x for x in args if isinstance(x, ca.SX)]
        value = np.asarray(ca.Function("f", symbols, [out])(*inputs)).ravel()
        assert np.allclose(value, expected, rtol=1e-14, atol=1e-14)


def test_low_speed_is_max_and_min_of_the_given_band():
    assert low_speed(0.5, 2.0) == (2.0, 0.25) and low_speed(3.0, 2.0) == (3.0, 1.0)
    assert low_speed(2.0, 2.0) == (2.0, 1.0)
    D, k = low_speed(np.array([0.0, 0.5, 2.0, 3.0]), 2.0)
    assert np.array_equal(D, [2.0, 2.0, 2.0, 3.0]) and np.array_equal(k, [0.0, 0.25, 1.0, 1.0])
    x = ca.SX.sym("vx")
    with casadi_only():  # CasADi's max and min, not NumPy's on a symbol
        D, k = low_speed(x, 2.0)
    f = ca.Function("f", [x], [D, k])
    for v in (0.0, 0.5, 3.0):
        assert [float(r) for r in f(v)] == list(low_speed(v, 2.0))


@pytest.mark.parametrize("symbolic", range(8))
def test_eq3_with_one_symbol_among_numbers_is_the_numeric_eq3(symbolic):
    values = [3.0, -1.0, 0.7, 0.3, 0.6, 0.2, 0.07, -1.0]  # z, u; vx inside the band of v_low = 2
    x = ca.SX.sym("x")
    mixed = [x if i == symbolic else v for i, v in enumerate(values)]
    with casadi_only():
        rows = rhs(mixed[:6], mixed[6:], STIFF_CAR)
    numeric = rhs(values[:6], values[6:], STIFF_CAR)
    for row, expected in zip(rows, numeric, strict=True):
        assert value_at(row, x, values[symbolic]) == pytest.approx(expected, rel=1e-14, abs=1e-14)


def test_eq3_of_numpy_arrays_is_numpy_arrays():
    Z = np.array([[0.0, 0.0, 12.0, 0.3, 0.2, 0.1], [1.0, 2.0, 0.5, -0.2, 1.0, -0.3]])
    U = np.array([[0.05, 0.5], [-0.2, -3.0]])
    rows = rhs(list(Z.T), list(U.T))
    assert all(isinstance(r, np.ndarray) and r.shape == (2,) for r in rows)
    for i in range(2):
        assert np.array_equal(np.array(rows)[:, i], dynamics(Z[i], U[i]))


@pytest.mark.parametrize("vx, ts, needed", [
    (30.0, 0.05, 431), (2.0, 0.05, 6007), (0.0, 0.05, 6005),  # needed: h |lambda| <= 0.05 for the stiff car
    (30.0, 0.004, 35), (30.0, 0.0005, 8),  # 8 sub-steps at least: a power of two already
])
def test_plant_step_takes_the_documented_substeps_of_the_given_car(vx, ts, needed):
    """The sub-steps are plant_substeps(vx) of the car given, rounded up to a power of two, in chunks of 256."""
    z, u = np.array([0.0, 0.0, vx, 0.2, 0.1, 0.3]), np.array([0.1, 0.5])
    lam = ts * lateral_stiffness(vx, STIFF_CAR)
    assert plant_substeps(vx, ts, STIFF_CAR) == needed == max(8, math.ceil(lam / 0.05))
    total = 2 ** math.ceil(math.log2(needed))
    chunks = max(1, total // 256)
    expected = z
    for _ in range(chunks):
        expected = integrator(total // chunks, STIFF_CAR)(expected, u, ts / chunks)
    assert np.array_equal(plant_step(z, u, ts, STIFF_CAR), expected)
    if needed > 256:  # the stiff car needs more than Table I's, and the sample is split
        assert plant_substeps(vx, ts) < needed and chunks >= 2


def test_the_dense_integrator_returns_one_row_per_substep_boundary():
    z, u = np.array([0.0, 0.0, 10.0, 0.2, 0.1, 0.3]), np.array([0.1, 0.5])
    for n in (1, 2, 8):
        rows = integrator(n, STIFF_CAR, dense=True)(z, u, 0.05)
        assert rows.shape == (n + 1, 6) and np.array_equal(rows[0], z)
        assert np.array_equal(rows[-1], integrator(n, STIFF_CAR)(z, u, 0.05))
