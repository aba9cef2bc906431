"""The closed loop and result.json (docs/file-formats.md), with simple test-double controllers."""

import dataclasses
import json
import math
import os
import signal

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpcbook.constraints import Obstacle, lateral_error
from mpcbook.controllers.base import ControlProblem, ControlStep
from mpcbook.metrics import dense_path, dense_times, path_clearance, polyline_violation, summarize
from mpcbook.model import dynamics, plant_step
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


RESULT_KEYS = {"scenario", "controller", "solver", "ts", "horizon", "obstacles", "road", "time", "states", "inputs",
               "reference", "solve_time_s", "status", "summary", "interrupted", "settings", "plans"}
SUMMARY_KEYS = {"steps", "failures", "collision", "min_clearance_m", "max_road_violation_m", "rms_position_error_m",
                "solve_time_s", "clearance_per_obstacle_m", "status_counts", "max_road_violation_path_m", "steering",
                "model_validity"}


def test_result_layout_and_replay(tmp_path):
    problem = _problem([Obstacle(30.0, 4.0, 0.5)])
    z0 = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    res = run_closed_loop(problem, PurePursuit(problem), z0, 60, scenario="t")
    path = res.to_json(tmp_path / "r" / "result.json")
    d = json.loads(path.read_text())
    assert set(d) == RESULT_KEYS and set(d["summary"]) == SUMMARY_KEYS
    K = d["summary"]["steps"]
    assert K == 60 and d["summary"]["failures"] == 0 and d["status"] == ["optimal"] * K
    assert len(d["states"]) == K + 1 and len(d["reference"]) == K + 1 and len(d["time"]) == K + 1
    assert len(d["inputs"]) == K and len(d["status"]) == K and len(d["solve_time_s"]) == K
    assert (d["scenario"], d["controller"], d["solver"], d["ts"], d["horizon"]) == ("t", "pursuit", "none", 0.05, 8)
    assert d["obstacles"] == [{"x": 30.0, "y": 4.0, "radius": 0.5, "vx": 0.0, "vy": 0.0}] and d["interrupted"] is False
    assert d["road"] == {"width_right": 2.0, "width_left": 2.0}
    np.testing.assert_allclose(d["time"], 0.05 * np.arange(K + 1), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(d["reference"], problem.reference[: K + 1])
    assert d["states"][0] == z0.tolist()
    # the summary's solve times are those of the steps: min, max, middle value and mean recomputed here
    t = sorted(d["solve_time_s"])
    assert d["summary"]["solve_time_s"] == {"mean": pytest.approx(sum(t) / K, rel=1e-12),
                                            "median": pytest.approx((t[K // 2 - 1] + t[K // 2]) / 2, rel=1e-12),
                                            "min": t[0], "max": t[-1]}
    assert all(x > 0 for x in t)
    # each step's plan: the controller's predicted (X, Y), N + 1 rows (the test double predicts standing still)
    assert len(d["plans"]) == K
    for k, plan in enumerate(d["plans"]):
        assert np.array(plan).shape == (9, 2) and plan == [d["states"][k][:2]] * 9
    # every controller setting of the run, with the box actually used
    m = problem.mpc
    fields = {f.name for f in dataclasses.fields(MPCParams)} - {"extra"}
    assert set(d["settings"]) == fields | {"position_bounds"}
    assert d["settings"]["horizon"] == 8 and d["settings"]["ts"] == 0.05
    assert d["settings"]["Q"] == list(m.Q) and d["settings"]["delta_max"] == m.delta_max
    assert d["settings"]["position_bounds"] == [None, None, None, None]  # +-inf has no JSON form: null
    # the steering figures of the applied inputs
    U = np.array(d["inputs"])
    steering = d["summary"]["steering"]
    assert steering["peak_abs_delta_rad"] == pytest.approx(np.abs(U[:, 0]).max(), rel=1e-15)
    assert steering["delta_limit_steps"] == int(np.sum(np.abs(U[:, 0]) >= m.delta_max - 1e-6))
    assert steering["accel_limit_steps"] == int(np.sum((U[:, 1] <= m.a_min + 1e-6) | (U[:, 1] >= m.a_max - 1e-6)))
    # replaying the inputs with an independent accurate ODE solver reproduces the states
    S = np.array(d["states"])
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


def test_controller_exception_is_recorded_and_handled():
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, fail_at={3, 4}), np.array([0, 0, 10.0, 0, 0, 0]), 10)
    assert res.status[3] == res.status[4] == "solver_error"
    assert res.summary["failures"] == 2 and res.summary["steps"] == 10
    assert "solver exploded" in res.infos[3]["exception"]
    # the emergency input keeps the steering and brakes within the rate limit
    assert res.inputs[3][0] == pytest.approx(res.inputs[2][0])
    assert res.inputs[3][1] == pytest.approx(max(-6.0, res.inputs[2][1] - 1.5))


class CtrlC(PurePursuit):
    """Presses Ctrl-C (a real SIGINT to this process) ``presses`` times while computing step ``at``."""

    def __init__(self, problem, at, presses=1):
        super().__init__(problem)
        self.at, self.presses = at, presses

    def step(self, k, z, u_prev):
        if k == self.at:
            for _ in range(self.presses):
                os.kill(os.getpid(), signal.SIGINT)
        return super().step(k, z, u_prev)


def test_ctrl_c_finishes_the_current_step_and_keeps_every_completed_one(tmp_path):
    problem = _problem()
    before = signal.getsignal(signal.SIGINT)
    res = run_closed_loop(problem, CtrlC(problem, at=7), np.array([0, 0, 10.0, 0, 0, 0]), 30)
    # the step during which Ctrl-C came is completed and kept, then the loop stops
    assert res.interrupted and res.summary["steps"] == 8 and len(res.states) == 9 and len(res.status) == 8
    assert signal.getsignal(signal.SIGINT) is before  # the loop's own handler is removed again
    d = json.loads(res.to_json(tmp_path / "result.json").read_text())
    assert d["interrupted"] is True and len(d["inputs"]) == 8 and len(d["states"]) == 9


def test_an_interrupt_between_a_steps_input_and_its_state_keeps_the_result_consistent(monkeypatch):
    """A second Ctrl-C may land after step k's input is recorded and before its end state is: step k is dropped."""
    import mpcbook.simulate as simulate_module

    checked = []
    original = simulate_module.divergence

    def interrupted_at_3(z, z_next, mpc):  # runs between the two appends
        checked.append(len(checked))
        if len(checked) == 4:
            raise KeyboardInterrupt
        return original(z, z_next, mpc)

    monkeypatch.setattr(simulate_module, "divergence", interrupted_at_3)
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 10)
    assert res.interrupted and len(res.inputs) == 3 and len(res.states) == 4 and len(res.status) == 3
    assert len(res.plans) == len(res.infos) == len(res.solve_time_s) == 3 and res.summary["steps"] == 3


def test_the_settings_are_plain_json_values():
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 2)
    assert res.settings["Q"] == list(problem.mpc.Q) and res.settings["R"] == list(problem.mpc.R)
    assert res.settings["P"] == list(problem.mpc.P)
    assert res.settings["position_bounds"] == list(problem.position_bounds)
    assert json.loads(json.dumps(res.settings)) == res.settings  # lists, not tuples: unchanged by a file
    assert set(res.settings) == {f.name for f in dataclasses.fields(problem.mpc)}
    assert all(res.settings[f.name] == getattr(problem.mpc, f.name) for f in dataclasses.fields(problem.mpc)
               if f.name not in ("Q", "R", "P", "position_bounds"))


