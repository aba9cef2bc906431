"""The NMPC of Problem 1 (eq. 11a-e): built once, warm-started, the side chosen, failures handled."""

import dataclasses
import math
import time

import casadi as ca
import numpy as np
import pytest

from mpcbook.constraints import Obstacle, lateral_error, road_halfspaces
from mpcbook.controllers.base import STATUSES, ControlProblem
from mpcbook.controllers.nmpc import (
    NMPC,
    admissible_input,
    chord_deviation,
    ipopt_status,
    obstacle_parameters,
    prediction_substeps,
    push_to_free_side,
    road_parameters,
)
from mpcbook.lpv import continuous_matrices
from mpcbook.metrics import dense_path, path_clearance
from mpcbook.model import dynamics, euler_step, plant_step, rk4_step, slip_angles
from mpcbook.params import MPCParams, VehicleParams
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop

OK = ("optimal", "optimal_inaccurate")


def _straight(width_right=1.0, width_left=4.0, obstacles=(), speed=12.0, n=120, **mpc):
    """A straight road along +X at ``speed`` m/s (nothing of the paper's map)."""
    s = np.arange(n) * speed * 0.05
    return ControlProblem(reference=kinematic_reference(s, np.zeros(n), 0.05), width_right=width_right,
                          width_left=width_left, obstacles=tuple(obstacles), mpc=MPCParams(**mpc))


def _run(problem, z0, steps):
    controller = NMPC(problem)
    return controller, run_closed_loop(problem, controller, z0, steps)


def _paper(name, **changes):
    sc = load_scenario(name)
    return sc, sc.control_problem(sc.mpc.with_(**changes) if changes else None)


# ---------------------------------------------------------------- construction and warm start
def test_opti_is_built_once_per_controller():
    problem = _straight()
    before = NMPC.builds
    c = NMPC(problem)
    assert NMPC.builds == before + 1
    z, u = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), np.zeros(2)
    for k in range(5):
        step = c.step(k, z, u)
        z, u = plant_step(z, step.u, 0.05), step.u
    assert NMPC.builds == before + 1  # five solves, no rebuild
    NMPC(problem)
    assert NMPC.builds == before + 2


def test_warm_start_primal_and_dual_from_the_second_step():
    sc, problem = _paper("paper-rt")
    c = NMPC(problem)
    z, u = sc.initial_state, np.zeros(2)
    first = c.step(0, z, u)
    assert first.status == "optimal" and c.last_guess["kind"] == "cold"
    assert not np.any(c.last_guess["lam_g0"])  # cold: no multipliers yet
    Z_prev, U_prev = c._plan
    lam_prev = c._duals.copy()
    z1 = plant_step(z, first.u, 0.05)
    second = c.step(1, z1, first.u)
    assert second.status == "optimal" and c.last_guess["kind"] == "shifted"
    Zg, Ug = c._unpack(c.last_guess["x0"])
    N = c.N
    np.testing.assert_array_equal(Zg[:, 0], z1)
    np.testing.assert_array_equal(Zg[:, 1:N], Z_prev[:, 2:])
    np.testing.assert_allclose(Zg[:, N], c.model_step(Z_prev[:, N], U_prev[:, N - 1]).full().ravel())
    np.testing.assert_array_equal(Ug[:, :N - 1], U_prev[:, 1:])
    lam0 = c.last_guess["lam_g0"]
    assert np.any(lam0)
    for name, start, size, rows in c._groups:
        old, new = lam_prev[start:start + size], lam0[start:start + size]
        if rows:  # per-step groups shift by one step
            np.testing.assert_array_equal(new[:size - rows], old[rows:], err_msg=name)
        else:
            np.testing.assert_array_equal(new, old, err_msg=name)
    # and the warm start pays: the same step solved cold takes more IPOPT iterations
    cold = NMPC(problem).step(1, z1, first.u)
    np.testing.assert_allclose(cold.u, second.u, atol=1e-5)
    assert second.info["iterations"] < cold.info["iterations"]


# ---------------------------------------------------------------- Problem 1, line by line
def test_one_solve_satisfies_problem_1():
    sc, problem = _paper("paper-obstacle")
    mpc, N = problem.mpc, problem.mpc.horizon
    # drive the closed loop to the step where the obstacle is closest to the horizon's middle
    c = NMPC(problem)
    z, u = sc.initial_state, np.zeros(2)
    obstacle = problem.obstacles[0]
    for k in range(60):
        step = c.step(k, z, u)
        if k >= 50 and np.min(np.hypot(*(step.predicted_states[:, :2] - obstacle.center).T)) < 1.5:
            break
        z, u = plant_step(z, step.u, mpc.ts), step.u
    assert step.status == "optimal"
    Z, U, ref = step.predicted_states, step.predicted_inputs, problem.window(k)
    np.testing.assert_array_equal(Z[0], z)  # (11c)
    for i in range(N):  # (11b): the paper's forward Euler model
        np.testing.assert_allclose(Z[i + 1], euler_step(Z[i], U[i], mpc.ts), atol=1e-6)
    tol = 1e-6
    # (11d): Table II boxes, |psi| (absolute in the paper scenario), road of eq. (6), circle of eq. (7)
    assert np.all(Z[1:, 2] >= mpc.vx_min - tol) and np.all(np.abs(Z[1:, 3]) <= mpc.vy_max + tol)
    assert np.all(np.abs(Z[1:, 4]) <= mpc.psi_max + tol) and np.all(np.abs(Z[1:, 5]) <= mpc.omega_max + tol)
    e = lateral_error(Z[1:, 0], Z[1:, 1], ref[1:, 0], ref[1:, 1], ref[1:, 4])
    assert np.all(e >= -problem.width_right - tol) and np.all(e <= problem.width_left + tol)
    # with the sampling margin no predicted chord enters the disc
    seg = path_clearance(Z[:, :2], problem.obstacles)[0]
    assert seg >= -tol
    # and the sampling margin itself: each sample clears the disc enlarged by half the adjacent chord
    # and by the path's second-order deviation from the Euler chord, ts^2/2 |acc|, acc from eq. (3)
    r, centre = obstacle.radius + mpc.safety_margin, obstacle.center
    dev = []
    for i in range(N):
        f = dynamics(Z[i], U[i])
        acc = math.hypot(U[i, 1], f[3] + Z[i, 5] * Z[i, 2])  # planar acceleration: a and vy_dot + omega vx
        dev.append(0.5 * mpc.ts**2 * math.sqrt(acc**2 + 5.0**2))  # with the 5 m/s^2 smoothing floor
    slack = []
    for i in range(1, N + 1):
        d2 = float(np.sum((Z[i, :2] - centre) ** 2))
        slack.append(d2 - np.sum((Z[i, :2] - Z[i - 1, :2]) ** 2) / 4 - (r + dev[i - 1]) ** 2)
        slack.append(d2 - np.sum((Z[i + 1, :2] - Z[i, :2]) ** 2) / 4 - (r + dev[i]) ** 2 if i < N else d2 - r**2)
    assert min(slack) >= -1e-6
    assert min(slack) <= 1e-4  # the margin is what holds the plan off the disc at this step
    # (11e): input box and rate limits, the first against u_prev
    assert np.all(U >= mpc.input_lower - tol) and np.all(U <= mpc.input_upper + tol)
    dU = np.diff(np.vstack([u, U]), axis=0)
    assert np.all(np.abs(dU) <= mpc.input_rate + tol)
    # (11a): the objective IPOPT reports is the paper's cost of the plan
    E = Z - ref
    cost = sum(E[i] @ np.diag(mpc.Q) @ E[i] + U[i] @ np.diag(mpc.R) @ U[i] for i in range(N))
    cost += E[N] @ np.diag(mpc.P) @ E[N]
    assert step.info["objective"] == pytest.approx(cost, rel=1e-9)
    # the pass side is the wide (left) side: lateral error beside the obstacle is positive
    assert c.sides == (1,)


def test_paper_exact_setting_imposes_eq_7_only_at_samples():
    _, problem = _paper("paper-obstacle", sampling_margin=False)
    c = NMPC(problem)
    names = [g[0] for g in c._groups]
    sizes = {g[0]: g[2] for g in c._groups}
    assert "obstacles" in names and sizes["obstacles"] == problem.mpc.horizon  # one row per sample
    _, problem = _paper("paper-obstacle")
    assert {g[0]: g[2] for g in NMPC(problem)._groups}["obstacles"] == 2 * problem.mpc.horizon


def test_far_obstacle_costs_nothing():
    """An obstacle beyond the horizon's reach leaves the solution unchanged."""
    free = _straight()
    far = _straight(obstacles=[Obstacle(60.0, 0.0, 1.0)])
    a, b = NMPC(free), NMPC(far)
    z, u = np.array([0.0, 0.1, 12.0, 0.0, 0.02, 0.0]), np.zeros(2)
    for k in range(4):
        sa, sb = a.step(k, z, u), b.step(k, z, u)
        assert sb.info["active_obstacles"] == []
        np.testing.assert_allclose(sb.predicted_states, sa.predicted_states, atol=1e-7)
        z, u = plant_step(z, sa.u, 0.05), sa.u


