"""Mutation testing of mpcbook's core modules with mutmut 3 (docs/mutation.md).

Usage (from the repository root, with the ``mutation`` extra installed; ``make mutation`` does both)::

    python tools/mutation.py                        # every module of tools/mutation.toml, one by one
    python tools/mutation.py mpcbook/metrics.py     # one module
    python tools/mutation.py mpcbook/metrics.py --survivors   # re-test only the last run's survivors
    python tools/mutation.py mpcbook/metrics.py --resume      # go on with a stopped run
    python tools/mutation.py mpcbook/metrics.py --functions summarize,dense_path   # some functions only

Each module is mutated on its own, in a scratch copy of the package and the tests under
``build/mutation/<module>/`` (mutmut's ``mutants/`` folder lives there), with the test files the
table ``tools/mutation.toml`` lists for it. Afterwards it prints ``mutation score: K/M killed`` and
the surviving mutants (function, the line before and after the change), and writes the figures of
every module run so far to ``build/mutation/report.json`` and ``build/mutation/report.md``.

Equivalent mutants (changes no test can detect) are listed, each with a one-line reason, in
``tools/mutation-equivalents.toml``; they are matched by module, function and the changed
lines (not by mutmut's mutant number, which moves when the code changes) and excluded from
``M``. A timeout counts as killed (the tests did not pass); a mutant no selected test reaches
counts as a survivor. A run stopped by Ctrl-C still writes its figures: the mutants it had not
tested yet are reported as *not tested* (neither killed nor surviving), and ``--resume`` tests
them, keeping mutmut's verdicts of the rest (mutmut itself forgets the verdicts that a changed
function or a changed test file may have changed).
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from fnmatch import fnmatch
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "tools" / "mutation.toml"
EQUIVALENTS = ROOT / "tools" / "mutation-equivalents.toml"
BUILD = ROOT / "build" / "mutation"

#: mutmut's verdicts, grouped: detected, not detected, not run yet (a stopped run; not counted).
#: Anything else (a pragma, a type checker) is not counted either.
KILLED = ("killed", "timeout", "segfault")
SURVIVED = ("survived", "no tests", "suspicious")
NOT_TESTED = ("not checked", "check was interrupted by user")


class UsageError(Exception):
    """A wrong module name or a broken table: one line, exit code 2."""


@dataclass
class Mutant:
    """One mutant that was not killed: where it is and what it changes."""

    name: str
    function: str
    status: str
    before: str
    after: str
    reason: str | None = None  # set for a listed equivalent


@dataclass
class ModuleReport:
    """The figures of one module's run."""

    module: str
    tests: list[str]
    total: int = 0
    killed: int = 0
    survived: list[Mutant] = field(default_factory=list)
    equivalent: list[Mutant] = field(default_factory=list)
    stale_equivalents: list[str] = field(default_factory=list)
    seconds: float = 0.0
    load_before: tuple[float, float, float] = (0.0, 0.0, 0.0)
    load_after: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mutmut_exit_code: int = 0
    partial: bool = False  # only the last run's survivors were run again (--survivors), or some functions
    functions: list[str] = field(default_factory=list)  # the functions mutated (--functions); empty: all
    untested: list[str] = field(default_factory=list)  # mutants a stopped run had not tested yet
    stopped: bool = False  # the run was stopped (Ctrl-C) before mutmut had tested every mutant
    resumed: bool = False  # went on from a stopped run's verdicts (--resume); `seconds` is this part
    source_sha256: str = ""
    function_sha: dict[str, str] = field(default_factory=dict)  # per function, to re-run what changed
    killed_by_function: dict[str, int] = field(default_factory=dict)
    total_by_function: dict[str, int] = field(default_factory=dict)

    @property
    def counted(self) -> int:
        return self.killed + len(self.survived)

    @property
    def score(self) -> float:
        return self.killed / self.counted if self.counted else 1.0


def load_table(path: Path = TABLE) -> tuple[dict[str, list[str]], list[str]]:
    """``({module: [test files]}, pytest_args)`` from ``tools/mutation.toml``."""
    doc = tomllib.loads(path.read_text())
    modules = doc.get("modules", {})
    if not modules:
        raise UsageError(f"{path}: [modules]: no module listed")
    for module, tests in modules.items():
        if not (ROOT / module).is_file():
            raise UsageError(f"{path}: modules.{module!r}: no such file")
        for test in tests:
            if not (ROOT / test).is_file():
                raise UsageError(f"{path}: modules.{module!r}: no such test file {test!r}")
    return modules, list(doc.get("settings", {}).get("pytest_args", []))


