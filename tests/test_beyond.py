"""LPVMPC beyond the paper: embeddings in the QP, iterated scheduling (SQP), the scheduling trust region."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest

from mpcbook.comparison import solve_problem1_with_rows
from mpcbook.constraints import Obstacle
from mpcbook.controllers import make_controller
from mpcbook.controllers.algorithm1 import Algorithm1, rollout
from mpcbook.controllers.base import ControlProblem
from mpcbook.controllers.lpvmpc import LPVMPC
from mpcbook.model import dynamics, euler_step
from mpcbook.params import MPCParams, ParameterError, VehicleParams
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import ScenarioError, load_scenario, parse_scenario
from mpcbook.simulate import run_closed_loop

TOL = 1e-4


def bend_problem(mpc: MPCParams, obstacle: bool = True) -> tuple[ControlProblem, np.ndarray]:
    """A road turning left through 60 degrees, heading north-east, obstacle on the reference."""
    s = np.arange(0.0, 90.0, 12.0 * 0.05)
    heading = 0.9 + 0.6 * np.clip(s / 60.0, 0.0, 1.0)
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * np.diff(s))])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * np.diff(s))])
    ref = kinematic_reference(x, y, mpc.ts)
    obstacles = (Obstacle(float(x[40]), float(y[40]), 1.0),) if obstacle else ()
    problem = ControlProblem(reference=ref, width_right=1.5, width_left=4.0, obstacles=obstacles, mpc=mpc)
    z0 = np.array([ref[0, 0], ref[0, 1], ref[0, 2], 0.0, ref[0, 4], 0.0])
    return problem, z0


def drive_to(controller, problem, z0, k_end):
    """Run the closed loop up to sample ``k_end`` and return the last state and input."""
    res = run_closed_loop(problem, controller, z0, k_end)
    return res.states[-1], res.inputs[-1]


def with_mpc(problem, **changes):
    return ControlProblem(**{**problem.__dict__, "mpc": problem.mpc.with_(**changes)})


@pytest.mark.parametrize("embedding", ["paper", "secant", "ltv"])
@pytest.mark.parametrize("trust", [0.0, 0.1])
@pytest.mark.parametrize("mode", ["soft", "hard"])
def test_variant_problem_is_dpp(embedding, trust, mode):
    mpc = MPCParams(embedding=embedding, trust_region=trust, trust_region_mode=mode, obstacle_constraint=mode)
    ctrl = LPVMPC(bend_problem(mpc)[0])
    assert ctrl.backend.problem.is_dpp()
    assert ("scheduling trust region" in ctrl.backend.constraint_groups) == (trust > 0)


@pytest.mark.parametrize("embedding", ["sinc", "secant", "ltv"])
def test_plan_satisfies_the_affine_model_and_every_line_of_problem_2(embedding):
    mpc = MPCParams(embedding=embedding, obstacle_constraint="hard")
    problem, z0 = bend_problem(mpc)
    ctrl = LPVMPC(problem)
    z, u_prev = drive_to(ctrl, problem, z0, 30)
    step = ctrl.step(30, z, u_prev)
    assert step.status == "optimal"
    data, Z, U = ctrl.last_qp, np.array(step.predicted_states), step.predicted_inputs
    Z[:, :2] -= data.origin  # the QP's (centred) frame
    z = z - np.concatenate([data.origin, np.zeros(4)])
    assert np.max(np.abs(data.c)) > 1e-3 or embedding == "sinc"  # the affine term is used
    for i in range(mpc.horizon):  # (14b')
        assert np.abs(Z[i + 1] - data.A[i] @ Z[i] - data.B[i] @ U[i] - data.c[i]).max() < TOL
    assert np.abs(Z[0] - z).max() < TOL  # (14c)
    lat = np.sum(data.road_normal * Z[1:, :2], axis=1)  # eq. (6)
    assert np.all(lat <= data.road_upper + TOL) and np.all(lat >= data.road_lower - TOL)
    rows = data.obs_a * Z[1:, 0] + data.obs_b * Z[1:, 1] - data.obs_c  # eq. (8), hard
    assert np.all(rows >= -TOL)
    assert np.all(np.abs(np.diff(np.vstack([u_prev, U]), axis=0)) <= mpc.input_rate + TOL)


def _iterate(embedding, iterations=30, source="plan"):
    mpc = MPCParams(embedding=embedding, scheduling_iterations=iterations, scheduling_tolerance=1e-7,
                    obstacle_constraint="hard", schedule_source=source)
    problem, z0 = bend_problem(mpc)
    warm_mpc = mpc.with_(scheduling_iterations=1, embedding="ltv")  # the same start for every embedding
    warm = LPVMPC(ControlProblem(**{**problem.__dict__, "mpc": warm_mpc}))
    z, u_prev = drive_to(warm, problem, z0, 32)  # up to the obstacle, then one iterated step
    ctrl = LPVMPC(problem)
    ctrl.algorithm.plan_states = warm.algorithm.plan_states
    ctrl.algorithm.plan_inputs = warm.algorithm.plan_inputs
    ctrl.algorithm.used_schedule = warm.algorithm.used_schedule
    step = ctrl.step(32, z, u_prev)
    return ctrl, step, z, u_prev


@pytest.mark.parametrize("embedding, source", [("secant", "plan"), ("ltv", "plan"), ("ltv", "rollout")])
def test_iterated_scheduling_converges_to_a_plan_of_the_nonlinear_model(embedding, source):
    ctrl, step, z, _ = _iterate(embedding, source=source)
    info = step.info
    assert step.status == "optimal" and info["scheduling_converged"]
    assert 1 < info["scheduling_iterations"] < 30
    assert info["scheduling_change"] <= 1e-7
    Z, U = step.predicted_states, step.predicted_inputs
    defect = max(np.abs(Z[i + 1] - euler_step(Z[i], U[i], 0.05)).max() for i in range(8))
    assert defect < 1e-5  # eq. (11b) holds: the fixed point is a plan of Problem 1's model
    assert np.abs(rollout(z, U, ctrl.problem) - Z).max() < 1e-5


def test_converged_ltv_iteration_is_the_sqp_solution_of_problem_1_and_exact_embedding_is_not_optimal():
    ltv, step_ltv, z, u_prev = _iterate("ltv")
    qp = ltv.last_qp
    guess = (step_ltv.predicted_states - np.concatenate([qp.origin, np.zeros(4)]), step_ltv.predicted_inputs)
    Z_nlp, U_nlp, J_nlp = solve_problem1_with_rows(ltv.problem, qp, guess)
    # the SQP (Gauss-Newton) fixed point is the NLP's KKT point
    assert np.abs(step_ltv.predicted_inputs - U_nlp).max() < 1e-4
    assert np.abs(qp.to_world(Z_nlp) - step_ltv.predicted_states).max() < 1e-4
    sec, step_sec, z2, _ = _iterate("secant")
    assert np.array_equal(z, z2)
    J_ltv = step_ltv.info["objective"]
    J_sec = step_sec.info["objective"]
    assert abs(J_ltv - J_nlp) < 1e-4 * max(1.0, J_nlp)
    # the exact embedding's fixed point satisfies the dynamics but misses the gradient of A(p): worse cost
    assert J_sec > J_ltv + 1e-6


def test_trust_region_hard_bounds_the_move_from_the_schedule():
    r_angle, r_speed = 0.02, 0.1
    mpc = MPCParams(embedding="secant", trust_region=r_angle, trust_region_speed=r_speed,
                    trust_region_mode="hard", obstacle_constraint="soft")
    problem, z0 = bend_problem(mpc)
    ctrl = LPVMPC(problem)
    res = run_closed_loop(problem, ctrl, z0, 40)
    assert res.summary["steps"] == 40  # never a crash: a failed step is recorded and falls back
    assert res.status.count("optimal") >= 30
    step = ctrl.step(40, res.states[-1], res.inputs[-1])
    assert step.status == "optimal"
    centre, centre_delta = ctrl.last_qp.trust_states, ctrl.last_qp.trust_inputs  # the schedule: (vx, vy, psi)
    Z, U = step.predicted_states, step.predicted_inputs
    assert np.all(np.abs(Z[1:8, 2:4] - centre[1:8, 0:2]) <= r_speed + TOL)
    assert np.all(np.abs(Z[1:8, 4] - centre[1:8, 2]) <= r_angle + TOL)
    assert np.all(np.abs(U[:, 0] - centre_delta) <= r_angle + TOL)
    # and the box binds somewhere: without it the plan moves further from the schedule
    assert max(np.abs(Z[1:8, 4] - centre[1:8, 2]).max(), np.abs(U[:, 0] - centre_delta).max()) > 0.5 * r_angle


def test_soft_trust_region_reports_its_slack_and_tightens_the_plan():
    base = MPCParams(embedding="secant", obstacle_constraint="soft")
    problem, z0 = bend_problem(base)
    free = LPVMPC(problem)
    z, u_prev = drive_to(free, problem, z0, 30)
    plain = LPVMPC(problem)
    tight = LPVMPC(ControlProblem(**{**problem.__dict__, "mpc": base.with_(trust_region=1e-3)}))
    for c in (plain, tight):
        c.algorithm.plan_states = free.algorithm.plan_states
        c.algorithm.plan_inputs = free.algorithm.plan_inputs
        c.algorithm.used_schedule = free.algorithm.used_schedule
    a, b = plain.step(30, z, u_prev), tight.step(30, z, u_prev)
    assert b.info["trust_region_violation"] >= 0.0 and "trust_region_violation" not in a.info
    move = lambda ctrl, s: np.abs(s.predicted_inputs[:, 0] - ctrl.last_qp.trust_inputs).max()  # noqa: E731
    assert move(tight, b) <= move(plain, a) + 1e-9


@pytest.mark.parametrize("field, value, match", [
    ("embedding", "tangent", "embedding: must be one of"),
    ("scheduling_iterations", 0, "scheduling_iterations: must be an integer >= 1"),
    ("scheduling_tolerance", 0.0, "scheduling_tolerance"),
    ("schedule_source", "guess", "schedule_source"),
    ("trust_region", -0.1, "trust_region: must be"),
    ("trust_region_speed", 0.0, "trust_region_speed"),
    ("trust_region_mode", "medium", "trust_region_mode"),
    ("trust_region_weight", math.inf, "trust_region_weight"),
])
def test_bad_options_name_the_field(field, value, match):
    with pytest.raises(ParameterError, match=match):
        MPCParams().with_(**{field: value, "embedding": "secant" if field != "embedding" else value})


def _scenario(controller: str) -> str:
    return f"""