# ---------------------------------------------------------------- prediction models
def test_euler_prediction_is_eq_11b():
    _, problem = _paper("paper-rt")
    F = NMPC(problem).model_step
    rng = np.random.default_rng(4)
    for _ in range(20):
        z = np.array([*rng.uniform(-50, 50, 2), rng.uniform(1, 30), *rng.uniform(-2, 2, 3)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-6, 2)])
        np.testing.assert_allclose(F(z, u).full().ravel(), euler_step(z, u, 0.05), rtol=1e-13, atol=1e-12)


def test_zoh_prediction_is_stable_at_vx_min_and_accurate():
    """docs/paper-notes.md, euler-low-speed: one RK4 step per sample is unstable at low speed; the sub-steps are not."""
    mpc = MPCParams()
    n = prediction_substeps(mpc.vx_min, mpc.ts)
    A_c, _ = continuous_matrices(np.array([mpc.vx_min, 0.0, 0.0, 0.0]))
    lam = np.linalg.eigvals(A_c)

    def rk4_gain(h):
        w = h * lam
        return np.max(np.abs(1 + w + w**2 / 2 + w**3 / 6 + w**4 / 24))

    assert rk4_gain(mpc.ts / n) <= 1.0
    assert rk4_gain(mpc.ts) > 1.0  # a single RK4 step diverges at 1 m/s
    assert prediction_substeps(10.0, mpc.ts) == 1
    problem = _straight(discretization="zoh")
    F = NMPC(problem).model_step
    for vx in (mpc.vx_min, 3.0, 12.0):
        z, u = np.array([0.0, 0.0, vx, 0.1, 0.05, 0.2]), np.array([0.1, 0.5])
        np.testing.assert_allclose(F(z, u).full().ravel(), plant_step(z, u, mpc.ts), atol=2e-4)


# ---------------------------------------------------------------- failures
def test_ipopt_status_mapping():
    assert ipopt_status("Solve_Succeeded", 0.0) == "optimal"
    assert ipopt_status("Solved_To_Acceptable_Level", 0.0) == "optimal_inaccurate"
    assert ipopt_status("Maximum_Iterations_Exceeded", 1e-7) == "optimal_inaccurate"
    assert ipopt_status("Maximum_Iterations_Exceeded", 1e-2) == "solver_error"
    # up to 1e-4 inclusive, for every limit IPOPT may stop at
    for limit in ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded"):
        assert ipopt_status(limit, 1e-4) == "optimal_inaccurate"
        assert ipopt_status(limit, np.nextafter(1e-4, 1.0)) == "solver_error"
    assert ipopt_status("Infeasible_Problem_Detected", 1.0) == "infeasible"
    assert ipopt_status("Restoration_Failed", 0.0) == "solver_error"
    assert ipopt_status("Invalid_Number_Detected", 0.0) == "solver_error"


def test_exception_in_the_solver_falls_back_to_the_shifted_plan():
    problem = _straight()
    c = NMPC(problem)
    z, u = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), np.zeros(2)
    good = c.step(0, z, u)

    def broken(*args):
        raise RuntimeError("Error in Function::call for 'nmpc_warm'")

    c._solve_warm = c._solve_cold = broken
    z1 = plant_step(z, good.u, 0.05)
    bad = c.step(1, z1, good.u)
    assert bad.status == "solver_error" and "Function::call" in bad.info["error"]
    lo = np.maximum(problem.mpc.input_lower, good.u - problem.mpc.input_rate)
    hi = np.minimum(problem.mpc.input_upper, good.u + problem.mpc.input_rate)
    np.testing.assert_allclose(bad.u, np.clip(good.predicted_inputs[1], lo, hi))
    np.testing.assert_allclose(bad.predicted_states[:-1], good.predicted_states[1:])
    z, u = z1, bad.u
    statuses = []
    for k in range(2, 2 + problem.mpc.horizon):
        s = c.step(k, z, u)
        assert np.all(np.isfinite(s.u)) and np.all(np.abs(s.u - u) <= problem.mpc.input_rate + 1e-12)
        statuses.append(s.status)
        z, u = plant_step(z, s.u, 0.05), s.u
    assert statuses[:-2] == ["solver_error"] * (problem.mpc.horizon - 2)  # the plan, shifted
    assert statuses[-2:] == ["fallback"] * 2  # the plan ran out after N failed steps
    assert set(statuses) <= set(STATUSES)


def test_non_finite_ipopt_result_is_a_solver_error_and_the_plan_is_kept():
    """IPOPT reports success but hands back NaN: the step is a failure, the shifted plan is applied."""
    problem = _straight()
    c = NMPC(problem)
    z, u = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), np.zeros(2)
    good = c.step(0, z, u)
    real = c._solve_warm

    class NaNSolve:
        def __call__(self, *args):
            out = [np.asarray(v, dtype=float).copy() for v in real(*args)]
            out[0][3] = np.nan  # one entry of the primal solution
            return out

        def stats(self):
            return {"return_status": "Solve_Succeeded", "iter_count": 4}

    c._solve_warm = c._solve_cold = NaNSolve()
    z1 = plant_step(z, good.u, 0.05)
    bad = c.step(1, z1, good.u)
    assert bad.status == "solver_error" and bad.info["return_status"] == "Solve_Succeeded"
    assert np.all(np.isfinite(bad.u)) and np.all(np.isfinite(bad.predicted_states))
    lo = np.maximum(problem.mpc.input_lower, good.u - problem.mpc.input_rate)
    hi = np.minimum(problem.mpc.input_upper, good.u + problem.mpc.input_rate)
    np.testing.assert_allclose(bad.u, np.clip(good.predicted_inputs[1], lo, hi))
    assert bad.info["plan_age"] == 1


def test_blocked_road_is_infeasible_not_a_crash():
    """A disc wider than the road: IPOPT cannot pass; every step returns an admissible input."""
    problem = _straight(width_right=1.0, width_left=1.0, obstacles=[Obstacle(30.0, 0.0, 3.0)])
    z0 = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0])
    controller, res = _run(problem, z0, 45)
    assert len(res.status) == 45 or res.terminated
    failed = [s for s in res.status if s not in OK]
    assert failed and set(failed) <= {"infeasible", "solver_error", "fallback"}
    assert "infeasible" in failed
    mpc = problem.mpc
    assert np.all(res.inputs >= mpc.input_lower - 1e-12) and np.all(res.inputs <= mpc.input_upper + 1e-12)
    dU = np.diff(np.vstack([np.zeros(2), res.inputs]), axis=0)
    assert np.all(np.abs(dU) <= mpc.input_rate + 1e-12)
    # a failed step with the blockage in the horizon brakes as hard as the rate limit allows and
    # keeps the steering of the last plan; the status stays IPOPT's verdict
    blocked = [k for k, info in enumerate(res.infos) if info.get("blocked")]
    assert blocked and all(res.status[k] in ("infeasible", "solver_error") for k in blocked)
    for k in blocked:
        assert res.inputs[k][1] == pytest.approx(max(mpc.a_min, res.inputs[k - 1][1] - mpc.da_max), abs=1e-12)
    assert res.inputs[blocked[-1]][1] == mpc.a_min
    assert res.states[-1, 2] < res.states[blocked[0], 2] - 0.8 * abs(mpc.a_min) * mpc.ts * (len(blocked) - 4)


# ---------------------------------------------------------------- which side (any road)
@pytest.mark.slow
@pytest.mark.parametrize("width_right, width_left, offset, side", [
    (1.0, 4.0, 0.0, +1),   # obstacle on the reference, wide left road: pass left
    (4.0, 1.0, 0.0, -1),   # mirrored road: pass right
    (3.0, 3.0, 0.8, -1),   # symmetric road, obstacle left of the reference: pass right
])
def test_pass_side_is_the_free_side(width_right, width_left, offset, side):
    obstacle = Obstacle(40.0, offset, 1.0)
    problem = _straight(width_right, width_left, [obstacle])
    z0 = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0])
    controller, res = _run(problem, z0, 100)
    assert controller.sides == (side,)
    assert res.summary["failures"] == 0
    path = dense_path(res.states, res.inputs, problem.mpc.ts, problem.vehicle)
    assert path_clearance(path[:, :2], problem.obstacles)[0] >= 0.0
    beside = np.argmin(np.abs(res.states[:, 0] - obstacle.x))
    assert side * (res.states[beside, 1] - obstacle.y) > obstacle.radius
    assert res.summary["max_road_violation_m"] <= 1e-3


# ---------------------------------------------------------------- the paper's scenarios
@pytest.mark.slow
def test_paper_obstacle_passes_on_the_wide_side_without_contact():
    sc, problem = _paper("paper-obstacle")
    controller, res = _run(problem, sc.initial_state, sc.steps)
    s = res.summary
    assert s["failures"] == 0 and set(res.status) <= set(OK)
    assert s["min_clearance_m"] >= 0.0 and not s["collision"]  # continuous path, default margin
    assert s["max_road_violation_m"] <= 1e-3
    ob = problem.obstacles[0]
    beside = np.argmin(np.hypot(res.states[:, 0] - ob.x, res.states[:, 1] - ob.y))
    ref = problem.reference[beside]
    assert lateral_error(res.states[beside, 0], res.states[beside, 1], ref[0], ref[1], ref[4]) > ob.radius
    assert controller.sides == (1,)


