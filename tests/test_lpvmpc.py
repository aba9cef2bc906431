"""LPVMPC (Problem 2, eq. 14a-e, and Algorithm 1): the QP, the schedule, fallbacks, closed loops."""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from mpcbook.constraints import Obstacle, lateral_error, obstacle_clearance, tangent_halfspace
from mpcbook.controllers import make_controller
from mpcbook.controllers.algorithm1 import Algorithm1, chord_margin, initial_schedule, schedule_from_plan, shifted_plan
from mpcbook.controllers.backends import CvxpyBackend
from mpcbook.controllers.base import ControlProblem
from mpcbook.controllers.lpvmpc import LPVMPC
from mpcbook.lpv import discrete_matrices
from mpcbook.params import MPCParams, ParameterError
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop

TOL = 1e-4  # constraints must hold to this


def straight_problem(obstacles=(), mpc=None, length=80.0, speed=12.0, width_right=2.0, width_left=3.0):
    n = int(length / (speed * 0.05)) + 1
    x = np.linspace(0.0, length, n)
    y = 0.3 * x  # a straight road at an angle, not aligned with an axis
    return ControlProblem(reference=kinematic_reference(x, y, 0.05), width_right=width_right,
                          width_left=width_left, obstacles=tuple(obstacles), mpc=mpc or MPCParams())


def on_road_obstacle(problem, k_obs, lateral=0.0, radius=1.0):
    r = problem.reference[k_obs]
    n = np.array([-math.sin(r[4]), math.cos(r[4])])
    c = r[:2] + lateral * n
    return Obstacle(float(c[0]), float(c[1]), radius)


def start_state(problem):
    r = problem.reference[0]
    return np.array([r[0], r[1], r[2], 0.0, r[4], 0.0])


def with_mpc(problem, **changes):
    return ControlProblem(**{**problem.__dict__, "mpc": problem.mpc.with_(**changes)})


def check_solution_feasible(ctrl: LPVMPC, data, states, inputs, tol=TOL):
    """Every line of Problem 2 holds for a returned plan (world coordinates; ``data`` is centred)."""
    mpc, N = ctrl.problem.mpc, ctrl.problem.mpc.horizon
    Z, U = np.array(states), inputs
    Z[:, :2] -= data.origin
    assert np.abs(Z[0] - data.z0).max() < tol  # (14c)
    for i in range(N):  # (14b)
        assert np.abs(Z[i + 1] - data.A[i] @ Z[i] - data.B[i] @ U[i] - data.c[i]).max() < tol
    assert np.all(U >= mpc.input_lower - tol) and np.all(U <= mpc.input_upper + tol)  # (14e)
    dU = np.diff(np.vstack([data.u_prev, U]), axis=0)
    assert np.all(np.abs(dU) <= mpc.input_rate + tol)  # Sec. IV rates
    Zi = Z[1:]
    assert np.all(Zi[:, 2] >= mpc.vx_min - tol) and np.all(np.abs(Zi[:, 3]) <= mpc.vy_max + tol)
    assert np.all(np.abs(Zi[:, 5]) <= mpc.omega_max + tol)
    lat = np.sum(data.road_normal * Zi[:, :2], axis=1)  # eq. (6)
    assert np.all(lat <= data.road_upper + tol) and np.all(lat >= data.road_lower - tol)


# ---------------------------------------------------------------------------- structure
@pytest.mark.parametrize("formulation", ["lean", "literal"])
@pytest.mark.parametrize("mode", ["soft", "hard"])
@pytest.mark.parametrize("n_obs", [0, 2])
def test_problem_is_dpp(formulation, mode, n_obs):
    problem = straight_problem(mpc=MPCParams(obstacle_constraint=mode))
    obs = [on_road_obstacle(problem, 40 + 20 * j) for j in range(n_obs)]
    problem = straight_problem(obs, mpc=MPCParams(obstacle_constraint=mode))
    algorithm = Algorithm1(problem)
    backend = CvxpyBackend(algorithm.layout, formulation=formulation)
    assert backend.problem.is_dpp()
    assert backend.problem.is_qp()
    backend.set_parameters(algorithm.data(0, start_state(problem), np.zeros(2)))
    with warnings.catch_warnings():  # CVXPY warns when its QP path finds the problem not DPP
        warnings.simplefilter("error")
        backend.problem.get_problem_data(cp.OSQP)
    assert backend.z.shape == (6, problem.mpc.horizon + 1) and backend.u.shape == (2, problem.mpc.horizon)
    assert (backend.s is not None) == (mode == "soft" and n_obs > 0)


