"""`mpcbook campaign`: spec validation, draws, Wilson intervals, the runner on Dask (resuming,
failed tasks, Ctrl-C, a killed client and a killed worker) and the summary."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mpcbook.campaign import apply_draw, draw, execute_run, load_spec, run_campaign, summarize_campaign
from mpcbook.campaign.roadframe import RoadFrame, road_coordinates, road_point
from mpcbook.campaign.spec import SpecError
from mpcbook.campaign.summary import distribution, wilson_interval
from mpcbook.cli import main
from mpcbook.reference import paper_sine_road
from mpcbook.scenario import load_scenario

SUITE = Path(__file__).parent / "scenarios"
STRAIGHT = SUITE / "straight-lane-change.toml"
Z95 = 1.959963984540054  # Phi^-1(0.975)


def _spec(tmp_path, body: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


BASE = f'''name = "t"
scenario = "{STRAIGHT}"
controllers = ["nmpc"]
runs = 3
seed = 1
steps = 6
'''


# ---------------------------------------------------------------- spec validation
BAD = [
    ("rnus = 3\n", "rnus", "unknown key"),
    ("[vary]\nbogus = [0, 1]\n", "vary.bogus", "unknown key"),
    ("[vary]\nobstacle_offset = 0.5\n", "vary.obstacle_offset", "must be [low, high]"),
    ("[vary]\nobstacle_offset = [1.0, 0.0]\n", "vary.obstacle_offset", "low must be <= high"),
    ("[vary]\nobstacle_offset = [0.0, \"a\"]\n", "vary.obstacle_offset", "two finite numbers"),
    ("[vary]\nobstacle_radius = [0.0, 1.0]\n", "vary.obstacle_radius", "must be > 0"),
    ("[vary]\ninitial_speed = [-1.0, 1.0]\n", "vary.initial_speed", "must be > 0"),
    ("[vary]\nhorizon = [4, 8.5]\n", "vary.horizon", "two integers"),
    ("[vary]\nhorizon = [4, 400]\n", "vary.horizon", "at 400 the scenario is invalid: road.x: needs at least"),
    ("[vary]\nobstacle_count = [0, 3]\n", "vary.obstacle_count", "high must be <= 1"),
    ("[vary]\nroad_amplitude = [1.0, 2.0]\n", "vary.road_amplitude", "unknown key"),  # no generator here
    ("[solvers]\nlpvmpc = \"osqp\"\n", "solvers.lpvmpc", "not one of the spec's controllers"),
    ("[solvers]\nnmpc = 3\n", "solvers.nmpc", "must be a string"),
    ("road_tolerance = -1.0\n", "road_tolerance", "must be a finite number >= 0"),
]


@pytest.mark.parametrize("extra, key, problem", BAD)
def test_bad_spec_keys_are_one_line_naming_file_and_key(tmp_path, extra, key, problem):
    path = _spec(tmp_path, BASE + extra)
    with pytest.raises(SpecError) as err:
        load_spec(path)
    text = str(err.value)
    assert text.startswith(f"{path}: {key}: ") and problem in text and "\n" not in text


@pytest.mark.parametrize("old, new, key, problem", [
    ("runs = 3", "runs = 0", "runs", "must be >= 1"),
    ("runs = 3", "runs = \"3\"", "runs", "must be an integer"),
    ("runs = 3\n", "", "runs", "missing"),
    ("seed = 1", "seed = -1", "seed", "must be >= 0"),
    ("seed = 1", "seed = 1.5", "seed", "must be an integer"),
    ('controllers = ["nmpc"]', "controllers = []", "controllers", "non-empty list"),
    ('controllers = ["nmpc"]', 'controllers = ["mpc"]', "controllers", "unknown controller 'mpc'"),
    ('controllers = ["nmpc"]', 'controllers = ["nmpc", "nmpc"]', "controllers", "twice"),
    ('name = "t"', 'name = "a/b"', "name", "without '/'"),
    ("steps = 6", "steps = 100000", "steps", "must be <= 159"),
    (f'scenario = "{STRAIGHT}"', 'scenario = "nowhere.toml"', "scenario", "no such built-in scenario or file"),
    ("seed = 1", "seed = [", "toml", "not valid TOML"),
])
def test_bad_top_level_values(tmp_path, old, new, key, problem):
    path = _spec(tmp_path, BASE.replace(old, new))
    with pytest.raises(SpecError) as err:
        load_spec(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and problem in str(err.value)


def test_spec_keys_that_need_an_obstacle_or_a_solver_make_controller_accepts(tmp_path):
    path = _spec(tmp_path, BASE.replace(str(STRAIGHT), "paper-rt") + "[vary]\nobstacle_offset = [0.0, 1.0]\n")
    with pytest.raises(SpecError, match=r"vary.obstacle_offset: the scenario builtin:paper-rt has no obstacle"):
        load_spec(path)
    body = BASE.replace('["nmpc"]', '["lpvmpc"]') + '[solvers]\nlpvmpc = "no-such-solver"\n'
    with pytest.raises(SpecError, match=r"solvers.lpvmpc: rejected: .*no-such-solver"):
        load_spec(_spec(tmp_path, body))
    with pytest.raises(SpecError, match=r": file: no such file"):
        load_spec(tmp_path / "absent.toml")


def test_a_valid_spec_with_every_kind_of_key(tmp_path):
    body = '''name = "all"
description = "every key"
scenario = "paper-obstacle"
controllers = ["lpvmpc", "nmpc"]
runs = 200
seed = 7
road_tolerance = 0.001
[solvers]
lpvmpc = "clarabel"
[vary]
obstacle_offset = [-0.8, 0.8]
obstacle_radius = [0.6, 1.4]
initial_speed = [9.0, 11.0]
obstacle_speed = [0.0, 6.0]
road_amplitude = [15.0, 19.0]
horizon = [6, 10]
'''
    spec = load_spec(_spec(tmp_path, body))
    assert spec.controllers == ("lpvmpc", "nmpc") and spec.runs == 200 and spec.solvers == {"lpvmpc": "clarabel"}
    assert list(spec.vary) == sorted(spec.vary) and spec.vary["horizon"] == (6, 10)
    assert spec.key("road_amplitude").needs == "generator" and spec.key("horizon").integer
    assert spec.fingerprint()["scenario_sha256"] == spec.scenario_sha256 and "runs" not in spec.fingerprint()


def test_the_shipped_campaign_specs_load():
    """``campaigns/*.toml`` are what a user copies first: each must be a valid spec, drawn in range."""
    shipped = sorted((Path(__file__).resolve().parents[1] / "campaigns").glob("*.toml"))
    assert shipped
    for path in shipped:
        spec = load_spec(path)
        assert spec.runs >= 1 and spec.controllers
        for r in (0, spec.runs - 1):
            values, _ = draw(spec, r)
            for key, (low, high) in spec.vary.items():
                assert low <= values[key] <= high, (path.name, key)


def test_cli_spec_errors_exit_2_with_one_line(tmp_path, capsys):
    path = _spec(tmp_path, BASE + "[vary]\nobstacle_radius = [0.0, 1.0]\n")
    assert main(["campaign", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: vary.obstacle_radius" in err
    good = _spec(tmp_path, BASE, "good.toml")
    assert main(["campaign", str(good), "--out", str(tmp_path / "o"), "--workers", "2",
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert main(["campaign", str(good), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2


def test_without_dask_the_command_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    good = _spec(tmp_path, BASE)
    assert main(["campaign", str(good), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'mpcbook[campaign]'" in err
    assert not (tmp_path / "o").exists()  # nothing started


# ---------------------------------------------------------------- Wilson interval and distributions
def test_wilson_interval_against_hand_computation_and_scipy():
    from scipy.stats import binomtest

    # by hand: k = 0 and k = n have the closed forms z^2 / (n + z^2) and n / (n + z^2)
    assert wilson_interval(0, 10) == pytest.approx((0.0, Z95**2 / (10 + Z95**2)), abs=1e-12)
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + Z95**2), 1.0), abs=1e-12)
    # k = 7, n = 10 written out: centre (0.7 + z^2/20) / (1 + z^2/10), half z/(1 + z^2/10) sqrt(0.021 + z^2/400)
    c = (0.7 + Z95**2 / 20) / (1 + Z95**2 / 10)
    h = Z95 / (1 + Z95**2 / 10) * math.sqrt(0.7 * 0.3 / 10 + Z95**2 / 400)
    assert wilson_interval(7, 10) == pytest.approx((c - h, c + h), abs=1e-12)
    assert wilson_interval(7, 10) == pytest.approx((0.3967781, 0.8922087), abs=1e-6)  # textbook value
    for k, n in [(0, 1), (1, 1), (3, 17), (150, 200), (199, 200), (200, 200), (50, 400)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-9)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(5, 4)


def test_wilson_interval_contains_the_proportion_exactly():
    """The report draws k/n with error bars k/n - lo and hi - k/n: both must be >= 0 (at k = 0 or n the rounding
    of centre -/+ half used to miss the proportion by 1e-16, and matplotlib refused the figure)."""
    for n in range(1, 301):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n)
    assert wilson_interval(0, 13)[0] == 0.0 and wilson_interval(13, 13)[1] == 1.0


def test_distribution_of_known_values():
    d = distribution([5.0, 1.0, None, 3.0, 2.0, 4.0, float("nan")])
    assert d == pytest.approx({"count": 5, "min": 1.0, "p05": 1.2, "p25": 2.0, "median": 3.0, "p75": 4.0,
                               "p95": 4.8, "max": 5.0, "mean": 3.0}, abs=1e-12)
    assert distribution([None]) is None


# ---------------------------------------------------------------- draws and the scenarios they give
def _load(tmp_path, vary: str, base: str = BASE, runs: int = 3) -> object:
    return load_spec(_spec(tmp_path, base.replace("runs = 3", f"runs = {runs}") + "[vary]\n" + vary))


def test_draws_depend_on_seed_and_run_only(tmp_path):
    vary = "obstacle_offset = [-0.8, 0.8]\nobstacle_radius = [0.6, 1.4]\nhorizon = [6, 9]\n"
    small, large = _load(tmp_path, vary, runs=3), _load(tmp_path, vary, runs=300)
    for r in range(3):
        assert draw(small, r) == draw(large, r)  # growing the campaign keeps its first draws
    values = [draw(large, r)[0] for r in range(300)]
    offsets = np.array([v["obstacle_offset"] for v in values])
    assert offsets.min() >= -0.8 and offsets.max() <= 0.8 and offsets.std() > 0.3
    horizons = {v["horizon"] for v in values}
    assert horizons == {6, 7, 8, 9} and all(isinstance(v["horizon"], int) for v in values)
    other = load_spec(_spec(tmp_path, BASE.replace("seed = 1", "seed = 2") + "[vary]\n" + vary, "o.toml"))
    assert draw(other, 0) != draw(small, 0)


def test_obstacle_count_draws_a_subset_of_the_scenarios_obstacles(tmp_path):
    base = BASE.replace(str(STRAIGHT), str(SUITE / "two-obstacles.toml"))
    spec = _load(tmp_path, "obstacle_count = [0, 2]\n", base=base, runs=60)
    two = load_scenario(SUITE / "two-obstacles.toml").obstacles
    seen = set()
    for r in range(60):
        values, subset = draw(spec, r)
        assert len(subset) == values["obstacle_count"] and subset == sorted(subset)
        sc = apply_draw(spec, values, subset)
        assert sc.obstacles == tuple(two[i] for i in subset)
        seen.add(tuple(subset))
    assert seen == {(), (0,), (1,), (0, 1)}


def test_applied_draws_on_a_straight_road(tmp_path):
    spec = _load(tmp_path, "obstacle_offset = [0.0, 1.0]\n")
    base = load_scenario(STRAIGHT)
    values = {"obstacle_offset": 0.7, "obstacle_shift": -3.0, "obstacle_radius": 0.9, "obstacle_speed": 4.0,
              "obstacle_lateral_speed": -0.5, "initial_speed": 9.5, "initial_offset": 0.4,
              "road_width_left": 2.0, "road_width_right": 3.0, "safety_margin": 0.2, "horizon": 6}
    sc = apply_draw(spec, values, None)
    ob = sc.obstacles[0]  # the road runs along +X: its normal is +Y
    assert (ob.x, ob.y, ob.radius, ob.vx, ob.vy) == pytest.approx((45.0 - 3.0, 0.7, 0.9, 4.0, -0.5), abs=1e-12)
    assert sc.initial_state[2] == 9.5 and sc.initial_state[:2] == pytest.approx([0.0, 0.4], abs=1e-12)
    assert (sc.width_left, sc.width_right, sc.mpc.safety_margin, sc.mpc.horizon) == (2.0, 3.0, 0.2, 6)
    assert sc.steps == 6 and np.array_equal(sc.road_x, base.road_x)
    # nothing drawn: the file's obstacle, exactly
    assert apply_draw(spec, {}, None).obstacles == base.obstacles


def test_obstacles_follow_a_drawn_road(tmp_path):
    spec = _load(tmp_path, "road_amplitude = [12.0, 20.0]\n", base=BASE.replace(str(STRAIGHT), "paper-obstacle"))
    base = load_scenario("paper-obstacle")
    frame0 = RoadFrame(np.column_stack([base.road_x, base.road_y]))
    s0, e0, _, _ = road_coordinates(frame0, base.obstacles[0].center)
    sc = apply_draw(spec, {"road_amplitude": 12.0, "obstacle_offset": 0.5}, None)
    x, y = paper_sine_road(amplitude=12.0, ts=0.05)
    assert np.allclose(sc.road_x, x) and np.allclose(sc.road_y, y)
    frame = RoadFrame(np.column_stack([sc.road_x, sc.road_y]))
    s, e, _, _ = road_coordinates(frame, sc.obstacles[0].center)
    assert (s, e) == pytest.approx((s0, e0 + 0.5), abs=1e-6)  # same place along the new road, 0.5 m to the left


def test_road_coordinates_round_trip():
    x, y = paper_sine_road(ts=0.05)
    frame = RoadFrame(np.column_stack([x, y]))
    rng = np.random.default_rng(0)
    seg = np.diff(frame.S)
    for _ in range(200):
        j = int(rng.integers(0, len(seg)))
        s = frame.S[j] + rng.uniform(0.2, 0.8) * seg[j]
        e = rng.uniform(-2.0, 2.0)
        p, d, n = road_point(frame, s, e)
        assert math.hypot(*d) == pytest.approx(1.0) and abs(d @ n) < 1e-12
        s2, e2, _, _ = road_coordinates(frame, p)
        assert (s2, e2) == pytest.approx((s, e), abs=1e-9)
    assert frame.length == pytest.approx(float(np.sum(np.hypot(np.diff(x), np.diff(y)))))


# ---------------------------------------------------------------- one run, and a run whose task raises
FAILING = '''name = "f"
scenario = "paper-obstacle"
controllers = ["nmpc"]
runs = 3
seed = 0
steps = 4
[vary]
horizon = [8, 40]
road_n_points = [12, 60]
'''


def test_execute_run_returns_the_result_or_the_error(tmp_path):
    spec = load_spec(_spec(tmp_path, FAILING))
    invalid = [draw(spec, r)[0]["road_n_points"] < draw(spec, r)[0]["horizon"] + 2 for r in range(3)]
    assert invalid == [False, False, True]  # run 2 draws a road shorter than its horizon
    ok = execute_run(spec, 0, "nmpc")
    assert set(ok) == {"result"} and ok["result"]["campaign"]["values"] == draw(spec, 0)[0]
    assert ok["result"]["summary"]["steps"] == 4 and ok["result"]["horizon"] == draw(spec, 0)[0]["horizon"]
    bad = execute_run(spec, 2, "nmpc")
    assert set(bad) == {"error"} and bad["error"]["error"].startswith("ScenarioError: ")
    assert "road.x: needs at least horizon + 2" in bad["error"]["error"] and "Traceback" in bad["error"]["traceback"]
    assert bad["error"]["campaign"]["run"] == 2 and bad["error"]["campaign"]["values"] == draw(spec, 2)[0]


# ---------------------------------------------------------------- the runner on a local cluster
def _timeless(summary: dict) -> dict:
    """The summary without its one wall-clock figure (each controller's step-time distribution)."""
    out = json.loads(json.dumps(summary))
    for c in out["controllers"].values():
        c.pop("median_step_time_s")
    return out


@pytest.mark.slow
def test_local_campaign_records_failures_resumes_and_grows(tmp_path):
    spec_path = _spec(tmp_path, FAILING)
    out = tmp_path / "out"
    assert run_campaign(load_spec(spec_path), out, workers=1, progress=False) == 0
    runs = out / "runs"
    assert sorted(p.name for p in runs.iterdir()) == ["00000-nmpc", "00001-nmpc", "00002-nmpc"]
    assert (runs / "00002-nmpc" / "error.json").is_file() and not (runs / "00002-nmpc" / "result.json").exists()
    summary = json.loads((out / "summary.json").read_text())
    c = summary["controllers"]["nmpc"]
    assert (c["runs"], c["errors"], c["successes"]) == (3, 1, 2) and summary["complete"]
    assert c["ci95"] == pytest.approx(list(wilson_interval(2, 3)))
    assert c["tyre_range_share"] is None or 0.0 <= c["tyre_range_share"] <= 1.0
    assert "ScenarioError" in (out / "report.md").read_text() and (out / "success_vs_horizon.png").is_file()
    stamp = {p: p.stat().st_mtime_ns for p in runs.rglob("*.json")}
    # a rerun submits nothing and gives the same summary
    assert run_campaign(load_spec(spec_path), out, workers=1, progress=False) == 0
    assert json.loads((out / "campaign.json").read_text())["sessions"][-1]["submitted"] == 0
    assert json.loads((out / "summary.json").read_text()) == summary
    # growing the campaign runs only the new draws, and the old files stay as they were
    spec_path.write_text(FAILING.replace("runs = 3", "runs = 4"))
    assert run_campaign(load_spec(spec_path), out, workers=1, progress=False) == 0
    assert json.loads((out / "campaign.json").read_text())["sessions"][-1]["submitted"] == 1
    assert {p: p.stat().st_mtime_ns for p in stamp} == stamp
    assert json.loads((out / "summary.json").read_text())["controllers"]["nmpc"]["runs"] == 4
    # a changed spec is refused
    spec_path.write_text(FAILING.replace("runs = 3", "runs = 4").replace("seed = 0", "seed = 5"))
    with pytest.raises(SpecError, match="seed: differs from the campaign"):
        run_campaign(load_spec(spec_path), out, workers=1, progress=False)


# ---------------------------------------------------------------- a Dask scheduler and workers as processes
DASK = Path(sys.executable).parent / "dask"
SHORT = f'''name = "dask-test"
scenario = "{STRAIGHT}"
controllers = ["nmpc"]
runs = 6
seed = 3
steps = 30
[vary]
obstacle_offset = [-0.8, 0.8]
obstacle_radius = [0.6, 1.4]
initial_speed = [11.0, 13.0]
'''


def _start(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def _wait(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def _finished(out: Path) -> list[Path]:
    return sorted(out.glob("runs/*/result.json"))