@pytest.mark.slow
def test_paper_exact_obstacle_constraint_cuts_the_disc_between_samples():
    """Without the sampling margin eq. (7) holds only at the samples of a forward Euler plan."""
    sc, problem = _paper("paper-obstacle", sampling_margin=False)
    _, res = _run(problem, sc.initial_state, 80)
    assert res.summary["failures"] == 0
    assert res.summary["min_clearance_m"] < 0.0  # the cut the default margin removes


@pytest.mark.slow
def test_paper_rt_tracks_and_keeps_the_road():
    sc, problem = _paper("paper-rt")
    _, res = _run(problem, sc.initial_state, sc.steps)
    assert res.summary["failures"] == 0
    assert res.summary["max_road_violation_m"] == 0.0
    assert res.summary["max_road_violation_path_m"] == 0.0
    assert res.summary["rms_position_error_m"] <= 0.12  # about a decimetre RMS


@pytest.mark.parametrize("change, field", [
    ({"discretization": "rk45"}, "discretization"),
    ({"heading_bound": "sideways"}, "heading_bound"),
    ({"horizon": 0}, "horizon"),
])
def test_bad_settings_name_the_field(change, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        NMPC(_straight(**change))


@pytest.mark.slow
def test_two_obstacles_slalom_on_their_free_sides():
    """One circle per obstacle per step: each passed on its own free side, both cleared."""
    obstacles = [Obstacle(30.0, -0.8, 1.0), Obstacle(70.0, 0.8, 1.0)]
    problem = _straight(3.0, 3.0, obstacles, n=150)
    controller, res = _run(problem, np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), 135)
    assert controller.sides == (1, -1)
    assert res.summary["failures"] == 0 and res.summary["max_road_violation_m"] <= 1e-3
    path = dense_path(res.states, res.inputs, problem.mpc.ts, problem.vehicle)
    assert min(path_clearance(path[:, :2], problem.obstacles)) >= 0.0
    for ob, side in zip(obstacles, controller.sides, strict=True):
        beside = np.argmin(np.abs(res.states[:, 0] - ob.x))
        assert side * (res.states[beside, 1] - ob.y) > ob.radius


@pytest.mark.slow
def test_obstacle_on_a_curved_road_towards_minus_x():
    """A right-hand bend driven clockwise, wide side on the right: nothing of the paper's map."""
    R_arc, speed, n = 40.0, 11.0, 160
    theta = np.pi - np.arange(n) * speed * 0.05 / R_arc  # from (-40, 0), heading +Y then turning right
    x, y = R_arc * np.cos(theta), R_arc * np.sin(theta)
    reference = kinematic_reference(x, y, 0.05)
    i = 60
    obstacle = Obstacle(float(x[i]), float(y[i]), 0.8)
    problem = ControlProblem(reference=reference, width_right=3.5, width_left=1.5, obstacles=(obstacle,),
                             mpc=MPCParams())
    z0 = reference[0].copy()
    controller, res = _run(problem, z0, 120)
    assert controller.sides == (-1,)  # the wide side is the right
    assert res.summary["failures"] == 0 and res.summary["min_clearance_m"] >= 0.0
    assert res.summary["max_road_violation_m"] <= 1e-3


# ---------------------------------------------------------------- the pieces of a step, one by one
def test_admissible_input_clips_to_the_box_and_the_rate_around_u_prev():
    mpc = MPCParams()
    u_prev = np.array([0.1, 0.0])
    np.testing.assert_array_equal(admissible_input(np.array([0.2, 0.5]), u_prev, mpc), [0.2, 0.5])
    out = admissible_input(np.array([2.0, -9.0]), u_prev, mpc)  # far outside: the tighter of box and rate
    np.testing.assert_allclose(out, [min(0.1 + mpc.ddelta_max, mpc.delta_max), -mpc.da_max], rtol=1e-15)
    out = admissible_input(np.array([-2.0, 9.0]), u_prev, mpc)
    np.testing.assert_allclose(out, [max(0.1 - mpc.ddelta_max, -mpc.delta_max), mpc.da_max], rtol=1e-15)
    edge = np.array([mpc.delta_max - 0.01, mpc.a_max])
    np.testing.assert_allclose(admissible_input(np.array([1.0, 5.0]), edge, mpc), [mpc.delta_max, mpc.a_max])
    np.testing.assert_array_equal(admissible_input(np.array([np.nan, np.inf]), u_prev, mpc), [0.0, 0.0])


def test_chord_deviation_is_ts_squared_over_2_or_8_times_the_planar_acceleration():
    import casadi as ca

    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    z, u = np.array([0.0, 0.0, 11.0, 0.4, 0.1, 0.3]), np.array([0.05, -3.0])
    f = dynamics(z, u)
    acc = math.hypot(u[1], f[3] + z[5] * z[2])
    for mpc, factor in ((MPCParams(), 0.5), (MPCParams(discretization="zoh"), 0.125), (MPCParams(ts=0.1), 0.5)):
        dev = ca.Function("d", [zs, us], [chord_deviation(zs, us, mpc)])
        assert float(dev(z, u)) == pytest.approx(factor * mpc.ts**2 * math.sqrt(acc**2 + 25.0), rel=1e-12)
    light = VehicleParams(m=1000.0)
    dev = ca.Function("d", [zs, us], [chord_deviation(zs, us, MPCParams(), light)])
    f = dynamics(z, u, light)
    assert float(dev(z, u)) == pytest.approx(0.5 * 0.05**2 * math.sqrt(9.0 + (f[3] + z[5] * z[2]) ** 2 + 25.0))


def test_road_parameters_are_eq_6_for_the_predicted_steps():
    straight = _straight(width_right=1.5, width_left=2.5, n=30)
    s = np.arange(30) * 0.6
    bend = dataclasses.replace(straight, reference=kinematic_reference(20 * np.sin(s / 20), 20 * (1 - np.cos(s / 20)),
                                                                       0.05))  # a 20 m radius
    for problem in (straight, bend):
        window = problem.window(3)
        G, h = road_parameters(problem, window)
        N = problem.mpc.horizon
        assert G.shape == (2, 2 * N) and h.shape == (2, N)
        for i in range(1, N + 1):  # i = 0 is the measured state: no row for it
            Gi, hi = road_halfspaces(window[i, 0], window[i, 1], window[i, 4], 1.5, 2.5)
            np.testing.assert_array_equal(G[:, 2 * i - 2:2 * i], Gi)
            np.testing.assert_array_equal(h[:, i - 1], hi)
    # on the bend every step has its own rows, the heading (not the yaw rate) turning them
    assert np.ptp(h, axis=1).min() > 0.1 and np.ptp(window[1:, 4]) > 0.1 and np.ptp(window[1:, 5]) < 1e-9


def test_obstacle_activity_follows_the_horizons_reach():
    """Active when the disc is within (N + 1) ts v + R_1 + R_2 of the car; inactive: radius 0, true centre."""
    obstacles = [Obstacle(20.0, 0.0, 1.0), Obstacle(60.0, 0.0, 2.0)]
    problem = _straight(width_right=1.0, width_left=4.0, obstacles=obstacles, speed=12.0)
    window = problem.window(0)
    reach = (problem.mpc.horizon + 1) * 0.05 * 12.0 + 5.0  # 10.4 m
    radii = np.array([1.0, 2.0])
    for x, expected in ((20.0 - 1.0 - reach - 0.01, [False, False]), (20.0 - 1.0 - reach + 0.01, [True, False]),
                        (60.0 - 2.0 - reach + 0.01, [False, True])):  # 27 m past the first: inactive
        z = np.array([x, 0.0, 12.0, 0.0, 0.0, 0.0])
        centres, r, active = obstacle_parameters(problem, radii, z, window)
        assert active.tolist() == expected
        # static obstacles: the same centre at every predicted step, (M, N + 1, 2)
        np.testing.assert_array_equal(centres, np.broadcast_to([[[20.0, 0.0]], [[60.0, 0.0]]], (2, len(window), 2)))
        np.testing.assert_array_equal(r, np.where(active, radii, 0.0))
    # the reference's speed counts when it is the larger one
    z = np.array([20.0 - 1.0 - reach - 0.5, 0.0, 2.0, 0.0, 0.0, 0.0])
    assert obstacle_parameters(problem, radii, z, window)[2].tolist() == [False, False]
    fast = window.copy()
    fast[:, 2] = 20.0
    assert obstacle_parameters(problem, radii, z, fast)[2].tolist() == [True, False]
    # the reference's speed is its planar speed, lateral part included: 12 and 5 m/s make 13
    gap = (problem.mpc.horizon + 1) * 0.05 * 12.5 + 5.0  # between the reaches at 12 and 13 m/s
    z = np.array([20.0 - 1.0 - gap, 0.0, 2.0, 0.0, 0.0, 0.0])
    sideways = window.copy()
    sideways[:, 2], sideways[:, 3] = 12.0, 5.0
    assert obstacle_parameters(problem, radii, z, sideways)[2].tolist() == [True, False]
    # the car's own speed is its vx; a lateral speed does not stretch the reach
    slow = window.copy()
    slow[:, 2] = 1.0
    z = np.array([20.0 - 1.0 - (problem.mpc.horizon + 1) * 0.05 * 3.0 - 5.0, 0.0, 2.0, 5.0, 0.0, 0.0])
    assert obstacle_parameters(problem, radii, z, slow)[2].tolist() == [False, False]
    z[2] = 4.0
    assert obstacle_parameters(problem, radii, z, slow)[2].tolist() == [True, False]


