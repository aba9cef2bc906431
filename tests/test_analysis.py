"""Tests of mpcbook.analysis: linearisation, modes, discretisation, MPC gain, figures."""

from __future__ import annotations

import control as ct
import cvxpy as cp
import matplotlib.pyplot as plt
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from mpcbook.analysis import (
    DESIGNS,
    batch_gain,
    casadi_jacobians,
    characteristic_speed,
    closed_loop_sweep,
    controllability,
    critical_euler_speed,
    critical_oversteer_speed,
    critical_rk4_speed,
    finite_horizon_gain,
    lateral_matrices,
    lateral_modes,
    lateral_system,
    linearize,
    lqr_gain,
    mpc_closed_loop_matrix,
    plots,
    reference_schedule,
    riccati_gains,
    schedule_controllability,
    stable_intervals,
    stable_rk4_substeps,
    steady_cornering,
    straight_line,
    tracking_error_model,
    understeer_gradient,
    yaw_rate_gain,
    zoh_lateral_matrix,
)
from mpcbook.lpv import continuous_matrices, discrete_matrices
from mpcbook.model import dynamics, plant_step
from mpcbook.params import INPUT_NAMES, STATE_NAMES, MPCParams, VehicleParams
from mpcbook.reference import kinematic_reference, paper_sine_road

POINTS = [straight_line(1.0), straight_line(10.0), straight_line(60.0),
          steady_cornering(3.0, 0.5), steady_cornering(10.0, 0.05), steady_cornering(20.0, 0.2)]
MPC = MPCParams()
RK4_REAL_LIMIT = 2.785293563405282  # where RK4's stability polynomial crosses -1 on the real axis


def lateral_rho_euler(vx: float, ts: float) -> float:
    """Independent: eigenvalues of I + ts A from the LPV matrices, rows/cols (vy, omega)."""
    A_c, _ = continuous_matrices((vx, 0.0, 0.0, 0.0))
    lam = np.linalg.eigvals(A_c[np.ix_([3, 5], [3, 5])])
    return float(np.max(np.abs(1.0 + ts * lam)))


# --- 1. linearisation ------------------------------------------------------------------------

@pytest.mark.parametrize("point", POINTS, ids=lambda p: p.label)
def test_python_control_linearize_matches_casadi_jacobian(point):
    lin = linearize(point)
    A, B = casadi_jacobians(point)
    np.testing.assert_allclose(lin.A, A, rtol=0, atol=1e-6)
    np.testing.assert_allclose(lin.B, B, rtol=0, atol=1e-6)
    assert lin.state_labels == list(STATE_NAMES)
    assert lin.input_labels == list(INPUT_NAMES)


def test_casadi_jacobian_matches_central_differences():
    point = steady_cornering(15.0, 0.1)
    A, B = casadi_jacobians(point)
    h = 1e-6
    for j in range(6):
        dz = np.zeros(6)
        dz[j] = h
        col = (dynamics(point.z + dz, point.u) - dynamics(point.z - dz, point.u)) / (2 * h)
        np.testing.assert_allclose(A[:, j], col, atol=1e-6)
    for j in range(2):
        du = np.zeros(2)
        du[j] = h
        col = (dynamics(point.z, point.u + du) - dynamics(point.z, point.u - du)) / (2 * h)
        np.testing.assert_allclose(B[:, j], col, atol=1e-6)


@pytest.mark.parametrize("vx,delta", [(3.0, 0.4), (15.0, 0.05), (40.0, -0.01)])
def test_steady_cornering_holds_the_velocities(vx, delta):
    point = steady_cornering(vx, delta)
    f = dynamics(point.z, point.u)
    np.testing.assert_allclose(f[[2, 3, 5]], 0.0, atol=1e-10)
    assert np.sign(point.z[5]) == np.sign(delta)


def test_jacobian_and_lpv_differ_only_by_heading_to_position():
    for vx in (2.0, 25.0):
        A_j, B_j = casadi_jacobians(straight_line(vx))
        A_c, B_c = continuous_matrices((vx, 0.0, 0.0, 0.0))
        diff = A_j - A_c
        expected = np.zeros((6, 6))
        expected[1, 4] = vx  # dY_dot/dpsi = vx: dropped by the scheduled embedding
        np.testing.assert_allclose(diff, expected, atol=1e-12)
        np.testing.assert_allclose(B_j, B_c, atol=1e-12)