name = "t"
[road]
x = [{", ".join(f"{v:.4f}" for v in np.linspace(0, 40, 60))}]
y = [{", ".join("0.0" for _ in range(60))}]
width_right = 1.0
width_left = 2.0
[initial]
state = [0.0, 0.0, 12.0, 0.0, 0.0, 0.0]
[controller]
{controller}
"""


def test_scenario_selects_the_options_and_rejects_bad_values():
    import tomllib

    keys = ('embedding = "ltv"\nscheduling_iterations = 3\ntrust_region = 0.05\npath_margin = true\n'
            'trust_region_mode = "hard"\nschedule_source = "rollout"')
    sc = parse_scenario(tomllib.loads(_scenario(keys)), "t.toml")
    assert (sc.mpc.embedding, sc.mpc.scheduling_iterations, sc.mpc.trust_region) == ("ltv", 3, 0.05)
    assert sc.mpc.path_margin is True
    assert sc.mpc.trust_region_mode == "hard" and sc.mpc.schedule_source == "rollout"
    assert type(make_controller("lpvmpc", sc.control_problem())) is LPVMPC
    for text, field in (('embedding = "exact"', "controller.embedding"),
                        ("scheduling_iterations = 2.5", "controller.scheduling_iterations"),
                        ("trust_region = -1.0", "controller.trust_region")):
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            parse_scenario(tomllib.loads(_scenario(text)), "t.toml")


def test_a_failed_qp_inside_the_iteration_keeps_the_last_good_plan(monkeypatch):
    mpc = MPCParams(embedding="ltv", scheduling_iterations=3, scheduling_tolerance=1e-9)
    problem, z0 = bend_problem(mpc, obstacle=False)
    ctrl = LPVMPC(problem)
    calls = {"n": 0}
    original = ctrl.backend.solve

    def flaky(qp):
        calls["n"] += 1
        if calls["n"] == 2:
            raise cp.SolverError("simulated failure")
        return original(qp)

    monkeypatch.setattr(ctrl.backend, "solve", flaky)
    step = ctrl.step(0, z0, np.zeros(2))
    assert calls["n"] == 2
    assert step.status == "optimal" and step.info["scheduling_iterations"] == 2
    assert step.info["scheduling_failed_iteration"] == 2 and not step.info["scheduling_converged"]


@pytest.mark.slow
@pytest.mark.parametrize("path_margin", [False, True])
def test_paper_obstacle_hard_secant_is_feasible_clears_and_costs_within_5_percent_of_nmpc(path_margin):
    from mpcbook.comparison import closed_loop_cost

    sc = load_scenario("paper-obstacle")
    hard = sc.mpc.with_(obstacle_constraint="hard", embedding="secant", path_margin=path_margin)
    problem = sc.control_problem(hard)
    res = run_closed_loop(problem, make_controller("lpvmpc", problem), sc.initial_state, sc.steps)
    nmpc_problem = sc.control_problem()
    ref = run_closed_loop(nmpc_problem, make_controller("nmpc", nmpc_problem), sc.initial_state, sc.steps)
    assert res.summary["failures"] == 0 and set(res.status) == {"optimal"}
    assert res.summary["min_clearance_m"] >= 0.0 and res.summary["max_road_violation_m"] <= 1e-3
    assert closed_loop_cost(res, hard) <= 1.05 * closed_loop_cost(ref, sc.mpc)  # at most 5 % dearer than soft
    assert res.summary["steering"]["peak_abs_delta_rad"] < sc.mpc.delta_max  # no chattering to the limit


@pytest.mark.parametrize("discretization, factor", [("euler", 0.5), ("zoh", 0.125)])
def test_path_margin_moves_active_rows_out_by_the_in_sample_deviation(discretization, factor):
    """The path's deviation from the chord within a sample: ``ts^2 / 2`` times the planar acceleration
    after an Euler step, ``ts^2 / 8`` after the exact (zero-order hold) one (the module notes), for a car
    other than Table I's."""
    mpc = MPCParams(embedding="secant", obstacle_constraint="hard", discretization=discretization)
    problem, z0 = bend_problem(mpc)
    car = VehicleParams(m=1500.0, C_af=120_000.0, l_f=1.3)
    problem = ControlProblem(**{**problem.__dict__, "vehicle": car})
    ctrl = LPVMPC(problem)
    z, u_prev = drive_to(ctrl, problem, z0, 30)
    algs = [Algorithm1(with_mpc(problem, path_margin=margin)) for margin in (True, False)]
    for alg in algs:  # the same previous plan, so the same schedule and rows
        alg.plan_states, alg.plan_inputs = ctrl.algorithm.plan_states, ctrl.algorithm.plan_inputs
        alg.used_schedule = ctrl.algorithm.used_schedule
    moved, data = (alg.data(30, z, u_prev) for alg in algs)  # with and without the margin
    assert data.obs_active.any()
    N = mpc.horizon
    states, inputs = np.array(algs[1].plan_states), np.array(algs[1].plan_inputs)  # the schedule's trajectory
    states[:N, 2:5] = data.schedule[:, [0, 1, 3]]
    inputs[:, 0] = data.schedule[:, 2]
    shift = (moved.obs_c - data.obs_c) / np.hypot(data.obs_a, data.obs_b).clip(1e-12)
    assert np.all(shift[~data.obs_active] == 0.0)
    z1 = data.A[0] @ data.z0 + data.B[0] @ inputs[0] + data.c[0]  # step 1: fixed by the measurement
    row_1 = moved.obs_a[:, 0] * z1[0] + moved.obs_b[:, 0] * z1[1] - moved.obs_c[:, 0]
    assert np.all(row_1[data.obs_active[:, 0]] >= -1e-12)
    for i in np.flatnonzero(data.obs_active[0, 1:]) + 1:  # step i + 1: intervals i and i + 1
        devs = []
        for k in (i, i + 1):
            if k < mpc.horizon:
                f = dynamics(states[k], inputs[k], car)
                devs.append(factor * mpc.ts**2 * math.hypot(inputs[k, 1], f[3] + states[k, 5] * states[k, 2]))
        assert shift[0, i] == pytest.approx(max(devs), rel=1e-12)
    assert 1e-4 < shift[data.obs_active].max() < 0.05  # millimetres to centimetres, as the note says


