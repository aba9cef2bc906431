"""The ``mpcbook`` command line (docs/cli.md): argument parsing and error messages only.

Exit codes: 0 when a run completed (infeasible steps and collisions are results, in
``result.json``), 2 for a usage error or an invalid scenario (one line on stderr, no
traceback), 1 for an internal error, 130 when interrupted (the partial result is
written first).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

__all__ = ["main"]


class UsageError(Exception):
    """A user's mistake on the command line: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage + error)
        raise UsageError(f"{self.prog}: {message}")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the command line (docs/cli.md)."""
    from .controllers import CONTROLLERS
    from .controllers.base import LPVMPC_SOLVERS, NMPC_SOLVERS

    parser = _Parser(prog="mpcbook", description="NMPC and LPVMPC for obstacle avoidance "
                     "(Nezami et al.): simulate, reproduce the paper, benchmark.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    rep = sub.add_parser("reproduce", help="both paper scenarios with both controllers, figures, report.md")
    rep.add_argument("--out", default="results/reproduce", help="output folder (default results/reproduce)")
    rep.add_argument("--quick", action="store_true", help="shortened run (for tests)")

    sim = sub.add_parser("simulate", help="run one scenario with one controller, write result.json")
    sim.add_argument("scenario", help="TOML file or built-in name (see `mpcbook scenarios`)")
    sim.add_argument("--controller", required=True, choices=list(CONTROLLERS))
    sim.add_argument("--solver", choices=list(dict.fromkeys(LPVMPC_SOLVERS + NMPC_SOLVERS)), default=None,
                     help="the LPVMPC's backend (osqp, the readable CVXPY problem, by default; clarabel; osqp-sparse; "
                          "daqp, the condensed QP) or the NMPC's method (ipopt, by default; rti, the real-time "
                          "iteration)")
    sim.add_argument("--steps", type=_positive_int, default=None, help="number of samples")
    sim.add_argument("--out", default=None, help="output folder (default results/<scenario>-<controller>)")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.add_argument("--figures", action="store_true", help="also write the run's figures (PNG) beside result.json")

    ben = sub.add_parser("bench", help="per-step solve times of every controller path, same-run ratios")
    ben.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ben.add_argument("--repeat", type=_positive_int, default=3, help="repetitions of each run (default 3)")
    ben.add_argument("--quick", action="store_true", help="a few steps per path (for tests)")

    scn = sub.add_parser("scenarios", help="list the built-in scenarios, show one, or export one to a file")
    what = scn.add_mutually_exclusive_group()
    what.add_argument("--show", metavar="NAME", help="print the built-in scenario's TOML file")
    what.add_argument("--export", nargs=2, metavar=("NAME", "FILE"), help="write the built-in scenario to FILE")

    plo = sub.add_parser("plot", help="draw saved runs: paths, inputs and step times as labelled PNG files")
    plo.add_argument("results", nargs="+", metavar="RESULT", help="result.json files (or folders holding one)")
    plo.add_argument("--out", required=True, help="folder for the figures")
    plo.add_argument("--gif", action="store_true", help="also write the animation of the runs (animation.gif)")

    camp = sub.add_parser("campaign", help="Monte-Carlo campaign: every controller on scenarios drawn from a spec, "
                          "on Dask (docs/campaigns.md)")
    camp.add_argument("spec", help="campaign spec (TOML)")
    camp.add_argument("--out", required=True, help="campaign folder (a rerun resumes it)")
    camp.add_argument("--workers", type=_positive_int, default=None,
                      help="worker processes of the local Dask cluster (default: the cores)")
    camp.add_argument("--scheduler", default=None, help="submit to an existing Dask scheduler, tcp://HOST:PORT")
    camp.add_argument("--quiet", action="store_true", help="no progress bar")

    asg = sub.add_parser("assign", help="the student edition of the chapters: notebooks without solutions")
    asg.add_argument("--out", required=True, help="output folder (the notebooks and a README for students)")
    asg.add_argument("chapters", nargs="*", help="only these chapters (file names or NN prefixes; default all)")

    grd = sub.add_parser("grade", help="grade submitted notebooks: DIR/grades.csv and a feedback file each")
    grd.add_argument("submissions", nargs="+", help="notebooks, or folders searched for *.ipynb")
    grd.add_argument("--out", required=True, help="output folder")
    grd.add_argument("--timeout", type=_positive_int, default=600, help="seconds per notebook (default 600)")
    grd.add_argument("--jobs", type=_positive_int, default=None, help="notebooks at once (default: the cores)")
    grd.add_argument("--chapter", default=None, help="grade every submission as this chapter (NN)")
    grd.add_argument("--gradescope", action="store_true", help="also write Gradescope's results.json files")
    grd.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _builtin_text(name: str) -> str:
    from importlib import resources

    from .scenario import builtin_scenarios

    known = builtin_scenarios()
    if name not in known:
        raise UsageError(f"mpcbook scenarios: no built-in scenario {name!r} (built-ins: {', '.join(known)})")
    return resources.files("mpcbook.scenarios").joinpath(f"{name}.toml").read_text()


def _file_backend() -> None:
    """Figures go to files: a non-interactive backend, unless the user chose one (MPLBACKEND)."""
    import os

    import matplotlib

    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")


def _cmd_plot(args: argparse.Namespace) -> int:
    _file_backend()
    from .plots import save_figures
    from .simulate import load_result

    runs = [load_result(path) for path in args.results]
    for path in save_figures(runs, Path(args.out), gif=args.gif):
        print(f"wrote {path}")
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenario import builtin_scenarios

    if args.show:
        print(_builtin_text(args.show), end="")
        return 0
    if args.export:
        name, target = args.export[0], Path(args.export[1])
        text = _builtin_text(name)
        if target.exists():
            raise UsageError(f"mpcbook scenarios: {target} exists; remove it or choose another file")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text)
        print(f"wrote {target} (built-in {name}; run it with: mpcbook simulate {target} --controller lpvmpc)")
        return 0
    for name, description in builtin_scenarios().items():
        print(f"{name:<16} {description}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .advice import discretization_warning, horizon_warning, lpvmpc_speed_warning
    from .controllers.base import LPVMPC_SOLVERS, NMPC_SOLVERS
    from .scenario import load_scenario
    from .simulate import simulate

    allowed = LPVMPC_SOLVERS if args.controller == "lpvmpc" else NMPC_SOLVERS
    if args.solver is not None and args.solver not in allowed:  # before the scenario is read and analysed
        raise UsageError(f"mpcbook simulate: --solver {args.solver} is not one of the {args.controller}'s "
                         f"({', '.join(allowed)})")
    scenario = load_scenario(args.scenario)
    if args.steps is not None:
        scenario = scenario.with_steps(args.steps)
    out_dir = Path(args.out) if args.out else Path("results") / f"{scenario.name}-{args.controller}"
    short_horizon = horizon_warning(scenario)
    warnings = [discretization_warning(scenario), short_horizon]
    if args.controller == "lpvmpc":
        warnings.append(lpvmpc_speed_warning(scenario))
    for warning in filter(None, warnings):
        print(f"warning: {warning}", file=sys.stderr)
    note = scenario.note
    if args.controller != "lpvmpc" and scenario.lpvmpc_note:  # print notes only for the controller they concern
        note = note.removesuffix(scenario.lpvmpc_note).removesuffix("; also ") or None
    if note:
        print(f"note: {scenario.source}: {note}", file=sys.stderr)
    path = out_dir / "result.json"
    result = simulate(scenario, args.controller, solver=args.solver, progress=not args.quiet, checkpoint=path)
    result.to_json(path)
    _print_summary(result, path, short_horizon)
    if args.figures:
        _file_backend()
        from .plots import save_figures

        for figure in save_figures([result], out_dir):
            print(f"  wrote {figure}")
    return 130 if result.interrupted else 0


def _print_summary(result, path: Path, short_horizon: str | None = None) -> None:
    s = result.summary
    t = s["solve_time_s"]
    clearance = "n/a (no obstacle)" if s["min_clearance_m"] is None else f"{s['min_clearance_m']:.3f} m"
    lines = []
    if result.terminated:  # first: nothing below is the figure of a clean run
        lines.append(f"TERMINATED at {result.terminated}; the figures below cover only the {s['steps']} steps"
                     " before it")
    lines += [
        f"{result.scenario} / {result.controller} ({result.solver}): {s['steps']} steps,"
        f" {s['failures']} failed, collision: {'YES' if s['collision'] else 'no'}",
        f"  min clearance {clearance}, max road violation {s['max_road_violation_m']:.4f} m,"
        f" RMS position error {s['rms_position_error_m']:.3f} m",
        f"  step time median {1e3 * t['median']:.2f} ms, mean {1e3 * t['mean']:.2f} ms,"
        f" max {1e3 * t['max']:.2f} ms",
    ]
    if result.interrupted:
        lines.append("  interrupted: the completed steps are saved")
    if short_horizon and (s["failures"] or s["collision"] or result.terminated):
        lines.append(f"  the horizon is a likely cause: {short_horizon.split(': ', 1)[1]}")
    lines.append(f"  wrote {path}")
    print("\n".join(lines))
    warning = validity_warning(s.get("model_validity"))
    if warning:
        print(f"warning: {warning}", file=sys.stderr)


def validity_warning(validity: dict | None) -> str | None:
    """One line saying how far a run went beyond the linear tyre (``summary.model_validity``), or ``None``."""
    if not validity or validity["valid"]:
        return None
    slip = max(validity["max_abs_slip_front_rad"], validity["max_abs_slip_rear_rad"])
    return (f"the run leaves the tyre model's range on {validity['steps_beyond']} steps: slip angle up to"
            f" {math.degrees(slip):.1f} deg (linear to {math.degrees(validity['slip_limit_rad']):.1f} deg),"
            f" lateral acceleration up to {validity['max_lateral_accel_mps2']:.1f} m/s^2 (friction limit"
            f" {validity['friction_limit_mps2']:.1f} m/s^2); eq. (3)'s linear tyre is not a real car there")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    _file_backend()
    from .quick import is_quick
    from .report import reproduce

    return reproduce(Path(args.out), quick=args.quick or is_quick())


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench
    from .quick import is_quick

    return run_bench(json_path=Path(args.json) if args.json else None, repeat=args.repeat,
                     quick=args.quick or is_quick())


def _cmd_campaign(args: argparse.Namespace) -> int:
    from .campaign import DaskMissing, load_spec, run_campaign

    if args.scheduler is not None and args.workers is not None:
        raise UsageError("mpcbook campaign: --workers sizes the local cluster; the --scheduler's cluster has its own")
    try:
        return run_campaign(load_spec(args.spec), args.out, workers=args.workers, scheduler=args.scheduler,
                            progress=not args.quiet)
    except DaskMissing as err:
        raise UsageError(str(err)) from None


def _cmd_assign(args: argparse.Namespace) -> int:
    from .book import CHAPTERS_DIR, find_chapters
    from .course.assign import AssignError, build_student_edition

    chapters = None
    if args.chapters:
        try:
            known = find_chapters(CHAPTERS_DIR)
        except FileNotFoundError:
            raise UsageError(f"mpcbook assign: no chapters at {CHAPTERS_DIR} (it runs in a checkout)") from None
        chapters = [p for p in known if any(p.name == n or p.name.startswith(n) for n in args.chapters)]
        unknown = [n for n in args.chapters if not any(p.name == n or p.name.startswith(n) for p in known)]
        if unknown:
            raise UsageError(f"mpcbook assign: no chapter matches {', '.join(unknown)}")
    try:
        written = build_student_edition(Path(args.out), chapters)
    except AssignError as err:
        raise UsageError(f"mpcbook assign: {err}") from None
    print(f"wrote {len(written)} student notebooks and {Path(args.out) / 'README.md'}")
    return 0


def _cmd_grade(args: argparse.Namespace) -> int:
    from .course.grade import GradeError, grade_submissions

    try:
        run = grade_submissions(args.submissions, Path(args.out), timeout=args.timeout, jobs=args.jobs,
                                gradescope=args.gradescope, chapter=args.chapter, progress=not args.quiet)
    except GradeError as err:
        raise UsageError(f"mpcbook grade: {err}") from None
    graded = sum(r.status == "graded" for r in run.results)
    print(f"{len(run.results)} submissions, {graded} graded in full; wrote {Path(args.out) / 'grades.csv'}")
    if run.interrupted:
        return 130
    return 1 if run.internal_errors else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mpcbook`` console script."""
    from .scenario import ScenarioError
    from .simulate import ResultError

    try:
        args = build_parser().parse_args(argv)
        handler = {"scenarios": _cmd_scenarios, "simulate": _cmd_simulate, "plot": _cmd_plot,
                   "reproduce": _cmd_reproduce, "bench": _cmd_bench, "campaign": _cmd_campaign,
                   "assign": _cmd_assign, "grade": _cmd_grade}[args.command]
        return handler(args)
    except (UsageError, ScenarioError, ResultError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
