"""Moving obstacles: the Obstacle API, where the car meets them, clearances along the continuous
path against the moving centre, the scenario keys, plots, and the NMPC on the moving scenarios."""

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.patches import Circle
from scipy.integrate import solve_ivp

from mpcbook.blockage import find_blockages, plan_stop
from mpcbook.constraints import (
    Obstacle,
    free_side,
    meeting_point,
    obstacle_clearance,
    side_gaps,
    tangent_halfspace,
    tangent_halfspaces,
)
from mpcbook.controllers import make_controller
from mpcbook.controllers.base import ControlProblem
from mpcbook.controllers.nmpc import NMPC, obstacle_parameters
from mpcbook.metrics import dense_path, dense_times, path_clearance
from mpcbook.model import dynamics
from mpcbook.params import MPCParams
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import ScenarioError, load_scenario, parse_scenario
from mpcbook.simulate import run_closed_loop

MOVING = Path(__file__).parent / "scenarios"
TS = 0.05


def _straight_ref(n=200, speed=10.0):
    s = speed * TS * np.arange(n)
    return kinematic_reference(s, np.zeros(n), TS)


# ---------------------------------------------------------------- the Obstacle API
def test_center_at_and_the_horizon_centres():
    ob = Obstacle(3.0, -1.0, 0.5, vx=2.0, vy=-0.5)
    assert ob.moving and not Obstacle(3.0, -1.0, 0.5).moving
    np.testing.assert_array_equal(ob.center_at(0.0), [3.0, -1.0])
    np.testing.assert_allclose(ob.center_at(2.0), [7.0, -2.0], rtol=0, atol=1e-15)
    t = np.array([0.0, 0.5, 4.0])
    assert ob.center_at(t).shape == (3, 2)
    np.testing.assert_allclose(ob.center_at(t), np.column_stack([3.0 + 2.0 * t, -1.0 - 0.5 * t]), atol=1e-15)
    C = ob.centers_over_horizon(k=7, horizon=8, ts=TS)
    assert C.shape == (9, 2)
    for i in range(9):  # row i is the centre at t = (k + i) ts
        np.testing.assert_allclose(C[i], [3.0 + 2.0 * (7 + i) * TS, -1.0 - 0.5 * (7 + i) * TS], atol=1e-14)
    static = Obstacle(3.0, -1.0, 0.5).centers_over_horizon(12, 8, TS)
    assert np.array_equal(static, np.tile([3.0, -1.0], (9, 1)))  # exactly the centre at every step


def test_obstacle_json_round_trip_and_older_results():
    ob = Obstacle(1.5, 2.5, 0.8, vx=-3.0, vy=0.25)
    d = ob.to_dict()
    assert d == {"x": 1.5, "y": 2.5, "radius": 0.8, "vx": -3.0, "vy": 0.25}
    assert Obstacle.from_dict(json.loads(json.dumps(d))) == ob
    assert Obstacle.from_dict({"x": 1.0, "y": 2.0, "radius": 0.5}) == Obstacle(1.0, 2.0, 0.5)  # no vx, vy: static


def test_obstacle_clearance_against_the_centre_at_each_time():
    ob = Obstacle(10.0, 0.0, 1.0, vx=-2.0)
    t = np.array([0.0, 1.0, 2.0])
    X, Y = np.array([0.0, 6.0, 6.0]), np.array([0.0, 2.0, 0.0])
    # centres (10, 0), (8, 0), (6, 0): distances 10, hypot(2, 2), 0
    np.testing.assert_allclose(obstacle_clearance(X, Y, ob, t=t), [9.0, math.hypot(2, 2) - 1.0, -1.0], atol=1e-14)
    with pytest.raises(ValueError, match="time"):
        obstacle_clearance(X, Y, ob)