def test_bad_operating_point_is_rejected():
    with pytest.raises(ValueError, match="vx"):
        straight_line(0.0)
    with pytest.raises(ValueError, match="delta"):
        steady_cornering(10.0, float("nan"))


# --- 2. lateral modes and understeer ---------------------------------------------------------

def test_lateral_modes_stable_for_every_speed_from_1_to_60():
    speeds = np.linspace(1.0, 60.0, 591)
    modes = lateral_modes(speeds)
    assert np.all(modes.max_real_part < 0.0)
    # python-control's damp is consistent with the matrix: wn = |lambda|, zeta wn = -Re(lambda),
    # and the product of the natural frequencies is det(A_lat)
    np.testing.assert_allclose(modes.natural_frequency, np.abs(modes.poles), rtol=1e-12)
    np.testing.assert_allclose(modes.damping * modes.natural_frequency, -modes.poles.real, rtol=1e-12)
    for v, wn, zeta in zip(speeds[::50], modes.natural_frequency[::50], modes.damping[::50], strict=True):
        A, _ = lateral_matrices(v)
        np.testing.assert_allclose(wn[0] * wn[1], np.linalg.det(A), rtol=1e-10)
        assert np.all(zeta > 0)


def test_lateral_block_equals_the_full_jacobian_at_straight_driving():
    A_lat, B_lat = lateral_matrices(17.0)
    A_j, B_j = casadi_jacobians(straight_line(17.0))
    np.testing.assert_allclose(A_lat, A_j[np.ix_([3, 5], [3, 5])], atol=1e-12)
    np.testing.assert_allclose(B_lat, B_j[[3, 5], :1], atol=1e-12)


def test_understeer_gradient_and_yaw_rate_gain():
    K = understeer_gradient()
    assert K > 0.0  # Table I understeers: stable at every speed
    assert critical_oversteer_speed() == np.inf
    for vx in (2.0, 10.0, characteristic_speed(), 80.0):
        dc = ct.dcgain(lateral_system(vx))
        np.testing.assert_allclose(dc[0], yaw_rate_gain(vx), rtol=1e-10)
        np.testing.assert_allclose(dc[1], vx * yaw_rate_gain(vx), rtol=1e-10)  # a_y = vx omega
    # the yaw-rate gain peaks at the characteristic speed
    v = np.linspace(5.0, 100.0, 2000)
    assert abs(v[np.argmax([yaw_rate_gain(x) for x in v])] - characteristic_speed()) < 0.1


@pytest.mark.parametrize("car", [VehicleParams(), VehicleParams(l_f=1.4, l_r=1.04, C_ar=1.2e5)])
def test_lateral_determinant_is_the_understeer_formula(car):
    L = car.l_f + car.l_r
    K = understeer_gradient(car)
    for vx in (1.0, 7.0, 30.0, 90.0):
        A, _ = lateral_matrices(vx, car)
        expected = 4 * car.C_af * car.C_ar * L**2 / (car.m * car.I_z * vx**2) * (1 + K * vx**2 / L)
        np.testing.assert_allclose(np.linalg.det(A), expected, rtol=1e-10)
        assert np.trace(A) < 0


def test_oversteering_car_loses_lateral_stability_at_the_critical_speed():
    over = VehicleParams(l_f=1.4, l_r=1.04)  # CoG moved back: oversteer
    assert understeer_gradient(over) < 0.0
    v_c = critical_oversteer_speed(over)
    crossing = brentq(lambda v: np.linalg.det(lateral_matrices(v, over)[0]), 5.0, 500.0)
    np.testing.assert_allclose(crossing, v_c, rtol=1e-9)
    assert lateral_modes([0.99 * v_c], over).max_real_part[0] < 0.0
    assert lateral_modes([1.01 * v_c], over).max_real_part[0] > 0.0
    with pytest.raises(ValueError, match="understeer"):
        characteristic_speed(over)


# --- 3. discretisation -----------------------------------------------------------------------

def test_critical_euler_speed_at_paper_sample_time():
    v_c = critical_euler_speed(0.05)
    assert 9.5 < v_c < 10.5  # the paper starts at 10 m/s: on the boundary (docs/paper-notes.md, euler-low-speed)
    assert lateral_rho_euler(0.99 * v_c, 0.05) > 1.0
    assert lateral_rho_euler(1.01 * v_c, 0.05) < 1.0
    assert lateral_rho_euler(1.0, 0.05) > 12.0  # docs/paper-notes.md, euler-low-speed: about 22 at vx_min


