"""Scenario files: the built-ins, and one clear line for every invalid field (docs/file-formats.md)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mpcbook.cli import main
from mpcbook.scenario import ScenarioError, builtin_scenarios, load_scenario, road_band_box

GOOD = """
name = "straight"
[road]
x = [{x}]
y = [{y}]
width_right = 1.5
width_left = 3.5
[[obstacle]]
x = 20.0
y = 0.0
radius = 1.0
[initial]
state = [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
"""


def _good_text(n=40):
    xs = ", ".join(f"{0.5 * i:.2f}" for i in range(n))
    ys = ", ".join("0.0" for _ in range(n))
    return GOOD.format(x=xs, y=ys)


def test_builtins_load_and_match_the_paper():
    names = builtin_scenarios()
    assert set(names) >= {"paper-rt", "paper-obstacle"}
    rt, oa = load_scenario("paper-rt"), load_scenario("paper-obstacle")
    assert rt.obstacles == () and len(oa.obstacles) == 1
    ob = oa.obstacles[0]
    assert (ob.x, ob.y, ob.radius) == (29.4819, 17.4753, 1.0)
    np.testing.assert_array_equal(oa.initial_state, [0, 0, 10, 0, 0, 0])
    assert oa.position_bounds == (-1.0, 150.0, -1.0, 120.0)
    assert oa.steps == 285 and oa.mpc.horizon == 8 and oa.mpc.ts == 0.05
    # the reconstructed road stays inside Table II's box, widened by the road widths
    box = road_band_box(oa.road_x, oa.road_y, 0.0, 0.0)
    assert box[0] >= -1 and box[1] <= 150 - 1 and box[2] >= -1 and box[3] <= 120
    # the obstacle sits on the reference (closest point within half a sample spacing)
    d = np.hypot(oa.road_x - ob.x, oa.road_y - ob.y).min()
    assert d < 0.5 * np.max(np.hypot(np.diff(oa.road_x), np.diff(oa.road_y)))
    # reference speed: about 10 m/s in the bends, about 50 km/h at the obstacle
    ref = oa.reference
    i = int(np.argmin(np.hypot(oa.road_x - ob.x, oa.road_y - ob.y)))
    assert ref[:, 2].min() == pytest.approx(10.0, abs=0.05)
    assert ref[i, 2] == pytest.approx(50 / 3.6, abs=0.05)


def test_a_file_scenario_defaults_its_box_to_the_road_band(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(_good_text())
    s = load_scenario(f)
    assert s.position_bounds == pytest.approx((-3.5, 19.5 + 3.5, -3.5, 3.5))
    assert s.steps == 40 - 8 - 1
    p = s.control_problem()
    assert p.reference.shape == (40, 6) and p.position_bounds == s.position_bounds


def test_road_from_a_csv_file(tmp_path):
    (tmp_path / "pts.csv").write_text("x,y\n" + "\n".join(f"{i * 0.6},{0.01 * i * i}" for i in range(30)))
    f = tmp_path / "s.toml"
    f.write_text('name = "csv"\n[road]\nfile = "pts.csv"\nwidth_right = 1\nwidth_left = 2\n'
                 "[initial]\nstate = [0, 0, 12, 0, 0, 0]\n")
    s = load_scenario(f)
    assert len(s.road_x) == 30 and s.road_y[-1] == pytest.approx(0.01 * 29 * 29)


def _mutations():
    """(description, transform of the good text, field that must be named)."""
    return [
        ("zero radius", lambda t: t.replace("radius = 1.0", "radius = 0.0"), "obstacle[0].radius"),
        ("negative radius", lambda t: t.replace("radius = 1.0", "radius = -2"), "obstacle[0].radius"),
        ("negative width", lambda t: t.replace("width_left = 3.5", "width_left = -1"), "road.width_left"),
        ("zero width", lambda t: t.replace("width_right = 1.5", "width_right = 0"), "road.width_right"),
        ("vx <= 0", lambda t: t.replace("0.0, 0.0, 10.0", "0.0, 0.0, 0.0"), "initial.state[2]"),
        ("NaN in state", lambda t: t.replace("0.0, 0.0, 10.0", "nan, 0.0, 10.0"), "initial.state[0]"),
        ("NaN radius", lambda t: t.replace("radius = 1.0", "radius = nan"), "obstacle[0].radius"),
        ("inf in road", lambda t: t.replace("x = [0.00,", "x = [inf,"), "road.x[0]"),
        ("mismatched lengths", lambda t: t.replace("y = [0.0, ", "y = ["), "road.y"),
        ("too few points", lambda t: _good_text(9), "road.x"),
        ("unknown key", lambda t: t.replace("radius = 1.0", "radius = 1.0\nraduis = 2"), "obstacle[0].raduis"),
        ("unknown top key", lambda t: "colour = 1\n" + t, "colour"),
        ("unknown controller key", lambda t: t + "[controller]\nhorizn = 8\n", "controller.horizn"),
        ("wrong type", lambda t: t.replace("radius = 1.0", 'radius = "big"'), "obstacle[0].radius"),
        ("wrong type bool", lambda t: t.replace("radius = 1.0", "radius = true"), "obstacle[0].radius"),
        ("bad choice", lambda t: t + '[controller]\ndiscretization = "rk45"\n', "controller.discretization"),
        ("horizon float", lambda t: t + "[controller]\nhorizon = 8.5\n", "controller.horizon"),
        ("negative ts", lambda t: t + "[controller]\nts = -0.05\n", "controller.ts"),
        ("bad box", lambda t: t + "[controller]\nposition_bounds = [5, 1, 0, 1]\n", "controller.position_bounds"),
        ("too many steps", lambda t: t + "[simulation]\nsteps = 500\n", "simulation.steps"),
        ("state length", lambda t: t.replace("0.0, 0.0, 10.0, 0.0, 0.0, 0.0", "0.0, 10.0"), "initial.state"),
        ("missing name", lambda t: t.replace('name = "straight"', ""), "name"),
        ("missing initial", lambda t: t.split("[initial]")[0], "initial"),
        ("unreadable TOML", lambda t: t.replace("[road]", "[road"), "toml"),
        ("coincident points", lambda t: t.replace("x = [0.00, 0.50", "x = [0.00, 0.00"), "road.x"),
        ("negative margin", lambda t: t + "[controller]\nsafety_margin = -0.1\n", "controller.safety_margin"),
        ("R zero", lambda t: t + "[controller]\nR = [0.0, 0.1]\n", "controller.R[0]"),
    ]


@pytest.mark.parametrize("label,mutate,field", _mutations(), ids=[m[0] for m in _mutations()])
def test_invalid_field_is_named_on_one_line(tmp_path, label, mutate, field):
    f = tmp_path / "bad.toml"
    f.write_text(mutate(_good_text()))
    with pytest.raises(ScenarioError) as err:
        load_scenario(f)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(f) + ": ")
    assert err.value.field == field, msg


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mpcbook.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


@pytest.mark.parametrize("label,mutate,field", _mutations()[::3], ids=[m[0] for m in _mutations()[::3]])
def test_simulate_exits_2_with_one_line_and_no_traceback(tmp_path, monkeypatch, capsys, label, mutate, field):
    """The command's own entry point, in this process (the one below runs it as a process)."""
    f = tmp_path / "bad.toml"
    f.write_text(mutate(_good_text()))
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", str(f), "--controller", "lpvmpc"]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert str(f) in lines[0] and field in lines[0]
    assert not (tmp_path / "results").exists()


def test_an_invalid_scenario_file_exits_2_from_the_console_command(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(_good_text().replace("x = [0.00, 0.50", "x = [0.00, 0.00"))
    proc = _cli("simulate", str(f), "--controller", "lpvmpc", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(f) in lines[0] and "road.x" in lines[0]
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("args", [
    ("simulate", "paper-rt"),  # no controller
    ("simulate", "paper-rt", "--controller", "pid"),
    ("simulate", "paper-rt", "--controller", "lpvmpc", "--steps", "0"),
    ("simulate", "paper-rt", "--controller", "lpvmpc", "--steps", "1000"),
    ("simulate", "paper-rt", "--controller", "nmpc", "--solver", "osqp"),
    ("simulate", "missing.toml", "--controller", "nmpc"),
    ("frobnicate",),
])
def test_usage_errors_exit_2_on_one_line(tmp_path, monkeypatch, capsys, args):
    """In this process: argparse's own usage errors leave ``main`` as ``SystemExit(2)``, the others as 2."""
    monkeypatch.chdir(tmp_path)
    try:
        code = main(list(args))
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "results").exists()


def test_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.strip().splitlines()]
    assert {"paper-rt", "paper-obstacle"} <= set(names)


def test_builtin_files_are_package_data():
    import mpcbook

    root = Path(mpcbook.__file__).parent / "scenarios"
    assert (root / "paper-rt.toml").is_file() and (root / "paper-obstacle.toml").is_file()
    assert np.all(np.isfinite(load_scenario("paper-rt").reference))


def _straight_doc(v0, spacing, **controller):
    s = spacing * np.arange(60)
    doc = {"name": "straight", "road": {"x": s.tolist(), "y": (0 * s).tolist(), "width_right": 2.0,
                                        "width_left": 2.0}, "initial": {"state": [0.0, 0.0, v0, 0.0, 0.0, 0.0]}}
    if controller:
        doc["controller"] = controller
    return doc


def test_auto_embedding_keeps_the_paper_where_it_is_stable_and_switches_where_not():
    from mpcbook.analysis.closed_loop import mpc_closed_loop_matrix
    from mpcbook.scenario import parse_scenario

    for name in ("paper-rt", "paper-obstacle"):
        assert load_scenario(name).mpc.embedding == "paper" and load_scenario(name).note is None
    slow = parse_scenario(_straight_doc(12.0, 0.6), "slow.toml")
    assert slow.mpc.embedding == "paper" and slow.note is None
    # scenario files default to the LPVMPC's in-sample path margin; an explicit false is kept
    assert slow.mpc.path_margin
    assert not parse_scenario(_straight_doc(12.0, 0.6, path_margin=False), "s.toml").mpc.path_margin
    fast = parse_scenario(_straight_doc(30.0, 1.5), "fast.toml")
    assert fast.mpc.embedding == "secant" and fast.mpc.path_margin
    assert "linearly unstable" in fast.note and "\n" not in fast.note
    # the switch follows the chapter-7 analysis, not a fixed speed
    rho = np.max(np.abs(np.linalg.eigvals(mpc_closed_loop_matrix(30.0, fast.mpc.with_(embedding="paper")))))
    assert rho > 1.0
    forced = parse_scenario(_straight_doc(30.0, 1.5, embedding="paper"), "forced.toml")
    assert forced.mpc.embedding == "paper" and forced.note is None


def test_lpvmpc_options_are_validated_and_stored(tmp_path):
    from mpcbook.scenario import parse_scenario

    sc = parse_scenario(_straight_doc(12.0, 0.6, schedule_relaxation=0.0, reference_retry=False,
                                      activation_band=0.5, initial_schedule="reference"), "x.toml")
    assert (sc.mpc.schedule_relaxation, sc.mpc.reference_retry, sc.mpc.activation_band,
            sc.mpc.initial_schedule) == (0.0, False, 0.5, "reference")
    for key, bad in (("schedule_relaxation", 1.0), ("reference_retry", 1), ("activation_band", -1.0),
                     ("initial_schedule", "warm")):
        with pytest.raises(ScenarioError) as err:
            parse_scenario(_straight_doc(12.0, 0.6, **{key: bad}), "x.toml")
        assert err.value.field == f"controller.{key}"
