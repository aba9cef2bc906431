"""``mpcbook bench``: per-step solve times of every controller path, with same-run ratios.

All paths run in one process, interleaved (repetition outermost), on both paper
scenarios with the scenario files' settings; each closed loop is timed per whole
controller step (``solve_time_s`` of ``result.json``). Reported per path: median, mean,
min and max over the steps after the first, the first step separately (it includes any
lazy setup), the construction of the controller (``setup_s``, before the loop), and the
speed-up of the reference path (:data:`REFERENCE`, the NMPC with IPOPT) over the path:
the ratio of the reference's median to the path's, from the same run.

Paths (every LPVMPC path is the one :class:`~mpcbook.controllers.lpvmpc.LPVMPC` with the
scenario's settings; only the backend or the listed options differ):

* ``lpvmpc-cvxpy-osqp``: the readable CVXPY problem of Problem 2 with OSQP (the default);
* ``lpvmpc-cvxpy-clarabel``: the same with Clarabel;
* ``lpvmpc-osqp-sparse``: the same QP assembled by hand as sparse matrices, a persistent OSQP;
* ``lpvmpc-condensed-daqp``: the same QP condensed (states eliminated) and solved by DAQP, its
  numbers from one compiled function per controller;
* ``lpvmpc-secant-hard``: the condensed backend with the secant embedding, path margin and the
  hard tangent constraint (chapter 8);
* ``nmpc-ipopt``: Problem 1 with CasADi Opti and IPOPT, the reference of the speed-ups;
* ``nmpc-rti``: Problem 1 by real-time iteration (one Gauss-Newton QP per sample, DAQP);
* ``nmpc-do-mpc``: do-mpc's NMPC on the same problem (benchmark-only extra).

Beside the times each row carries the closed loop's figures (failures, clearance, RMS error) and
``path_gap_m``, the largest distance between its path and the reference path's at the same sample.
A horizon sweep ``N in {8, 16, 32, 64}`` runs the sparse and condensed LPVMPC and the NMPC on the
first :data:`SWEEP_STEPS` samples of ``paper-obstacle`` (the overtaking included), and fits the
growth of the median step time, ``t ~ N^e``, per path (``growth_exponent``).
A **long run** (:func:`long_run`: one lap of ``circuit-lap``, 3,250 steps, on the condensed LPVMPC,
with the partial ``result.json`` kept as ``mpcbook simulate`` keeps it) compares the closed loop's wall
time with the sum of its controller steps: what the loop itself costs (the plant, the incremental
summary, the checkpoints). Absolute times are noisy on a shared machine; ratios of medians from one run are the
figures to quote. Beside each whole step the table gives the solver's own median time
(``solver_median_s``: OSQP's ``info.run_time``, which includes its ``update`` and the
refactorisation it triggers; CVXPY's ``solve_time``; the CasADi call into IPOPT), so the
part of a step spent in Python is visible. Tests check the JSON schema, never the times.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["PATHS", "REFERENCE", "run_bench", "bench_paths", "SWEEP_HORIZONS", "growth_exponent", "long_run",
           "LONG_RUN"]

REFERENCE = "nmpc-ipopt"
#: Paths whose missing package only removes a row (the ``bench`` extra).
OPTIONAL_PATHS = ("nmpc-do-mpc",)
SWEEP_HORIZONS = (8, 16, 32, 64)
SWEEP_STEPS = 100
SWEEP_PATHS = ("lpvmpc-osqp-sparse", "lpvmpc-condensed-daqp", "nmpc-ipopt")
#: Chapter 8's recommended variant: secant embedding, path margin, hard tangent.
SECANT_OPTIONS = {"embedding": "secant", "path_margin": True, "obstacle_constraint": "hard"}


def _path(controller: str, solver: str | None = None, **changes) -> Callable:
    """A factory ``problem -> controller`` through :func:`mpcbook.controllers.make_controller`."""
    def make(problem):
        import dataclasses

        from .controllers import make_controller

        if changes:
            problem = dataclasses.replace(problem, mpc=problem.mpc.with_(**changes))
        return make_controller(controller, problem, solver=solver)
    return make


def _dompc(problem):
    from .peers.dompc import DoMPC

    return DoMPC(problem)


#: Path name -> factory ``problem -> controller``.
PATHS: dict[str, Callable] = {
    "lpvmpc-cvxpy-osqp": _path("lpvmpc", "osqp"),
    "lpvmpc-cvxpy-clarabel": _path("lpvmpc", "clarabel"),
    "lpvmpc-osqp-sparse": _path("lpvmpc", "osqp-sparse"),
    "lpvmpc-condensed-daqp": _path("lpvmpc", "daqp"),
    "lpvmpc-secant-hard": _path("lpvmpc", "daqp", **SECANT_OPTIONS),
    REFERENCE: _path("nmpc"),
    "nmpc-rti": _path("nmpc", "rti"),
    "nmpc-do-mpc": _dompc,
}


def _stats(times: list[float]) -> dict:
    t = np.asarray(times, dtype=float)
    later = t[1:] if t.size > 1 else t
    return {"median_s": float(np.median(later)), "mean_s": float(np.mean(later)), "min_s": float(np.min(later)),
            "max_s": float(np.max(later)), "first_step_s": float(t[0]), "samples": int(later.size)}


def bench_paths(paths: dict[str, Callable], scenarios: tuple[str, ...], repeat: int, steps: int | None = None,
                mpc_changes: dict | None = None, log=print) -> tuple[dict, dict]:
    """Run every available path on every scenario ``repeat`` times, interleaved.

    Returns
    -------
    results : dict
        ``results[scenario][path]`` -> statistics (seconds), failures and closed-loop metrics.
    missing : dict
        Path -> the reason it could not run (e.g. do-mpc not installed).
    """
    from .scenario import load_scenario
    from .simulate import run_closed_loop

    times: dict = {s: {p: [] for p in paths} for s in scenarios}
    firsts: dict = {s: {p: [] for p in paths} for s in scenarios}
    setups: dict = {s: {p: [] for p in paths} for s in scenarios}
    solver: dict = {s: {p: [] for p in paths} for s in scenarios}
    extra: dict = {s: {} for s in scenarios}
    paths_xy: dict = {s: {} for s in scenarios}
    missing: dict = {}
    for rep in range(repeat):
        for scen in scenarios:
            sc = load_scenario(scen)
            mpc = sc.mpc.with_(**(mpc_changes or {}))
            problem = sc.control_problem(mpc)
            n = min(steps or sc.steps, sc.max_steps)
            for name, make in paths.items():
                if name in missing:
                    continue
                try:
                    t_setup = time.perf_counter()
                    controller = make(problem)
                    setups[scen][name].append(time.perf_counter() - t_setup)
                except ImportError as err:
                    if name not in OPTIONAL_PATHS:  # a broken import is a bug, not a missing peer
                        raise
                    missing[name] = f"not installed: {err}"
                    continue
                res = run_closed_loop(problem, controller, sc.initial_state, n, scenario=scen)
                t = res.solve_time_s
                firsts[scen][name].append(t[0])
                times[scen][name].extend(t[1:])
                solver[scen][name].extend(float(i["solver_time_s"]) for i in res.infos[1:]
                                          if i.get("solver_time_s") is not None)
                s = res.summary
                extra[scen][name] = {"failures": s["failures"], "collision": s["collision"],
                                     "min_clearance_m": s["min_clearance_m"],
                                     "rms_position_error_m": s["rms_position_error_m"]}
                paths_xy[scen][name] = res.states[:, :2]
                log(f"  [{rep + 1}/{repeat}] {scen:<15} {name:<22} median {1e3 * np.median(t[1:]):7.3f} ms"
                    f"  first {1e3 * t[0]:7.1f} ms  failures {s['failures']}")
    results: dict = {}
    for scen in scenarios:
        results[scen] = {}
        for name in paths:
            if name in missing or not times[scen][name]:
                continue
            st = _stats([float(np.median(firsts[scen][name]))] + times[scen][name])
            st["setup_s"] = float(np.median(setups[scen][name]))
            # the solver's own time per step (OSQP's run_time, CVXPY's solve_time, the IPOPT call)
            st["solver_median_s"] = float(np.median(solver[scen][name])) if solver[scen][name] else None
            st.update(extra[scen][name])
            st["steps_per_run"] = len(times[scen][name]) // repeat + 1
            ref = paths_xy[scen].get(REFERENCE)
            if ref is not None:
                n_common = min(len(ref), len(paths_xy[scen][name]))
                st["path_gap_m"] = float(np.max(np.hypot(*(paths_xy[scen][name][:n_common] - ref[:n_common]).T)))
            results[scen][name] = st
    return results, missing


#: The long run: scenario and path.
LONG_RUN = ("circuit-lap", "lpvmpc-condensed-daqp")


def long_run(steps: int | None = None, log=print) -> dict:
    """One long closed loop (:data:`LONG_RUN`): its wall time against the sum of its controller steps.

    Returns
    -------
    dict
        ``scenario``, ``path``, ``steps``, ``wall_s`` (the closed loop, checkpoints included),
        ``controller_s`` (the sum of ``solve_time_s``), ``ratio`` (``wall_s / controller_s``),
        ``overhead_s``, ``loop_steps_per_s``, ``controller_steps_per_s``, ``checkpoints`` and the run's
        ``failures`` and ``min_clearance_m``.
    """
    import tempfile

    from .scenario import load_scenario
    from .simulate import run_closed_loop

    scenario, name = LONG_RUN
    sc = load_scenario(scenario)
    n = min(steps or sc.steps, sc.max_steps)
    problem = sc.control_problem()
    controller = PATHS[name](problem)
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = Path(tmp) / "result.json"
        t0 = time.perf_counter()
        res = run_closed_loop(problem, controller, sc.initial_state, n, scenario=scenario, checkpoint=checkpoint)
        wall = time.perf_counter() - t0
    ctrl = float(sum(res.solve_time_s))
    out = {"scenario": scenario, "path": name, "steps": len(res.inputs), "wall_s": wall, "controller_s": ctrl,
           "ratio": wall / ctrl, "overhead_s": wall - ctrl, "loop_steps_per_s": len(res.inputs) / wall,
           "controller_steps_per_s": len(res.inputs) / ctrl, "checkpoints": res.checkpoints,
           "failures": res.summary["failures"], "min_clearance_m": res.summary["min_clearance_m"]}
    log(f"  long run {scenario} ({out['steps']} steps, {name}): closed loop {wall:.2f} s, controller steps "
        f"{ctrl:.2f} s")
    return out


def growth_exponent(horizons: list[int], medians: list[float]) -> float:
    """``e`` of the least-squares fit ``log t = e log N + b`` (the step time's growth with the horizon)."""
    return float(np.polyfit(np.log(np.asarray(horizons, float)), np.log(np.asarray(medians, float)), 1)[0])


def _ratios(results: dict) -> None:
    """``speedup``: the reference path's median over each path's (same scenario, same run)."""
    for rows in results.values():
        ref = rows.get(REFERENCE)
        for st in rows.values():
            st["speedup"] = (ref["median_s"] / st["median_s"]) if ref else None


def _table(results: dict, missing: dict) -> str:
    out = []
    for scen, rows in results.items():
        out.append(f"\n{scen}: per-step time after the first (ms); speed-up: median of {REFERENCE} over the path's")
        out.append(f"  {'path':<24}{'median':>9}{'mean':>9}{'min':>9}{'max':>9}{'first':>9}{'setup':>9}"
                   f"{'speed-up':>10}{'solver':>9}  failures")
        for name, st in rows.items():
            ratio = "-" if st.get("speedup") is None else f"{st['speedup']:.1f}x"
            own = "-" if st.get("solver_median_s") is None else f"{1e3 * st['solver_median_s']:.3f}"
            out.append(f"  {name:<24}{1e3 * st['median_s']:9.3f}{1e3 * st['mean_s']:9.3f}{1e3 * st['min_s']:9.3f}"
                       f"{1e3 * st['max_s']:9.3f}{1e3 * st['first_step_s']:9.1f}{1e3 * st['setup_s']:9.1f}{ratio:>10}"
                       f"{own:>9}  {st['failures']}")
    for name, why in missing.items():
        out.append(f"  {name:<24} missing: {why}")
    out.append("  solver: median of the solver's own time per step (OSQP's run_time: update, iterations and"
               " polish; CVXPY's solve_time; the calls into DAQP and IPOPT); the rest of a step is Python")
    return "\n".join(out)


def run_bench(json_path: Path | None = None, repeat: int = 3, quick: bool = False) -> int:
    """Run the benchmark, print the tables, optionally write JSON; returns the exit code."""
    from .report import machine_info

    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    steps = 30 if quick else None
    log(f"mpcbook bench: {len(PATHS)} paths x 2 scenarios x {repeat} repetitions (interleaved)")
    results, missing = bench_paths(PATHS, ("paper-rt", "paper-obstacle"), repeat, steps=steps, log=log)
    _ratios(results)
    log(f"horizon sweep N in {SWEEP_HORIZONS} on paper-obstacle ({SWEEP_STEPS} steps)")
    sweep: dict = {}
    sweep_paths = {p: PATHS[p] for p in SWEEP_PATHS if p not in missing}
    for N in (SWEEP_HORIZONS[:2] if quick else SWEEP_HORIZONS):
        res, miss = bench_paths(sweep_paths, ("paper-obstacle",), 1 if quick else max(1, repeat - 1),
                                steps=15 if quick else SWEEP_STEPS, mpc_changes={"horizon": N}, log=log)
        for name, st in res["paper-obstacle"].items():
            sweep.setdefault(name, {})[str(N)] = st
        missing.update(miss)
    exponents = {name: growth_exponent([int(n) for n in rows], [rows[n]["median_s"] for n in rows])
                 for name, rows in sweep.items() if len(rows) > 1}
    log(f"long run: {LONG_RUN[0]} with {LONG_RUN[1]}")
    long = long_run(200 if quick else None, log=log)
    doc = {"machine": machine_info(), "repeat": repeat, "reference": REFERENCE, "scenarios": results,
           "horizon_sweep": sweep, "growth_exponent": exponents, "missing": missing, "long_run": long,
           "wall_time_s": time.perf_counter() - t0}
    print(_table(results, missing))
    print(f"\nhorizon sweep on paper-obstacle, median ms per step / failed steps (first {SWEEP_STEPS} samples)")
    Ns = sorted({int(n) for rows in sweep.values() for n in rows})
    print(f"  {'path':<24}" + "".join(f"{'N=' + str(n):>14}" for n in Ns) + f"{'growth':>10}")
    for name, rows in sweep.items():
        cells = [f"{1e3 * rows[str(n)]['median_s']:8.3f} /{rows[str(n)]['failures']:3d}" if str(n) in rows
                 else f"{'-':>14}" for n in Ns]
        growth = f"N^{exponents[name]:.2f}" if name in exponents else "-"
        print(f"  {name:<24}" + "".join(f"{c:>14}" for c in cells) + f"{growth:>10}")
    print(f"\nlong run {long['scenario']}, {long['steps']} steps, {long['path']}: closed loop {long['wall_s']:.2f} s"
          f" ({long['loop_steps_per_s']:.0f} steps/s), controller steps {long['controller_s']:.2f} s"
          f" ({long['controller_steps_per_s']:.0f} steps/s): {long['ratio']:.2f}x, the loop's own cost"
          f" {long['overhead_s']:.2f} s ({long['checkpoints']} checkpoints written)")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(doc, indent=1))
        print(f"wrote {json_path}")
    return 0