def test_tangent_rows_at_per_step_centres_equal_the_scalar_construction():
    rng = np.random.default_rng(3)
    ob = Obstacle(20.0, 0.5, 1.2, vx=4.0, vy=0.3)
    C = ob.centers_over_horizon(30, 8, TS)
    X, Y = C[:, 0] + rng.uniform(-2, 2, 9), C[:, 1] + rng.uniform(-1, 1, 9)
    psi = rng.uniform(-0.2, 0.2, 9)
    a, b, c = tangent_halfspaces(ob, X, Y, psi, 1, 0.1, centers=C)
    for i in range(9):
        hs = tangent_halfspace(Obstacle(C[i, 0], C[i, 1], ob.radius), X[i], Y[i], psi[i], 1, 0.1)
        assert (a[i], b[i], c[i]) == pytest.approx((hs.a, hs.b, hs.c), rel=1e-12, abs=1e-12)
    # without centres: the obstacle's own (t = 0) centre, as before
    a0, b0, c0 = tangent_halfspaces(ob, X, Y, psi, 1, 0.1)
    hs0 = tangent_halfspace(Obstacle(ob.x, ob.y, ob.radius), X[4], Y[4], psi[4], 1, 0.1)
    assert (a0[4], b0[4], c0[4]) == pytest.approx((hs0.a, hs0.b, hs0.c), rel=1e-12, abs=1e-12)


# ---------------------------------------------------------------- where the car meets it
def test_meeting_point_of_a_slower_car_is_where_the_reference_catches_it():
    ref = _straight_ref(300)  # 10 m/s
    ob = Obstacle(25.0, 0.0, 1.0, vx=6.0)
    k, c = meeting_point(ob, ref, TS)
    assert k == round(25.0 / (10.0 - 6.0) / TS)  # 6.25 s
    np.testing.assert_allclose(c, [25.0 + 6.0 * k * TS, 0.0], atol=1e-12)
    # a static obstacle: the reference point nearest to its centre (ts not needed)
    k_s, c_s = meeting_point(Obstacle(41.2, 0.3, 1.0), ref)
    assert k_s == int(np.argmin(np.hypot(ref[:, 0] - 41.2, ref[:, 1] - 0.3))) and np.array_equal(c_s, [41.2, 0.3])
    # an oncoming car: the two close at 18 m/s
    k_o, _ = meeting_point(Obstacle(90.0, 3.5, 1.0, vx=-8.0), ref, TS)
    assert k_o == round(90.0 / 18.0 / TS)
    # a car faster than the reference never meets it: the closest is at the start
    assert meeting_point(Obstacle(10.0, 0.0, 1.0, vx=15.0), ref, TS)[0] == 0
    with pytest.raises(ValueError, match="ts"):
        meeting_point(ob, ref)


def test_free_side_is_decided_where_the_car_meets_a_crossing_obstacle():
    ref = _straight_ref(200)
    # at t = 0 on the left half of a 3 m + 3 m road; it crosses to the right at 1.5 m/s and is
    # at Y = -1 when the car reaches X = 20 m (t = 2 s)
    crossing = Obstacle(20.0, 2.0, 1.0, vy=-1.5)
    assert free_side(dataclasses.replace(crossing, vy=0.0), ref, 3.0, 3.0) == -1  # judged at t = 0: the right
    left, right = side_gaps(crossing, ref, 3.0, 3.0, ts=TS)
    assert (left, right) == pytest.approx((3.0 - (-1.0 + 1.0), 3.0 - (1.0 + 1.0)), abs=1e-9)
    assert free_side(crossing, ref, 3.0, 3.0, ts=TS) == 1  # where the car meets it: the left
    with pytest.raises(ValueError, match="ts"):
        free_side(crossing, ref, 3.0, 3.0)


def test_a_wide_car_driving_away_blocks_the_road_and_the_stop_is_before_where_it_starts():
    ref = _straight_ref(300)
    wide = Obstacle(40.0, 0.0, 2.5, vx=4.0)  # fills a 2 m + 2 m road
    blocks = find_blockages(ref, [wide], 2.0, 2.0, ts=TS)
    assert len(blocks) == 1
    b = blocks[0]
    k, c = meeting_point(wide, ref, TS)
    assert b.index == k and b.arc_length == pytest.approx(c[0], abs=1e-9)  # where the car meets it
    assert b.closest_arc_length == pytest.approx(40.0, abs=1e-9)  # it never comes closer than its start
    mpc = MPCParams()
    x, y, block = plan_stop(ref[:, 0], ref[:, 1], ref, [wide], 2.0, 2.0, mpc)
    assert block is not None
    assert x[-1] == pytest.approx(40.0 - 2.5 - 1.5, abs=1e-9)  # the re-timed reference ends there
    # a wide car that does not block where the car meets it: it has left the road by then
    leaving = Obstacle(40.0, 0.0, 2.5, vy=6.0)
    assert find_blockages(ref, [leaving], 2.0, 2.0, ts=TS) == []