def test_a_disc_exactly_at_the_reach_is_within_it_and_the_default_sample_is_the_first():
    """Numbers exact in binary: ts = 1/16 s, N = 7, 12 m/s and roads of 1 and 4 m reach (N + 1) ts v + R_1 + R_2
    = 11 m; a disc of radius 1 whose centre is 12 m ahead is at the reach, so it is active, and one ulp farther
    it is not. Without ``k`` the centres are those of sample 0."""
    mover = Obstacle(12.0, 0.0, 1.0, vx=-8.0)
    problem = _straight(width_right=1.0, width_left=4.0, obstacles=[mover], ts=0.0625, horizon=7)
    window = problem.window(0).copy()
    window[:, 2], window[:, 3] = 12.0, 0.0
    z = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0])
    at = dataclasses.replace(problem, obstacles=(Obstacle(12.0, 0.0, 1.0),))
    assert obstacle_parameters(at, np.array([1.0]), z, window)[2].tolist() == [True]
    past = dataclasses.replace(problem, obstacles=(Obstacle(np.nextafter(12.0, 13.0), 0.0, 1.0),))
    assert obstacle_parameters(past, np.array([1.0]), z, window)[2].tolist() == [False]
    C, _, _ = obstacle_parameters(problem, np.array([1.0]), z, window)
    np.testing.assert_array_equal(C[0], mover.centers_over_horizon(0, 7, 0.0625))
    assert C[0, 0].tolist() == [12.0, 0.0] and C[0, 7].tolist() == [12.0 - 7 * 0.5, 0.0]


def test_push_to_free_side_moves_only_wrong_points_to_the_middle_of_the_gap():
    ob = Obstacle(10.0, 0.0, 1.0)
    problem = _straight(width_right=1.0, width_left=4.0, obstacles=[ob], n=40)
    window = problem.window(14)  # reference points 8.4 .. 13.2 m: the obstacle in the middle
    Zg = window.T.copy()
    moved = push_to_free_side(Zg, window, problem, np.array([1.0]), (1,), np.array([True]))
    assert moved
    for i in range(1, Zg.shape[1]):
        along = window[i, 0] - ob.x
        # the chord to the (already placed) previous point enlarges the circle: R = sqrt(r^2 + (L/2)^2)
        L = math.hypot(window[i, 0] - Zg[0, i - 1], 0.0 - Zg[1, i - 1])
        R = math.sqrt(1.0 + (L / 2) ** 2)
        assert Zg[0, i] == window[i, 0]  # moved along the road normal only
        if abs(along) < R:  # beside the disc: halfway between the enlarged circle and the left edge
            assert Zg[1, i] == pytest.approx(0.5 * (math.sqrt(R**2 - along**2) + 4.0), rel=1e-12)
        else:
            assert Zg[1, i] == 0.0
    again = Zg.copy()
    assert not push_to_free_side(again, window, problem, np.array([1.0]), (1,), np.array([True]))
    np.testing.assert_array_equal(again, Zg)  # already on the free side: nothing moves
    idle = window.T.copy()
    assert not push_to_free_side(idle, window, problem, np.array([1.0]), (1,), np.array([False]))


@pytest.mark.parametrize("change, message", [
    ({"vx_min": -1.0}, "^vx_min: must be >= 0, got -1$"),
    ({"discretization": "rk45"}, "^discretization: must be one of 'euler', 'zoh', got 'rk45'$"),
    ({"heading_bound": "sideways"}, "^heading_bound: must be one of 'absolute', 'relative', got 'sideways'$"),
    ({"horizon": 0}, "^horizon: must be an integer >= 1, got 0$"),
])
def test_bad_settings_are_named_exactly(change, message):
    with pytest.raises(ValueError, match=message):
        NMPC(_straight(**change))


def test_bad_problems_are_named():
    ok = _straight(n=20)
    bad_ref = ok.reference.copy()
    bad_ref[3, 2] = np.nan
    cases = [(dataclasses.replace(ok, reference=bad_ref),
              r"^reference: must be a finite \(n, 6\) array of \[X, Y, vx, vy, psi, omega\]$"),
             (dataclasses.replace(ok, width_right=0.0), "^width_right/width_left: road widths must be > 0$"),
             (dataclasses.replace(ok, reference=ok.reference[:, :5]), "^reference: must be a finite"),
             (dataclasses.replace(ok, width_left=0.0), "^width_right/width_left: road widths must be > 0$"),
             (dataclasses.replace(ok, width_right=-1.0), "^width_right/width_left: road widths must be > 0$"),
             (dataclasses.replace(ok, obstacles=(Obstacle(5.0, 0.0, 0.0),)), r"^obstacle\.radius: must be > 0$")]
    for problem, message in cases:
        with pytest.raises(ValueError, match=message):
            NMPC(problem)


def test_solve_once_leaves_the_warm_start_memory_alone():
    problem = _straight(n=40, horizon=4)
    c = NMPC(problem)
    z = np.array([0.0, 0.3, 12.0, 0.0, 0.0, 0.0])
    once = c.solve_once(0, z, np.zeros(2))
    assert once.status == "optimal" and once.info["warm_start"] == "given"
    assert c._plan is None and c.last_guess == {}
    step = c.step(0, z, np.zeros(2))
    np.testing.assert_allclose(step.u, once.u, atol=1e-6)  # the same problem, solved from the reference
    # another initial guess, the same (convex here) problem: the same answer
    guess = np.tile(z, (5, 1))
    other = c.solve_once(0, z, np.zeros(2), states_guess=guess, inputs_guess=np.full((4, 2), 0.1))
    np.testing.assert_allclose(other.u, once.u, atol=1e-5)
    assert step.info["warm_start"] == "cold" and set(step.info) >= {
        "return_status", "iterations", "objective", "max_violation", "active_constraints", "solver_time_s",
        "plan_age", "sides", "active_obstacles"}
    assert step.info["return_status"] == "Solve_Succeeded" and step.info["plan_age"] == 0
    assert step.info["max_violation"] <= 1e-6 and 0 < step.info["solver_time_s"]


# ---------------------------------------------------------------- Problem 1 at any point
def _problem_1_by_hand(problem, substeps, Z, U, z_k, z_ref, u_prev, G, h, centres, radii):
    """Problem 1's rows at the point ``(Z, U)`` (6 x N+1, 2 x N) and data, written from its equations, in the
    NLP's order (group by group, step after step, column-major within a step): each row's violation
    ``max(lower - row, row - upper)`` (an equality's is ``|residual|``), and the value of (11a).
    ``centres[j, i]`` is obstacle ``j``'s centre at step ``i``, ``radii[j]`` its radius plus margin."""
    mpc, veh = problem.mpc, problem.vehicle
    N, ts = Z.shape[1] - 1, mpc.ts

    def both(value, lo, hi):
        return np.maximum(lo - value, value - hi)

    def predict(z, u):  # (11b): forward Euler, or RK4 sub-steps under the held input
        if mpc.discretization == "euler":
            return z + ts * dynamics(z, u, veh)
        for _ in range(substeps):
            z = rk4_step(z, u, ts / substeps, veh)
        return z

    rows = {"initial": np.abs(Z[:, 0] - z_k),
            "dynamics": np.abs(np.concatenate([Z[:, i + 1] - predict(Z[:, i], U[:, i]) for i in range(N)]))}
    X_lo, X_hi, Y_lo, Y_hi = problem.position_bounds
    lo = np.array([X_lo, Y_lo, mpc.vx_min, -mpc.vy_max, -mpc.psi_max, -mpc.omega_max])
    hi = np.array([X_hi, Y_hi, mpc.vx_max, mpc.vy_max, mpc.psi_max, mpc.omega_max])
    box = []
    for i in range(1, N + 1):
        state = Z[:, i].copy()
        if mpc.heading_bound == "relative":
            state[4] -= z_ref[4, i]  # |psi - psi_ref| <= psi_max
        box.append(both(state, lo, hi))
    rows["state_box"] = np.concatenate(box)
    rows["road"] = np.concatenate([G[:, 2 * i - 2:2 * i] @ Z[:2, i] - h[:, i - 1] for i in range(1, N + 1)])  # (6)
    if len(problem.obstacles):
        def deviation(z, u):  # ts^2/2 (Euler) or ts^2/8 (RK4) times the planar acceleration, 5 m/s^2 floor
            f = dynamics(z, u, veh)
            acc = np.hypot(f[2] - z[5] * z[3], f[3] + z[5] * z[2])  # d/dt of the world-frame velocity
            return (0.5 if mpc.discretization == "euler" else 0.125) * ts**2 * math.sqrt(acc**2 + 25.0)

        obs = []
        for i in range(1, N + 1):
            for j, ob in enumerate(problem.obstacles):
                r, d2 = radii[j], np.sum((Z[:2, i] - centres[j, i]) ** 2)
                moved = ts * np.array([ob.vx, ob.vy])  # the obstacle's own step: chords of the relative path

                def chord(a, b):
                    return np.sum((Z[:2, b] - Z[:2, a] - moved) ** 2) / 4  # noqa: B023

                if not mpc.sampling_margin:
                    obs.append(r**2 - d2)  # eq. (7)
                    continue
                obs.append(chord(i - 1, i) + (r + deviation(Z[:, i - 1], U[:, i - 1])) ** 2 - d2)
                obs.append(chord(i, i + 1) + (r + deviation(Z[:, i], U[:, i])) ** 2 - d2 if i < N else r**2 - d2)
        rows["obstacles"] = np.array(obs)
    if mpc.slip_limit > 0:
        front = [slip_angles(Z[:, i], U[:, i], veh)[0] for i in range(N)]
        rear = [slip_angles(Z[:, i + 1], U[:, i], veh)[1] for i in range(N)]
        rows["slip_front"] = np.abs(front) - mpc.slip_limit
        rows["slip_rear"] = np.abs(rear) - mpc.slip_limit
    rows["input_box"] = np.concatenate([both(U[:, i], mpc.input_lower, mpc.input_upper) for i in range(N)])
    dU = np.diff(np.column_stack([u_prev, U]), axis=1)
    rows["input_rate"] = np.concatenate([np.abs(dU[:, i]) - mpc.input_rate for i in range(N)])
    E = Z - z_ref
    cost = sum(E[:, i] @ np.diag(mpc.Q) @ E[:, i] + U[:, i] @ np.diag(mpc.R) @ U[:, i] for i in range(N))
    return rows, cost + E[:, N] @ np.diag(mpc.P) @ E[:, N]