def _campaign(spec: Path, out: Path, address: str, log: Path) -> subprocess.Popen:
    # SIGINT at its default (a background job may inherit it ignored): Ctrl-C is part of the test
    return subprocess.Popen([sys.executable, "-m", "mpcbook.cli", "campaign", str(spec), "--out", str(out),
                             "--scheduler", address, "--quiet"], stdout=log.open("a"), stderr=subprocess.STDOUT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.slow
@pytest.mark.skipif(not DASK.exists(), reason="needs the optional extra 'campaign' (dask[distributed])")
def test_campaign_on_dask_processes_survives_a_killed_client_ctrl_c_and_a_killed_worker(tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs = [_start([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(sched_file)], tmp_path / "scheduler.log")]
    try:
        _wait(lambda: sched_file.exists() and sched_file.stat().st_size > 0, 120, "the scheduler")
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = [str(DASK), "worker", "--scheduler-file", str(sched_file), "--nthreads", "1", "--no-dashboard",
                  "--no-nanny"]
        procs.append(_start(worker, tmp_path / "worker1.log"))
        spec = _spec(tmp_path, SHORT)
        log = tmp_path / "campaign.log"

        # 1. the client killed outright (SIGKILL) mid-way: what was written stays, whole
        interrupted = tmp_path / "interrupted"
        proc = _campaign(spec, interrupted, address, log)
        _wait(lambda: len(_finished(interrupted)) >= 1, 300, "a first finished run")
        proc.kill()
        proc.wait(timeout=30)
        kept = _finished(interrupted)
        assert 1 <= len(kept) < 6
        for p in kept:
            assert json.loads(p.read_text())["summary"]["steps"] == 30  # complete files only
        assert not list(interrupted.glob("runs/*/.*.tmp"))

        # 2. resumed, then Ctrl-C (SIGINT) after one more run: exit 130, everything finished kept
        proc = _campaign(spec, interrupted, address, log)
        _wait(lambda: len(_finished(interrupted)) > len(kept), 300, "a resumed run")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130
        after_ctrl_c = _finished(interrupted)
        assert set(kept) <= set(after_ctrl_c)

        # 3. resumed again with a second worker; the first one killed once a run has come back
        procs.append(_start(worker, tmp_path / "worker2.log"))
        before = len(_finished(interrupted))
        proc = _campaign(spec, interrupted, address, log)
        if before < 6:
            _wait(lambda: len(_finished(interrupted)) > before or proc.poll() is not None, 300, "a run")
        _stop(procs[1])
        assert proc.wait(timeout=600) == 0, log.read_text()
        # the killed client recorded no session; the Ctrl-C one and the last did
        sessions = json.loads((interrupted / "campaign.json").read_text())["sessions"]
        assert [s["interrupted"] for s in sessions] == [True, False]
        assert len(kept) + sum(s["finished"] for s in sessions) == 6  # every run written exactly once

        # 4. the same spec uninterrupted: the same summary (but for the step times)
        whole = tmp_path / "whole"
        proc = _campaign(spec, whole, address, log)
        assert proc.wait(timeout=600) == 0, log.read_text()
        a = json.loads((interrupted / "summary.json").read_text())
        b = json.loads((whole / "summary.json").read_text())
        assert a["complete"] and b["complete"] and a["controllers"]["nmpc"]["runs"] == 6
        assert _timeless(a) == _timeless(b)
        for p in _finished(whole):  # and the same trajectories, run by run
            q = interrupted / p.relative_to(whole)
            assert json.loads(p.read_text())["states"] == json.loads(q.read_text())["states"]
        assert summarize_campaign(load_spec(spec), interrupted) == a
    finally:
        for p in reversed(procs):
            _stop(p)