def test_lean_form_canonicalises_to_the_hand_sized_qp():
    """The lean QP has exactly the decision variables z, u, s; the literal form adds helpers."""
    problem = straight_problem([Obstacle(30.0, 9.0, 1.0)])
    N = problem.mpc.horizon
    sizes = {}
    algorithm = Algorithm1(problem)
    for form in ("lean", "literal"):
        backend = CvxpyBackend(algorithm.layout, formulation=form)
        backend.set_parameters(algorithm.data(0, start_state(problem), np.zeros(2)))
        data, _, _ = backend.problem.get_problem_data(cp.OSQP)
        sizes[form] = data["P"].shape[0]
    assert sizes["lean"] == 6 * (N + 1) + 2 * N + N  # z, u, one slack per step
    assert sizes["literal"] > sizes["lean"]


@pytest.mark.parametrize("solver", ["osqp", "clarabel"])
def test_canonicalised_once_at_construction(monkeypatch, solver):
    """The chain is built in the constructor; no step canonicalises again."""
    problem = straight_problem([Obstacle(20.0, 6.0, 1.0)])
    calls = []
    original = cp.Problem._construct_chain

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "_construct_chain", counting)
    ctrl = LPVMPC(problem, solver=solver)
    assert len(calls) == 1
    param_prog = ctrl.backend.problem._cache.param_prog
    out = ctrl.step(0, start_state(problem), np.zeros(2))
    for k in range(1, 6):
        assert out.status == "optimal"
        out = ctrl.step(k, out.predicted_states[1], out.u)
    assert len(calls) == 1
    assert ctrl.backend.problem._cache.param_prog is param_prog


# ---------------------------------------------------------------------------- one QP
def test_solution_satisfies_problem_2_and_solvers_agree():
    """OSQP and Clarabel, lean and literal forms: one solution of the same QP data, to 1e-6."""
    problem = straight_problem()
    problem = straight_problem([on_road_obstacle(problem, 14)])  # enters the horizon after a few steps
    z, u = start_state(problem), np.zeros(2)
    osqp_ctrl = LPVMPC(problem)
    # (the literal form is compared through Clarabel: OSQP, first order, reaches only its
    # eps-level accuracy there when its polishing fails on the helper variables)
    layout = osqp_ctrl.algorithm.layout
    others = [(CvxpyBackend(layout, "clarabel"), 1e-6), (CvxpyBackend(layout, "clarabel", "literal"), 1e-6)]
    seen_active = False
    for k in range(10):
        out = osqp_ctrl.step(k, z, u)
        data = osqp_ctrl.last_qp
        assert out.status == "optimal"
        check_solution_feasible(osqp_ctrl, data, out.predicted_states, out.predicted_inputs)
        for other, tol in others:
            res = other.solve(data)
            assert res.status == "optimal"
            assert np.abs(data.to_world(res.states) - out.predicted_states).max() < tol
            assert np.abs(res.inputs - out.predicted_inputs).max() < tol
            assert abs(res.info["objective"] - out.info["objective"]) < tol * max(1.0, out.info["objective"])
        seen_active |= bool(data.obs_active.any())
        z, u = out.predicted_states[1], out.u
    assert seen_active


def test_objective_is_problem_2_cost():
    """The lean objective plus its constant equals (14a) evaluated on the solution."""
    problem = straight_problem()
    ctrl = LPVMPC(problem)
    out = ctrl.step(0, start_state(problem) + np.array([0, 0.5, 0, 0, 0, 0]), np.zeros(2))
    m, Z, U, R = problem.mpc, out.predicted_states, out.predicted_inputs, problem.window(0)
    cost = sum((Z[i] - R[i]) @ m.Q_matrix @ (Z[i] - R[i]) + U[i] @ m.R_matrix @ U[i] for i in range(m.horizon))
    cost += (Z[-1] - R[-1]) @ m.P_matrix @ (Z[-1] - R[-1])
    assert abs(out.info["objective"] - cost) < 1e-6 * max(1.0, cost)