def test_ctrl_c_during_the_last_step_still_marks_the_run_interrupted():
    """Every step ran, but the user asked to stop: the result says so (a script may rely on it)."""
    problem = _problem()
    res = run_closed_loop(problem, CtrlC(problem, at=9), np.array([0, 0, 10.0, 0, 0, 0]), 10)
    assert res.interrupted and res.summary["steps"] == 10 and len(res.states) == 11
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 10)
    assert not res.interrupted


def test_solve_times_are_the_controllers_own_step_on_the_clock(monkeypatch):
    """With a clock under the test's control: each step advances it by its own duration."""
    import types

    import mpcbook.simulate as simulate_module

    clock = {"now": 1000.0}
    monkeypatch.setattr(simulate_module, "time", types.SimpleNamespace(perf_counter=lambda: clock["now"]))
    problem = _problem()

    class Timed(PurePursuit):
        def step(self, k, z, u_prev):
            clock["now"] += 0.125 * (k + 1)
            return super().step(k, z, u_prev)

    res = run_closed_loop(problem, Timed(problem), np.array([0, 0, 10.0, 0, 0, 0]), 4)
    assert res.solve_time_s == [0.125, 0.25, 0.375, 0.5]


def test_a_second_ctrl_c_stops_at_once_and_keeps_the_steps_before():
    problem = _problem()
    before = signal.getsignal(signal.SIGINT)
    res = run_closed_loop(problem, CtrlC(problem, at=5, presses=2), np.array([0, 0, 10.0, 0, 0, 0]), 30)
    # the second press interrupts step 5 itself: steps 0-4 are kept, consistent
    assert res.interrupted and res.summary["steps"] == 5 and len(res.states) == 6 and len(res.inputs) == 5
    assert signal.getsignal(signal.SIGINT) is before


