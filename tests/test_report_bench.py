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


def _ink(im):
    """Fractions of the picture that are coloured (data lines, discs) and dark (axes, text)."""
    rgb = np.asarray(im.convert("RGB"), dtype=float) / 255.0
    chroma = rgb.max(axis=2) - rgb.min(axis=2)
    return float(np.mean(chroma > 0.25)), float(np.mean(rgb.mean(axis=2) < 0.5))


@pytest.mark.slow
def test_reproduce_writes_every_figure_and_run(reproduced):
    for name in FIGURES:
        with Image.open(reproduced / name) as im:
            assert im.size[0] > 300 and im.size[1] > 200
            coloured, dark = _ink(im)
        # not a blank canvas: plotted data in colour and labelled axes in black
        assert coloured > 2e-4 and dark > 2e-3, (name, coloured, dark)  # measured: 8e-4 to 1e-2, and 0 blank
    with Image.open(reproduced / "overtaking.gif") as gif:
        assert getattr(gif, "n_frames", 1) > 5
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"), dtype=float)
        assert _ink(gif)[0] > 1e-3
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"), dtype=float)
    assert np.mean(np.any(first != last, axis=2)) > 1e-3  # the car moves between the first and last frame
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
    from mpcbook.report import EXTRA_RUNS

    for scen, table in (("paper-rt", "Table III"), ("paper-obstacle", "Table IV")):
        block = text.split(table, 1)[1].split("##", 1)[0]
        header = next(line for line in block.splitlines() if line.startswith("| | NMPC (ours)"))
        assert [f"{title} (ours)" for title in EXTRA_RUNS.values()] == [c.strip() for c in header.split("|")[6:-1]]
        rows = {m.group(1): [float(v) for v in re.findall(r"([\d.]+) ms", m.group(2))] for m in re.finditer(
            r"^\| (Average|Maximum|Minimum) time \|(.*)$", block, flags=re.MULTILINE)}
        assert set(rows) == {"Average", "Maximum", "Minimum"}
        columns = [(0, "nmpc"), (2, "lpvmpc")] + [(4 + i, run) for i, run in enumerate(EXTRA_RUNS)]
        for row, key, idx in (("Average", "mean", 0), ("Maximum", "max", 1), ("Minimum", "min", 2)):
            assert len(rows[row]) == 4 + len(EXTRA_RUNS)
            for col, run in columns:
                d = json.loads((reproduced / f"{scen}-{run}" / "result.json").read_text())
                ours = 1e3 * np.asarray(d["solve_time_s"])
                expected = {"mean": ours.mean(), "max": ours.max(), "min": ours.min()}[key]
                assert rows[row][col] == pytest.approx(expected, abs=0.006), (scen, row, run)
            for col, ctrl in ((1, "nmpc"), (3, "lpvmpc")):
                assert rows[row][col] == pytest.approx(1e3 * PAPER_TIMES[scen][ctrl][idx])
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
    titles = {title: run for run, title in EXTRA_RUNS.items()}
    split = re.findall(r"(" + "|".join(map(re.escape, titles)) + r"): ([\d.]+) ms per step, of which the solver's "
                       r"own time ([\d.]+) ms and Python ([\d.]+) ms \((paper-rt|paper-obstacle), medians\)", text)
    assert {(titles[m[0]], m[4]) for m in split} == {(r, s) for r in EXTRA_RUNS for s in ("paper-rt", "paper-obstacle")}
    for title, step, solver, python, scen in split:
        d = json.loads((reproduced / f"{scen}-{titles[title]}" / "result.json").read_text())
        assert float(step) == pytest.approx(1e3 * np.median(d["solve_time_s"][1:]), abs=0.006)
        assert float(solver) == pytest.approx(1e3 * np.median(d["solver_own_time_s"][1:]), abs=0.006)
        assert float(python) == pytest.approx(float(step) - float(solver), abs=0.011)


#: Paths whose solver time is our own perf_counter around the solver call (DAQP, IPOPT), not a time the
#: solver reports from its own clock (CVXPY's solve_time, OSQP's run_time: measured at 0.7 % above the whole
#: step's median once, on a loaded machine).
SAME_CLOCK = ("lpvmpc-condensed-daqp", "lpvmpc-secant-hard", "nmpc-ipopt", "nmpc-rti")