# ---------------------------------------------------------------------------- Algorithm 1
def test_schedule_k0_frozen_then_shifted_from_plan():
    problem = straight_problem(mpc=MPCParams(schedule_relaxation=0.0))
    algo = Algorithm1(problem)
    N = problem.mpc.horizon
    z0 = np.array([0.0, 0.0, 11.0, 0.2, 0.29, 0.01])
    d0 = algo.data(0, z0, np.array([0.05, 0.0]))
    assert np.allclose(d0.schedule, np.tile([11.0, 0.2, 0.05, 0.29], (N, 1)))
    A, B = discrete_matrices(d0.schedule[0], problem.mpc.ts, method="euler")
    assert np.array_equal(d0.A[0], A) and np.array_equal(d0.B[3], B)
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.normal(size=(N + 1, 2)), rng.uniform(5, 15, N + 1), rng.normal(size=(N + 1, 3))])
    inputs = rng.normal(scale=0.1, size=(N, 2))
    algo.accept(states, inputs)
    d1 = algo.data(1, states[1], inputs[0])
    expected = np.column_stack([states[1:N + 1, 2], states[1:N + 1, 3],
                                np.append(inputs[1:, 0], inputs[-1, 0]), states[1:N + 1, 4]])
    assert np.allclose(d1.schedule, expected)


def test_schedule_relaxation_averages_previous_schedule():
    problem = straight_problem(mpc=MPCParams(schedule_relaxation=0.5))
    algo = Algorithm1(problem)
    N = problem.mpc.horizon
    z0 = start_state(problem)
    d0 = algo.data(0, z0, np.zeros(2))
    states = np.tile(z0, (N + 1, 1))
    states[:, 4] += np.linspace(0, 0.2, N + 1)
    inputs = np.full((N, 2), 0.1)
    algo.accept(states, inputs)
    d1 = algo.data(1, states[1], inputs[0])
    plan = schedule_from_plan(*shifted_plan(states, inputs), problem.mpc.vx_min)
    assert np.allclose(d1.schedule, 0.5 * d0.schedule + 0.5 * plan)  # d0 is constant, so its shift equals it
    with pytest.raises(ParameterError, match=r"schedule_relaxation: must be in \[0, 1\), got 1"):
        MPCParams(schedule_relaxation=1.0)


def test_road_rows_equal_road_halfspaces():
    from mpcbook.constraints import road_halfspaces

    problem = load_scenario("paper-obstacle").control_problem()
    algo = Algorithm1(problem)
    d = world_rows(algo.data(40, problem.reference[40], np.zeros(2)))
    ref = problem.window(40)
    for i in range(problem.mpc.horizon):
        G, h = road_halfspaces(ref[i + 1, 0], ref[i + 1, 1], ref[i + 1, 4], problem.width_right, problem.width_left)
        assert np.allclose(d.road_normal[i], G[0], atol=1e-15)
        assert np.isclose(d.road_upper[i], h[0], rtol=1e-15) and np.isclose(d.road_lower[i], -h[1], rtol=1e-15)


def test_scheduled_speed_is_clipped_to_vx_min():
    problem = straight_problem()
    vx_min = problem.mpc.vx_min
    assert initial_schedule(np.array([0, 0, 0.0, 0, 0, 0]), np.zeros(2), 4, vx_min)[:, 0].min() == vx_min
    states = np.zeros((9, 6))
    states[:, 2] = np.linspace(3.0, -1.0, 9)
    sched = schedule_from_plan(states, np.zeros((8, 2)), vx_min)
    assert sched[:, 0].min() == vx_min and np.all(np.isfinite(sched))