def test_keyboard_interrupt_from_the_controller_keeps_completed_steps(tmp_path):
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, interrupt_at=7), np.array([0, 0, 10.0, 0, 0, 0]), 30)
    assert res.interrupted and res.summary["steps"] == 7 and len(res.states) == 8
    d = json.loads(res.to_json(tmp_path / "result.json").read_text())
    assert d["interrupted"] is True and len(d["inputs"]) == 7


class NaNAt(PurePursuit):
    """Returns a NaN steering angle at the given steps."""

    def __init__(self, problem, at):
        super().__init__(problem)
        self.at = set(at)

    def step(self, k, z, u_prev):
        out = super().step(k, z, u_prev)
        if k in self.at:
            out.u = np.array([np.nan, out.u[1]])
        return out


def test_a_non_finite_input_never_reaches_the_plant():
    problem = _problem()
    seen = []

    def plant(z, u, ts, params):
        seen.append(np.array(u, dtype=float))
        return plant_step(z, u, ts, params)

    res = run_closed_loop(problem, NaNAt(problem, {4}), np.array([0, 0, 10.0, 0, 0, 0]), 8, plant=plant)
    assert all(np.all(np.isfinite(u)) for u in seen) and len(seen) == 8
    assert res.status[4] == "solver_error" and res.status.count("solver_error") == 1
    assert res.infos[4] == {"exception": "FloatingPointError: controller returned a non-finite input"}
    # the emergency input: the steering of step 3 kept, braking by the rate limit
    assert res.inputs[4][0] == res.inputs[3][0]
    assert res.inputs[4][1] == pytest.approx(max(problem.mpc.a_min, res.inputs[3][1] - problem.mpc.da_max))
    np.testing.assert_array_equal(np.array(seen), res.inputs)


def test_checkpoint_holds_the_completed_steps_during_the_run(tmp_path, monkeypatch):
    import mpcbook.simulate as simulate_module

    monkeypatch.setattr(simulate_module, "CHECKPOINT_COST_RATIO", 0.0)  # every 50 steps, however cheap a step
    problem = _problem()
    ckpt = tmp_path / "out" / "result.json"
    read = {}

    class Reader(PurePursuit):
        def step(self, k, z, u_prev):
            if k in (49, 50, 99, 101):  # the checkpoint is written after steps 49 and 99
                read[k] = json.loads(ckpt.read_text()) if ckpt.exists() else None
            return super().step(k, z, u_prev)

    res = run_closed_loop(problem, Reader(problem), np.array([0, 0, 10.0, 0, 0, 0]), 105, checkpoint=ckpt)
    assert read[49] is None  # nothing before 50 steps
    assert read[50]["summary"]["steps"] == 50 and len(read[50]["states"]) == 51
    assert read[99]["summary"]["steps"] == 50 and read[101]["summary"]["steps"] == 100
    np.testing.assert_array_equal(read[101]["states"], res.states[:101])  # the same data, not a copy of it
    assert json.loads(ckpt.read_text()) == json.loads(json.dumps(res.to_dict()))  # final write at the end
    assert not ckpt.with_suffix(".json.tmp").exists()  # written atomically