# ---------------------------------------------------------------- clearance along the continuous path
def test_path_clearance_of_a_crossing_obstacle_equals_the_closed_form():
    t = np.linspace(0.0, 4.0, 401)
    path = np.column_stack([10.0 * t, 0.0 * t])  # the car along X at 10 m/s
    ob = Obstacle(20.0, -4.0, 0.5, vy=1.5)  # crosses the road
    # relative position q(t) = q0 + w t with q0 = (-20, 4), w = (10, -1.5): min |q| = |q0 x w| / |w|
    expected = abs(-20.0 * -1.5 - 4.0 * 10.0) / math.hypot(10.0, 1.5) - 0.5
    assert path_clearance(path, [ob], t)[0] == pytest.approx(expected, abs=1e-12)
    # judged against its centre at t = 0 the pass would look 3.5 m wide
    assert path_clearance(path, [Obstacle(20.0, -4.0, 0.5)])[0] == pytest.approx(3.5, abs=1e-12)
    with pytest.raises(ValueError, match="time"):
        path_clearance(path, [ob])


def test_dense_times_belong_to_the_dense_path():
    states = np.array([[0, 0, 10.0, 0, 0, 0], [0.5, 0, 10.0, 0, 0, 0], [1.0, 0, 2.0, 0, 0, 0], [1.1, 0, 2, 0, 0, 0]])
    inputs = np.zeros((3, 2))
    P, T = dense_path(states, inputs, TS), dense_times(states, inputs, TS)
    assert len(P) == len(T) and T[0] == 0.0 and T[-1] == pytest.approx(3 * TS)
    assert np.all(np.diff(T) > 0)
    for k in range(4):  # the samples are rows of both, at t = k ts
        j = int(np.flatnonzero(np.isclose(T, k * TS, rtol=0, atol=1e-12))[0])
        np.testing.assert_array_equal(P[j], states[k])


def _clearance_by_solve_ivp(states, inputs, ts, obstacle, per_sample=120):
    """Independent re-derivation: scipy's integrator on eq. (3) between the samples, the moving centre."""
    best = np.inf
    for k in range(len(inputs)):
        sol = solve_ivp(lambda _t, z, u=inputs[k]: np.asarray(dynamics(z, u)).ravel(), (0.0, ts), states[k],
                        method="DOP853", rtol=1e-10, atol=1e-10, dense_output=True)
        tau = np.linspace(0.0, ts, per_sample)
        p = sol.sol(tau)[:2].T
        c = obstacle.center_at(k * ts + tau)
        best = min(best, float(np.min(np.hypot(*(p - c).T))))
    return best - obstacle.radius


# ---------------------------------------------------------------- scenario files and result.json
def _doc(name="overtake-straight"):
    return tomllib.loads((MOVING / f"{name}.toml").read_text())


def test_scenario_reads_vx_vy_and_defaults_to_static():
    sc = load_scenario(MOVING / "overtake-straight.toml")
    assert sc.obstacles[0] == Obstacle(25.0, 0.0, 1.0, vx=6.0, vy=0.0)
    doc = _doc()
    del doc["obstacle"][0]["vx"], doc["obstacle"][0]["vy"]
    assert parse_scenario(doc, "x.toml").obstacles[0] == Obstacle(25.0, 0.0, 1.0)


@pytest.mark.parametrize("value, problem", [("6", "must be a number"), (float("inf"), "must be finite"),
                                            (True, "must be a number")])
