"""Messages of mpcbook simulate: a short horizon, notes for the controller they concern, plain numbers."""

import tomllib
from pathlib import Path

import numpy as np

from mpcbook.advice import horizon_warning
from mpcbook.cli import main
from mpcbook.scenario import load_scenario

SUITE = Path(__file__).parent / "scenarios"


def _write(tmp_path, doc_text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(doc_text)
    return path


def test_horizon_of_one_is_warned_and_named_in_the_failure_summary(tmp_path, capsys):
    """horizon = 1 sees 0.5 m ahead at 10 m/s, the car needs 8.3 m to stop: the warning, and the failures named."""
    text = (SUITE / "straight-lane-change.toml").read_text()
    doc = tomllib.loads(text)
    sc = load_scenario(SUITE / "straight-lane-change.toml")
    v = float(max(sc.initial_state[2], sc.reference[:, 2].max()))
    path = _write(tmp_path, text.replace("[initial]", "[controller]\nhorizon = 1\n\n[initial]", 1))
    assert "controller" not in doc  # (the file sets no controller table of its own)
    code = main(["simulate", str(path), "--controller", "lpvmpc", "--solver", "daqp", "--quiet", "--steps", "80",
                 "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert code == 0
    warning = [line for line in err.splitlines() if "looks" in line]
    assert len(warning) == 1 and warning[0].startswith("warning: ")
    assert f"horizon N = 1 looks {0.05 * v:.1f} m ahead" in warning[0] and f"{v * v / 12:.1f} m needed" in warning[0]
    # a one-sample plan sees the obstacle only when it is upon it: the run fails or collides, and says why
    assert "collision: YES" in out or " 0 failed" not in out
    assert "the horizon is a likely cause: horizon N = 1" in out
    # the paper's own horizon is checked the same way: 8 samples at 13.9 m/s look 5.6 m ahead, a stop takes 16 m
    paper = load_scenario("paper-obstacle")
    v = float(max(paper.initial_state[2], paper.reference[:, 2].max()))
    assert (horizon_warning(paper) is not None) is (8 * 0.05 * v < v * v / 12.0)
    assert horizon_warning(load_scenario("paper-rt")) is None  # no obstacle: nothing to stop for


def test_the_lpvmpc_note_is_printed_for_lpvmpc_runs_only(tmp_path, capsys):
    s = 1.5 * np.arange(60)
    text = (f'name = "fast"\n[road]\nx = {s.tolist()}\ny = {(0 * s).tolist()}\nwidth_right = 2.0\nwidth_left = 2.0\n'
            '[initial]\nstate = [0.0, 0.0, 30.0, 0.0, 0.0, 0.0]\n[simulation]\nsteps = 3\n')
    path = _write(tmp_path, text)
    sc = load_scenario(path)
    assert sc.lpvmpc_note and sc.note == sc.lpvmpc_note
    for controller, shown in (("lpvmpc", True), ("nmpc", False)):
        assert main(["simulate", str(path), "--controller", controller, "--quiet", "--out",
                     str(tmp_path / controller)]) == 0
        err = capsys.readouterr().err
        assert ("embedding" in err and "note: " in err) is shown


def test_a_bad_initial_speed_prints_a_plain_number(tmp_path, capsys):
    text = (SUITE / "straight-lane-change.toml").read_text()
    doc = tomllib.loads(text)
    z0 = doc["initial"]["state"]
    bad = text.replace(f"state = {z0}".replace("'", ""), "state = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]")
    path = _write(tmp_path, bad)
    assert main(["simulate", str(path), "--controller", "nmpc", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "np.float64" not in err and "vx must be > 0, got 0" in err