def test_checkpoint_survives_a_crash_of_the_plant(tmp_path):
    """An internal error ends the run, but the steps up to the last checkpoint are on disk."""
    problem = _problem()
    ckpt = tmp_path / "result.json"

    def plant(z, u, ts, params):
        if z[0] > 35.0:
            raise RuntimeError("plant crashed")
        return plant_step(z, u, ts, params)

    with pytest.raises(RuntimeError, match="plant crashed"):
        run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 100, plant=plant,
                        checkpoint=ckpt)
    d = json.loads(ckpt.read_text())
    assert d["summary"]["steps"] == 50 and d["interrupted"] is False


def test_no_obstacle_gives_null_clearance_and_nan_is_written_as_null(tmp_path):
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 5)
    res.summary["rms_position_error_m"] = float("nan")
    res.solve_time_s[2] = float("inf")
    res.infos[1]["solver_time_s"] = np.float64("nan")
    res.summary["solve_time_s"]["max"] = float("inf")  # a key of the summary named like a long list of the file
    text = res.to_json(tmp_path / "result.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    d = json.loads(text)
    assert d["obstacles"] == [] and d["summary"]["min_clearance_m"] is None and d["summary"]["collision"] is False
    assert d["summary"]["clearance_per_obstacle_m"] == []
    assert d["summary"]["rms_position_error_m"] is None and d["solve_time_s"][2] is None
    assert d["solver_own_time_s"] == [None] * 5  # the test double reports no solver time; the NaN one is null too
    assert d["solve_time_s"][1] == res.solve_time_s[1]
    assert d["summary"]["solve_time_s"]["max"] is None and d["summary"]["solve_time_s"]["min"] > 0
    # and read back: each null is NaN again, nothing else changed
    from mpcbook.simulate import load_result

    res.plans[3][4, 1] = np.nan
    again = load_result(res.to_json(tmp_path / "result.json"))
    assert math.isnan(again.solve_time_s[2]) and again.solve_time_s[:2] == res.solve_time_s[:2]
    assert math.isnan(again.plans[3][4, 1]) and np.array_equal(again.plans[2], res.plans[2])
    assert again.summary["rms_position_error_m"] is None and again.infos[1] == {"solver_time_s": None}
    assert np.array_equal(again.states, res.states)


def test_the_writer_refuses_a_nan_that_got_past_the_conversion_and_leaves_the_old_file(tmp_path, monkeypatch):
    """Defence in depth: should a non-finite number reach the writer, it raises instead of writing NaN, and the
    result.json already there (the last checkpoint) is left whole; no temporary file is left beside it."""
    import mpcbook.simulate as simulate_module

    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 3)
    path = res.to_json(tmp_path / "result.json")
    before = path.read_text()
    monkeypatch.setattr(simulate_module.SimulationResult, "to_dict", lambda self: {"summary": {"x": float("nan")}})
    with pytest.raises(ValueError, match="not JSON compliant"):
        res.to_json(path)
    assert path.read_text() == before and sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]


def test_a_braking_car_stops_and_stands_without_nan(tmp_path):
    """Braking through vx = 0: the low-speed model and the plant's brakes hold the car; every step runs."""
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, brake=True), np.array([0, 0, 3.0, 0, 0, 0]), 60)
    assert res.terminated is None and res.summary["steps"] == len(res.inputs) == 60
    vx = res.states[:, 2]
    assert np.all(np.isfinite(res.states)) and vx.min() >= 0.0 and vx[-1] < 1e-3
    assert np.all(res.inputs[-10:, 1] < 0)  # still braking, and the car does not roll backwards
    stopped = int(np.argmax(vx < 1e-3))
    assert np.abs(res.states[stopped:][:, [0, 1, 4]] - res.states[stopped, [0, 1, 4]]).max() < 1e-3  # it stands
    assert np.abs(res.states[stopped:][:, [3, 5]]).max() < 1e-3  # no drift, no yaw
    text = res.to_json(tmp_path / "result.json").read_text()
    assert "NaN" not in text and "Infinity" not in text


