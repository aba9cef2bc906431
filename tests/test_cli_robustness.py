"""Command-line robustness: interruption, determinism, fuzzed scenario files."""

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpcbook.scenario import ScenarioError, load_scenario, parse_scenario

SUITE = Path(__file__).parent / "scenarios"


def _base_doc():
    return tomllib.loads((SUITE / "straight-lane-change.toml").read_text())


values = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                   st.text(max_size=8), st.lists(st.floats(allow_nan=True), max_size=8),
                   st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))
paths = st.sampled_from([("name",), ("description",), ("road", "width_right"), ("road", "width_left"),
                         ("road", "x"), ("road", "y"), ("road", "generator"), ("initial", "state"),
                         ("controller", "horizon"), ("controller", "ts"), ("controller", "Q"),
                         ("controller", "discretization"), ("controller", "position_bounds"),
                         ("controller", "safety_margin"), ("controller", "sampling_margin"),
                         ("simulation", "steps"), ("road", "bogus"), ("bogus",)])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(paths, values), min_size=1, max_size=3))
def test_loader_accepts_or_rejects_with_one_line_naming_the_field(edits):
    doc = _base_doc()
    for path, value in edits:
        node = doc
        for key in path[:-1]:
            node = node.setdefault(key, {})
        if value is None:
            node.pop(path[-1], None)
        else:
            node[path[-1]] = value
    try:
        sc = parse_scenario(doc, "fuzz.toml")
    except ScenarioError as err:
        msg = str(err)
        assert "\n" not in msg and msg.startswith("fuzz.toml: ")
        assert err.field and err.field.split(".")[0].split("[")[0] in {
            "name", "description", "road", "obstacle", "initial", "controller", "simulation", "bogus"}
        return
    # accepted: everything a controller reads is finite and consistent
    assert np.all(np.isfinite(sc.reference)) and sc.initial_state[2] > 0
    assert 1 <= sc.steps <= sc.max_steps and sc.width_left > 0 and sc.width_right > 0