def test_obstacle_rows_activation_and_inactive_rows():
    problem = straight_problem()
    near = on_road_obstacle(problem, 6)  # reference points 5..7 inside the disc
    far = on_road_obstacle(problem, 100)  # far beyond the horizon
    problem = straight_problem([near, far])
    algo = Algorithm1(problem)
    d = world_rows(algo.data(0, start_state(problem), np.zeros(2)))
    ref = problem.window(0)
    inside = np.hypot(ref[1:, 0] - near.x, ref[1:, 1] - near.y) < near.radius
    assert np.array_equal(d.obs_active[0], inside) and inside.any()
    assert not d.obs_active[1].any()
    off = ~d.obs_active
    assert np.all(d.obs_a[off] == 0) and np.all(d.obs_b[off] == 0) and np.all(d.obs_c[off] == -1)
    # an active row excludes the (enlarged) disc and is met on the free side
    for i in np.flatnonzero(d.obs_active[0]):
        a, b, c = d.obs_a[0, i], d.obs_b[0, i], d.obs_c[0, i]
        assert abs(math.hypot(a, b) - 1) < 1e-12
        assert a * near.x + b * near.y - c < -near.radius + 1e-9
    # rule 2: a scheduled position next to the disc activates a row the reference alone would not
    N = problem.mpc.horizon
    plan = np.tile(start_state(problem), (N + 1, 1))
    plan[:, :2] = np.array([near.x, near.y]) + np.array([0.0, 2.0])
    algo.accept(plan, np.zeros((N, 2)))
    d2 = algo.data(1, plan[1], np.zeros(2))
    assert d2.obs_active[0].all()
    # the centred QP's rows are the world rows moved with the origin: every active row excludes the disc
    world = world_rows(d2)
    assert np.all(world.obs_a[0] * near.x + world.obs_b[0] * near.y - world.obs_c[0] < -near.radius + 1e-9)


def test_chord_margin_keeps_chords_out_of_the_disc():
    rng = np.random.default_rng(3)
    for _ in range(200):
        r, L = rng.uniform(0.3, 3.0), rng.uniform(0.0, 2.0)
        rp = r + chord_margin(r, L)
        a = rng.uniform(0, 2 * np.pi)
        p1 = rp * np.array([np.cos(a), np.sin(a)])
        # second point on the enlarged circle at chord length L
        phi = 2 * math.asin(min(1.0, L / (2 * rp)))
        p2 = rp * np.array([np.cos(a + phi), np.sin(a + phi)])
        t = np.linspace(0, 1, 201)[:, None]
        assert np.hypot(*(p1 + t * (p2 - p1)).T).min() >= r - 1e-12


def world_rows(qp):
    """A centred StageQP's road and obstacle rows moved back to world coordinates (a copy)."""
    from types import SimpleNamespace

    oX, oY = qp.origin
    shift = qp.road_normal @ qp.origin
    c = np.where(qp.obs_active, qp.obs_c + qp.obs_a * oX + qp.obs_b * oY, qp.obs_c)
    return SimpleNamespace(road_normal=qp.road_normal, road_upper=qp.road_upper + shift,
                           road_lower=qp.road_lower + shift, obs_a=qp.obs_a, obs_b=qp.obs_b, obs_c=c,
                           obs_active=qp.obs_active)