class Chatty(PurePursuit):
    """Returns solver details of every kind; only plain numbers, strings and flags are kept."""

    def step(self, k, z, u_prev):
        out = super().step(k, z, u_prev)
        out.info = {"iterations": np.int64(7), "objective": np.float32(0.5), "slack": 1.25, "kind": "warm",
                    "retried": True, "error": None, "count": 3, "plan": np.zeros(3), "rows": [1, 2],
                    "groups": {"a": 1}}
        return out


def test_step_details_are_kept_as_plain_values():
    problem = _problem()
    res = run_closed_loop(problem, Chatty(problem), np.array([0, 0, 10.0, 0, 0, 0]), 2)
    assert res.infos[1] == {"iterations": 7, "objective": 0.5, "slack": 1.25, "kind": "warm", "retried": True,
                            "error": None, "count": 3}
    assert type(res.infos[1]["iterations"]) is int and type(res.infos[1]["objective"]) is float
    json.dumps(res.to_dict(), allow_nan=False)


def test_a_run_past_the_end_of_the_road_holds_the_last_reference_row():
    s = np.linspace(0, 12, 25)
    problem = ControlProblem(reference=kinematic_reference(s, 0 * s, 0.05), width_right=2.0, width_left=2.0,
                             mpc=MPCParams())

    class Bare:  # a controller with no solver attribute
        name = "bare"

        def step(self, k, z, u_prev):
            return ControlStep(u=np.zeros(2), status="optimal", predicted_states=np.tile(z, (9, 1)),
                               predicted_inputs=np.zeros((8, 2)))

    res = run_closed_loop(problem, Bare(), problem.reference[0].copy(), 30)
    assert res.solver == "" and len(res.reference) == 31
    np.testing.assert_array_equal(res.reference[:25], problem.reference)
    np.testing.assert_array_equal(res.reference[25:], np.tile(problem.reference[-1], (6, 1)))


def test_an_input_as_a_column_or_as_integers_is_applied_as_two_floats():
    problem = _problem()

    class Shaped(PurePursuit):
        def step(self, k, z, u_prev):
            out = super().step(k, z, u_prev)
            out.u = np.array([[0], [1]]) if k % 2 else [0, 1]  # a column, then a list of integers
            return out

    res = run_closed_loop(problem, Shaped(problem), np.array([0, 0, 10.0, 0, 0, 0]), 4)
    assert res.status == ["optimal"] * 4 and res.inputs.dtype == np.float64
    np.testing.assert_array_equal(res.inputs, [[0.0, 1.0]] * 4)


def test_a_controller_whose_plan_cannot_be_read_is_recorded_as_failed():
    """A plan that is not an array of states fails the step like an exception would: recorded, handled."""
    problem = _problem()

    class NoPlan(PurePursuit):
        def step(self, k, z, u_prev):
            out = super().step(k, z, u_prev)
            if k == 1:
                out.predicted_states = None
            return out

    res = run_closed_loop(problem, NoPlan(problem), np.array([0, 0, 10.0, 0, 0, 0]), 3)
    assert res.status == ["optimal", "solver_error", "optimal"] and res.infos[1]["exception"].startswith("IndexError")
    np.testing.assert_array_equal(res.plans[1], np.tile(res.states[1, :2], (problem.mpc.horizon + 1, 1)))
    assert [p.shape for p in res.plans] == [(problem.mpc.horizon + 1, 2)] * 3


def test_plans_of_changing_length_are_written_and_read_back(tmp_path):
    """A controller may shorten its horizon near the end of the road: each step's plan is kept as it was."""
    from mpcbook.simulate import load_result

    problem = _problem()

    class Shrinking(PurePursuit):
        def step(self, k, z, u_prev):
            out = super().step(k, z, u_prev)
            out.predicted_states = out.predicted_states[: 9 - k]
            return out

    res = run_closed_loop(problem, Shrinking(problem), np.array([0, 0, 10.0, 0, 0, 0]), 4)
    assert [p.shape for p in res.plans] == [(9, 2), (8, 2), (7, 2), (6, 2)]
    d = res.to_dict()
    assert [len(p) for p in d["plans"]] == [9, 8, 7, 6] and d["plans"][3] == res.plans[3].tolist()
    again = load_result(res.to_json(tmp_path / "result.json"))
    assert all(np.array_equal(a, b) for a, b in zip(again.plans, res.plans, strict=True))