def _simulate(*args, cwd, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "mpcbook.cli", "simulate", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.slow
def test_sigint_writes_partial_result_and_exits_130(tmp_path):
    proc = _simulate("paper-obstacle", "--controller", "nmpc", "--out", str(tmp_path / "out"), cwd=tmp_path)
    result = tmp_path / "out" / "result.json"
    # wait until the loop has run: the progress bar shows a step count
    deadline = time.time() + 120
    seen = ""
    while time.time() < deadline:
        ch = proc.stderr.read(1)
        if not ch:
            break
        seen += ch
        if "/285" in seen:  # the progress bar printed its first step
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    d = json.loads(result.read_text())
    assert d["interrupted"] is True
    K = d["summary"]["steps"]
    assert 0 < K < 285
    assert len(d["states"]) == K + 1 and len(d["inputs"]) == K and len(d["status"]) == K


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lpvmpc", "nmpc"])
def test_same_scenario_twice_gives_identical_states(tmp_path, controller):
    runs = []
    for i in range(2):
        proc = _simulate(str(SUITE / "obstacle-near-start.toml"), "--controller", controller, "--steps", "40",
                         "--quiet", "--out", str(tmp_path / str(i)), cwd=tmp_path)
        proc.communicate(timeout=300)
        assert proc.returncode == 0
        runs.append(json.loads((tmp_path / str(i) / "result.json").read_text()))
    assert runs[0]["states"] == runs[1]["states"]
    assert runs[0]["inputs"] == runs[1]["inputs"]


def test_suite_files_load():
    names = sorted(p.stem for p in SUITE.glob("*.toml"))
    assert len(names) >= 7
    for p in SUITE.glob("*.toml"):
        assert load_scenario(p).name == p.stem


# ---------------------------------------------------------------- the simulate command, in process
def _straight_file(tmp_path, speed, spacing, **controller):
    s = spacing * np.arange(80)
    lines = ['name = "straight"', "[road]", f"x = {s.tolist()}", f"y = {[0.0] * len(s)}", "width_right = 2.0",
             "width_left = 2.0", "[initial]", f"state = [0.0, 0.0, {speed}, 0.0, 0.0, 0.0]", "[controller]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in controller.items()]
    path = tmp_path / "straight.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_simulate_with_clarabel_end_to_end(tmp_path, capsys):
    from mpcbook.cli import main

    runs = {}
    for solver in ("clarabel", "osqp"):
        assert main(["simulate", "paper-rt", "--controller", "lpvmpc", "--solver", solver, "--steps", "4",
                     "--quiet", "--out", str(tmp_path / solver)]) == 0
        runs[solver] = json.loads((tmp_path / solver / "result.json").read_text())
    out = capsys.readouterr()
    d = runs["clarabel"]
    assert d["solver"] == "clarabel" and d["controller"] == "lpvmpc" and d["summary"]["steps"] == 4
    assert d["status"] == ["optimal"] * 4 and d["summary"]["min_clearance_m"] is None
    # two solvers, one QP: the same inputs
    np.testing.assert_allclose(d["inputs"], runs["osqp"]["inputs"], atol=1e-4)
    assert "paper-rt / lpvmpc (clarabel): 4 steps, 0 failed, collision: no" in out.out
    assert "min clearance n/a (no obstacle)" in out.out and f"wrote {tmp_path / 'clarabel' / 'result.json'}" in out.out
    assert out.err == ""  # --quiet, the paper's speeds: no progress bar, no warning


def test_simulate_warns_when_euler_runs_below_its_critical_speed(tmp_path, capsys):
    from mpcbook.analysis import critical_euler_speed
    from mpcbook.cli import main

    path = _straight_file(tmp_path, 5.0, 0.25, discretization="euler")
    assert main(["simulate", str(path), "--controller", "nmpc", "--steps", "2", "--quiet", "--out",
                 str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: {path}: speeds down to 5.00 m/s lie below ")
    assert f"{critical_euler_speed(0.05):.2f} m/s" in err[0] and 'discretization = "zoh"' in err[0]
    # the same road with the exact prediction: no warning
    path = _straight_file(tmp_path, 5.0, 0.25, discretization="zoh")
    assert main(["simulate", str(path), "--controller", "nmpc", "--steps", "1", "--quiet", "--out",
                 str(tmp_path / "zoh")]) == 0
    assert capsys.readouterr().err == ""


def test_simulate_warns_when_the_papers_lpvmpc_is_unstable_at_the_top_speed(tmp_path, capsys):
    from mpcbook.cli import main

    path = _straight_file(tmp_path, 30.0, 1.5, embedding="paper")
    assert main(["simulate", str(path), "--controller", "lpvmpc", "--steps", "2", "--quiet", "--out",
                 str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: {path}: speeds up to 30.0 m/s;")
    assert "linearly unstable above about" in err[0] and 'embedding = "secant"' in err[0]
    # the NMPC has no such limit: no warning for it
    assert main(["simulate", str(path), "--controller", "nmpc", "--steps", "1", "--quiet", "--out",
                 str(tmp_path / "nmpc")]) == 0
    assert capsys.readouterr().err == ""


def test_simulate_prints_the_scenarios_note(tmp_path, capsys):
    from mpcbook.cli import main

    path = SUITE / "blocked-road.toml"
    assert main(["simulate", str(path), "--controller", "nmpc", "--steps", "2", "--quiet", "--out",
                 str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.splitlines()
    notes = [line for line in err if line.startswith("note: ")]
    assert len(notes) == 1 and notes[0].startswith(f"note: {path}: ") and "blocks the whole road" in notes[0]
    # its braking reference ends below the Euler prediction's critical speed, and N = 8 looks less far
    # ahead than the car needs to stop: each said once, one line each, and nothing else
    warnings = [line for line in err if not line.startswith("note: ")]
    assert len(warnings) == 2 and all(line.startswith(f"warning: {path}: ") for line in warnings)
    assert sum(" speeds down to " in line for line in warnings) == 1
    assert sum(" looks " in line and " needed to stop " in line for line in warnings) == 1


def test_an_internal_error_exits_1(tmp_path):
    """A bug (here: the closed loop raising) is not a usage error: exit code 1, with the traceback."""
    code = ("import sys\nimport mpcbook.simulate\n"
            "def boom(*args, **kwargs):\n    raise RuntimeError('internal failure for the test')\n"
            "mpcbook.simulate.run_closed_loop = boom\nfrom mpcbook.cli import main\n"
            "sys.exit(main(['simulate', 'paper-rt', '--controller', 'nmpc', '--steps', '1', '--quiet']))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "RuntimeError: internal failure for the test" in proc.stderr
