"""``mpcbook reproduce``: both paper scenarios with both controllers, figures and report.md.

Writes into the output folder:

* ``<scenario>-<run>/result.json`` for every run of :data:`RUNS`: the paper's two controllers
  (``nmpc``: IPOPT; ``lpvmpc``: the readable CVXPY problem), the LPVMPC on its fast backends
  (``lpvmpc-osqp-sparse``, ``lpvmpc-daqp``: the same plan, tested) and the NMPC by real-time
  iteration (``nmpc-rti``), each written as the run goes, so an interrupted run keeps what it has;
* the paper's figures as PNG: ``fig2_tangent_construction.png`` (the missing Fig. 2 for the
  actual scenario), ``fig3_paths_rt.png``, ``fig4_steering_rt.png``, ``fig5_acceleration_rt.png``,
  ``fig6_paths_obstacle.png`` (with a zoom on the overtaking), ``fig7_steering_obstacle.png``,
  ``fig8_acceleration_obstacle.png``, and ``solve_times.png``;
* ``overtaking.gif``: the overtaking with each controller's predicted horizon;
* ``report.md``: Tables III and IV beside the paper's numbers, the machine, the metrics and
  a short reading of the differences.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

__all__ = ["reproduce", "PAPER_TIMES", "machine_info", "write_report"]

#: Tables III and IV of the paper (Matlab 2019, YALMIP, i7-8650U): (average, maximum, minimum) s.
PAPER_TIMES = {
    "paper-rt": {"nmpc": (0.2602, 1.4996, 0.0739), "lpvmpc": (0.0067, 0.0848, 0.0037)},
    "paper-obstacle": {"nmpc": (0.7187, 4.2031, 0.2559), "lpvmpc": (0.0066, 0.0857, 0.0037)},
}
SCENARIOS = ("paper-rt", "paper-obstacle")
CONTROLLERS = ("nmpc", "lpvmpc")
#: Every run of a scenario: name -> (controller, solver). The first two are the paper's; the LPVMPC's fast
#: backends solve the same QP (the same plan); the real-time iteration is the NMPC's one-QP-per-sample method.
RUNS: dict[str, tuple[str, str | None]] = {
    "nmpc": ("nmpc", None), "lpvmpc": ("lpvmpc", None), "lpvmpc-osqp-sparse": ("lpvmpc", "osqp-sparse"),
    "lpvmpc-daqp": ("lpvmpc", "daqp"), "nmpc-rti": ("nmpc", "rti"),
}
#: The runs beside the paper's two, with their column titles.
EXTRA_RUNS = {"lpvmpc-osqp-sparse": "LPVMPC, sparse OSQP", "lpvmpc-daqp": "LPVMPC, condensed DAQP",
              "nmpc-rti": "NMPC, real-time iteration"}
QUICK_STEPS = {"paper-rt": 40, "paper-obstacle": 90}


def machine_info() -> dict:
    """Platform, CPU, core count and the versions of the solvers, for the report."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for pkg in ("numpy", "scipy", "cvxpy", "osqp", "clarabel", "casadi", "control"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "absent"
    return {"platform": platform.platform(), "python": sys.version.split()[0], "cpu": cpu,
            "cores": os.cpu_count(), "versions": versions}


def _make(run: str, problem):
    from .controllers import make_controller

    controller, solver = RUNS[run]
    return make_controller(controller, problem, solver=solver)


def _run(scenario_name: str, controller_name: str, out: Path, quick: bool) -> dict:
    from .scenario import load_scenario
    from .simulate import run_closed_loop

    scenario = load_scenario(scenario_name)
    steps = min(scenario.steps, QUICK_STEPS[scenario_name]) if quick else scenario.steps
    problem = scenario.control_problem()
    controller = _make(controller_name, problem)
    path = out / f"{scenario_name}-{controller_name}" / "result.json"
    result = run_closed_loop(problem, controller, scenario.initial_state, steps, scenario=scenario.name,
                             progress=True, checkpoint=path)
    result.to_json(path)
    if result.interrupted:
        raise KeyboardInterrupt
    return result.to_dict()