def test_a_failed_steps_plan_is_the_measured_state_held():
    problem = _problem()
    res = run_closed_loop(problem, PurePursuit(problem, fail_at={2}), np.array([0, 0, 10.0, 0, 0, 0]), 4)
    np.testing.assert_array_equal(res.plans[2], np.tile(res.states[2, :2], (9, 1)))
    assert res.infos[2] == {"exception": "RuntimeError: solver exploded"}


def test_progress_bar_on_stderr(capsys):
    problem = _problem()
    run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 6, scenario="demo",
                    progress=True)
    err = capsys.readouterr().err
    frames = err.split("\r")[1:]
    assert frames[0].startswith("demo pursuit [####    ") and " 1/6 optimal " in frames[0]  # 1/6 of 24
    assert frames[-1].startswith("demo pursuit [" + "#" * 24 + "] 6/6 optimal ") and frames[-1].endswith(" s\n")
    assert not err.endswith("\n\n")  # one line end, no blank line after the bar
    run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 3, progress=True)
    assert capsys.readouterr().err.split("\r")[-1].startswith("run pursuit [" + "#" * 24 + "] 3/3")
    run_closed_loop(problem, PurePursuit(problem, interrupt_at=2), np.array([0, 0, 10.0, 0, 0, 0]), 5, progress=True)
    err = capsys.readouterr().err
    assert err.startswith("\rrun pursuit [####    ") and " 1/5 " in err and err.endswith(" s\n")  # line closed
    run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 3)
    assert capsys.readouterr().err == ""  # quiet by default


def test_a_run_in_a_worker_thread_leaves_the_signal_handler_alone():
    """Campaign workers run closed loops in threads, where Python allows no signal handler to be set."""
    import threading

    problem = _problem()
    before = signal.getsignal(signal.SIGINT)
    out: dict = {}

    def work():
        try:
            out["result"] = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, 0, 0]), 5)
        except BaseException as err:  # noqa: BLE001 - the test reports whatever the thread raised
            out["error"] = err

    worker = threading.Thread(target=work)
    worker.start()
    worker.join()
    assert "error" not in out, out.get("error")
    assert out["result"].summary["steps"] == 5 and not out["result"].interrupted
    assert signal.getsignal(signal.SIGINT) is before


