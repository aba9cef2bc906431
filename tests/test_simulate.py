"""The closed loop and result.json (docs/file-formats.md), with simple test-double controllers."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpcbook.constraints import Obstacle, lateral_error
from mpcbook.controllers.base import ControlProblem, ControlStep
from mpcbook.metrics import dense_path, dense_times, path_clearance, polyline_violation, summarize
from mpcbook.model import dynamics
from mpcbook.params import MPCParams
from mpcbook.reference import kinematic_reference
from mpcbook.simulate import run_closed_loop


class PurePursuit:
    """A test double: geometric steering towards a point ahead, speed held by a P loop."""

    name, solver = "pursuit", "none"

    def __init__(self, problem, fail_at=(), interrupt_at=None, brake=False, bias=0.0, accel=None):
        self.p, self.fail_at, self.interrupt_at = problem, set(fail_at), interrupt_at
        self.brake, self.bias, self.accel = brake, bias, accel

    def step(self, k, z, u_prev):
        if k == self.interrupt_at:
            raise KeyboardInterrupt
        if k in self.fail_at:
            raise RuntimeError("solver exploded")
        ref = self.p.window(k)
        target = ref[min(4, len(ref) - 1)]
        ang = np.arctan2(target[1] - z[1], target[0] - z[0]) - z[4]
        delta = np.clip(1.5 * ang + self.bias, -0.5, 0.5)
        a = -6.0 if self.brake else np.clip(1.0 * (ref[0, 2] - z[2]), -6, 2) if self.accel is None else self.accel
        N = self.p.mpc.horizon
        return ControlStep(u=np.array([delta, a]), status="optimal",
                           predicted_states=np.tile(z, (N + 1, 1)), predicted_inputs=np.zeros((N, 2)))


def _problem(obstacles=()):
    s = np.linspace(0, 60, 121)
    x, y = s, 2.0 * np.sin(s / 15.0)
    return ControlProblem(reference=kinematic_reference(x, y, 0.05), width_right=2.0, width_left=2.0,
                          obstacles=tuple(obstacles), mpc=MPCParams())


def test_result_layout_and_replay(tmp_path):
    problem = _problem([Obstacle(30.0, 4.0, 0.5)])
    z0 = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    res = run_closed_loop(problem, PurePursuit(problem), z0, 60, scenario="t")
    path = res.to_json(tmp_path / "r" / "result.json")
    d = json.loads(path.read_text())
    K = d["summary"]["steps"]
    assert K == 60
    assert len(d["states"]) == K + 1 and len(d["reference"]) == K + 1 and len(d["time"]) == K + 1
    assert len(d["inputs"]) == K and len(d["status"]) == K and len(d["solve_time_s"]) == K
    for key in ("scenario", "controller", "solver", "ts", "horizon", "obstacles", "summary"):
        assert key in d
    for key in ("steps", "failures", "collision", "min_clearance_m", "max_road_violation_m",
                "rms_position_error_m", "solve_time_s"):
        assert key in d["summary"]
    # replaying the inputs with an independent accurate ODE solver reproduces the states
    S, U = np.array(d["states"]), np.array(d["inputs"])
    z = S[0]
    for k, u in enumerate(U):
        z = solve_ivp(lambda t, x, u=u: dynamics(x, u), (0, d["ts"]), z, method="DOP853",
                      rtol=1e-11, atol=1e-11).y[:, -1]
        assert np.abs(z - S[k + 1]).max() < 1e-6
        z = S[k + 1]


def test_summary_is_rederived_from_raw_data():
    ob = Obstacle(30.0, 2.0, 0.8)
    problem = _problem([ob])
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 80)
    S, U, ref = res.states, res.inputs, res.reference
    # clearance on a path integrated independently, densely
    pts = [S[0, :2]]
    for k, u in enumerate(U):
        sol = solve_ivp(lambda t, x, u=u: dynamics(x, u), (0, 0.05), S[k], method="DOP853", rtol=1e-10,
                        atol=1e-10, dense_output=True)
        pts.extend(sol.sol(np.linspace(0, 0.05, 200)[1:]).T[:, :2])
    pts = np.array(pts)
    clearance = np.hypot(pts[:, 0] - ob.x, pts[:, 1] - ob.y).min() - ob.radius
    assert res.summary["min_clearance_m"] == pytest.approx(clearance, abs=1e-4)
    assert res.summary["collision"] == (clearance < 0)
    e = lateral_error(S[:, 0], S[:, 1], ref[:, 0], ref[:, 1], ref[:, 4])
    viol = max(0.0, (e - 2.0).max(), (-2.0 - e).max())
    assert res.summary["max_road_violation_m"] == pytest.approx(viol, abs=1e-12)
    rms = np.sqrt(np.mean(np.sum((S[:, :2] - ref[:, :2]) ** 2, axis=1)))
    assert res.summary["rms_position_error_m"] == pytest.approx(rms, rel=1e-12)


def test_clearance_sees_a_cut_between_samples():
    """A straight path whose samples clear the disc but whose chord cuts it."""
    states = np.array([[0, 0.5, 14.0, 0, 0, 0], [0.7, 0.5, 14.0, 0, 0, 0]], dtype=float)
    ob = Obstacle(0.35, 0.0, np.hypot(0.35, 0.5) - 1e-3)  # both samples 1 mm outside
    sample_clear = np.hypot(states[:, 0] - ob.x, states[:, 1] - ob.y) - ob.radius
    assert np.all(sample_clear > 0)
    assert path_clearance(states[:, :2], [ob])[0] < -0.1


def test_dense_path_matches_solve_ivp():
    z0, u = np.array([0, 0, 12.0, 0.2, 0.1, 0.3]), np.array([0.2, -1.0])
    P = dense_path(np.array([z0, z0]), np.array([u]), 0.05, points=16)
    n = len(P) - 1  # sub-intervals chosen for accuracy at this speed (at least 16)
    assert n >= 16
    sol = solve_ivp(lambda t, x: dynamics(x, u), (0, 0.05), z0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    np.testing.assert_allclose(P[:-1], sol.sol(np.linspace(0, 0.05, n + 1)[:-1]).T, atol=1e-9)


def test_polyline_violation_signs():
    road = np.column_stack([np.linspace(0, 10, 11), np.zeros(11)])
    assert polyline_violation(np.array([[5.0, 1.9], [5.0, -0.9]]), road, 1.0, 2.0) == 0.0
    assert polyline_violation(np.array([[5.0, 2.5]]), road, 1.0, 2.0) == pytest.approx(0.5)
    assert polyline_violation(np.array([[5.0, -1.25]]), road, 1.0, 2.0) == pytest.approx(0.25)


def test_controller_exception_is_recorded_and_handled():
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, fail_at={3, 4}), np.array([0, 0, 10.0, 0, 0, 0]), 10)
    assert res.status[3] == res.status[4] == "solver_error"
    assert res.summary["failures"] == 2 and res.summary["steps"] == 10
    assert "solver exploded" in res.infos[3]["exception"]
    # the emergency input keeps the steering and brakes within the rate limit
    assert res.inputs[3][0] == pytest.approx(res.inputs[2][0])
    assert res.inputs[3][1] == pytest.approx(max(-6.0, res.inputs[2][1] - 1.5))


def test_interrupt_keeps_completed_steps(tmp_path):
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, interrupt_at=7), np.array([0, 0, 10.0, 0, 0, 0]), 30)
    assert res.interrupted and res.summary["steps"] == 7 and len(res.states) == 8
    d = json.loads(res.to_json(tmp_path / "result.json").read_text())
    assert d["interrupted"] is True and len(d["inputs"]) == 7


def test_plant_leaving_its_domain_ends_the_run_without_nan(tmp_path):
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, brake=True), np.array([0, 0, 3.0, 0, 0, 0]), 60)
    assert res.terminated and "vx" in res.terminated
    assert res.summary["steps"] < 60
    assert np.all(np.isfinite(res.states)) and np.all(res.states[:, 2] >= 0.1)
    text = res.to_json(tmp_path / "result.json").read_text()
    assert "NaN" not in text and "Infinity" not in text


def test_polyline_violation_equals_brute_force_on_wiggly_roads():
    def brute(P, R, wr, wl):
        a, d = R[:-1], np.diff(R, axis=0)
        rel = P[:, None, :] - a[None]
        t = np.clip(np.einsum("mij,ij->mi", rel, d) / np.einsum("ij,ij->i", d, d), 0, 1)
        gap = rel - t[..., None] * d[None]
        dist = np.hypot(gap[..., 0], gap[..., 1])
        j, r = dist.argmin(1), np.arange(len(P))
        signed = np.sign(d[j, 0] * rel[r, j, 1] - d[j, 1] * rel[r, j, 0]) * dist[r, j]
        return max(0.0, (signed - wl).max(), (-wr - signed).max())

    rng = np.random.default_rng(0)
    for _ in range(20):
        s = np.cumsum(rng.uniform(0.1, 2.0, 200))  # uneven spacing, tight and loose wiggles
        road = np.column_stack([s, 5 * np.sin(s / rng.uniform(2, 20))])
        pts = road[rng.integers(0, 200, 1500)] + rng.normal(0, rng.uniform(0.5, 6), (1500, 2))
        wr, wl = rng.uniform(0.5, 3, 2)
        assert polyline_violation(pts, road, wr, wl) == pytest.approx(brute(pts, road, wr, wl), abs=1e-12)


def _reference_figures(res, problem):
    """The dense-path figures computed the pre-incremental way: one dense path of the whole run, every
    segment of it against each obstacle, every point of it against the road."""
    S, U = res.states, res.inputs
    path = dense_path(S, U, problem.mpc.ts, problem.vehicle)
    times = dense_times(S, U, problem.mpc.ts, problem.vehicle)
    clear = path_clearance(path[:, :2], problem.obstacles, times)
    road = polyline_violation(path[:, :2], problem.reference[:, :2], problem.width_right, problem.width_left)
    return clear, road


def test_incremental_summary_equals_the_whole_run_summary(tmp_path, monkeypatch):
    """Checkpoints bring the summary up to date piece by piece; its figures are those of the whole run, bit for bit."""
    import mpcbook.simulate as simulate_module

    monkeypatch.setattr(simulate_module, "CHECKPOINT_EVERY", 7)
    monkeypatch.setattr(simulate_module, "CHECKPOINT_COST_RATIO", 0.0)
    obstacles = [Obstacle(30.0, 2.5, 0.8), Obstacle(45.0, -3.0, 0.6, vx=-2.0, vy=0.5)]
    problem = dataclasses.replace(_problem(obstacles), width_right=0.1, width_left=0.15)
    ckpt = tmp_path / "result.json"
    res = run_closed_loop(problem, PurePursuit(problem, bias=0.2), np.array([0, 0, 10.0, 0, 0, 0]), 90,
                          checkpoint=ckpt)
    assert res.checkpoints > 10
    clear, road = _reference_figures(res, problem)
    s = res.summary
    assert s["clearance_per_obstacle_m"] == clear and s["max_road_violation_path_m"] == road
    assert road > 0.01  # (intervals not searched are those that provably stay inside; this run does leave)
    whole = summarize(res.states, res.inputs, res.reference, res.status, res.solve_time_s, problem.mpc.ts,
                      problem.obstacles, problem.width_right, problem.width_left, road_xy=problem.reference[:, :2],
                      params=problem.vehicle, limits={"delta_max": problem.mpc.delta_max, "a_bounds": (-6.0, 2.0),
                                                       "rate": (problem.mpc.ddelta_max, problem.mpc.da_max)})
    assert {k: v for k, v in whole.items() if k != "solve_time_s"} == {k: v for k, v in s.items()
                                                                       if k != "solve_time_s"}
    assert json.loads(ckpt.read_text())["summary"]["clearance_per_obstacle_m"] == clear


def test_checkpoints_cost_a_bounded_share_of_the_run(tmp_path, monkeypatch):
    """With a clock under the test's control: a step takes 10 ms, a write 1 s; a write then waits 19 s."""
    import mpcbook.simulate as simulate_module

    clock = {"now": 0.0, "writes": 0}
    monkeypatch.setattr(simulate_module, "_clock", lambda: clock["now"])
    original = simulate_module.SimulationResult.to_json

    def slow_write(self, path):
        clock["now"] += 1.0
        clock["writes"] += 1
        return original(self, path)

    monkeypatch.setattr(simulate_module.SimulationResult, "to_json", slow_write)

    class Ticking(PurePursuit):
        def step(self, k, z, u_prev):
            clock["now"] += 0.01
            return super().step(k, z, u_prev)

    problem = _problem()
    res = run_closed_loop(problem, Ticking(problem), np.array([0, 0, 10.0, 0, 0, 0]), 110,
                          checkpoint=tmp_path / "r.json")
    # 110 steps = 1.1 s of steps: the first checkpoint at step 50 (1 s), none after it, then the final write
    assert clock["writes"] == res.checkpoints == 2
    assert clock["writes"] - 1 <= 1 + (0.01 * 110) / (1.0 + simulate_module.CHECKPOINT_COST_RATIO) + 1
    assert json.loads((tmp_path / "r.json").read_text())["summary"]["steps"] == 110