@pytest.mark.slow
def test_bench_json_schema(tmp_path):
    path = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "mpcbook.cli", "bench", "--quick", "--repeat", "1", "--json",
                           str(path)], capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    d = json.loads(path.read_text())
    assert set(d) >= {"machine", "repeat", "reference", "scenarios", "horizon_sweep", "growth_exponent", "missing"}
    assert set(d["scenarios"]) == {"paper-rt", "paper-obstacle"}
    from mpcbook.bench import OPTIONAL_PATHS, PATHS, REFERENCE, SWEEP_PATHS, growth_exponent

    assert d["reference"] == REFERENCE == "nmpc-ipopt"
    assert {"lpvmpc-condensed-daqp", "nmpc-rti", "lpvmpc-osqp-sparse"} <= set(PATHS)
    for rows in d["scenarios"].values():
        assert set(PATHS) - set(OPTIONAL_PATHS) <= set(rows)  # only an optional peer may be missing
        assert set(d["missing"]) <= set(OPTIONAL_PATHS)
        for name, st in rows.items():
            for key in ("median_s", "mean_s", "min_s", "max_s", "first_step_s", "setup_s", "speedup", "path_gap_m",
                        "failures", "rms_position_error_m"):
                assert key in st, (name, key)
            assert 0 < st["min_s"] <= st["median_s"] <= st["max_s"]
            assert st["speedup"] == pytest.approx(rows[REFERENCE]["median_s"] / st["median_s"])
            assert st["path_gap_m"] >= 0.0 and (name != REFERENCE or st["path_gap_m"] == 0.0)
            if name not in OPTIONAL_PATHS:  # our paths report the solver's own time
                assert st["solver_median_s"] > 0, name
            if name in SAME_CLOCK:  # timed with our perf_counter inside the step: a part of each step's time
                assert st["solver_median_s"] <= st["median_s"], name
        # the fast backends solve the readable path's QP: the same plan, hence the same closed loop
        gap = np.max(np.abs(rows["lpvmpc-condensed-daqp"]["rms_position_error_m"]
                            - rows["lpvmpc-cvxpy-osqp"]["rms_position_error_m"]))
        assert gap < 1e-6
    for why in d["missing"].values():
        assert isinstance(why, str) and why
    # the horizon sweep: every sweep path at each horizon run, and the exponent is the fit of its medians
    assert set(d["horizon_sweep"]) == set(SWEEP_PATHS) and set(d["growth_exponent"]) == set(SWEEP_PATHS)
    for name, rows in d["horizon_sweep"].items():
        assert set(rows) == {"8", "16"}  # --quick sweeps the two shortest horizons
        Ns = sorted(rows, key=int)
        expected = np.log(rows[Ns[1]]["median_s"] / rows[Ns[0]]["median_s"]) / np.log(int(Ns[1]) / int(Ns[0]))
        assert d["growth_exponent"][name] == pytest.approx(expected, rel=1e-9)
        assert growth_exponent([8, 16], [rows["8"]["median_s"], rows["16"]["median_s"]]) == pytest.approx(expected)
    assert "speed-up" in proc.stdout and "horizon sweep" in proc.stdout and "solver" in proc.stdout
    assert "growth" in proc.stdout

    # the long run (shortened by --quick): the closed loop's wall time against its controller steps
    long = d["long_run"]
    assert long["scenario"] == "circuit-lap" and long["steps"] == 200 and long["failures"] == 0
    assert long["ratio"] == pytest.approx(long["wall_s"] / long["controller_s"])
    assert long["wall_s"] > long["controller_s"]
    assert "long run circuit-lap" in proc.stdout

def test_growth_exponent_recovers_a_power_law():
    from mpcbook.bench import SWEEP_HORIZONS, growth_exponent

    Ns = list(SWEEP_HORIZONS)
    assert growth_exponent(Ns, [3e-4 * n**1.7 for n in Ns]) == pytest.approx(1.7, abs=1e-12)
    # least squares, not the end points: noise on the middle horizons moves it
    noisy = [3e-4 * n**1.7 * f for n, f in zip(Ns, (1.0, 1.3, 0.8, 1.0), strict=True)]
    assert growth_exponent(Ns, noisy) != pytest.approx(1.7, abs=1e-3)