def test_bad_obstacle_velocity_is_one_line_naming_the_key(value, problem):
    doc = _doc()
    doc["obstacle"][0]["vy"] = value
    with pytest.raises(ScenarioError) as err:
        parse_scenario(doc, "bad.toml")
    assert str(err.value).startswith("bad.toml: obstacle[0].vy: " + problem) and "\n" not in str(err.value)
    doc = _doc()
    doc["obstacle"][0]["speed"] = 3.0
    with pytest.raises(ScenarioError, match=r"bad.toml: obstacle\[0\].speed: unknown key"):
        parse_scenario(doc, "bad.toml")


def test_cli_rejects_a_bad_velocity_with_exit_2(tmp_path, capsys):
    from mpcbook.cli import main

    text = (MOVING / "overtake-straight.toml").read_text().replace("vx = 6.0", 'vx = "fast"')
    (tmp_path / "bad.toml").write_text(text)
    assert main(["simulate", str(tmp_path / "bad.toml"), "--controller", "nmpc", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "obstacle[0].vx: must be a number" in err


def test_result_json_obstacles_carry_their_velocity():
    for name, expected in (("overtake-straight", {"x": 25.0, "y": 0.0, "radius": 1.0, "vx": 6.0, "vy": 0.0}),
                           ("straight-lane-change", {"x": 45.0, "y": 0.0, "radius": 1.0, "vx": 0.0, "vy": 0.0})):
        sc = load_scenario(MOVING / f"{name}.toml").with_steps(3)
        p = sc.control_problem()
        res = run_closed_loop(p, NMPC(p), sc.initial_state, sc.steps)
        assert json.loads(json.dumps(res.to_dict()))["obstacles"] == [expected]


# ---------------------------------------------------------------- the NMPC's obstacle parameters
def test_nmpc_obstacle_parameters_predict_the_centres_and_the_activity():
    ref = _straight_ref(300)  # 10 m/s
    ahead = Obstacle(25.0, 0.0, 1.0, vx=6.0)
    coming = Obstacle(200.0, 3.5, 1.0, vx=-30.0)  # far at the start, closing at 40 m/s
    problem = ControlProblem(reference=ref, width_right=1.75, width_left=5.25, obstacles=(ahead, coming))
    N = problem.mpc.horizon
    radii = np.array([1.0, 1.0])
    reach = (N + 1) * TS * 10.0 + 1.75 + 5.25  # (N + 1) ts v + R_1 + R_2, m
    C, r, active = obstacle_parameters(problem, radii, ref[0].copy(), problem.window(0), k=0)
    assert C.shape == (2, N + 1, 2)
    np.testing.assert_allclose(C[0], ahead.centers_over_horizon(0, N, TS), rtol=0, atol=1e-12)
    assert not active.any() and np.all(r == 0.0)  # 25 m and 200 m away: out of reach
    # k = 80 (t = 4 s): the slow car is 9 m ahead (active); the oncoming one 80 m away, and still
    # 68 m at the end of the horizon (inactive)
    C, r, active = obstacle_parameters(problem, radii, ref[80].copy(), problem.window(80), k=80)
    np.testing.assert_allclose(C[1], coming.centers_over_horizon(80, N, TS), rtol=0, atol=1e-12)
    assert active.tolist() == [True, False] and r.tolist() == [1.0, 0.0]
    # k = 90: the oncoming car is 20 m away now, out of reach, but its predicted positions come within it
    C, r, active = obstacle_parameters(problem, radii, ref[90].copy(), problem.window(90), k=90)
    here = np.hypot(*(C[1, 0] - ref[90, :2])) - 1.0
    nearest = np.min(np.hypot(*(C[1] - ref[90, :2]).T)) - 1.0
    assert here > reach >= nearest
    assert active.tolist() == [True, True] and r.tolist() == [1.0, 1.0]


def test_nmpc_chords_of_a_static_obstacle_are_the_cars_own():
    ob, moving = Obstacle(5.0, 0.0, 1.0), Obstacle(5.0, 0.0, 1.0, vx=2.0, vy=-1.0)
    problem = ControlProblem(reference=_straight_ref(40), width_right=2.0, width_left=2.0, obstacles=(moving,))
    c = NMPC(problem)
    step = np.array([0.5, 0.1])
    assert c._relative_step(step, ob) is step  # the static rows are today's, untouched
    np.testing.assert_allclose(np.asarray(c._relative_step(step, moving)).ravel(), step - TS * np.array([2.0, -1.0]))


# ---------------------------------------------------------------- the NMPC on the moving scenarios
def problem_reference(sc):
    return sc.control_problem().reference


def _run(name, kind):
    sc = load_scenario(MOVING / f"{name}.toml")
    problem = sc.control_problem()
    controller = make_controller(kind, problem)
    return sc, controller, run_closed_loop(problem, controller, sc.initial_state, sc.steps, scenario=sc.name)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["nmpc", "lpvmpc"])
@pytest.mark.parametrize("name, side", [("overtake-straight", 1), ("overtake-paper-road", 1), ("oncoming", -1)])
def test_both_controllers_drive_the_moving_scenarios_safely(name, side, kind):
    sc, controller, res = _run(name, kind)
    s = res.summary
    ob = sc.obstacles[0]
    assert (controller.sides if kind == "nmpc" else controller.algorithm.sides) == (side,)
    assert s["steps"] == sc.steps and not res.terminated and not res.interrupted
    assert s["failures"] == 0 and set(res.status) <= {"optimal", "optimal_inaccurate"}
    # clearance >= 0 re-derived from the states and the moving centre with scipy's integrator
    clearance = _clearance_by_solve_ivp(res.states, res.inputs, sc.mpc.ts, ob)
    assert clearance >= 0.0
    assert s["min_clearance_m"] == pytest.approx(clearance, abs=1e-3) and not s["collision"]
    assert s["max_road_violation_m"] <= 1e-6 and s["max_road_violation_path_m"] <= 1e-6  # the solvers' tolerance
    assert res.to_dict()["obstacles"] == [ob.to_dict()]
    end = ob.center_at(sc.steps * sc.mpc.ts)
    if name.startswith("overtake"):  # it got past: 2 s after the meeting, ahead along the slower car's track
        k = meeting_point(ob, problem_reference(sc), sc.mpc.ts)[0] + 40
        direction = ob.velocity / np.hypot(*ob.velocity)
        assert float(direction @ (res.states[k, :2] - ob.center_at(k * sc.mpc.ts))) > 3.0
    else:  # kept its lane: never beyond the centre line 1.75 m to the left
        e = -np.sin(res.reference[:, 4]) * (res.states[:, 0] - res.reference[:, 0]) + np.cos(
            res.reference[:, 4]) * (res.states[:, 1] - res.reference[:, 1])
        assert np.max(e) < 1.75 and res.states[-1, 0] > end[0] + 20.0


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["nmpc", "lpvmpc"])
def test_a_controller_that_ignores_the_motion_hits_the_slower_car(kind):
    """The same run with the obstacle frozen at its start in the controller's problem: the car
    swerves around where the slower car was and then drives into it."""
    sc = load_scenario(MOVING / "overtake-straight.toml")
    moving = sc.obstacles[0]
    frozen = dataclasses.replace(sc.control_problem(), obstacles=(dataclasses.replace(moving, vx=0.0, vy=0.0),))
    res = run_closed_loop(frozen, make_controller(kind, frozen), sc.initial_state, sc.steps)
    path, times = dense_path(res.states, res.inputs, sc.mpc.ts), dense_times(res.states, res.inputs, sc.mpc.ts)
    assert path_clearance(path[:, :2], [moving], times)[0] < -0.5