def _rows_step_by_step(alg, z_ref, schedule, scheduled_xy):
    """The activation rules and rows of eq. (8) written one step at a time (scheduling's notes)."""
    problem, mpc, N = alg.problem, alg.problem.mpc, alg.horizon
    n_obs = len(problem.obstacles)
    a, b, c = np.zeros((n_obs, N)), np.zeros((n_obs, N)), -np.ones((n_obs, N))
    active = np.zeros((n_obs, N), dtype=bool)
    speed = np.append(schedule[1:, 0], schedule[-1, 0])
    for j, (ob, side) in enumerate(zip(problem.obstacles, alg.sides, strict=True)):
        rows = []
        for i in range(1, N + 1):
            L = speed[i - 1] * mpc.ts
            margin = alg.margin + (chord_margin(ob.radius + alg.margin, L) if mpc.sampling_margin else 0.0)
            on = math.hypot(z_ref[i, 0] - ob.x, z_ref[i, 1] - ob.y) < ob.radius + alg.margin
            if scheduled_xy is not None:
                on = on or math.hypot(scheduled_xy[i, 0] - ob.x, scheduled_xy[i, 1] - ob.y) <= (
                    ob.radius + margin + mpc.activation_band + L)
            rows.append((i, margin, on))
        direction = alg.blocked[j]
        if direction is not None:
            if any(on for _, _, on in rows):
                for i, margin, _ in rows:
                    a[j, i - 1], b[j, i - 1] = -direction
                    c[j, i - 1] = -float(direction @ ob.center) + ob.radius + margin
                    active[j, i - 1] = True
            continue
        for i, margin, on in rows:
            if on:
                hs = tangent_halfspace(ob, z_ref[i, 0], z_ref[i, 1], z_ref[i, 4], side, margin)
                a[j, i - 1], b[j, i - 1], c[j, i - 1] = hs.a, hs.b, hs.c
                active[j, i - 1] = True
    return a, b, c, active


@pytest.mark.parametrize("name", ["paper-obstacle", "tests/scenarios/two-obstacles.toml",
                                  "tests/scenarios/blocked-road.toml"])
@pytest.mark.parametrize("sampling_margin", [True, False])
def test_obstacle_rows_equal_the_step_by_step_rules(name, sampling_margin):
    """The vectorised rows of Algorithm1.numbers equal the rules applied one step at a time."""
    sc = load_scenario(name)
    problem = sc.control_problem(sc.mpc.with_(sampling_margin=sampling_margin, path_margin=False))
    alg = Algorithm1(problem, compiled=False)
    rng = np.random.default_rng(7)
    N, seen = problem.mpc.horizon, 0
    for ob in problem.obstacles:
        k_obs = int(np.argmin(np.hypot(problem.reference[:, 0] - ob.x, problem.reference[:, 1] - ob.y)))
        for k in range(max(0, k_obs - 3 * N), k_obs + 2):
            z_ref = problem.window(k)
            schedule = np.column_stack([z_ref[:N, 2] + rng.normal(0, 1, N), z_ref[:N, 3], rng.normal(0, 0.1, N),
                                        z_ref[:N, 4]])
            schedule[:, 0] = np.maximum(schedule[:, 0], problem.mpc.vx_min)
            plan_xy = z_ref[:, :2] + rng.normal(0, 1.5, (N + 1, 2))  # a plan that lags, leads or swerves
            for xy in (None, plan_xy):
                # a plan carrying this schedule (and these positions), at the world origin so rows stay world rows
                plan = np.zeros((N + 1, 6))
                plan[:N, 2], plan[:N, 3], plan[:N, 4] = schedule[:, 0], schedule[:, 1], schedule[:, 3]
                plan[N, 2] = schedule[-1, 0]
                if xy is not None:
                    plan[:, :2] = xy
                inputs = np.column_stack([schedule[:, 2], np.zeros(N)])
                z0 = np.array([0.0, 0.0, schedule[0, 0], 0.0, 0.0, 0.0])
                n = alg.numbers(z0, np.zeros(2), z_ref, plan, inputs, np.zeros((N, 4)), 0.0, False, xy is not None,
                                k * problem.mpc.ts, alg.scene)
                qp = alg.stage_qp(n)
                got = (qp.obs_a, qp.obs_b, qp.obs_c, qp.obs_active)
                want = _rows_step_by_step(alg, z_ref, schedule, xy)
                assert np.array_equal(got[3], want[3])
                for g, w in zip(got[:3], want[:3], strict=True):
                    np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * (1 + np.abs(w)).max())
                seen += int(want[3].sum())
    assert seen > 0  # the windows did reach the obstacles