def test_compiled_integrator_gives_the_numbers_of_the_unrolled_one(monkeypatch, tmp_path):
    """The plant's RK4 as machine code (CasADi mapaccum, compiled) and as one unrolled expression graph: same bits."""
    from mpcbook.controllers.kernel import compiler
    from mpcbook.model import rk4_function
    from mpcbook.params import VehicleParams

    monkeypatch.setenv("MPCBOOK_COMPILE", "1")
    monkeypatch.setenv("MPCBOOK_CACHE", str(tmp_path))
    if compiler() is None:
        pytest.skip("no C compiler on this machine (the compiled integrator is then not used)")
    p = VehicleParams()
    compiled = rk4_function.__wrapped__(16, p, dense=True)
    monkeypatch.setenv("MPCBOOK_COMPILE", "0")
    unrolled = rk4_function.__wrapped__(16, p, dense=True)
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = np.array([rng.uniform(-50, 50), rng.uniform(-5, 5), rng.uniform(1, 30), rng.uniform(-1, 1),
                      rng.uniform(-1, 1), rng.uniform(-0.5, 0.5)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-6, 2)])
        a, b = np.asarray(compiled(z, u, 0.05)), np.asarray(unrolled(z, u, 0.05))
        assert a.shape == b.shape == (6, 17)
        assert np.array_equal(a, b)