def _figures(results: dict, out: Path, quick: bool) -> list[str]:
    import matplotlib.pyplot as plt

    from . import plots
    from .constraints import free_side
    from .scenario import load_scenario

    written = []

    def save(fig, name):
        fig.savefig(out / name, dpi=130)
        plt.close(fig)
        written.append(name)

    for scen, tag in (("paper-rt", "rt"), ("paper-obstacle", "obstacle")):
        sc = load_scenario(scen)
        runs = {c: results[(scen, c)] for c in CONTROLLERS if (scen, c) in results}
        if not runs:
            continue
        ref, m = sc.reference, sc.mpc
        zoom = (sc.obstacles[0].x, sc.obstacles[0].y) if sc.obstacles else None
        label = "Reference tracking" if tag == "rt" else "Obstacle avoidance"
        fig_no = (3, 4, 5) if tag == "rt" else (6, 7, 8)
        save(plots.fig_paths(runs, ref, sc.width_right, sc.width_left,
                             f"Fig. {fig_no[0]}: {label.lower()} by NMPC and LPVMPC", zoom=zoom),
             f"fig{fig_no[0]}_paths_{tag}.png")
        save(plots.fig_inputs(runs, "steering", (-m.delta_max, m.delta_max),
                              f"Fig. {fig_no[1]}: {label.lower()}, steering angles"),
             f"fig{fig_no[1]}_steering_{tag}.png")
        save(plots.fig_inputs(runs, "acceleration", (m.a_min, m.a_max),
                              f"Fig. {fig_no[2]}: {label.lower()}, accelerations"),
             f"fig{fig_no[2]}_acceleration_{tag}.png")
        if sc.obstacles:
            ob = sc.obstacles[0]
            side = free_side(ob, ref, sc.width_right, sc.width_left, m.safety_margin)
            k = plots.first_window_inside(ref, ob, m.horizon, m.safety_margin)
            save(plots.fig_tangent_construction(sc.control_problem().window(k), ob, side, m.safety_margin,
                                                reference=ref, width_right=sc.width_right,
                                                width_left=sc.width_left,
                                                title=f"Fig. 2 (reconstructed): eq. (8) at sample k = {k}"),
                 "fig2_tangent_construction.png")
            near = np.flatnonzero(np.hypot(ref[:, 0] - ob.x, ref[:, 1] - ob.y) < 20.0)
            n = min(len(r["inputs"]) for r in runs.values())
            frames = range(int(near[0]), min(n, int(near[-1]) + 1)) if near.size else range(n)
            if quick:
                frames = range(frames.start, min(frames.stop, frames.start + 12))
            plots.animate_overtaking(runs, ref, sc.width_right, sc.width_left, out / "overtaking.gif",
                                     frames=frames)
            written.append("overtaking.gif")
    times = {f"{c} / {s}": np.asarray(results[(s, c)]["solve_time_s"]) for s in SCENARIOS for c in RUNS
             if (s, c) in results}
    if times:
        save(plots.fig_solve_times(times, "per-step solve time (first step includes setup)"), "solve_times.png")
    return written


def _fmt_ms(x: float) -> str:
    return f"{1e3 * x:.2f} ms"