def test_lpvmpc_rows_sit_at_the_predicted_centres_with_the_relative_chord_margin():
    """Eq. (8) for a moving obstacle, by geometry: every active row of step i is a line at distance
    R = r + safety + chord margin from the centre predicted for t_k + i ts (the chord of one sample of
    travel relative to the obstacle), facing the free side (path margin off: nothing else moves it)."""
    sc = load_scenario(MOVING / "overtake-straight.toml")
    problem = sc.control_problem(sc.mpc.with_(path_margin=False))
    ob, ts, N = sc.obstacles[0], sc.mpc.ts, sc.mpc.horizon
    res = run_closed_loop(problem, make_controller("lpvmpc", problem), sc.initial_state, 115)
    replay = make_controller("lpvmpc", problem)
    side = replay.algorithm.sides[0]
    r = ob.radius + sc.mpc.safety_margin
    checked = 0
    for k in range(115):
        replay.step(k, res.states[k], res.inputs[k - 1] if k else np.zeros(2))
        qp = replay.last_qp
        for i in np.flatnonzero(qp.obs_active[0]):
            vx, psi = qp.schedule[min(i + 1, N - 1), 0], qp.schedule[min(i + 1, N - 1), 3]
            rel = math.hypot(vx * math.cos(psi) - ob.vx, vx * math.sin(psi) - ob.vy) * ts
            R = math.sqrt(r**2 + rel**2 / 4)  # r + chord margin
            a, b = qp.obs_a[0, i], qp.obs_b[0, i]
            c = qp.obs_c[0, i] + a * qp.origin[0] + b * qp.origin[1]  # back to the map's frame
            cx, cy = ob.center_at((k + i + 1) * ts)
            assert math.hypot(a, b) == pytest.approx(1.0, abs=1e-12)
            assert c - (a * cx + b * cy) == pytest.approx(R, abs=1e-9)
            psi_ref = problem.window(k)[i + 1, 4]
            assert side * (-math.sin(psi_ref) * a + math.cos(psi_ref) * b) > 0.0  # towards the free side
            checked += 1
    assert checked >= 5


