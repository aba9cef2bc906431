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