NLP_CASES = {
    "paper": {"heading_bound": "absolute"},
    "zoh": {"discretization": "zoh"},
    "zoh, relative heading, no margin, slip bound": {"discretization": "zoh", "heading_bound": "relative",
                                                     "sampling_margin": False, "slip_limit": 0.3},
    "euler, slip bound, short": {"slip_limit": 0.3, "horizon": 2},
    "one step": {"horizon": 1},
}


@pytest.mark.parametrize("moving", [False, True], ids=["static", "a mover and a static disc"])
@pytest.mark.parametrize("case", list(NLP_CASES))
def test_problem_1s_rows_and_objective_at_any_point(case, moving):
    """The NLP IPOPT is handed, evaluated by CasADi at a random point with random data (any parameter
    value: states, reference, road rows, centres, radii), is Problem 1: every row of every constraint
    group violates its bounds by exactly what eqs. (11b)-(11e), (6), (7) and the sampling margin's
    chord rows give, in the order of the group's rows, and its objective is (11a). A finite position box
    and Q, R, P unlike the paper's (every weight different) make a row or a weight taken from the wrong
    entry visible; so does a car other than Table I's."""
    rng = np.random.default_rng(23)
    mpc = MPCParams(**{"horizon": 5, **NLP_CASES[case]})
    mpc = dataclasses.replace(mpc, Q=rng.uniform(0.5, 3.0, 6), P=rng.uniform(0.5, 3.0, 6), R=rng.uniform(0.5, 3.0, 2))
    obstacles = (Obstacle(30.0, 1.0, 1.0), *((Obstacle(20.0, -1.0, 0.8, vx=4.0, vy=-1.5),) if moving else ()))
    base = _straight(obstacles=obstacles)
    car = VehicleParams(C_af=120_000.0, C_ar=210_000.0, l_f=1.3, l_r=1.2, I_z=2500.0, m=1500.0)  # not Table I's
    problem = dataclasses.replace(base, mpc=mpc, vehicle=car, position_bounds=(-5.0, 80.0, -6.0, 7.0))
    c = NMPC(problem)
    assert c.substeps == (1 if mpc.discretization == "euler" else prediction_substeps(mpc.vx_min, mpc.ts, car))
    N, M = mpc.horizon, len(obstacles)
    nlp = ca.Function("nlp", [c.opti.x, c.opti.p], [c.opti.f, c.opti.g, c.opti.lbg, c.opti.ubg])
    names = [name for name, *_ in c._groups]
    signs = {name: set() for name in names}
    for _ in range(3):
        # a point around the road, on the scale of Table II's bounds, so that rows both hold and fail
        Z = np.vstack([rng.uniform(-10, 90, N + 1), rng.uniform(-8, 9, N + 1), rng.uniform(1.0, 25.0, N + 1),
                       rng.normal(scale=1.2, size=(3, N + 1))])
        U = np.vstack([rng.normal(scale=0.25, size=N), rng.normal(scale=2.0, size=N)])
        z_k, z_ref, u_prev = Z[:, 0] + rng.normal(size=6), Z + rng.normal(size=Z.shape), rng.normal(size=2)
        G, h = rng.normal(size=(2, 2 * N)), rng.normal(scale=3.0, size=(2, N))
        centres = Z[:2].T + rng.normal(scale=2.5, size=(M, N + 1, 2))  # the discs near the plan: rows hold and fail
        radii = rng.uniform(0.5, 3.0, M)
        # the parameters in the order they are declared, each column-major (CasADi's opti.p)
        obs_c = centres.transpose(2, 1, 0).reshape(2, -1)  # column i M + j: obstacle j at step i
        p = np.concatenate([v.ravel(order="F") for v in (z_k, z_ref, u_prev, G, h, obs_c, radii)])
        x = np.concatenate([Z.ravel(order="F"), U.ravel(order="F")])
        f, g, lbg, ubg = (np.asarray(v).ravel() for v in nlp(x, p))
        want, cost = _problem_1_by_hand(problem, c.substeps, Z, U, z_k, z_ref, u_prev, G, h, centres, radii)
        # the prediction model by its argument names, as its signature ``z_next = F(z, u)`` documents it
        step_1 = c.model_step(z=Z[:, 0], u=U[:, 0])["z_next"].full().ravel()
        np.testing.assert_allclose(np.abs(step_1 - Z[:, 1]), want["dynamics"][:6], rtol=1e-12, atol=1e-12)
        assert names == list(want)
        got = np.maximum(lbg - g, g - ubg)
        for name, start, size, rows in c._groups:
            assert size == want[name].size, name
            assert rows == (0 if name == "initial" else size // N) and size == (6 if name == "initial" else rows * N)
            np.testing.assert_allclose(got[start:start + size], want[name], rtol=1e-12, atol=1e-12, err_msg=name)
            signs[name] |= set(np.sign(want[name]).tolist())
        assert float(f[0]) == pytest.approx(cost, rel=1e-12)
    # the draws make every inequality row group both hold and fail somewhere
    for name in names:
        assert signs[name] >= ({1.0} if name in ("initial", "dynamics") else {-1.0, 1.0}), (name, signs[name])


# ---------------------------------------------------------------- a step's plan after each verdict
class ScriptedSolve:
    """Stands in for ``NMPC._solve``: hands back the scripted verdicts in turn, with the plan ``(Z, U)`` for an
    accepted one, and records the initial guesses it was given."""

    def __init__(self, controller, verdicts):
        self.c, self.verdicts, self.guesses, self.solvers, self.params = controller, list(verdicts), [], [], []

    def __call__(self, solve, params, x0, lam0, info):
        self.guesses.append(x0)
        self.solvers.append("cold" if solve is self.c._solve_cold else "warm" if solve is self.c._solve_warm else solve)
        self.params.append(params)
        status, plan = self.verdicts.pop(0)
        info["return_status"] = status
        if plan is None:
            return status, None, None
        Z, U = plan
        return status, np.concatenate([Z.ravel(order="F"), U.ravel(order="F")]), np.zeros(self.c.ng)


def _random_plan(rng, N, mpc):
    Z = rng.normal(size=(6, N + 1))
    U = np.vstack([rng.uniform(-mpc.delta_max, mpc.delta_max, N), rng.uniform(mpc.a_min, mpc.a_max, N)])
    return Z, U


def test_each_verdict_gives_the_documented_input_and_plan():
    """An accepted plan (``optimal`` or ``optimal_inaccurate``) is applied and kept; after ``a`` failed steps
    the input is the kept plan's input ``a`` and the plan is the kept one shifted by ``a`` (its last column
    repeated); after ``N`` failures the status is ``fallback``: steer to 0 and brake (``a_min``), the plan the
    measured state held. Every input is admissible around ``u_prev``; integer data, a column or a row, give the
    same float plans."""
    problem = _straight(horizon=5, n=60)
    mpc, N = problem.mpc, 5
    c = NMPC(problem)
    rng = np.random.default_rng(2)
    Z, U = _random_plan(rng, N, mpc)
    Z2, U2 = _random_plan(rng, N, mpc)
    c._solve = ScriptedSolve(c, [("optimal_inaccurate", (Z, U))] + [("infeasible", None)] * (N + 1)
                             + [("optimal", (Z2, U2))])
    z, u_prev = np.array([0, 0, 12, 0, 0, 0]), np.array([0, 0])  # integers, as a file may give them
    for k in range(N + 3):
        # any array of six and two numbers: a column and a row at odd samples
        step = c.step(k, z.reshape(6, 1), u_prev.reshape(1, 2)) if k % 2 else c.step(k, z, u_prev)
        age = step.info["plan_age"]
        if k == 0 or k == N + 2:
            Zk, Uk = (Z, U) if k == 0 else (Z2, U2)
            assert (step.status, age) == (("optimal_inaccurate", 0) if k == 0 else ("optimal", 0))
            want_u, want_Z, want_U = Uk[:, 0], Zk, Uk
        elif k < N:
            assert (step.status, age) == ("infeasible", k)
            want_u = U[:, k]
            want_Z = np.column_stack([Z[:, k:]] + [Z[:, -1]] * k)
            want_U = np.column_stack([U[:, k:]] + [U[:, -1]] * k)
        else:
            assert (step.status, age) == ("fallback", k)
            want_u = np.array([0.0, mpc.a_min])
            want_Z, want_U = np.column_stack([z] * (N + 1)), np.column_stack([want_u] * N)
        assert "blocked" not in step.info
        np.testing.assert_array_equal(step.u, admissible_input(want_u, u_prev, mpc))
        assert step.predicted_states.dtype == step.predicted_inputs.dtype == np.float64
        np.testing.assert_array_equal(step.predicted_states, want_Z.T)
        np.testing.assert_array_equal(step.predicted_inputs, want_U.T)
        u_prev = step.u


def test_a_failed_step_with_a_blocking_disc_in_the_horizon_brakes_with_the_kept_steering():
    """A disc wider than the road (no gap on either side): a failed step while it is within the horizon's reach
    brakes (``a_min``) and keeps the steering of the kept plan at its age (the last one past the horizon, 0 with
    no plan), the plan the measured state held; the status stays the solver's and ``info["blocked"]`` says so.
    The same disc out of reach changes nothing: the kept plan, shifted, as without it."""
    N = 5
    near = _straight(width_right=1.0, width_left=1.0, obstacles=[Obstacle(6.0, 0.0, 3.0)], horizon=N, n=60)
    far = dataclasses.replace(near, obstacles=(Obstacle(30.0, 0.0, 3.0),))
    mpc = near.mpc
    rng = np.random.default_rng(4)
    Z, U = _random_plan(rng, N, mpc)
    z = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0])
    c = NMPC(near)
    assert c.blocking.tolist() == [True]
    c._solve = ScriptedSolve(c, [("infeasible", None), ("optimal", (Z, U))] + [("solver_error", None)] * (N + 2))
    u_prev = np.zeros(2)
    for k in range(N + 4):
        step = c.step(k, z, u_prev)
        assert step.info["active_obstacles"] == [0]
        if k == 1:
            assert step.status == "optimal" and "blocked" not in step.info
            np.testing.assert_array_equal(step.predicted_inputs, U.T)
        else:
            age = step.info["plan_age"]
            assert step.status == ("infeasible" if k == 0 else "solver_error") and step.info["blocked"] is True
            assert age == (1 if k == 0 else k - 1)
            want_u = np.array([0.0 if k == 0 else U[0, min(age, N - 1)], mpc.a_min])
            np.testing.assert_array_equal(step.u, admissible_input(want_u, u_prev, mpc))
            np.testing.assert_array_equal(step.predicted_states, np.tile(z, (N + 1, 1)))
            np.testing.assert_array_equal(step.predicted_inputs, np.tile(want_u, (N, 1)))
        u_prev = step.u
    c = NMPC(far)
    assert c.blocking.tolist() == [True]
    c._solve = ScriptedSolve(c, [("optimal", (Z, U)), ("infeasible", None)])
    first = c.step(0, z, np.zeros(2))
    step = c.step(1, z, first.u)
    assert step.info["active_obstacles"] == [] and "blocked" not in step.info
    np.testing.assert_array_equal(step.u, admissible_input(U[:, 1], first.u, mpc))
    np.testing.assert_array_equal(step.predicted_inputs[:-1], U.T[1:])


