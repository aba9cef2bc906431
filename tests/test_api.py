"""The public API (``import mpcbook as mb``), the figures of runs, and the commands that draw them."""

import json
import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import matplotlib
import numpy as np
import pytest

import mpcbook as mb
from mpcbook.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"
STEPS = 12  # enough samples for every figure; the obstacle is not reached


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.fixture(scope="module")
def runs():
    sc = mb.load_scenario("paper-obstacle")
    return sc, mb.simulate(sc, "lpvmpc", steps=STEPS), mb.simulate(sc, "nmpc", steps=STEPS)


def test_import_loads_nothing_heavy_and_chooses_no_backend():
    code = ("import sys, mpcbook as mb; assert mb.__version__; "
            "print(sorted(m for m in ('matplotlib', 'cvxpy', 'casadi') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_plots_keep_the_users_backend():
    code = ("import matplotlib; matplotlib.use('svg'); import mpcbook.plots, matplotlib.pyplot as plt; "
            "plt.figure(); print(matplotlib.get_backend())")
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "svg"
    env["MPLBACKEND"] = "pdf"
    code = "import mpcbook.plots, matplotlib; print(matplotlib.get_backend())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "pdf"


def test_simulate_runs_the_scenario_with_the_options(runs):
    sc, lpv, nmpc = runs
    assert isinstance(lpv, mb.SimulationResult) and lpv.controller == "lpvmpc" and nmpc.controller == "nmpc"
    assert lpv.states.shape == (STEPS + 1, 6) and np.array_equal(lpv.states[0], sc.initial_state)
    short = mb.simulate("paper-rt", "lpvmpc", steps=3, horizon=5, solver="clarabel")
    assert short.horizon == 5 and short.settings["horizon"] == 5 and short.solver == "clarabel"
    assert short.scenario == "paper-rt" and len(short.inputs) == 3
    # the module is still a module: the stable names keep working beside the call
    from mpcbook.simulate import run_closed_loop

    assert mb.simulate.run_closed_loop is run_closed_loop and callable(mb.simulate)


@pytest.mark.parametrize("kwargs, message", [
    ({"horizn": 5}, "unknown option.*horizn"),
    ({"solver": "osqp", "controller": "nmpc"}, "solver: must be one of 'ipopt', 'rti' for the nmpc, got 'osqp'"),
    ({"solver": "rti"}, "solver: must be one of .*'daqp'.* for the lpvmpc, got 'rti'"),
])
def test_simulate_rejects_bad_options_with_one_line(kwargs, message):
    controller = kwargs.pop("controller", "lpvmpc")
    with pytest.raises(ValueError, match=message) as err:
        mb.simulate("paper-rt", controller, steps=2, **kwargs)
    assert "\n" not in str(err.value)


def test_simulate_names_every_unknown_option_and_the_known_ones():
    import dataclasses

    known = ", ".join(sorted(f.name for f in dataclasses.fields(mb.MPCParams)))
    with pytest.raises(ValueError) as err:
        mb.simulate("paper-rt", "lpvmpc", steps=2, solvr="osqp", horizn=5)
    assert str(err.value) == f"simulate: unknown option(s) horizn, solvr: the options are MPCParams fields ({known})"


def test_simulate_keeps_its_checkpoint_file_where_asked(tmp_path):
    res = mb.simulate("paper-rt", "lpvmpc", steps=3, checkpoint=tmp_path / "partial.json")
    assert res.checkpoints == 1 and json.loads((tmp_path / "partial.json").read_text()) == res.to_dict()


def test_simulate_shows_progress_only_when_asked(capfd):
    mb.simulate("paper-rt", "lpvmpc", steps=2)
    assert capfd.readouterr().err == ""
    mb.simulate("paper-rt", "lpvmpc", steps=2, progress=True)
    err = capfd.readouterr().err
    assert err.startswith("\rpaper-rt lpvmpc [") and " 2/2 " in err and err.endswith(" s\n")


def test_simulate_rejects_steps_beyond_the_road():
    with pytest.raises(mb.ScenarioError, match=r"--steps: must be an integer in \[1, 293\]"):
        mb.simulate("paper-rt", "lpvmpc", steps=10_000)


def test_save_and_load_round_trip(runs, tmp_path):
    _, lpv, _ = runs
    path = lpv.save(tmp_path / "run")
    assert path == tmp_path / "run" / "result.json" and path.is_file()
    for source in (tmp_path / "run", path):
        again = mb.load_result(source)
        assert np.array_equal(again.states, lpv.states) and np.array_equal(again.inputs, lpv.inputs)
        assert again.summary == lpv.summary and again.status == lpv.status and again.settings == lpv.settings
        assert again.to_dict() == lpv.to_dict()  # nothing lost on the way through the file


def test_each_broken_file_gets_its_own_message(runs, tmp_path):
    """The whole message, word for word: the file, the key and the problem, with the figures that are wrong."""
    data = runs[1].to_dict()
    path = tmp_path / "result.json"

    def message(content) -> str:
        path.write_text(json.dumps(content))
        with pytest.raises(mb.ResultError) as err:
            mb.load_result(path)
        assert (err.value.source, err.value.field) == (str(path), str(err.value).split(": ")[1])
        return str(err.value)

    assert message([data]) == f"{path}: (top level): must be a JSON object"
    for key in ("scenario", "controller", "ts", "horizon", "states", "inputs", "reference", "solve_time_s", "status"):
        assert message({k: v for k, v in data.items() if k != key}) == f"{path}: {key}: missing (required)"
    assert message(dict(data, inputs=data["inputs"][:-2])) == (
        f"{path}: states: has {STEPS + 1} rows, expected steps + 1 = {STEPS - 1}")
    assert message(dict(data, solve_time_s=data["solve_time_s"] + [0.1])) == (
        f"{path}: solve_time_s: has {STEPS + 1} entries, expected one per step ({STEPS})")
    assert message(dict(data, status=data["status"][:-1])) == (
        f"{path}: status: has {STEPS - 1} entries, expected one per step ({STEPS})")
    assert message(dict(data, reference="north")) == f"{path}: reference: must be a list of rows of 6 numbers"
    assert message(dict(data, states=[[0.0] * 5] * (STEPS + 1))) == (
        f"{path}: states: must be a list of rows of 6 numbers")
    assert message(dict(data, inputs=[[0.0, "fast"]] * STEPS)) == f"{path}: inputs: must be a list of rows of 2 numbers"
    assert message(dict(data, ts="fast")) == f"{path}: ts: must be a number"
    assert message(dict(data, ts=None)) == f"{path}: ts: must be a finite number"
    assert message(dict(data, ts=[0.05, 0.05])) == f"{path}: ts: must be a finite number"
    assert message(dict(data, horizon=9.5)) == f"{path}: horizon: must be an integer"
    assert message(dict(data, horizon="ten")) == f"{path}: horizon: must be an integer"
    assert message(dict(data, time=["soon"] * (STEPS + 1))) == f"{path}: time: must be a list of numbers"
    assert message(dict(data, status="optimal")) == f"{path}: status: must be a list, one entry per step ({STEPS})"
    assert message(dict(data, solve_time_s=["quick"] * STEPS)) == f"{path}: solve_time_s: must be a list of numbers"
    assert message(dict(data, time=data["time"][:-1])) == (
        f"{path}: time: has {STEPS} entries, expected steps + 1 = {STEPS + 1}")
    assert message(dict(data, road=[2.0, 2.0])) == f"{path}: road: must be an object {{width_right, width_left}}"
    assert message(dict(data, road={"width_right": "wide"})) == f"{path}: road.width_right: must be a number"
    assert message(dict(data, plans=[[[0.0, 0.0, 0.0]]] * STEPS)) == f"{path}: plans: must be a list of rows of [X, Y]"
    path.write_bytes(b"\xff\xfe{}")  # not UTF-8
    with pytest.raises(mb.ResultError) as err:
        mb.load_result(path)
    assert str(err.value).startswith(f"{path}: file: cannot read: 'utf-8' codec can't decode byte 0xff")
    assert (err.value.source, err.value.field) == (str(path), "file") and "\n" not in str(err.value)
    path.write_text("{not json")
    with pytest.raises(mb.ResultError) as err:
        mb.load_result(tmp_path)  # the folder: its result.json is read
    assert str(err.value) == f"{path}: json: not valid JSON: Expecting property name enclosed in double quotes: " \
                             "line 1 column 2 (char 1)"
    assert (err.value.source, err.value.field) == (str(path), "json")
    with pytest.raises(mb.ResultError) as err:
        mb.load_result(tmp_path / "absent.json")
    assert str(err.value) == f"{tmp_path / 'absent.json'}: file: no such file"
    with pytest.raises(mb.ResultError) as err:  # a dictionary from elsewhere, with no file: named "result"
        mb.SimulationResult.from_dict({})
    assert str(err.value) == "result: scenario: missing (required)"
    (tmp_path / "empty").mkdir()
    with pytest.raises(mb.ResultError) as err:  # a folder: its result.json is named
        mb.load_result(tmp_path / "empty")
    assert (err.value.source, err.value.field, err.value.problem) == (
        str(tmp_path / "empty" / "result.json"), "file", "no such file")


def test_a_file_with_the_required_keys_only_reads_with_the_documented_defaults(runs, tmp_path):
    """Another tool may write only the required keys, and whole numbers as integers."""
    _, lpv, _ = runs
    full = lpv.to_dict()
    data = {key: full[key] for key in ("scenario", "controller", "ts", "horizon", "states", "inputs", "reference",
                                       "solve_time_s", "status")}
    data["states"] = np.round(lpv.states).astype(int).tolist()
    path = tmp_path / "result.json"
    path.write_text(json.dumps(data))
    res = mb.load_result(path)
    assert res.states.dtype == np.float64 and np.array_equal(res.states, np.round(lpv.states))
    assert res.inputs.dtype == res.reference.dtype == np.float64
    assert np.array_equal(res.inputs, lpv.inputs) and np.array_equal(res.reference, lpv.reference)
    assert res.solver == "" and res.label == "lpvmpc" and res.obstacles == [] and res.plans == [] and res.infos == []
    assert math.isnan(res.width_right) and math.isnan(res.width_left)
    again = mb.load_result(res.save(tmp_path / "again"))  # saved again: the unknown widths are written as null
    assert json.loads((tmp_path / "again" / "result.json").read_text())["road"] == {"width_right": None,
                                                                                   "width_left": None}
    assert np.array_equal(again.states, res.states) and again.status == res.status
    assert np.array_equal(res.time, np.arange(STEPS + 1) * lpv.ts)
    assert res.interrupted is False and res.terminated is None and res.summary == {} and res.settings == {}
    # and the optional keys, when present, are read
    data.update(solver="osqp", obstacles=full["obstacles"], road=full["road"], interrupted=True,
                terminated="step 12: plant diverged", summary={"steps": STEPS}, settings={"horizon": 10},
                solver_own_time_s=[0.001] * STEPS, time=list(range(10, 11 + STEPS)),
                plans=[[[k, 0]] * (lpv.horizon + 1) for k in range(STEPS)])
    path.write_text(json.dumps(data))
    res = mb.load_result(path)
    assert res.time.dtype == np.float64 and np.array_equal(res.time, np.arange(10.0, 11 + STEPS))
    assert len(res.plans) == STEPS and all(p.dtype == np.float64 and p.shape == (lpv.horizon + 1, 2) for p in res.plans)
    assert [p[0, 0] for p in res.plans] == list(range(STEPS))
    assert res.solver == "osqp" and res.obstacles == full["obstacles"] and res.interrupted is True
    assert (res.width_right, res.width_left) == (full["road"]["width_right"], full["road"]["width_left"])
    assert res.terminated == "step 12: plant diverged" and res.to_dict()["terminated"] == "step 12: plant diverged"
    assert res.summary == {"steps": STEPS} and res.settings == {"horizon": 10}
    assert [i["solver_time_s"] for i in res.infos] == [0.001] * STEPS


def test_runs_are_labelled_from_themselves_and_coloured_by_order(runs):
    from mpcbook.plots import fig_paths, named_runs

    _, lpv, nmpc = runs
    assert [label for label, _ in named_runs([lpv, nmpc])] == ["lpvmpc (osqp)", "nmpc (ipopt)"]
    assert [label for label, _ in named_runs([lpv, lpv])] == ["lpvmpc (osqp)", "lpvmpc (osqp) #2"]
    other = mb.simulate("paper-rt", "lpvmpc", steps=2)
    assert [label for label, _ in named_runs([lpv, other])] == ["paper-obstacle: lpvmpc (osqp)",
                                                                "paper-rt: lpvmpc (osqp)"]
    ref = lpv.reference

    def colours(labels):
        fig = fig_paths(dict(zip(labels, (lpv, nmpc), strict=True)), ref, lpv.width_right, lpv.width_left, "t")
        lines = [line for line in fig.axes[0].get_lines() if line.get_label() in labels]
        return [matplotlib.colors.to_hex(line.get_color()) for line in lines]

    first = colours(["nmpc run", "lpvmpc run"])
    assert first == colours(["lpvmpc-x", "nmpc-y"]) == colours(["a", "b"])  # the label never picks the colour
    assert first[0] != first[1]


def test_overview_and_inputs_draw_the_bounds_in_the_axis_units(runs):
    sc, lpv, nmpc = runs
    fig = lpv.plot()
    assert fig.axes[0].get_title() == "paper-obstacle: path over the road band"
    assert lpv.plot(title="my run").axes[0].get_title() == "my run"
    labels = {ax.get_xlabel() for ax in fig.axes} | {ax.get_ylabel() for ax in fig.axes}
    assert {"X (m)", "Y (m)", "steering angle δ (deg)", "acceleration a (m/s²)", "time (s)"} <= labels
    fig = mb.plots.inputs([lpv, nmpc])
    steering, acceleration = fig.axes

    def bounds(ax):
        return sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == ":")

    assert np.allclose(bounds(steering), [-math.degrees(sc.mpc.delta_max), math.degrees(sc.mpc.delta_max)])
    assert np.allclose(bounds(acceleration), [sc.mpc.a_min, sc.mpc.a_max])
    traces = [line for line in steering.get_lines() if line.get_label() == "lpvmpc (osqp)"]
    assert np.allclose(traces[0].get_ydata()[:STEPS], np.degrees(lpv.inputs[:, 0]))  # drawn in degrees