def load_equivalents(path: Path = EQUIVALENTS) -> list[dict]:
    """The listed equivalent mutants: ``module``, ``function``, ``before``, ``after``, ``reason``."""
    if not path.exists():
        return []
    entries = tomllib.loads(path.read_text()).get("equivalent", [])
    for i, entry in enumerate(entries):
        missing = {"module", "function", "before", "after", "reason"} - set(entry)
        if missing:
            raise UsageError(f"{path}: equivalent[{i}]: missing {', '.join(sorted(missing))}")
    return entries


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def function_shas(path: Path) -> dict[str, str]:
    """A hash of every function and method of a module (``f`` or ``Class.method``), of its code."""
    tree = ast.parse(path.read_text())
    out = {}
    for node in tree.body:
        members = [(node.name, node)] if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) else []
        if isinstance(node, ast.ClassDef):
            members = [(f"{node.name}.{m.name}", m) for m in node.body
                       if isinstance(m, ast.FunctionDef | ast.AsyncFunctionDef)]
        for name, fn in members:
            out[name] = hashlib.sha256(ast.dump(fn).encode()).hexdigest()
    return out


def _mangled(module: str, function: str) -> str:
    """mutmut's name of a function's mutants, as a glob: ``mpcbook.model.x_dynamics__mutmut_*``."""
    dotted = module.removesuffix(".py").replace("/", ".")
    cls, _, name = function.rpartition(".")
    return f"{dotted}.{f'xǁ{cls}ǁ{name}' if cls else f'x_{name}'}__mutmut_*"


def _slug(module: str) -> str:
    return module.removeprefix("mpcbook/").removesuffix(".py").replace("/", "_")


def _function_name(mutant: str) -> str:
    """``mpcbook.controllers.nmpc.xǁNMPCǁstep__mutmut_3`` -> ``NMPC.step``."""
    mangled = mutant.partition("__mutmut_")[0].rpartition(".")[2]
    if "ǁ" in mangled:
        _, cls, func = mangled.split("ǁ")
        return f"{cls}.{func}"
    return mangled.removeprefix("x_")


def _changed_lines(diff: str) -> tuple[str, str]:
    """The removed and the added lines of a unified diff, stripped, one per line."""
    lines = diff.splitlines()
    before = [line[1:].strip() for line in lines if line.startswith("-") and not line.startswith("---")]
    after = [line[1:].strip() for line in lines if line.startswith("+") and not line.startswith("+++")]
    return "\n".join(before), "\n".join(after)


def _prepare(work: Path, module: str, tests: list[str], pytest_args: list[str], resume: bool = False) -> None:
    """A scratch copy of the package, the tests and the README, with mutmut's settings for this module.

    With ``resume`` mutmut's folder ``mutants/`` (its mutants and verdicts) is kept and only the
    copies are renewed, so mutmut sees what changed since the stopped run.
    """
    if resume:
        for name in ("mpcbook", "tests", "README.md", "pyproject.toml"):
            target = work / name
            shutil.rmtree(target) if target.is_dir() else target.unlink(missing_ok=True)
    else:
        if work.exists():
            shutil.rmtree(work)
        work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    shutil.copytree(ROOT / "mpcbook", work / "mpcbook", ignore=ignore)
    shutil.copytree(ROOT / "tests", work / "tests", ignore=ignore)
    shutil.copy2(ROOT / "README.md", work / "README.md")  # its API example is run by a test
    settings = {
        "source_paths": ["mpcbook"],
        "only_mutate": [module],
        "pytest_add_cli_args_test_selection": tests,
        "pytest_add_cli_args": pytest_args,
        # the workers fork from a server that only collected the tests: no cache filled by
        # another test's run (CasADi functions, lru_cache) leaks into a mutant's run
        "process_isolation": "forkserver",
        "use_git_change_detection": False,
        "also_copy": ["README.md"],  # into mutmut's own copy (mutants/), where the tests run
    }
    lines = ["", "[tool.mutmut]"] + [f"{key} = {json.dumps(value)}" for key, value in settings.items()]
    (work / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text() + "\n".join(lines) + "\n")