def test_the_initial_guess_is_the_kept_plan_shifted_its_end_propagated_and_pushed_to_the_free_side():
    """With a kept plan of age ``a`` the guess is the plan shifted by ``a + 1`` samples, the measured state first
    and the end propagated by the prediction model under the plan's last input, the inputs' last one repeated;
    solved warm (IPOPT's warm-start options). No plan, or one with nothing left (``a + 1 >= N``): the
    reference and zero inputs, cold. A guess with points beside the disc on the wrong side is pushed to the
    free side around the obstacle's predicted centres and solved cold ("pushed"; a cold guess stays "cold")."""
    N = 5
    mover = Obstacle(3.0, 0.0, 0.5, vx=-6.0)  # on the reference, coming: 0.3 m closer every sample
    problem = _straight(width_right=1.0, width_left=4.0, obstacles=[mover], horizon=N, n=60)
    c = NMPC(problem)
    mpc = problem.mpc
    z = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(6)
    far = [np.vstack([100.0 + rng.normal(size=(2, N + 1)), rng.normal(size=(4, N + 1))]), _random_plan(rng, N, mpc)[1]]
    c._solve = script = ScriptedSolve(c, [("optimal", tuple(far))] + [("infeasible", None)] * (N - 1)
                                      + [("optimal", tuple(far))])
    kinds = []
    for k in range(N + 1):
        step = c.step(k, z, np.zeros(2))
        assert step.status == ("optimal" if k in (0, N) else "infeasible")
        kinds.append(c.last_guess["kind"])
        Zg, Ug = c._unpack(c.last_guess["x0"])
        np.testing.assert_array_equal(script.guesses[-1], c.last_guess["x0"])
        np.testing.assert_array_equal(Zg[:, 0], z)
        window = problem.window(k)
        centres = mover.centers_over_horizon(k, N, mpc.ts)[None]
        if kinds[-1] == "cold":
            want = window.T.copy()
            want[:, 0] = z
            pushed = push_to_free_side(want, window, problem, c.radii, c.sides, np.array([True]), centres)
            if k == 0:  # the reference runs through the disc, which meets it 2 m ahead
                assert pushed
                static = window.T.copy()
                static[:, 0] = z
                push_to_free_side(static, window, problem, c.radii, c.sides, np.array([True]))
                assert np.abs(static - want).max() > 0.1  # around the centre at t = 0 the guess would differ
            np.testing.assert_array_equal(Zg, want)
            np.testing.assert_array_equal(Ug, np.zeros((2, N)))
        else:
            shift = k  # the plan of sample 0, kept through k - 1 failures
            Z, U = far
            want_U = np.column_stack([U[:, shift:]] + [U[:, -1]] * shift)
            want_Z = Z[:, shift:]
            for _ in range(shift):
                want_Z = np.column_stack([want_Z, c.model_step(want_Z[:, -1], U[:, -1]).full().ravel()])
            want_Z[:, 0] = z
            np.testing.assert_array_equal(Zg, want_Z)  # 100 m past the disc: nothing to push
            np.testing.assert_array_equal(Ug, want_U)
    # k = 0: no plan; then the plan of age 0..3 (shifts 1..4 < N); at age 4 nothing is left: cold again
    assert kinds == ["cold"] + ["shifted"] * (N - 1) + ["cold"]
    assert script.solvers == ["cold" if kind == "cold" else "warm" for kind in kinds]
    # a shifted guess through the disc: pushed, solved cold
    c = NMPC(problem)
    through = (problem.window(0).T.copy(), np.zeros((2, N)))  # the plan of sample 0 runs through the disc
    c._solve = script = ScriptedSolve(c, [("optimal", through), ("optimal", through)])
    c.step(0, z, np.zeros(2))
    c.step(1, z, np.zeros(2))
    assert c.last_guess["kind"] == "pushed" and script.solvers == ["cold", "cold"]


class FakeIpopt:
    """Stands in for the CasADi function of the NLP: hands back the given ``x, lam_g, f, g, lbg, ubg`` (as CasADi
    does, ``DM``) and statistics, or raises."""

    def __init__(self, out=None, stats=None, error=None):
        self.out, self._stats, self.error = out, stats or {}, error

    def __call__(self, *args):
        if self.error:
            raise self.error
        return [ca.DM(v) for v in self.out]

    def stats(self):
        return self._stats