@pytest.mark.slow
def test_path_margin_keeps_the_continuous_path_off_the_disc_on_the_bend():
    sc = load_scenario(str(__import__("pathlib").Path(__file__).parent / "scenarios" / "bend-obstacle.toml"))
    mpc = sc.mpc.with_(obstacle_constraint="hard", embedding="secant", path_margin=True)
    problem = sc.control_problem(mpc)
    res = run_closed_loop(problem, make_controller("lpvmpc", problem), sc.initial_state, sc.steps)
    assert res.summary["failures"] == 0 and res.summary["min_clearance_m"] >= 0.0
    assert res.summary["max_road_violation_m"] <= 1e-3


def test_closed_loop_cost_by_hand_and_bad_shapes():
    from types import SimpleNamespace

    from mpcbook.comparison import closed_loop_cost

    mpc = MPCParams(Q=(1, 2, 0, 0, 0, 0), R=(3, 0.5), P=(10, 0, 0, 0, 0, 0))
    states = np.zeros((3, 6))
    states[:, 0] = [1.0, 2.0, 3.0]
    states[1, 1] = 1.0
    inputs = np.array([[1.0, 5.0], [2.0, 0.0]])
    run = SimpleNamespace(states=states, inputs=inputs, reference=np.zeros((3, 6)))
    # k = 0: 1*1 + 3*1 + 0.5*25; k = 1: 1*4 + 2*1 + 3*4; terminal: 10*9
    assert closed_loop_cost(run, mpc) == pytest.approx(16.5 + 18.0 + 90.0, rel=1e-15)
    with pytest.raises(ValueError, match="K \\+ 1 states"):
        closed_loop_cost(SimpleNamespace(states=states, inputs=np.zeros((3, 2)), reference=states), mpc)


def test_compare_rows_and_ratios_on_a_short_run():
    from mpcbook.comparison import Variant, compare, markdown_table

    sc = load_scenario("paper-obstacle")
    variants = [Variant("NMPC", "nmpc"), Variant("secant", "lpvmpc", {"embedding": "secant"})]
    rows = compare(sc, variants, steps=20)
    assert [r["label"] for r in rows] == ["NMPC", "secant"]
    assert rows[0]["cost_ratio"] == 1.0 and rows[0]["time_ratio"] == 1.0
    assert rows[1]["cost_ratio"] == pytest.approx(rows[1]["cost"] / rows[0]["cost"])
    assert rows[1]["steps"] == 20 and rows[1]["median_readable_ms"] > 0
    table = markdown_table(rows).splitlines()
    assert len(table) == 4 and table[0].startswith("| label |") and "| secant |" in table[3]