# ---------------------------------------------------------------------------- failures
def test_infeasible_qp_falls_back_within_limits():
    problem = straight_problem(mpc=MPCParams(obstacle_constraint="hard"))
    ctrl = LPVMPC(problem)
    z = start_state(problem)
    z[:2] += 10.0 * np.array([-math.sin(z[4]), math.cos(z[4])])  # 10 m off a 3 m wide left side
    u_prev = np.array([0.1, 1.0])
    out = ctrl.step(0, z, u_prev)
    assert out.status == "infeasible" and out.info["fallback"]
    assert "solver_status" in out.info
    m = problem.mpc
    assert np.all(out.u >= m.input_lower) and np.all(out.u <= m.input_upper)
    assert np.all(np.abs(out.u - u_prev) <= m.input_rate + 1e-12)
    assert out.u[0] == pytest.approx(0.1) and out.u[1] == pytest.approx(1.0 - m.da_max)  # keep steering, brake
    assert out.predicted_states.shape == (m.horizon + 1, 6) and np.all(np.isfinite(out.predicted_states))


def test_solver_exception_and_bad_state_are_recorded(monkeypatch):
    problem = straight_problem()
    ctrl = LPVMPC(problem)
    z = start_state(problem)
    first = ctrl.step(0, z, np.zeros(2))
    assert first.status == "optimal"

    def boom(*args, **kwargs):
        raise cp.SolverError("injected failure")

    # OSQP fails alone: the same data is re-solved by the Clarabel backup
    monkeypatch.setattr(ctrl.backend.problem, "solve", boom)
    rescued = ctrl.step(1, first.predicted_states[1], first.u)
    assert rescued.status == "optimal" and rescued.info["backup_solver"] == "cvxpy-clarabel"
    qp = ctrl.last_qp
    reference = CvxpyBackend(ctrl.algorithm.layout, "clarabel").solve(qp)
    assert np.abs(rescued.predicted_states - qp.to_world(reference.states)).max() < 1e-9
    ctrl.algorithm.accept(first.predicted_states, first.predicted_inputs)  # as if step 1 had not happened
    # every solver fails: recorded, fallback input
    monkeypatch.setattr(cp.Problem, "solve", boom)
    out = ctrl.step(1, first.predicted_states[1], first.u)
    assert out.status == "solver_error" and "injected" in out.info["error"]
    assert np.allclose(out.u, np.clip(first.predicted_inputs[1], first.u - problem.mpc.input_rate,
                                      first.u + problem.mpc.input_rate))
    monkeypatch.undo()
    bad = ctrl.step(2, np.full(6, np.nan), out.u)
    assert bad.status == "fallback" and np.all(np.isfinite(bad.u))
    again = ctrl.step(3, first.predicted_states[1], bad.u)  # and it recovers
    assert again.status == "optimal"


def test_bad_options_name_the_field():
    problem = straight_problem()
    with pytest.raises(ValueError, match="solver: must be one of 'osqp', 'clarabel', 'osqp-sparse'"):
        LPVMPC(problem, solver="gurobi")
    with pytest.raises(ValueError) as err:
        CvxpyBackend(Algorithm1(problem).layout, formulation="pretty")
    assert str(err.value) == "formulation: must be one of 'lean', 'literal', got 'pretty'"
    with pytest.raises(ValueError) as err:
        CvxpyBackend(Algorithm1(problem).layout, solver="osqp-sparse")  # a backend of its own, not a CVXPY solver
    assert str(err.value) == "solver: must be one of 'osqp', 'clarabel', got 'osqp-sparse'"
    with pytest.raises(ParameterError, match="obstacle_constraint: must be one of 'soft', 'hard', got 'firm'"):
        MPCParams(obstacle_constraint="firm")
    with pytest.raises(ParameterError, match="activation_band: must be >= 0, got -1"):
        problem.mpc.with_(activation_band=-1.0)
    with pytest.raises(ParameterError, match="initial_schedule: must be one of 'frozen', 'reference'"):
        MPCParams(initial_schedule="zero")


# ---------------------------------------------------------------------------- closed loops
def _run(name, solver="osqp", **mpc_changes):
    sc = load_scenario(name)
    mpc = sc.mpc.with_(**mpc_changes) if mpc_changes else sc.mpc
    problem = sc.control_problem(mpc)
    return problem, run_closed_loop(problem, make_controller("lpvmpc", problem, solver=solver), sc.initial_state,
                                    sc.steps, scenario=sc.name)