@pytest.mark.parametrize("case, words", [
    ("nan", "no longer finite"), ("fast", "vx rose from"), ("yaw", "|omega| rose from")])
def test_divergence_ends_the_run_naming_reason_and_step(tmp_path, case, words):
    """A plant state beyond its range ends the run at that step; the summary says so first; result.json is written."""
    problem = _problem()
    mpc = {"nan": MPCParams(), "fast": MPCParams(vx_max=11.0), "yaw": MPCParams(omega_max=0.08)}[case]
    problem = dataclasses.replace(problem, mpc=mpc)
    from mpcbook.model import plant_step

    def plant(z, u, ts, params):
        z_next = plant_step(z, u, ts, params)
        if case == "nan" and z[0] > 20.0:
            z_next[3] = np.nan
        return z_next

    ckpt = tmp_path / "result.json"
    controller = PurePursuit(problem, accel=1.0 if case == "fast" else None)
    z0 = np.array([0, 0, 10.0, 0, np.arctan(2.0 / 15.0), 0])  # along the road: no yaw transient at the start
    res = run_closed_loop(problem, controller, z0, 115, plant=plant, checkpoint=ckpt)
    k = res.summary["steps"]
    assert 0 < k < 115 and res.terminated.startswith(f"step {k}: ") and words in res.terminated
    assert next(iter(res.summary)) == "terminated"
    assert res.summary["terminated"] == {"step": k, "reason": res.terminated.split(": ", 1)[1]}
    # the states kept are the valid ones: every sample before step k is inside the range, the step k ends outside
    S = res.states
    assert len(S) == k + 1 and np.all(np.isfinite(S))
    assert np.all(S[:, 2] <= mpc.vx_max) and np.all(np.abs(S[:, 5]) <= mpc.omega_max)
    d = json.loads(ckpt.read_text())
    assert d["terminated"] == res.terminated and d["summary"]["terminated"]["step"] == k