def test_the_controller_gets_float_states_from_an_integer_initial_state():
    problem = _problem()
    seen: list[tuple] = []

    class Recording(PurePursuit):
        def step(self, k, z, u_prev):
            seen.append((z.dtype, u_prev.dtype, z.shape, u_prev.shape))
            return super().step(k, z, u_prev)

    res = run_closed_loop(problem, Recording(problem), [0, 0, 10, 0, 0, 0], 3)
    assert seen == [(np.dtype(np.float64), np.dtype(np.float64), (6,), (2,))] * 3
    assert res.states.dtype == np.float64 and np.array_equal(res.states[0], [0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    seen.clear()  # a plant that reports whole numbers (a quantised measurement)

    def rounded(z, u, ts, params):
        return np.round(plant_step(z, u, ts, params)).astype(int)

    res = run_closed_loop(problem, Recording(problem), np.array([0, 0, 10.0, 0, 0, 0]), 3, plant=rounded)
    assert seen == [(np.dtype(np.float64), np.dtype(np.float64), (6,), (2,))] * 3 and res.states.dtype == np.float64


def test_the_summary_reintegrates_the_path_with_the_problems_own_car():
    """The continuous-path clearance is re-integrated between the samples with the car that ran, not Table I's."""
    from mpcbook.params import VehicleParams

    car = dataclasses.replace(VehicleParams(), m=2600.0, I_z=4200.0, C_af=90e3)
    problem = dataclasses.replace(_problem((Obstacle(25.0, 2.0 * np.sin(25.0 / 15.0) + 1.2, 0.5),)), vehicle=car)
    res = run_closed_loop(problem, PurePursuit(problem), np.array([0, 0, 10.0, 0, np.arctan(2.0 / 15.0), 0]), 60)
    m = problem.mpc
    limits = {"delta_max": m.delta_max, "a_bounds": (m.a_min, m.a_max), "rate": (m.ddelta_max, m.da_max)}

    def figures(params):
        return summarize(res.states, res.inputs, res.reference, res.status, res.solve_time_s, m.ts, problem.obstacles,
                         problem.width_right, problem.width_left, road_xy=problem.reference[:, :2], params=params,
                         limits=limits)

    own, table_1 = figures(car), figures(VehicleParams())
    assert res.summary == own
    # and the plant moved with that car
    assert np.array_equal(res.states[1], plant_step(res.states[0], res.inputs[0], m.ts, car))
    assert not np.array_equal(res.states[1], plant_step(res.states[0], res.inputs[0], m.ts, VehicleParams()))
    assert own["clearance_per_obstacle_m"] != table_1["clearance_per_obstacle_m"]  # the car makes a difference


def test_progress_bar_redraws_at_most_twice_a_second_and_always_at_the_end(monkeypatch, capsys):
    """With a clock under the test's control: a frame 0.5 s or more after the last one, and the last step's."""
    import types

    import mpcbook.simulate as simulate_module

    clock = {"now": 0.0}
    monkeypatch.setattr(simulate_module, "time", types.SimpleNamespace(perf_counter=lambda: clock["now"]))

    def frame(done, total, hashes, status, elapsed):
        return f"\rroad lpvmpc [{'#' * hashes}{' ' * (24 - hashes)}] {done}/{total} {status.ljust(18)} {elapsed} s"

    bar = simulate_module._Progress(5, "road lpvmpc", True)  # the clock reads 0.0: the first frame is drawn still
    for now, k, status in ((0.0, 0, "optimal"), (0.25, 1, "optimal"), (0.5, 2, "infeasible"), (0.75, 3, "optimal"),
                           (1.0, 4, "fallback")):
        clock["now"] = now
        bar.update(k, status)
    assert capsys.readouterr().err == (frame(1, 5, 4, "optimal", "  0.0") + frame(3, 5, 14, "infeasible", "  0.5")
                                       + frame(5, 5, 24, "fallback", "  1.0") + "\n")  # the last frame ends the line
    bar.close()
    assert capsys.readouterr().err == ""
    clock["now"] = 0.0
    bar = simulate_module._Progress(5, "road lpvmpc", True)
    bar.update(0, "optimal")  # drawn at 0.0 s on the clock
    bar.close()
    assert capsys.readouterr().err == frame(1, 5, 4, "optimal", "  0.0") + "\n"
    clock["now"] = 10.0  # a run stopped early: close() ends the line the bar left open
    bar = simulate_module._Progress(5, "road lpvmpc", True)
    clock["now"] = 12.5
    bar.update(0, "optimal")
    bar.close()
    assert capsys.readouterr().err == frame(1, 5, 4, "optimal", "  2.5") + "\n"
    bar.close()
    assert capsys.readouterr().err == ""  # closed once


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


def _clocked_checkpoints(monkeypatch, step_s: float, write_s: float):
    """The checkpoints' clock under the test's control: each step takes ``step_s``, each write ``write_s``.

    Returns the list the step count of every write is appended to, and the controller that ticks.
    """
    import mpcbook.simulate as simulate_module

    clock = {"now": 0.0}
    written: list[int] = []
    monkeypatch.setattr(simulate_module, "_clock", lambda: clock["now"])
    original = simulate_module.SimulationResult.to_json

    def timed_write(self, path):
        clock["now"] += write_s
        written.append(len(self.inputs))
        return original(self, path)

    monkeypatch.setattr(simulate_module.SimulationResult, "to_json", timed_write)

    class Ticking(PurePursuit):
        def step(self, k, z, u_prev):
            clock["now"] += step_s
            return super().step(k, z, u_prev)

    return written, Ticking


def test_checkpoints_cost_a_bounded_share_of_the_run(tmp_path, monkeypatch):
    """A step takes 10 ms, a write 1 s; a write then waits 19 s."""
    import mpcbook.simulate as simulate_module

    written, Ticking = _clocked_checkpoints(monkeypatch, 0.01, 1.0)
    problem = _problem()
    res = run_closed_loop(problem, Ticking(problem), np.array([0, 0, 10.0, 0, 0, 0]), 110,
                          checkpoint=tmp_path / "r.json")
    # 110 steps = 1.1 s of steps: the first checkpoint at step 50 (1 s), none after it, then the final write
    assert len(written) == res.checkpoints == 2
    assert written == [50, 110]  # the first as soon as 50 steps are done (at 0.5 s), whatever the clock reads
    assert len(written) - 1 <= 1 + (0.01 * 110) / (1.0 + simulate_module.CHECKPOINT_COST_RATIO) + 1
    assert json.loads((tmp_path / "r.json").read_text())["summary"]["steps"] == 110


def test_each_checkpoint_waits_its_cost_ratio_times_the_last_writes_time(tmp_path, monkeypatch):
    """A step takes 0.125 s and a write 0.5 s (exact in binary): after a write ending at ``t`` the next one
    waits until ``t + 19 * 0.5`` s and at least 50 steps, so the writes fall after steps 50, 126, 202."""
    import mpcbook.simulate as simulate_module

    written, Ticking = _clocked_checkpoints(monkeypatch, 0.125, 0.5)
    s = np.linspace(0, 150, 301)
    problem = ControlProblem(reference=kinematic_reference(s, 0 * s, 0.05), width_right=2.0, width_left=2.0,
                             obstacles=(), mpc=MPCParams())
    assert simulate_module.CHECKPOINT_COST_RATIO == 19.0 and simulate_module.CHECKPOINT_EVERY == 50
    res = run_closed_loop(problem, Ticking(problem), np.array([0, 0, 10.0, 0, 0, 0]), 250,
                          checkpoint=tmp_path / "r.json")
    assert res.terminated is None and written == [50, 126, 202, 250] and res.checkpoints == 4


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


def test_divergence_reads_each_bound_inclusively_and_gives_both_figures():
    """On a bound is inside the range; past it, the message has the last valid figure beside the new one."""
    from mpcbook.simulate import VX_PLANT_MIN, divergence

    mpc = MPCParams(vx_max=25.0, omega_max=1.5)
    z = np.array([1.0, 2.0, 10.0, 0.5, 0.1, -0.2])

    def after(index, value):
        z_next = z.copy()
        z_next[index] = value
        return z_next

    assert divergence(z, z, mpc) is None
    for index, value in ((2, VX_PLANT_MIN), (2, 25.0), (5, 1.5), (5, -1.5)):
        assert divergence(z, after(index, value), mpc) is None
    assert divergence(z, after(3, np.nan), mpc) == "plant diverged: the state is no longer finite (vx was 10 m/s)"
    assert divergence(z, after(0, np.inf), mpc) == "plant diverged: the state is no longer finite (vx was 10 m/s)"
    assert divergence(z, after(2, -0.25), mpc) == (
        "plant speed vx fell from 10 to -0.25 m/s (< -0.1) in one sample: the car would roll backwards, which the"
        " model does not describe; the run stops here")
    assert divergence(z, after(2, 25.5), mpc) == "plant diverged: vx rose from 10 to 25.5 m/s (> vx_max = 25)"
    assert divergence(z, after(5, -1.75), mpc) == (
        "plant diverged: |omega| rose from 0.2 to 1.75 rad/s (> omega_max = 1.5)")
    assert divergence(z, after(5, 1.625), mpc) == (
        "plant diverged: |omega| rose from 0.2 to 1.62 rad/s (> omega_max = 1.5)")


@pytest.mark.parametrize("case, words", [
    ("nan", "no longer finite"), ("fast", "vx rose from"), ("yaw", "|omega| rose from"),
    ("backwards", "would roll backwards")])
def test_divergence_ends_the_run_naming_reason_and_step(tmp_path, case, words):
    """A plant state beyond its range ends the run at that step; the summary says so first; result.json is written."""
    problem = _problem()
    mpc = {"nan": MPCParams(), "fast": MPCParams(vx_max=11.0), "yaw": MPCParams(omega_max=0.08),
           "backwards": MPCParams()}[case]
    problem = dataclasses.replace(problem, mpc=mpc)
    from mpcbook.model import plant_step

    def plant(z, u, ts, params):
        z_next = plant_step(z, u, ts, params)
        if case == "nan" and z[0] > 20.0:
            z_next[3] = np.nan
        if case == "backwards" and z[0] > 20.0:
            z_next[2] = -0.5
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