def test_critical_euler_speed_scales_with_ts():
    # the paper's eq. (3) all the way down (the low-speed model's band moved to 1e-9 m/s)
    paper = VehicleParams(v_low=1e-9)
    ts = np.array([0.001, 0.01, 0.02, 0.05, 0.1])
    v = np.array([critical_euler_speed(t, paper) for t in ts])
    assert np.all(np.diff(v) > 0.0)
    # small ts: the fast lateral eigenvalue is -c/vx, so v_c -> ts c / 2 with c = rho(lim vx A_lat)
    A1, _ = lateral_matrices(1e-6, paper)
    c = np.max(np.abs(np.linalg.eigvals(1e-6 * A1)))
    np.testing.assert_allclose(v[0] / ts[0], c / 2.0, rtol=1e-3)
    np.testing.assert_allclose(critical_rk4_speed(0.001, 1, paper) / 0.001, c / RK4_REAL_LIMIT, rtol=1e-3)
    # the package's model: above v_low the same critical speeds; below it the lateral block stays the one at
    # v_low, so a step short enough to be stable there is stable at every speed
    for t, v_paper in zip(ts, v, strict=True):
        if v_paper > VehicleParams().v_low:
            assert critical_euler_speed(t) == v_paper
        else:
            assert critical_euler_speed(t) == 0.01  # stable at the lowest speed searched


def test_critical_rk4_speeds_of_notes_item_11():
    assert 7.5 < critical_rk4_speed(0.05, 1) < 7.9
    assert 3.9 < critical_rk4_speed(0.05, 2) < 4.3
    # n sub-steps of ts are stable exactly where one step of ts / n is
    for n in (2, 3, 5):
        np.testing.assert_allclose(critical_rk4_speed(0.05, n), critical_rk4_speed(0.05 / n, 1), rtol=1e-8)
    assert critical_rk4_speed(0.05, 1) < critical_euler_speed(0.05)


@pytest.mark.parametrize("vx_min", [1.0, 4.0])
def test_fewest_stable_rk4_substeps(vx_min):
    n = stable_rk4_substeps(0.05, vx_min)
    assert critical_rk4_speed(0.05, n) <= vx_min < critical_rk4_speed(0.05, n - 1)
    # independently: at vx_min, n sub-steps are stable, n - 1 are not
    A, _ = lateral_matrices(vx_min)
    for k, stable in ((n, True), (n - 1, False)):
        hA = 0.05 / k * A
        R = np.eye(2) + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
        rho = np.max(np.abs(np.linalg.eigvals(np.linalg.matrix_power(R, k))))
        assert (rho < 1.0) == stable


def test_zoh_is_exact_and_stable_at_every_speed():
    for vx in np.geomspace(1.0, 100.0, 15):
        A, _ = lateral_matrices(vx)
        Z = zoh_lateral_matrix(vx, 0.05)
        np.testing.assert_allclose(Z, expm(0.05 * A), atol=1e-12)
        assert np.max(np.abs(np.linalg.eigvals(Z))) < 1.0


def test_critical_speed_errors():
    assert critical_euler_speed(0.2) == np.inf  # Euler at 5 Hz: unstable at every speed
    assert all(lateral_rho_euler(v, 0.2) > 1.0 for v in np.geomspace(0.01, 100.0, 200))
    with pytest.raises(ValueError, match="ts"):
        critical_euler_speed(-0.05)
    with pytest.raises(ValueError, match="substeps"):
        critical_rk4_speed(0.05, 0)


# --- 4. controllability ----------------------------------------------------------------------

@pytest.mark.parametrize("point", POINTS, ids=lambda p: p.label)
def test_linearised_model_controllable_at_operating_points(point):
    c = controllability(*casadi_jacobians(point))
    assert c.controllable and c.ctrb_rank == 6 and c.pbh_rank == 6


def test_frozen_lpv_model_uncontrollable_along_the_paper_schedule():
    x, y = paper_sine_road()
    schedule = reference_schedule(kinematic_reference(x, y, 0.05))
    results = schedule_controllability(schedule)
    assert len(results) == len(x)
    for r in results:
        assert r.ctrb_rank == 5 and r.pbh_rank == 5
        np.testing.assert_allclose(r.uncontrollable, [0.0], atol=1e-12)
    # and the discrete LPV model has no dlqr gain, while the Jacobian model does
    lpv = tracking_error_model(12.0, 0.05, "lpv", "euler")
    jac = tracking_error_model(12.0, 0.05, "jacobian", "euler")
    assert lqr_gain(lpv.A, lpv.B, MPC.Q_matrix, MPC.R_matrix, 0.05) is None
    assert lqr_gain(jac.A, jac.B, MPC.Q_matrix, MPC.R_matrix, 0.05) is not None