def test_the_readme_api_example_runs(tmp_path, monkeypatch):
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)
    assert len(blocks) == 1, "README.md has one Python example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)  # noqa: S102 - the documented example itself
    lpv, nmpc, again = namespace["lpv"], namespace["nmpc"], namespace["again"]
    assert lpv.summary["failures"] == 0 and nmpc.horizon == 10
    assert (tmp_path / "results" / "mine" / "result.json").is_file()
    assert np.array_equal(again.states, lpv.states)
    assert namespace["fig"].axes and lpv.summary["min_clearance_m"] >= 0.0


def test_plot_command_writes_labelled_figures(runs, tmp_path, capsys):
    _, lpv, nmpc = runs
    lpv.save(tmp_path / "lpv")
    nmpc.save(tmp_path / "nmpc")
    out = tmp_path / "figures"
    assert main(["plot", str(tmp_path / "lpv" / "result.json"), str(tmp_path / "nmpc"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("paths.png", "inputs.png", "solve_times.png", "overview.png"):
        width, height = _png_size(out / name)
        assert width > 300 and height > 200 and f"wrote {out / name}" in printed
    assert not (out / "animation.gif").exists()


def test_simulate_command_writes_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "paper-rt", "--controller", "lpvmpc", "--steps", "5", "--out", str(out), "--quiet",
                 "--figures"]) == 0
    assert (out / "result.json").is_file() and _png_size(out / "paths.png")[0] > 300
    assert _png_size(out / "inputs.png")[0] > 300


def test_plot_command_rejects_a_missing_file_with_one_line(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nothing.json"), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {tmp_path / 'nothing.json'}: file: no such file\n"


def test_scenarios_show_and_export(tmp_path, capsys):
    from importlib import resources

    builtin = resources.files("mpcbook.scenarios").joinpath("paper-obstacle.toml").read_text()
    assert main(["scenarios", "--show", "paper-obstacle"]) == 0
    assert capsys.readouterr().out == builtin
    target = tmp_path / "mine.toml"
    assert main(["scenarios", "--export", "paper-obstacle", str(target)]) == 0
    assert tomllib.loads(target.read_text()) == tomllib.loads(builtin)
    exported, original = mb.load_scenario(target), mb.load_scenario("paper-obstacle")
    assert np.array_equal(exported.road_x, original.road_x) and exported.mpc == original.mpc
    capsys.readouterr()
    assert main(["scenarios", "--export", "paper-obstacle", str(target)]) == 2  # never overwrites
    assert "exists" in capsys.readouterr().err
    assert main(["scenarios", "--show", "paper-nothing"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