@pytest.fixture(scope="module")
def obstacle_runs():
    return {solver: _run("paper-obstacle", solver) for solver in ("osqp", "clarabel")}


@pytest.mark.slow
def test_paper_rt_tracks_without_failures():
    problem, res = _run("paper-rt")
    s = res.summary
    assert s["failures"] == 0 and s["status_counts"] == {"optimal": res.summary["steps"]}
    assert s["max_road_violation_m"] == 0.0 and s["max_road_violation_path_m"] == 0.0
    assert s["rms_position_error_m"] <= 0.12  # measured 0.118 m
    ref = res.reference
    lat = lateral_error(res.states[:, 0], res.states[:, 1], ref[:, 0], ref[:, 1], ref[:, 4])
    assert np.sqrt(np.mean(lat**2)) <= 0.1  # most of the error is a longitudinal lag while the road speeds up


@pytest.mark.slow
def test_paper_obstacle_overtakes_on_the_wide_side(obstacle_runs):
    problem, res = obstacle_runs["osqp"]
    s = res.summary
    assert s["failures"] == 0
    assert s["min_clearance_m"] >= 0.0 and not s["collision"]  # along the continuous path
    assert s["max_road_violation_m"] <= 1e-3 and s["max_road_violation_path_m"] <= 1e-3
    ob = problem.obstacles[0]
    k = int(np.argmin(obstacle_clearance(res.states[:, 0], res.states[:, 1], ob)))
    ref = problem.reference
    j = int(np.argmin(np.hypot(ref[:, 0] - ob.x, ref[:, 1] - ob.y)))
    e_car = lateral_error(res.states[k, 0], res.states[k, 1], ref[j, 0], ref[j, 1], ref[j, 4])
    e_obs = lateral_error(ob.x, ob.y, ref[j, 0], ref[j, 1], ref[j, 4])
    assert e_car > e_obs + ob.radius - 1e-9  # passes left of the disc: the 4 m side


@pytest.mark.slow
def test_paper_obstacle_steering_does_not_chatter(obstacle_runs):
    problem, res = obstacle_runs["osqp"]
    m, U = problem.mpc, res.inputs
    st = res.summary["steering"]
    assert st["delta_limit_steps"] == 0 and st["peak_abs_delta_rad"] <= 0.6 * m.delta_max
    assert longest_swing(U[:, 0]) <= 2  # measured: 2 (one overshoot on entering the manoeuvre)
    assert max(info["max_slack"] for info in res.infos) <= 1e-6  # the exact penalty keeps s = 0
    # the same scenario with Algorithm 1 as written (no schedule relaxation) does chatter
    paper = with_mpc(problem, schedule_relaxation=0.0, reference_retry=False)
    chatter = run_closed_loop(paper, LPVMPC(paper), res.states[0], 90)
    assert longest_swing(chatter.inputs[:, 0]) >= 4
    assert max(info["max_slack"] for info in chatter.infos) > 0.1


def longest_swing(delta, jump=0.1):
    """Longest run of consecutive steering steps larger than ``jump`` rad with alternating signs."""
    dd = np.diff(delta)
    best = run = 0
    for i, d in enumerate(dd):
        if abs(d) > jump and (run == 0 or np.sign(d) != np.sign(dd[i - 1])):
            run += 1
        else:
            run = 1 if abs(d) > jump else 0
        best = max(best, run)
    return best


@pytest.mark.slow
def test_clarabel_gives_the_same_trajectory(obstacle_runs):
    _, a = obstacle_runs["osqp"]
    _, b = obstacle_runs["clarabel"]
    assert b.summary["failures"] == 0
    assert np.hypot(*(a.states[:, :2] - b.states[:, :2]).T).max() <= 1e-6  # measured 2e-9 m