# --- 5. the unconstrained MPC gain -----------------------------------------------------------

def test_error_model_is_exact_for_the_lpv_reference():
    v, ts = 13.0, 0.05
    for method in ("euler", "zoh"):
        m = tracking_error_model(v, ts, "lpv", method)
        z_ref = np.array([3.0, 0.0, v, 0.0, 0.0, 0.0])
        np.testing.assert_allclose(m.A @ z_ref, z_ref + [v * ts, 0, 0, 0, 0, 0], atol=1e-12)
        assert m.dt == ts and m.state_labels == list(STATE_NAMES)


@pytest.mark.parametrize("vx,model,method", [(5.0, "lpv", "euler"), (13.0, "lpv", "zoh"),
                                             (13.0, "jacobian", "euler"), (30.0, "jacobian", "zoh")])
def test_finite_horizon_gain_equals_unconstrained_qp(vx, model, method):
    """The first block of the QP's solution is -K_0 e_0 (CVXPY, bounds present but inactive)."""
    m = tracking_error_model(vx, MPC.ts, model, method)
    A, B, N = m.A, m.B, MPC.horizon
    Q, R, P = MPC.Q_matrix, MPC.R_matrix, MPC.P_matrix
    K = finite_horizon_gain(A, B, Q, R, P, N)
    np.testing.assert_allclose(batch_gain(A, B, Q, R, P, N), K, atol=1e-9 * max(1.0, np.abs(K).max()))
    rng = np.random.default_rng(7)
    e0_par = cp.Parameter(6)
    e = cp.Variable((N + 1, 6))
    u = cp.Variable((N, 2))
    cost = cp.quad_form(e[N], P) + sum(cp.quad_form(e[i], Q) + cp.quad_form(u[i], R) for i in range(N))
    cons = [e[0] == e0_par]
    cons += [e[i + 1] == A @ e[i] + B @ u[i] for i in range(N)]
    cons += [u >= np.tile(MPC.input_lower, (N, 1)), u <= np.tile(MPC.input_upper, (N, 1))]  # (14e)
    prob = cp.Problem(cp.Minimize(cost), cons)
    for _ in range(3):
        e0 = 1e-3 * rng.standard_normal(6)
        e0_par.value = e0
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        assert prob.status == "optimal"
        assert np.all(np.abs(u.value) < 0.5 * MPC.input_upper)  # bounds inactive
        np.testing.assert_allclose(u.value[0], -K @ e0, atol=1e-6 * max(1.0, np.linalg.norm(K @ e0)))