def test_a_solve_reports_ipopts_figures_and_the_tight_rows_of_each_group():
    """``info`` after a solve: IPOPT's status and iteration count ("unknown" and -1 when it gives none), the
    objective, the largest violation of the returned point, the solver time, and per inequality group the rows
    within 1e-6 of a bound (the equality groups left out); a limit-stopped point within 1e-4 of feasible is
    accepted; an exception is a ``solver_error`` with its text, and no point."""
    problem = _straight(obstacles=[Obstacle(30.0, 1.0, 1.0)], horizon=4, slip_limit=0.2)
    c = NMPC(problem)
    rng = np.random.default_rng(8)
    ng, nx = c.ng, c.nx
    lbg, ubg = -1.0 - rng.uniform(size=ng), 1.0 + rng.uniform(size=ng)
    g = rng.uniform(-0.9, 0.9, ng)  # strictly inside
    tight = np.zeros(ng, bool)
    for _, start, size, _ in c._groups:
        for j, offset in enumerate((0.0, 5e-7, 2e-6, 1e-3)[: size]):
            at_lower = j % 2 == 0
            g[start + j] = lbg[start + j] + offset if at_lower else ubg[start + j] - offset
            tight[start + j] = offset <= 1e-6
    # a distance of exactly 1e-6 from a bound of 0 counts as tight, on either side
    name, start, size, _ = c._groups[-1]
    lbg[start + size - 1], g[start + size - 1] = 0.0, 1e-6
    ubg[start + size - 2], g[start + size - 2] = 0.0, -1e-6
    tight[start + size - 2:start + size] = True
    g[c._groups[2][1] + 5] = ubg[c._groups[2][1] + 5] + 3e-5  # one row violated by 3e-5
    x, lam, f = rng.normal(size=nx), rng.normal(size=ng), 12.5
    fake = FakeIpopt([x, lam, [f], g, lbg, ubg], {"return_status": "Maximum_Iterations_Exceeded", "iter_count": 17})
    info = {}
    t0 = time.perf_counter()
    status, x_out, lam_out = c._solve(fake, [], np.zeros(nx), np.zeros(ng), info)
    wall = time.perf_counter() - t0
    assert status == "optimal_inaccurate"
    np.testing.assert_array_equal(x_out, x)
    np.testing.assert_array_equal(lam_out, lam)
    assert (info["return_status"], info["iterations"], info["objective"]) == ("Maximum_Iterations_Exceeded", 17, f)
    assert info["max_violation"] == pytest.approx(3e-5, rel=1e-9)
    assert 0.0 <= info["solver_time_s"] <= wall
    want = {name: int(tight[start:start + size].sum()) for name, start, size, rows in c._groups
            if name not in ("initial", "dynamics")}
    assert info["active_constraints"] == want and set(want) == {
        "state_box", "road", "obstacles", "slip_front", "slip_rear", "input_box", "input_rate"}
    assert min(want.values()) >= 1 and max(want.values()) >= 3
    # past 1e-4 a limit-stopped point is not a solution; statistics without a status or a count
    g[c._groups[2][1] + 5] += 2e-4
    info = {}
    status, _, _ = c._solve(FakeIpopt([x, lam, [f], g, lbg, ubg], {}), [], np.zeros(nx), np.zeros(ng), info)
    assert status == "solver_error" and (info["return_status"], info["iterations"]) == ("unknown", -1)
    # a multiplier that is not finite
    lam[3] = np.inf
    status, _, _ = c._solve(FakeIpopt([x, lam, [f], g, lbg, ubg], {"return_status": "Solve_Succeeded"}), [],
                            np.zeros(nx), np.zeros(ng), {})
    assert status == "solver_error"
    info = {}
    status, x_out, lam_out = c._solve(FakeIpopt(error=RuntimeError("Error in Function::call")), [], np.zeros(nx),
                                      np.zeros(ng), info)
    assert (status, x_out, lam_out) == ("solver_error", None, None)
    assert info == {"return_status": "exception", "error": "Error in Function::call"}


def test_the_multipliers_of_each_group_are_shifted_by_whole_steps():
    """Step ``i`` of each per-step group's shifted multipliers is step ``min(i + s, N - 1)`` of the old ones,
    for every shift ``s`` (past the horizon the last step everywhere); the initial condition's are kept."""
    problem = _straight(obstacles=[Obstacle(30.0, 1.0, 1.0), Obstacle(50.0, -0.5, 0.5)], horizon=4, slip_limit=0.2)
    c = NMPC(problem)
    N = c.N
    lam = np.random.default_rng(9).normal(size=c.ng)
    for s in range(N + 3):
        out = c._shift_duals(lam, s)
        for name, start, size, rows in c._groups:
            old, new = lam[start:start + size], out[start:start + size]
            if not rows:
                np.testing.assert_array_equal(new, old, err_msg=name)
                continue
            assert size == rows * N, name
            for i in range(N):
                j = min(i + s, N - 1)
                np.testing.assert_array_equal(new[i * rows:(i + 1) * rows], old[j * rows:(j + 1) * rows], err_msg=name)


def test_solve_once_hands_ipopt_the_given_guess_and_returns_its_iterate():
    """``solve_once`` solves cold from the guess it is given (the reference and zero inputs by default), the
    measured state first; its plan is IPOPT's point (the guess itself when the solve raised); the obstacle data
    are those of sample ``k``."""
    N = 4
    mover = Obstacle(12.0, 0.5, 1.0, vx=-5.0)  # within reach at k = 7
    problem = _straight(obstacles=[mover], horizon=N, n=60)
    c = NMPC(problem)
    rng = np.random.default_rng(10)
    z, u_prev, k = np.array([3.0, 0.2, 12.0, 0.1, 0.0, 0.0]), np.array([0.01, 0.5]), 7
    states, inputs = rng.normal(size=(N + 1, 6)), rng.normal(scale=0.1, size=(N, 2))
    whole = np.tile([1, 0, 12, 0, 0, 0], (N + 1, 1)), np.ones((N, 2), dtype=int)  # integers: still a float guess
    Z, U = _random_plan(rng, N, problem.mpc)
    c._solve = script = ScriptedSolve(c, [("optimal", (Z, U)), ("solver_error", None), ("optimal", (Z, U)),
                                          ("solver_error", None)])
    once = c.solve_once(k, z.reshape(6, 1), u_prev.reshape(1, 2), states_guess=states, inputs_guess=inputs)
    Zg, Ug = c._unpack(script.guesses[0])
    want = states.copy()
    want[0] = z
    np.testing.assert_array_equal(Zg.T, want)
    np.testing.assert_array_equal(Ug.T, inputs)
    assert once.status == "optimal" and script.solvers == ["cold"]
    np.testing.assert_array_equal(once.predicted_states, Z.T)
    np.testing.assert_array_equal(once.predicted_inputs, U.T)
    np.testing.assert_array_equal(once.u, admissible_input(U[:, 0], u_prev, problem.mpc))
    assert once.info == {"warm_start": "given", "active_obstacles": [0], "sides": list(c.sides),
                         "return_status": "optimal"}
    centres = script.params[0][5].reshape(2, N + 1).T  # one obstacle: column i is its centre at step i
    np.testing.assert_array_equal(centres, mover.centers_over_horizon(k, N, problem.mpc.ts))
    # the solve raised: the plan is the guess
    failed = c.solve_once(k, z, u_prev, states_guess=states, inputs_guess=inputs)
    assert failed.status == "solver_error"
    np.testing.assert_array_equal(failed.predicted_states, want)
    np.testing.assert_array_equal(failed.predicted_inputs, inputs)
    # the default guess: the reference window and zero inputs
    c.solve_once(k, z, u_prev)
    Zg, Ug = c._unpack(script.guesses[2])
    window = problem.window(k).T.copy()
    window[:, 0] = z
    np.testing.assert_array_equal(Zg, window)
    np.testing.assert_array_equal(Ug, np.zeros((2, N)))
    assert c._plan is None and c.last_guess == {}
    failed = c.solve_once(k, z, u_prev, states_guess=whole[0], inputs_guess=whole[1])
    want = whole[0].astype(float)
    want[0] = z
    np.testing.assert_array_equal(failed.predicted_states, want)  # the measured state, not its integer part
    np.testing.assert_array_equal(failed.predicted_inputs, whole[1])
    assert failed.predicted_states.dtype == failed.predicted_inputs.dtype == np.float64


def _pushed_by_hand(Zg, window, problem, radii, sides, active, centres):
    """The free-side push as its documentation states it, point after point (each step from the point before,
    as moved): a guessed position of step ``i >= 1`` within ``R = sqrt(r^2 + (L/2)^2)`` of the centre along the
    road (``L`` the step relative to the obstacle) and not ``sqrt(R^2 - along^2)`` on the free side goes along
    the road normal to the middle between that depth and the free side's road edge (to the depth when the edge
    is nearer). Returns the moved guess and, per obstacle and point, what happened."""
    Zg, what = Zg.copy(), []
    for j in np.flatnonzero(active):
        ob, side = problem.obstacles[j], sides[j]
        for i in range(1, Zg.shape[1]):
            psi = window[i, 4]
            tangent, normal = np.array([np.cos(psi), np.sin(psi)]), side * np.array([-np.sin(psi), np.cos(psi)])
            relative = Zg[:2, i] - Zg[:2, i - 1] - problem.mpc.ts * np.array([ob.vx, ob.vy])
            R = np.sqrt(radii[j] ** 2 + np.sum(relative**2) / 4)
            d = Zg[:2, i] - centres[j, i]
            along, lateral = tangent @ d, normal @ d
            if abs(along) >= R:
                what.append((j, "ahead or behind"))
                continue
            depth = np.sqrt(R**2 - along**2)
            if lateral >= depth:
                what.append((j, "free side"))
                continue
            width = problem.width_left if side > 0 else problem.width_right
            edge = width - normal @ (centres[j, i] - window[i, :2])  # the road edge, from the centre along n
            Zg[:2, i] += (((depth + edge) / 2 if edge > depth else depth) - lateral) * normal
            what.append((j, "to the middle" if edge > depth else "to the disc's edge"))
    return Zg, what