def _run_mutmut(work: Path, names: list[str], workers: int) -> tuple[int, bool]:
    """Run mutmut in ``work``: ``(its exit code, whether Ctrl-C stopped it)``.

    mutmut writes each mutant's verdict as it comes, so a stopped run keeps what it tested. Ctrl-C
    reaches mutmut too (same process group); it is given a minute to stop its workers.
    """
    mutmut = Path(sys.executable).with_name("mutmut")
    if not mutmut.exists():
        raise UsageError("mutmut is not installed: `make mutation` installs it (the `mutation` extra)")
    # MPCBOOK_COMPILE=0: the compiled kernels run in CasADi's virtual machine (the same numbers, a slow test
    # checks it). A mutant of Algorithm 1's numbers changes the kernels, so with a C compiler every such mutant
    # would build its own libraries before a test could fail (measured: 6.2 s of gcc for paper-obstacle's fused
    # DAQP kernel, 1.4 s for the sparse backend's; each test scenario and setting is one more build).
    env = dict(os.environ, MPLBACKEND="Agg", MPCBOOK_QUICK="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MPCBOOK_COMPILE="0")
    cmd = [str(mutmut), "run", "--max-children", str(workers), *names]
    process = subprocess.Popen(cmd, cwd=work, env=env)
    try:
        return process.wait(), False
    except KeyboardInterrupt:
        try:
            process.wait(timeout=60)
        except (subprocess.TimeoutExpired, KeyboardInterrupt):
            process.kill()
            process.wait()
        return process.returncode, True


def _verdicts(work: Path, module: str) -> dict[str, str]:
    """mutmut's verdict of every mutant of ``module``: ``{mutant name: status}``."""
    from mutmut.stats import status_by_exit_code

    meta = json.loads((work / "mutants" / f"{module}.meta").read_text())
    return {name: status_by_exit_code[code] for name, code in meta["exit_code_by_key"].items()}


def _diff(work: Path, module: str, name: str) -> str:
    from mutmut.configuration import reset_config
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    here = Path.cwd()
    os.chdir(work)
    try:
        reset_config()
        return get_diff_for_mutant(name, path=module)
    finally:
        os.chdir(here)


def _match(mutant: Mutant, module: str, equivalents: list[dict]) -> dict | None:
    for entry in equivalents:
        if (entry["module"], entry["function"]) == (module, mutant.function) and (
                entry["before"].strip(), entry["after"].strip()) == (mutant.before, mutant.after):
            return entry
    return None


def mutate_module(module: str, tests: list[str], pytest_args: list[str], equivalents: list[dict],
                  workers: int, names: list[str] | None = None, resume: bool = False) -> ModuleReport:
    """Mutate one module, run its tests against every mutant (or ``names``), classify the rest.

    With ``resume`` the module's last run (``build/mutation/<module>/``) goes on where it stopped.
    """
    work = BUILD / _slug(module)
    if resume and not (work / "mutants" / f"{module}.meta").is_file():
        raise UsageError(f"{module}: no earlier run in {work} to resume; run it without --resume")
    report = ModuleReport(module=module, tests=tests, partial=names is not None, resumed=resume,
                          load_before=os.getloadavg(), source_sha256=_sha256(ROOT / module))
    # the hashes of the code that is mutated, taken now: the tree may change during a long run
    report.function_sha = function_shas(ROOT / module)
    t0 = time.perf_counter()
    _prepare(work, module, tests, pytest_args, resume=resume)
    report.mutmut_exit_code, report.stopped = _run_mutmut(work, names or [], workers)
    report.seconds = time.perf_counter() - t0
    report.load_after = os.getloadavg()
    verdicts = _verdicts(work, module)
    if names is not None:
        verdicts = {n: s for n, s in verdicts.items() if n in names or any(fnmatch(n, g) for g in names)}
    classify(report, verdicts, lambda name: _diff(work, module, name), equivalents, every_mutant=names is None)
    return report


def classify(report: ModuleReport, verdicts: dict[str, str], diff: Callable[[str], str], equivalents: list[dict],
             every_mutant: bool = True) -> None:
    """Count mutmut's ``verdicts`` (``{mutant name: status}``) into ``report``.

    Killed (a timeout and a crash count as killed), surviving, equivalent (a survivor listed in
    ``equivalents``), not tested (a stopped run) or not counted (a pragma, a type checker).
    ``diff(name)`` is the mutant's unified diff; with ``every_mutant`` a listed equivalent of the
    module that matched no survivor is reported as stale.
    """
    module = report.module
    report.total = len(verdicts)
    matched: set[int] = set()
    for name, status in sorted(verdicts.items(), key=lambda item: _sort_key(item[0])):
        function = _function_name(name)
        report.total_by_function[function] = report.total_by_function.get(function, 0) + 1
        if status in KILLED:
            report.killed += 1
            report.killed_by_function[function] = report.killed_by_function.get(function, 0) + 1
            continue
        if status in NOT_TESTED:
            report.untested.append(name)
            continue
        if status not in SURVIVED:  # skipped by a pragma or a type checker: not counted
            continue
        before, after = _changed_lines(diff(name))
        mutant = Mutant(name=name, function=function, status=status, before=before, after=after)
        entry = _match(mutant, module, equivalents)
        if entry is not None:
            mutant.reason = entry["reason"]
            matched.add(id(entry))
            report.equivalent.append(mutant)
        else:
            report.survived.append(mutant)
    # a stopped run has not seen every mutant, so an unmatched entry is not known to be stale
    if every_mutant and not report.untested:
        report.stale_equivalents = [f"{e['function']}: {e['before']} -> {e['after']}" for e in equivalents
                                    if e["module"] == module and id(e) not in matched]


def _sort_key(name: str) -> tuple[str, int]:
    head, _, number = name.rpartition("__mutmut_")
    return head, int(number) if number.isdigit() else 0


def print_report(report: ModuleReport) -> None:
    """The module's score, its survivors and its equivalents, on stdout."""
    print()
    print(f"== {report.module} (tests: {', '.join(report.tests)})")
    print(f"mutation score: {report.killed}/{report.counted} killed ({100 * report.score:.1f} %)"
          f"{_scope(report)}; {len(report.equivalent)} equivalent"
          f" excluded; {report.total} mutants; {report.seconds:.0f} s{' (resumed)' if report.resumed else ''}"
          f" (load {report.load_before[0]:.1f} -> {report.load_after[0]:.1f} on {os.cpu_count()} cores)")
    if report.untested:
        print(f"  NOT FINISHED: {len(report.untested)} of the {report.total} mutants not tested"
              f"{' (stopped by Ctrl-C)' if report.stopped else ''}; the score is over the tested ones;"
              f" `--resume` goes on")
    for title, mutants in (("survivors", report.survived), ("equivalent (not counted)", report.equivalent)):
        if mutants:
            print(f"{title}:")
        for m in mutants:
            print(f"  {m.name.rpartition('.')[2]} [{m.status}] {m.function}")
            print(f"      - {m.before.replace(chr(10), ' / ')}")
            print(f"      + {m.after.replace(chr(10), ' / ')}")
            if m.reason:
                print(f"      equivalent: {m.reason}")
    for stale in report.stale_equivalents:
        print(f"  note: listed equivalent no longer found (killed or code changed): {stale}")
    if report.mutmut_exit_code:
        print(f"  mutmut exited with code {report.mutmut_exit_code}: the figures above may be incomplete")


def _scope(report: ModuleReport) -> str:
    """What a partial run covered, for the score line."""
    if report.functions:
        return f" [only {', '.join(report.functions)}]"
    return " [survivors re-tested only]" if report.partial else ""


def write_reports(reports: list[ModuleReport]) -> None:
    """Merge this run's modules into ``build/mutation/report.json`` and rewrite ``report.md``."""
    BUILD.mkdir(parents=True, exist_ok=True)
    path = BUILD / "report.json"
    doc = json.loads(path.read_text()) if path.exists() else {"modules": {}}
    doc["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}
    for r in reports:
        row = asdict(r)
        row.update(score=r.score, counted=r.counted)
        doc["modules"][r.module] = row
    path.write_text(json.dumps(doc, indent=1))
    lines = ["# Mutation scores (tools/mutation.py)", "",
             "| module | killed / counted | score | equivalent | survivors | time | load (1 min) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for module, r in sorted(doc["modules"].items()):
        survivors = ", ".join(f"{m['function']}" for m in r["survived"]) or "none"
        unfinished = f" ({len(r['untested'])} of {r['total']} not tested)" if r.get("untested") else ""
        if r.get("functions"):
            unfinished += f" (only {', '.join(r['functions'])})"
        lines.append(f"| {module} | {r['killed']}/{r['counted']}{unfinished} | {100 * r['score']:.1f} %"
                     f" | {len(r['equivalent'])}"
                     f" | {survivors} | {r['seconds']:.0f} s | {r['load_before'][0]:.1f}-{r['load_after'][0]:.1f} |")
    (BUILD / "report.md").write_text("\n".join(lines) + "\n")


def _last_run(module: str) -> dict:
    """The module's row of ``build/mutation/report.json`` (empty before its first run)."""
    path = BUILD / "report.json"
    return json.loads(path.read_text())["modules"].get(module, {}) if path.exists() else {}


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse the arguments, run the modules one by one, print and write the report."""
    parser = argparse.ArgumentParser(description="mutation testing of mpcbook's core modules (mutmut 3)")
    parser.add_argument("modules", nargs="*", help="module paths as in tools/mutation.toml (default: all)")
    parser.add_argument("--survivors", action="store_true",
                        help="re-test only the survivors of the module's last run (after adding tests)")
    parser.add_argument("--resume", action="store_true",
                        help="go on with the module's stopped run, keeping mutmut's verdicts (not with --survivors)")
    parser.add_argument("--functions", metavar="NAMES",
                        help="mutate only these functions of one module, comma-separated (`f` or `Class.method`)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="mutants tested at once")
    args = parser.parse_args(argv)
    if args.resume and args.survivors:
        parser.error("--resume and --survivors do not go together")
    if args.functions is not None and (args.resume or args.survivors or len(args.modules) != 1):
        parser.error("--functions takes one module, without --resume or --survivors")
    try:
        table, pytest_args = load_table()
        equivalents = load_equivalents()
        unknown = [m for m in args.modules if m not in table]
        if unknown:
            raise UsageError(f"{TABLE}: modules: {', '.join(unknown)} not listed (known: {', '.join(table)})")
        reports = []
        for module in args.modules or list(table):
            names, functions = None, []
            if args.functions is not None:
                functions = [f.strip() for f in args.functions.split(",") if f.strip()]
                known = function_shas(ROOT / module)
                missing = [f for f in functions if f not in known]
                if missing or not functions:
                    raise UsageError(f"{module}: --functions: no function {', '.join(missing) or '(none given)'}"
                                     f" (known: {', '.join(known)})")
                names = [_mangled(module, f) for f in functions]
            previous = _last_run(module) if args.resume or args.survivors else {}
            if args.resume:  # a stopped run over some functions goes on over those functions only
                functions = previous.get("functions", [])
                names = [_mangled(module, f) for f in functions] or None
            if args.survivors:  # the survivors of a run over some functions: still those functions only
                if not previous.get("function_sha"):
                    raise UsageError(f"{module}: no previous run with function hashes; run it without --survivors")
                functions = previous.get("functions", [])
                now = function_shas(ROOT / module)
                changed = {f for f in set(now) | set(previous["function_sha"])
                           if now.get(f) != previous["function_sha"].get(f)}
                # the previous survivors of unchanged functions, and every mutant of a changed one
                names = [m["name"] for m in previous["survived"] if m["function"] not in changed]
                names += [n for n in previous.get("untested", []) if _function_name(n) not in changed]
                names += [_mangled(module, f) for f in sorted(changed) if f in now]
                if not names:
                    print(f"{module}: nothing to re-test (no survivors, no changed function)")
                    continue
            report = mutate_module(module, table[module], pytest_args, equivalents, args.workers, names,
                                   resume=args.resume)
            report.functions = functions
            if args.survivors:  # tests were only added: a mutant killed before in unchanged code stays killed
                kept = {f: n for f, n in previous["killed_by_function"].items() if f not in changed}
                report.killed += sum(kept.values())
                report.equivalent += [Mutant(**m) for m in previous["equivalent"] if m["function"] not in changed]
                for f, n in kept.items():
                    report.killed_by_function[f] = report.killed_by_function.get(f, 0) + n
                for f, n in previous["total_by_function"].items():
                    if f not in changed:
                        report.total_by_function[f] = n
                # every mutant once: an unchanged function's count is its last run's, whatever was re-tested
                report.total = sum(report.total_by_function.values())
            print_report(report)
            write_reports([report])
            reports.append(report)
            if report.stopped:  # Ctrl-C: what was tested is written; the next modules are not started
                print(f"stopped; wrote {BUILD / 'report.md'} and report.json", file=sys.stderr)
                return 130
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if len(reports) > 1:
        print("\nmodule                               killed/counted   score  equivalent  time")
        for r in reports:
            print(f"{r.module:<36} {r.killed:>6}/{r.counted:<7} {100 * r.score:6.1f} % {len(r.equivalent):>6}"
                  f"  {r.seconds:6.0f} s")
        print(f"wrote {BUILD / 'report.md'} and report.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