@pytest.mark.slow
def test_hard_tangent_as_written_fails_and_the_fallback_handles_it():
    """The paper as written (hard eq. 8, Algorithm 1 without relaxation) goes infeasible here."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(obstacle_constraint="hard"))
    paper = with_mpc(problem, schedule_relaxation=0.0, reference_retry=False)
    res = run_closed_loop(paper, LPVMPC(paper), sc.initial_state, 90)
    assert "infeasible" in res.status
    assert len(res.status) >= 80  # ran on without a crash (the plant may stop once the car leaves the road)
    m = problem.mpc
    U = res.inputs
    assert np.all(U >= m.input_lower - 1e-12) and np.all(U <= m.input_upper + 1e-12)
    assert np.all(np.abs(np.diff(U, axis=0)) <= m.input_rate + 1e-9)
    assert res.summary["collision"]  # measured: the car cuts the disc by about 0.38 m
    # with the default relaxation the same hard constraint stays feasible and clear
    ctrl = LPVMPC(problem)
    ok = run_closed_loop(problem, ctrl, sc.initial_state, sc.steps)
    assert ok.summary["failures"] == 0 and ok.summary["min_clearance_m"] >= 0.0


@pytest.mark.slow
def test_long_horizon_retry_on_reference_schedule():
    """N = 32 on the paper's road: plans' far headings wander and the QP goes infeasible; the retry fixes it."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(horizon=32))
    no_retry = with_mpc(problem, reference_retry=False)
    without = run_closed_loop(no_retry, LPVMPC(no_retry), sc.initial_state, 70)
    with_retry = run_closed_loop(problem, LPVMPC(problem), sc.initial_state, 70)
    assert without.status.count("infeasible") >= 10  # measured: infeasible from k = 41 on
    assert with_retry.summary["failures"] == 0
    assert any(info["recovered"] for info in with_retry.infos)


def test_initial_schedule_from_reference():
    problem = load_scenario("paper-obstacle").control_problem()
    z0 = problem.reference[0].copy()
    frozen = Algorithm1(problem).data(0, z0, np.zeros(2))
    from_ref = Algorithm1(with_mpc(problem, initial_schedule="reference")).data(0, z0, np.zeros(2))
    assert np.allclose(frozen.schedule, frozen.schedule[0])  # Algorithm 1, line 1
    assert np.allclose(from_ref.schedule[1:, 3], problem.reference[1:problem.mpc.horizon, 4])
    assert np.allclose(from_ref.schedule[0], [z0[2], z0[3], 0.0, z0[4]])



def test_blocked_road_uses_the_rear_tangent():
    """A disc wider than the road: 'stay behind it' on every step, so the QP brakes instead of swerving."""
    problem = straight_problem(width_right=1.0, width_left=1.0)
    blocker = on_road_obstacle(problem, 11, radius=2.5)  # reference point 8 (the horizon's end) inside
    problem = straight_problem([blocker], width_right=1.0, width_left=1.0)
    algo = Algorithm1(problem)
    assert algo.blocked[0] is not None and algo.sides == (1,)
    d = world_rows(algo.data(0, start_state(problem), np.zeros(2)))
    assert d.obs_active[0].all()
    t = algo.blocked[0]
    assert np.allclose(d.obs_a[0], -t[0]) and np.allclose(d.obs_b[0], -t[1])
    # every point of the half-space is behind the disc
    assert np.all(-t @ blocker.center - d.obs_c[0] <= -blocker.radius + 1e-12)
    ctrl = LPVMPC(problem)
    z, u = start_state(problem), np.zeros(2)
    for k in range(4):  # brakes straight, as hard as the rate limit allows, down to Table II's a_min
        out = ctrl.step(k, z, u)
        assert out.status == "optimal" and abs(out.u[0]) < 0.02
        assert out.u[1] == pytest.approx(max(problem.mpc.a_min, -(k + 1) * problem.mpc.da_max), abs=1e-6)
        z, u = out.predicted_states[1], out.u
    # (this car cannot stop within its 0.4 s horizon: later, the least violation of the soft rear tangent
    # also steers, since turning shortens the progress along the road; a reference that brakes in time,
    # brake_for_blockage, is what stops it: tests/scenarios/blocked-road.toml in the robustness suite)
    # (the closed loop on tests/scenarios/blocked-road.toml: tests/test_robustness_suite.py)
