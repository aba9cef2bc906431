"""The ``mpcbook`` command line (CONTRACT.md): argument parsing and error messages only.

Exit codes: 0 when a run completed (infeasible steps and collisions are results, in
``result.json``), 2 for a usage error or an invalid scenario (one line on stderr, no
traceback), 1 for an internal error, 130 when interrupted (the partial result is
written first).
"""

from __future__ import annotations

import argparse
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
    """The argument parser of CONTRACT.md's command line."""
    parser = _Parser(prog="mpcbook", description="NMPC and LPVMPC for obstacle avoidance "
                     "(Nezami et al.): simulate, reproduce the paper, benchmark.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    rep = sub.add_parser("reproduce", help="both paper scenarios with both controllers, figures, report.md")
    rep.add_argument("--out", default="results/reproduce", help="output folder (default results/reproduce)")
    rep.add_argument("--quick", action="store_true", help="shortened run (for tests)")

    sim = sub.add_parser("simulate", help="run one scenario with one controller, write result.json")
    sim.add_argument("scenario", help="TOML file or built-in name (see `mpcbook scenarios`)")
    sim.add_argument("--controller", required=True, choices=["lpvmpc", "nmpc"])
    sim.add_argument("--solver", choices=["osqp", "clarabel"], default=None,
                     help="QP solver of the LPVMPC (default osqp); the NMPC always uses IPOPT")
    sim.add_argument("--steps", type=_positive_int, default=None, help="number of samples")
    sim.add_argument("--out", default=None, help="output folder (default results/<scenario>-<controller>)")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")

    ben = sub.add_parser("bench", help="per-step solve times of every controller path, same-run ratios")
    ben.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ben.add_argument("--repeat", type=_positive_int, default=3, help="repetitions of each run (default 3)")
    ben.add_argument("--quick", action="store_true", help="a few steps per path (for tests)")

    sub.add_parser("scenarios", help="list the built-in scenarios")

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


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenario import builtin_scenarios

    for name, description in builtin_scenarios().items():
        print(f"{name:<16} {description}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .advice import discretization_warning, lpvmpc_speed_warning
    from .controllers import make_controller
    from .scenario import load_scenario
    from .simulate import run_closed_loop

    scenario = load_scenario(args.scenario)
    if args.steps is not None:
        scenario = scenario.with_steps(args.steps)
    if args.controller == "nmpc" and args.solver is not None:
        raise UsageError("mpcbook simulate: --solver applies to the lpvmpc only (the nmpc always uses IPOPT)")
    out_dir = Path(args.out) if args.out else Path("results") / f"{scenario.name}-{args.controller}"
    warnings = [discretization_warning(scenario)]
    if args.controller == "lpvmpc":
        warnings.append(lpvmpc_speed_warning(scenario))
    for warning in filter(None, warnings):
        print(f"warning: {warning}", file=sys.stderr)
    if scenario.note:
        print(f"note: {scenario.source}: {scenario.note}", file=sys.stderr)
    problem = scenario.control_problem()
    controller = make_controller(args.controller, problem, solver=args.solver)
    path = out_dir / "result.json"
    result = run_closed_loop(problem, controller, scenario.initial_state, scenario.steps,
                             scenario=scenario.name, progress=not args.quiet, checkpoint=path)
    result.to_json(path)
    _print_summary(result, path)
    return 130 if result.interrupted else 0


def _print_summary(result, path: Path) -> None:
    s = result.summary
    t = s["solve_time_s"]
    clearance = "n/a (no obstacle)" if s["min_clearance_m"] is None else f"{s['min_clearance_m']:.3f} m"
    lines = [
        f"{result.scenario} / {result.controller} ({result.solver}): {s['steps']} steps,"
        f" {s['failures']} failed, collision: {'YES' if s['collision'] else 'no'}",
        f"  min clearance {clearance}, max road violation {s['max_road_violation_m']:.4f} m,"
        f" RMS position error {s['rms_position_error_m']:.3f} m",
        f"  step time median {1e3 * t['median']:.2f} ms, mean {1e3 * t['mean']:.2f} ms,"
        f" max {1e3 * t['max']:.2f} ms",
    ]
    if result.interrupted:
        lines.append("  interrupted: the completed steps are saved")
    if result.terminated:
        lines.append(f"  terminated early: {result.terminated}")
    lines.append(f"  wrote {path}")
    print("\n".join(lines))


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .quick import is_quick
    from .report import reproduce

    return reproduce(Path(args.out), quick=args.quick or is_quick())


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench
    from .quick import is_quick

    return run_bench(json_path=Path(args.json) if args.json else None, repeat=args.repeat,
                     quick=args.quick or is_quick())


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

    try:
        args = build_parser().parse_args(argv)
        handler = {"scenarios": _cmd_scenarios, "simulate": _cmd_simulate, "reproduce": _cmd_reproduce,
                   "bench": _cmd_bench, "assign": _cmd_assign, "grade": _cmd_grade}[args.command]
        return handler(args)
    except (UsageError, ScenarioError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