def write_report(results: dict, out: Path, figures: list[str], quick: bool, wall: float) -> Path:
    """Write ``report.md`` from the runs' ``result.json`` dictionaries."""
    info = machine_info()
    lines = ["# mpcbook reproduce: Nezami et al., NMPC and LPVMPC for obstacle avoidance", ""]
    if quick:
        lines += ["**Quick mode**: shortened runs (" + ", ".join(f"{k}: {v} steps" for k, v in QUICK_STEPS.items())
                  + "); the figures of merit below are not the full scenario's.", ""]
    lines += [f"Machine: {info['cpu']}, {info['cores']} cores, {info['platform']}, Python {info['python']}; "
              + ", ".join(f"{k} {v}" for k, v in info["versions"].items()) + ".",
              f"Paper: Matlab 2019, YALMIP, IPOPT and quadprog, Intel i7-8650U laptop. Total wall time of this "
              f"run: {wall:.1f} s.", "",
              "The road is our reconstruction of the paper's (it gives no numbers; see `mpcbook/reference.py`), "
              "so paths and times compare in kind, not digit by digit.", ""]
    table_no = {"paper-rt": "III (reference tracking)", "paper-obstacle": "IV (obstacle avoidance)"}
    ratios = {}
    for scen in SCENARIOS:
        if not all((scen, c) in results for c in CONTROLLERS):
            continue
        extra = [r for r in EXTRA_RUNS if (scen, r) in results]
        lines += [f"## Table {table_no[scen]}: per-step solve time", "",
                  "| | NMPC (ours) | NMPC (paper) | LPVMPC (ours) | LPVMPC (paper) |"
                  + "".join(f" {EXTRA_RUNS[r]} (ours) |" for r in extra), "|---|---|---|---|---|" + "---|" * len(extra)]
        stats = {c: results[(scen, c)]["summary"]["solve_time_s"] for c in RUNS if (scen, c) in results}
        for row, key, idx in (("Average", "mean", 0), ("Maximum", "max", 1), ("Minimum", "min", 2)):
            lines.append(f"| {row} time | {_fmt_ms(stats['nmpc'][key])} | {_fmt_ms(PAPER_TIMES[scen]['nmpc'][idx])}"
                         f" | {_fmt_ms(stats['lpvmpc'][key])} | {_fmt_ms(PAPER_TIMES[scen]['lpvmpc'][idx])} |"
                         + "".join(f" {_fmt_ms(stats[r][key])} |" for r in extra))
        lines.append(f"| Median time | {_fmt_ms(stats['nmpc']['median'])} | - | "
                     f"{_fmt_ms(stats['lpvmpc']['median'])} | - |" + "".join(f" {_fmt_ms(stats[r]['median'])} |"
                                                                          for r in extra))
        ours = stats["nmpc"]["mean"] / stats["lpvmpc"]["mean"]
        paper = PAPER_TIMES[scen]["nmpc"][0] / PAPER_TIMES[scen]["lpvmpc"][0]
        faster = {r: stats["nmpc"]["mean"] / stats[r]["mean"] for r in extra}
        ratios[scen] = (ours, paper, faster)
        lines += ["", f"Average NMPC (IPOPT) / LPVMPC time: **{ours:.1f}x** here (readable CVXPY problem)"
                  + "".join(f", **{v:.1f}x** against {EXTRA_RUNS[r]}" for r, v in faster.items())
                  + f"; {paper:.0f}x in the paper.", ""]
    lines += ["## Figures of merit (computed on the continuous plant path)", "",
              "| run | steps | failed | collision | min clearance (m) | max road violation (m) | RMS error (m) "
              "| peak abs(steer) (deg) | steer-rate sign changes | step time median / max (ms) "
              "| tyre model valid (max slip deg, max lateral accel m/s^2) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for scen in SCENARIOS:
        for c in RUNS:
            if (scen, c) not in results:
                continue
            s = results[(scen, c)]["summary"]
            clear = "-" if s["min_clearance_m"] is None else f"{s['min_clearance_m']:.3f}"
            st = s.get("steering", {})
            lines.append(
                f"| {scen} / {c} | {s['steps']} | {s['failures']} | {'YES' if s['collision'] else 'no'} | {clear} | "
                f"{s['max_road_violation_m']:.4f} | {s['rms_position_error_m']:.3f} | "
                f"{np.degrees(st.get('peak_abs_delta_rad', 0.0)):.1f} | {st.get('steering_rate_sign_changes', 0)} | "
                f"{1e3 * s['solve_time_s']['median']:.2f} / {1e3 * s['solve_time_s']['max']:.2f} | "
                f"{_validity_cell(s.get('model_validity'))} |")
    lines.append("")
    if all(("paper-rt", c) in results for c in CONTROLLERS):
        A = np.asarray(results[("paper-rt", "nmpc")]["states"])[:, :2]
        B = np.asarray(results[("paper-rt", "lpvmpc")]["states"])[:, :2]
        n = min(len(A), len(B))
        gap = float(np.max(np.hypot(*(A[:n] - B[:n]).T)))
        lines += [f"Reference tracking: the NMPC and LPVMPC paths differ by at most **{gap:.3f} m** at the same "
                  "sample (the paper: \"almost identical\").", ""]
    lines += ["## Reading the differences", ""]
    lines += _reading(results, ratios)
    lines += ["", "## Files", ""] + [f"- `{f}`" for f in figures]
    lines += [f"- `{s}-{c}/result.json`" for s in SCENARIOS for c in RUNS if (s, c) in results]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _validity_cell(validity: dict | None) -> str:
    """``summary.model_validity`` in one table cell: valid or not, the peak slip angle and lateral acceleration."""
    if not validity:
        return "-"
    slip = np.degrees(max(validity["max_abs_slip_front_rad"], validity["max_abs_slip_rear_rad"]))
    verdict = "yes" if validity["valid"] else f"**no** ({validity['steps_beyond']} steps beyond)"
    return f"{verdict}: {slip:.1f}, {validity['max_lateral_accel_mps2']:.1f}"


def _reading(results: dict, ratios: dict) -> list[str]:
    out = []
    for scen, (ours, paper, faster) in ratios.items():
        if ours >= 1.0:
            claim = f"the readable LPVMPC is {ours:.1f}x faster than the NMPC on average"
        else:
            claim = f"the NMPC is {1 / ours:.1f}x faster than the readable LPVMPC on average"
        claim += "".join(f", {EXTRA_RUNS[r]} {v:.1f}x faster than the NMPC" for r, v in faster.items())
        out.append(f"- {scen}: {claim}, against {paper:.0f}x in the paper.")
    if ratios:
        out.append("- Why the readable ratio is far below the paper's: both of our controllers skip YALMIP's "
                   "per-call model building: the NMPC is a CasADi NLP built once and warm-started (the paper's NMPC "
                   "times, up to seconds per step, are mostly YALMIP and a cold IPOPT), the LPVMPC a CVXPY problem "
                   "canonicalised once; so the ratio shrinks. The readable LPVMPC still pays CVXPY's per-solve "
                   "Python work on every step; the fast backends solve the same QP without it.")
        split = []
        for s in ratios:
            for r in EXTRA_RUNS:
                run = results.get((s, r))
                own = [t for t in (run or {}).get("solver_own_time_s", [])[1:] if t is not None]
                if own:
                    step, solver = np.median(run["solve_time_s"][1:]), np.median(own)
                    split.append(f"{EXTRA_RUNS[r]}: {1e3 * step:.3f} ms per step, of which the solver's own time "
                                 f"{1e3 * solver:.3f} ms and Python {1e3 * (step - solver):.3f} ms ({s}, medians)")
        if split:
            out.append("- Where a fast step's time goes: " + "; ".join(split) + ".")
    for scen in SCENARIOS:
        for c in RUNS:
            if (scen, c) not in results:
                continue
            s = results[(scen, c)]["summary"]
            if s["collision"]:
                out.append(f"- {scen} / {c}: **the car hit the obstacle** (clearance {s['min_clearance_m']:.3f} m).")
            if s["failures"]:
                out.append(f"- {scen} / {c}: {s['failures']} steps fell back ({s.get('status_counts')}).")
            if s["max_road_violation_m"] > 1e-3:
                out.append(f"- {scen} / {c}: left the road by {s['max_road_violation_m']:.3f} m.")
            worst = s["solve_time_s"]["max"]
            if worst > 0.05:
                first = results[(scen, c)]["solve_time_s"][0]
                later = max(results[(scen, c)]["solve_time_s"][1:], default=0.0)
                out.append(f"- {scen} / {c}: slowest step {1e3 * worst:.1f} ms (first step, with setup, "
                           f"{1e3 * first:.1f} ms; slowest later step {1e3 * later:.1f} ms) against the 50 ms sample.")
    if ("paper-obstacle", "nmpc") in results and ("paper-obstacle", "lpvmpc") in results:
        sn = results[("paper-obstacle", "nmpc")]["summary"].get("steering", {})
        sl = results[("paper-obstacle", "lpvmpc")]["summary"].get("steering", {})
        out.append("- Obstacle avoidance, smoothness: steering-rate sign changes NMPC "
                   f"{sn.get('steering_rate_sign_changes')}, LPVMPC {sl.get('steering_rate_sign_changes')}; "
                   "peak steering NMPC "
                   f"{np.degrees(sn.get('peak_abs_delta_rad', 0)):.1f} deg, LPVMPC "
                   f"{np.degrees(sl.get('peak_abs_delta_rad', 0)):.1f} deg (the paper: the NMPC is smoother).")
    return out


def reproduce(out: Path, quick: bool = False) -> int:
    """Run the main job; returns the exit code (0, or 130 when interrupted)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict = {}
    code = 0
    try:
        for scen in SCENARIOS:
            for c in RUNS:
                results[(scen, c)] = _run(scen, c, out, quick)
    except KeyboardInterrupt:
        code = 130
        for scen in SCENARIOS:
            for c in RUNS:
                path = out / f"{scen}-{c}" / "result.json"
                if (scen, c) not in results and path.exists():
                    results[(scen, c)] = json.loads(path.read_text())
    print("writing figures ...", file=sys.stderr)
    figures = _figures(results, out, quick)
    report = write_report(results, out, figures, quick, time.perf_counter() - t0)
    print(f"wrote {report} and {len(figures)} figures in {out}")
    return code