def test_riccati_meets_dlqr():
    m = tracking_error_model(15.0, MPC.ts, "jacobian", "zoh")
    Q, R = MPC.Q_matrix, MPC.R_matrix
    K_inf, S, _ = ct.dlqr(m, Q, R)
    # the DARE solution is a fixed point of the recursion: every gain is the LQR gain
    K, P0 = riccati_gains(m.A, m.B, Q, R, S, 8)
    np.testing.assert_allclose(K, np.broadcast_to(K_inf, K.shape), atol=1e-8 * np.abs(K_inf).max())
    np.testing.assert_allclose(P0, S, rtol=1e-8, atol=1e-8 * np.abs(S).max())
    # with P = Q the finite-horizon gain converges to it as N grows
    gaps = [np.linalg.norm(finite_horizon_gain(m.A, m.B, Q, R, MPC.P_matrix, N) - K_inf) for N in (8, 40, 400)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-8 * np.linalg.norm(K_inf)


def test_riccati_rejects_bad_weights():
    m = tracking_error_model(15.0, MPC.ts)
    with pytest.raises(ValueError, match="R"):
        riccati_gains(m.A, m.B, MPC.Q_matrix, np.zeros((2, 2)), MPC.P_matrix, 8)
    with pytest.raises(ValueError, match="horizon"):
        riccati_gains(m.A, m.B, MPC.Q_matrix, MPC.R_matrix, MPC.P_matrix, 0)
    with pytest.raises(ValueError, match="model"):
        tracking_error_model(10.0, 0.05, model="kinematic")
    with pytest.raises(ValueError, match="relaxation"):
        mpc_closed_loop_matrix(10.0, MPC, relaxation=1.0)
    with pytest.raises(ValueError, match="design"):
        mpc_closed_loop_matrix(10.0, MPC, design="lqr")


def _nonlinear_algorithm1_map(v: float, mpc: MPCParams, relaxation: float = 0.0):
    """One step of the unconstrained LPVMPC of Algorithm 1 on the plant, written independently.

    ``x = (e, s)``: the error to the straight reference and the heading schedule; the
    other scheduled quantities sit at their reference values. The plan is a time-varying
    least squares over the horizon with eq. (13)'s matrices along the schedule; the next
    schedule is the plan's headings, averaged with the shifted old schedule (weight
    ``relaxation``) as mpcbook.controllers.algorithm1 does.
    """
    N, ts = mpc.horizon, mpc.ts
    sq = np.sqrt

    def step(x):
        e, s = x[:6], x[6:]
        z0 = np.array([0.0, 0.0, v, 0.0, 0.0, 0.0]) + e
        sched = [(v, 0.0, 0.0, s_i) for s_i in s]
        Phi, Gam = np.eye(6), np.zeros((6, 2 * N))
        rows, rhs = [], []
        for i in range(N):
            A, B = discrete_matrices(sched[i], ts, method=mpc.discretization)
            Phi, Gam = A @ Phi, A @ Gam
            Gam[:, 2 * i:2 * i + 2] += B
            W = sq(mpc.P_matrix if i == N - 1 else mpc.Q_matrix)
            ref = np.array([v * ts * (i + 1), 0.0, v, 0.0, 0.0, 0.0])
            rows.append(W @ Gam)
            rhs.append(W @ (ref - Phi @ z0))
        rows.append(np.kron(np.eye(N), sq(mpc.R_matrix)))
        rhs.append(np.zeros(2 * N))
        U = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0].reshape(N, 2)
        z, psi_plan = z0.copy(), []
        for i in range(N):  # the plan's headings psi_{1..N|k}: the next schedule
            A, B = discrete_matrices(sched[i], ts, method=mpc.discretization)
            z = A @ z + B @ U[i]
            psi_plan.append(z[4])
        z_next = plant_step(z0, U[0], ts)
        e_next = z_next - np.array([v * ts, 0.0, v, 0.0, 0.0, 0.0])
        shifted = np.append(s[1:], s[-1])
        return np.concatenate([e_next, relaxation * shifted + (1 - relaxation) * np.array(psi_plan)])

    return step


@pytest.mark.parametrize("v,method,w", [(10.0, "euler", 0.0), (40.0, "euler", 0.0), (20.0, "zoh", 0.0),
                                        (13.9, "euler", 0.5)])
def test_linearised_algorithm1_matches_the_nonlinear_loop(v, method, w):
    mpc = MPC.with_(discretization=method)
    step = _nonlinear_algorithm1_map(v, mpc, w)
    n = 6 + mpc.horizon
    h = 1e-6
    J = np.column_stack([(step(h * np.eye(n)[j]) - step(-h * np.eye(n)[j])) / (2 * h) for j in range(n)])
    M = mpc_closed_loop_matrix(v, mpc, design="lpv-algorithm1", relaxation=w)
    np.testing.assert_allclose(M, J, atol=2e-5 * max(1.0, np.abs(J).max()))


def test_closed_loop_designs_at_the_paper_speeds():
    speeds = np.array([10.0, 50.0 / 3.6])
    for design in DESIGNS[1:]:  # Algorithm 1 and the NMPC stabilise at the paper's speeds
        sweep = closed_loop_sweep(speeds, MPC, design=design)
        assert np.all(sweep.rho < 1.0)
    nmpc = closed_loop_sweep(np.linspace(8.0, 60.0, 27), MPC, design="nmpc")
    assert np.all(nmpc.rho < 1.0) and np.all(nmpc.rho_lqr < 1.0)
    assert stable_intervals([1, 2, 3, 4], [1.1, 0.9, 0.8, 1.0 - 1e-12]) == [(2.0, 3.0)]


# --- 6. figures ------------------------------------------------------------------------------

def _assert_labelled(fig):
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert axes
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel(), "every axis carries labels with units"
        assert ax.has_data()
    plt.close(fig)


def test_figures_are_produced_and_labelled():
    speeds = np.geomspace(1.0, 60.0, 25)
    _assert_labelled(plots.plot_lateral_root_locus(speeds))
    _assert_labelled(plots.plot_lateral_damping(speeds))
    _assert_labelled(plots.plot_discretization_stability(0.05, speeds))
    sweeps = [closed_loop_sweep(speeds, MPC, design=d) for d in DESIGNS]
    _assert_labelled(plots.plot_closed_loop(sweeps))
    _assert_labelled(plots.plot_lateral_bode([5.0, 20.0]))
    _assert_labelled(plots.plot_lateral_step([5.0, 20.0]))


