"""summary.model_validity: slip angles and lateral acceleration re-derived from result.json's raw states and inputs."""

import json
import math

import numpy as np
import pytest

from mpcbook.cli import main
from mpcbook.controllers import make_controller
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop

# Table I and the documented limits, written here so the figures are derived independently of mpcbook's model
C_AF, C_AR, L_F, L_R, MASS = 156_000.0, 193_000.0, 1.04, 1.4, 1919.0
SLIP_LINEAR, FRICTION = 0.1, 1.0 * 9.80665


def _rederive(doc: dict) -> dict:
    """Slip angles (Sec. II-A) and body-frame lateral acceleration (eq. 3d + omega vx) from the raw lists."""
    S, U = np.array(doc["states"], float)[:-1], np.array(doc["inputs"], float)
    vx, vy, omega, delta = S[:, 2], S[:, 3], S[:, 5], U[:, 0]
    alpha_f = delta - (vy + L_F * omega) / vx
    alpha_r = (L_R * omega - vy) / vx
    ay = 2.0 / MASS * (C_AF * alpha_f * np.cos(delta) + C_AR * alpha_r)
    beyond = (np.abs(alpha_f) > SLIP_LINEAR) | (np.abs(alpha_r) > SLIP_LINEAR) | (np.abs(ay) > FRICTION)
    return {"valid": not beyond.any(), "max_abs_slip_front_rad": np.abs(alpha_f).max(),
            "max_abs_slip_rear_rad": np.abs(alpha_r).max(), "max_lateral_accel_mps2": np.abs(ay).max(),
            "steps_beyond": int(beyond.sum())}


def _check(doc: dict) -> dict:
    mine, theirs = _rederive(doc), doc["summary"]["model_validity"]
    assert theirs["valid"] is mine["valid"] and theirs["steps_beyond"] == mine["steps_beyond"]
    for key in ("max_abs_slip_front_rad", "max_abs_slip_rear_rad", "max_lateral_accel_mps2"):
        assert theirs[key] == pytest.approx(mine[key], rel=1e-12, abs=1e-12)
    assert theirs["slip_limit_rad"] == SLIP_LINEAR and theirs["friction_limit_mps2"] == FRICTION
    return theirs


@pytest.mark.slow
@pytest.mark.parametrize("scenario, controller, solver", [
    ("paper-rt", "lpvmpc", "daqp"), ("paper-obstacle", "lpvmpc", "daqp"), ("paper-obstacle", "nmpc", None)])
def test_validity_of_the_paper_runs_rederived_from_result_json(tmp_path, scenario, controller, solver):
    sc = load_scenario(scenario)
    problem = sc.control_problem()
    res = run_closed_loop(problem, make_controller(controller, problem, solver=solver), sc.initial_state, sc.steps,
                          scenario=scenario)
    doc = json.loads(res.to_json(tmp_path / "result.json").read_text())
    v = _check(doc)
    if scenario == "paper-rt":  # the tracking run stays within the linear tyre and below mu g
        assert v["valid"] and v["steps_beyond"] == 0
        assert math.degrees(v["max_abs_slip_front_rad"]) < 4.0
    else:  # the paper's swerve: about 20 degrees of front slip, several times the friction limit
        assert not v["valid"] and v["steps_beyond"] >= 5
        assert math.degrees(v["max_abs_slip_front_rad"]) > 15.0 and v["max_lateral_accel_mps2"] > 3 * FRICTION


def test_a_road_beyond_the_friction_limit_is_invalid_with_one_cli_warning(tmp_path, capsys):
    """A 25 m bend driven at 20 m/s asks for 16 m/s^2: more than mu g."""
    theta = np.linspace(0.0, 1.5 * np.pi, 300)
    s = 20.0 * 0.05 * np.arange(40)  # the straight run-in, 1 m per sample at 20 m/s
    x = np.concatenate([s - s[-1] - 1.0, 25.0 * np.sin(theta)])
    y = np.concatenate([np.zeros_like(s), 25.0 * (1.0 - np.cos(theta))])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    grid = np.arange(0.0, arc[-1], 1.0)
    x, y = np.interp(grid, arc, x), np.interp(grid, arc, y)
    (tmp_path / "bend.toml").write_text(
        f'name = "tight-bend"\n[road]\nx = {list(map(float, x))}\ny = {list(map(float, y))}\n'
        f'width_right = 3.0\nwidth_left = 3.0\n[initial]\nstate = [{x[0]}, {y[0]}, 20.0, 0.0, 0.0, 0.0]\n'
        '[simulation]\nsteps = 100\n')
    code = main(["simulate", str(tmp_path / "bend.toml"), "--controller", "lpvmpc", "--solver", "daqp", "--quiet",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 0
    doc = json.loads((tmp_path / "out" / "result.json").read_text())
    v = _check(doc)
    assert not v["valid"] and v["max_lateral_accel_mps2"] > FRICTION
    lines = [line for line in err.splitlines() if "tyre model's range" in line]
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "np.float64" not in lines[0]