def test_the_free_side_push_on_a_bend_around_moving_discs_on_either_side():
    """On a bend (the heading turning the road frame), around two discs, the left one moving, each on its own
    free side, guesses scattered about the reference: the push moves exactly the points the rule names, as the
    rule says (to 1e-12 m), and says whether it moved any. Every case of the rule occurs."""
    s = np.arange(80) * 0.6
    ref = kinematic_reference(30 * np.sin(s / 30), 30 * (1 - np.cos(s / 30)), 0.05)  # a 30 m radius, to the left
    left, right = ref[30, :2] + 1.4 * np.array([-np.sin(ref[30, 4]), np.cos(ref[30, 4])]), ref[44, :2]
    obstacles = (Obstacle(*left, 0.7, vx=-1.0, vy=0.3), Obstacle(*right, 3.4))  # the second fills its free side
    problem = ControlProblem(reference=ref, width_right=1.5, width_left=3.5, obstacles=obstacles,
                             mpc=MPCParams(horizon=12))
    N, ts = 12, problem.mpc.ts
    sides, radii, active = (-1, 1), np.array([0.7, 3.4]) + 0.2, np.array([True, True])
    rng = np.random.default_rng(12)
    seen = set()
    for _ in range(60):
        k = rng.integers(18, 40)
        window = problem.window(k)
        centres = np.array([ob.centers_over_horizon(k, N, ts) for ob in obstacles])
        Zg = window.T.copy()
        Zg[:2] += rng.normal(scale=0.8, size=(2, N + 1))
        want, what = _pushed_by_hand(Zg, window, problem, radii, sides, active, centres)
        got = Zg.copy()
        moved = push_to_free_side(got, window, problem, radii, sides, active, centres)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got[:, 0], Zg[:, 0])  # the measured state is never moved
        assert moved is any(w.startswith("to the") for _, w in what)
        seen |= set(what)
    assert {w for _, w in seen} == {"ahead or behind", "free side", "to the middle", "to the disc's edge"}
    assert {(0, "to the middle"), (1, "to the disc's edge")} <= seen  # the moving disc's points among them
    # an inactive disc moves nothing, and no move is reported as False
    Zg = problem.window(30).T.copy()
    assert push_to_free_side(Zg.copy(), problem.window(30), problem, radii, sides, np.array([False, False]),
                             centres) is False


def test_a_guess_exactly_on_the_enlarged_disc_is_not_moved():
    """Numbers exact in binary on a road along X: a point whose step is zero (``R = r``) exactly ``r`` beside the
    centre on the free side, or exactly ``r`` ahead of it, is on the disc's edge, not inside it."""
    ob = Obstacle(10.0, 0.0, 1.5)
    problem = _straight(width_right=1.0, width_left=4.0, obstacles=[ob], n=40, horizon=3)
    window = problem.window(14).copy()
    window[:, 4] = 0.0
    for point in ([10.0, 1.5], [11.5, -0.5]):  # beside, on the free (left) side; ahead, on the wrong side
        Zg = window.T.copy()
        Zg[:2, 0] = Zg[:2, 1] = point  # a zero step into the point
        before = Zg.copy()
        assert push_to_free_side(Zg, window, problem, np.array([1.5]), (1,), np.array([True])) is True  # steps 2, 3
        np.testing.assert_array_equal(Zg[:, :2], before[:, :2])


@pytest.mark.parametrize("car", [VehicleParams(), VehicleParams(C_af=260_000.0, C_ar=300_000.0, m=1300.0, I_z=1800.0)],
                         ids=["Table I", "a stiffer, lighter car"])
def test_the_rk4_sub_steps_follow_the_cars_own_lateral_eigenvalues(car):
    """The sub-step count is the least ``n`` with ``ts / n |lambda| <= 2`` for the eigenvalues of eq. (3)'s
    lateral dynamics at ``vx_min`` (two tyres per axle, linear in the slip): the 2 x 2 matrix of ``(vy, omega)``
    written out here; the lateral speed and the heading of the scheduling do not change it."""
    for vx, ts in ((1.0, 0.05), (2.5, 0.05), (1.0, 0.1), (6.0, 0.02)):
        Cf, Cr, lf, lr, m, Iz = car.C_af, car.C_ar, car.l_f, car.l_r, car.m, car.I_z
        lateral = np.array([[-2 * (Cf + Cr) / (m * vx), -vx - 2 * (Cf * lf - Cr * lr) / (m * vx)],
                            [-2 * (Cf * lf - Cr * lr) / (Iz * vx), -2 * (Cf * lf**2 + Cr * lr**2) / (Iz * vx)]])
        lam = np.abs(np.linalg.eigvals(lateral)).max()
        n = prediction_substeps(vx, ts, car)
        assert ts / n * lam <= 2.0 < (ts / (n - 1) * lam if n > 1 else np.inf), (vx, ts, n)
    # the stiffer car needs more sub-steps than Table I's at 1 m/s
    assert prediction_substeps(1.0, 0.05, VehicleParams(C_af=260_000.0, C_ar=300_000.0, m=1300.0, I_z=1800.0)) > \
        prediction_substeps(1.0, 0.05) == 12


def test_ipopt_is_quiet_and_set_as_documented(monkeypatch, capfd):
    """Both solvers get IPOPT's tolerance and constraint-violation tolerance from ``mpc.solver_tolerance``, the
    paper's acceptable level 1e-4 and the iteration limit, quiet (nothing printed by a solve); the warm one adds
    IPOPT's warm-start options. ``ipopt_options`` reach both, over the defaults: an iteration limit of 2 stops
    IPOPT after 2 iterations."""
    calls = []
    original = ca.Opti.solver

    def recording(self, name, options):
        calls.append((name, dict(options)))
        return original(self, name, options)

    monkeypatch.setattr(ca.Opti, "solver", recording)
    problem = _straight(horizon=4, n=40, solver_tolerance=3e-7)
    c = NMPC(problem, max_iter=37)
    (cold_name, cold), (warm_name, warm) = calls
    assert cold_name == warm_name == "ipopt"
    assert cold == {"print_time": False, "expand": True, "ipopt.print_level": 0, "ipopt.sb": "yes",
                    "ipopt.tol": 3e-7, "ipopt.constr_viol_tol": 3e-7, "ipopt.acceptable_tol": 1e-4,
                    "ipopt.max_iter": 37}
    assert warm == {**cold, "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                    "ipopt.warm_start_slack_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
                    "ipopt.mu_init": 1e-4}
    capfd.readouterr()
    z = np.array([0.0, 0.5, 12.0, 0.0, 0.0, 0.0])
    first = c.step(0, z, np.zeros(2))
    second = c.step(1, z, first.u)
    assert (first.info["warm_start"], second.info["warm_start"]) == ("cold", "shifted")
    assert capfd.readouterr() == ("", "")  # IPOPT's banner and iterations, CasADi's timings: none
    calls.clear()
    NMPC(problem)
    assert [options["ipopt.max_iter"] for _, options in calls] == [200, 200]  # the documented default
    calls.clear()
    limited = NMPC(problem, ipopt_options={"ipopt.max_iter": 2})
    assert [options["ipopt.max_iter"] for _, options in calls] == [2, 2]
    step = limited.step(0, z, np.zeros(2))
    assert step.info["iterations"] == 2 and step.info["return_status"] == "Maximum_Iterations_Exceeded"


def test_the_enlarged_radii_and_the_blocking_discs():
    """Each disc's radius in the rows is its own plus ``safety_margin``; a disc blocks the road when neither gap
    beside it, the margin taken off both, is positive or zero (a gap of exactly 0 is the car touching the
    enlarged disc: passable), on roads of unequal widths either way round."""
    def blocking(width_right, width_left, radius, margin=0.0):
        problem = _straight(width_right=width_right, width_left=width_left, obstacles=[Obstacle(30.0, 0.0, radius)],
                            safety_margin=margin)
        c = NMPC(problem)
        np.testing.assert_array_equal(c.radii, [radius + margin])
        return bool(c.blocking[0])

    assert blocking(1.0, 1.0, 1.5)  # 0.5 m too wide on both sides
    assert not blocking(3.0, 1.0, 2.2) and not blocking(1.0, 3.0, 2.2)  # 0.8 m free on the wide side
    assert not blocking(1.0, 1.0, 0.5)  # 0.5 m free on both sides
    assert not blocking(1.0, 1.0, 1.0)  # exactly 0 m: touching
    assert blocking(1.0, 1.0, 0.9, margin=0.2) and not blocking(1.0, 1.0, 0.9, margin=0.05)
    assert not blocking(1.0, 1.0, 0.75, margin=0.25)  # 0.75 + 0.25 = 1: touching again