@pytest.mark.slow
@pytest.mark.parametrize("v", [50.0 / 3.6, 40.0])
def test_linear_analysis_predicts_the_package_lpvmpc(v):
    """The real LPVMPC (CVXPY + Clarabel, constraints present but inactive) follows the
    linearised Algorithm 1 on a straight road: it converges at 13.9 m/s and diverges at
    40 m/s at the predicted rate."""
    from mpcbook.controllers.base import ControlProblem
    from mpcbook.controllers.lpvmpc import LPVMPC
    from mpcbook.simulate import run_closed_loop

    steps, w = 12, MPC.schedule_relaxation
    mpc = MPC.with_(solver_tolerance=1e-9, schedule_relaxation=w)
    n = steps + mpc.horizon + 2
    x = np.arange(n) * v * mpc.ts
    ref = kinematic_reference(x, np.zeros(n), mpc.ts)
    problem = ControlProblem(ref, 3.0, 3.0, (), mpc, position_bounds=(-100.0, x[-1] + 100.0, -50.0, 50.0))
    z0 = np.array([0.0, 1e-4, v, 0.0, 1e-4, 0.0])  # small: the linear regime for 12 steps at 40 m/s
    result = run_closed_loop(problem, LPVMPC(problem, solver="clarabel"), z0, steps)
    assert set(result.status) == {"optimal"}
    real = result.states - ref[:steps + 1]

    M = mpc_closed_loop_matrix(v, mpc, design="lpv-algorithm1", relaxation=w)
    x_k = np.concatenate([z0 - ref[0], np.full(mpc.horizon, z0[4])])  # k = 0: schedule frozen at psi_0
    predicted = [x_k[:6]]
    for _ in range(steps):
        x_k = M @ x_k
        predicted.append(x_k[:6])
    predicted = np.array(predicted)
    deviation = np.linalg.norm(real - predicted, axis=1) / np.linalg.norm(predicted, axis=1)
    assert deviation.max() < 0.02
    rho = np.max(np.abs(np.linalg.eigvals(M)))
    growth = np.linalg.norm(real[-1]) / np.linalg.norm(real[-2])
    if rho > 1:
        assert np.linalg.norm(real[-1]) > 50 * np.linalg.norm(real[0])
        np.testing.assert_allclose(growth, rho, rtol=0.01)
    else:
        assert np.linalg.norm(real[-1]) < np.linalg.norm(real[0])


@pytest.mark.slow
@pytest.mark.parametrize("v,method,steps", [(20.0, "euler", 12), (3.0, "euler", 40), (3.0, "zoh", 40)])
def test_linear_analysis_predicts_the_package_nmpc(v, method, steps):
    """The real NMPC (CasADi Opti + IPOPT) follows the linearised Problem 1 on a straight road:
    with the paper's Euler prediction it diverges slowly at 3 m/s, with the exact one it converges."""
    from mpcbook.controllers.base import ControlProblem
    from mpcbook.controllers.nmpc import NMPC
    from mpcbook.simulate import run_closed_loop

    mpc = MPC.with_(solver_tolerance=1e-10, discretization=method)
    n = steps + mpc.horizon + 2
    x = np.arange(n) * v * mpc.ts
    ref = kinematic_reference(x, np.zeros(n), mpc.ts)
    problem = ControlProblem(ref, 3.0, 3.0, (), mpc, position_bounds=(-100.0, x[-1] + 100.0, -50.0, 50.0))
    z0 = np.array([0.0, 1e-4, v, 0.0, 1e-4, 0.0])
    result = run_closed_loop(problem, NMPC(problem), z0, steps)
    assert set(result.status) == {"optimal"}
    real = result.states - ref[:steps + 1]
    M = mpc_closed_loop_matrix(v, mpc, design="nmpc")
    predicted = [z0 - ref[0]]
    for _ in range(steps):
        predicted.append(M @ predicted[-1])
    predicted = np.array(predicted)
    deviation = np.linalg.norm(real - predicted, axis=1) / np.linalg.norm(predicted, axis=1)
    assert deviation.max() < 2e-3
    grows = np.linalg.norm(real[-1]) > np.linalg.norm(real[0])
    assert grows == (np.max(np.abs(np.linalg.eigvals(M))) > 1.0)
