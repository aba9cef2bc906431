"""`mpcbook reproduce --quick` and `mpcbook bench --quick`: outputs produced, numbers traceable.

No timing assertions: the tables' figures are checked to be the ones in result.json.
"""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from mpcbook.report import PAPER_TIMES

FIGURES = ["fig2_tangent_construction.png", "fig3_paths_rt.png", "fig4_steering_rt.png",
           "fig5_acceleration_rt.png", "fig6_paths_obstacle.png", "fig7_steering_obstacle.png",
           "fig8_acceleration_obstacle.png", "solve_times.png"]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    proc = subprocess.run([sys.executable, "-m", "mpcbook.cli", "reproduce", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.mark.slow
def test_reproduce_writes_every_figure_and_run(reproduced):
    for name in FIGURES:
        with Image.open(reproduced / name) as im:
            assert im.size[0] > 300 and im.size[1] > 200
    with Image.open(reproduced / "overtaking.gif") as gif:
        assert getattr(gif, "n_frames", 1) > 5
    for scen in ("paper-rt", "paper-obstacle"):
        for ctrl in ("nmpc", "lpvmpc"):
            d = json.loads((reproduced / f"{scen}-{ctrl}" / "result.json").read_text())
            assert d["scenario"] == scen and d["controller"] == ctrl
            assert len(d["states"]) == d["summary"]["steps"] + 1
            # the solver's own time is a part of every whole-step time
            own, whole = np.asarray(d["solver_own_time_s"], float), np.asarray(d["solve_time_s"])
            assert own.shape == whole.shape and np.all((own > 0) & (own <= whole))


@pytest.mark.slow
def test_report_tables_carry_our_numbers_and_the_papers(reproduced):
    text = (reproduced / "report.md").read_text()
    assert "Table III" in text and "Table IV" in text
    for scen, table in (("paper-rt", "Table III"), ("paper-obstacle", "Table IV")):
        block = text.split(table, 1)[1].split("##", 1)[0]
        rows = {m.group(1): [float(v) for v in m.groups()[1:]] for m in re.finditer(
            r"\| (Average|Maximum|Minimum) time \| ([\d.]+) ms \| ([\d.]+) ms \| ([\d.]+) ms \| ([\d.]+) ms \|", block)}
        assert set(rows) == {"Average", "Maximum", "Minimum"}
        for row, key, idx in (("Average", "mean", 0), ("Maximum", "max", 1), ("Minimum", "min", 2)):
            for col, ctrl in ((0, "nmpc"), (2, "lpvmpc")):
                d = json.loads((reproduced / f"{scen}-{ctrl}" / "result.json").read_text())
                ours = 1e3 * np.asarray(d["solve_time_s"])
                expected = {"mean": ours.mean(), "max": ours.max(), "min": ours.min()}[key]
                assert rows[row][col] == pytest.approx(expected, abs=0.006)
                assert rows[row][col + 1] == pytest.approx(1e3 * PAPER_TIMES[scen][ctrl][idx])
    assert "Machine:" in text and "Reading the differences" in text
    # the tyre-model column: each run's summary.model_validity, re-derived from its result.json
    for scen in ("paper-rt", "paper-obstacle"):
        for ctrl in ("nmpc", "lpvmpc"):
            d = json.loads((reproduced / f"{scen}-{ctrl}" / "result.json").read_text())
            v = d["summary"]["model_validity"]
            row = next(line for line in text.splitlines() if line.startswith(f"| {scen} / {ctrl} |"))
            cell = row.rstrip(" |").rsplit("| ", 1)[1]
            slip = np.degrees(max(v["max_abs_slip_front_rad"], v["max_abs_slip_rear_rad"]))
            assert cell.startswith("yes" if v["valid"] else "**no**") and f"{slip:.1f}, " in cell
    split = re.findall(r"([\d.]+) ms per step, of which OSQP's own time \(its update, iterations and polish\) "
                       r"([\d.]+) ms and Python ([\d.]+) ms \((paper-rt|paper-obstacle), medians\)", text)
    assert {m[3] for m in split} == {"paper-rt", "paper-obstacle"}
    for step, solver, python, scen in split:
        d = json.loads((reproduced / f"{scen}-lpvmpc-fast" / "result.json").read_text())
        assert float(step) == pytest.approx(1e3 * np.median(d["solve_time_s"][1:]), abs=0.006)
        assert float(solver) == pytest.approx(1e3 * np.median(d["solver_own_time_s"][1:]), abs=0.006)
        assert float(python) == pytest.approx(float(step) - float(solver), abs=0.011)


@pytest.mark.slow
def test_bench_json_schema(tmp_path):
    path = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "mpcbook.cli", "bench", "--quick", "--repeat", "1", "--json",
                           str(path)], capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    d = json.loads(path.read_text())
    assert set(d) >= {"machine", "repeat", "floor", "scenarios", "horizon_sweep", "missing"}
    assert set(d["scenarios"]) == {"paper-rt", "paper-obstacle"}
    from mpcbook.bench import OPTIONAL_PATHS, PATHS

    for rows in d["scenarios"].values():
        assert set(PATHS) - set(OPTIONAL_PATHS) <= set(rows)  # only an optional peer may be missing
        assert set(d["missing"]) <= set(OPTIONAL_PATHS)
        for name, st in rows.items():
            for key in ("median_s", "mean_s", "min_s", "max_s", "first_step_s", "setup_s", "ratio_to_floor"):
                assert key in st, (name, key)
            assert 0 < st["min_s"] <= st["median_s"] <= st["max_s"]
            if d["floor"] in rows:
                assert st["ratio_to_floor"] == pytest.approx(st["median_s"] / rows[d["floor"]]["median_s"])
            if name not in OPTIONAL_PATHS:  # our paths report the solver's own time, a part of each step
                assert 0 < st["solver_median_s"] <= st["median_s"], name
    for why in d["missing"].values():
        assert isinstance(why, str) and why
    assert "ratio" in proc.stdout and "horizon sweep" in proc.stdout and "solver" in proc.stdout
    # the long run (shortened by --quick): the closed loop's wall time against its controller steps
    long = d["long_run"]
    assert long["scenario"] == "circuit-lap" and long["steps"] == 200 and long["failures"] == 0
    assert long["ratio"] == pytest.approx(long["wall_s"] / long["controller_s"])
    assert long["wall_s"] > long["controller_s"]
    assert "long run circuit-lap" in proc.stdout