# ---------------------------------------------------------------- figures
def test_moving_obstacles_are_drawn_where_they_are():
    import matplotlib.pyplot as plt

    from mpcbook.plots import draw_obstacles, fig_paths, ghost_times

    ob = Obstacle(10.0, 1.0, 1.0, vx=2.0)
    fig, ax = plt.subplots()
    times = ghost_times(4.0, 5)
    np.testing.assert_allclose(times, [0.0, 1.0, 2.0, 3.0, 4.0])
    draw_obstacles(ax, [ob, Obstacle(0.0, 0.0, 0.5).to_dict()], times=times)
    discs = [p for p in ax.patches if isinstance(p, Circle)]
    centres = sorted(tuple(np.round(d.center, 12)) for d in discs)
    assert centres == sorted([(0.0, 0.0)] + [(10.0 + 2.0 * t, 1.0) for t in times])
    plt.close(fig)
    sc = load_scenario(MOVING / "oncoming.toml").with_steps(10)
    result = {"states": [[0, 0, 10, 0, 0, 0]] * 11, "inputs": [[0, 0]] * 10, "ts": TS,
              "obstacles": [o.to_dict() for o in sc.obstacles]}
    fig = fig_paths({"nmpc": result}, sc.reference, sc.width_right, sc.width_left, "t")
    discs = [p for p in fig.axes[0].patches if isinstance(p, Circle)]
    assert len(discs) == 5  # the ghosts over the run's 0.5 s
    plt.close(fig)


def test_animation_moves_the_obstacle_with_the_frames(tmp_path):
    from PIL import Image

    from mpcbook.plots import animate_overtaking

    sc = load_scenario(MOVING / "oncoming.toml")
    n = 6
    states = [[0.5 * k, 0.0, 10.0, 0.0, 0.0, 0.0] for k in range(n + 1)]
    result = {"states": states, "inputs": [[0, 0]] * n, "ts": TS, "plans": [],
              "obstacles": [sc.obstacles[0].to_dict()]}
    path = tmp_path / "a.gif"
    animate_overtaking({"nmpc": result}, sc.reference, sc.width_right, sc.width_left, path, center=(100.0, 2.0),
                       half_width=6.0)
    frames = []
    with Image.open(path) as im:
        for i in range(im.n_frames):
            im.seek(i)
            frames.append(np.asarray(im.convert("L"), dtype=float))
    assert len(frames) == n
    # the disc (grey 0.25, at 8 m/s towards smaller X) moves left from frame to frame by 0.4 m
    cols = []
    for f in frames:
        body = f[int(0.15 * len(f)):]  # below the title, whose text changes
        cols.append(np.median(np.nonzero((body > 58) & (body < 70))[1]))
    assert all(b < a for a, b in zip(cols, cols[1:], strict=False))
