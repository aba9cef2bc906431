"""tools/mutation.py, the mutation-testing report: how it counts verdicts and keeps a stopped run.

mutmut itself is not needed here (it is in the ``mutation`` extra only): the verdicts are given
as mutmut's status words, and mutmut's process is replaced where it would run.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("mpcbook_mutation_tool", ROOT / "tools" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


MODULE = "mpcbook/metrics.py"


def _name(function: str, n: int) -> str:
    return f"mpcbook.metrics.x_{function}__mutmut_{n}"


def _diff(name: str) -> str:
    n = int(name.rpartition("_")[2])
    return f"--- a\n+++ b\n@@ -1 +1 @@\n-    x = {n}\n+    x = {n + 1}\n"


VERDICTS = {
    _name("summarize", 1): "killed",
    _name("summarize", 2): "timeout",
    _name("summarize", 3): "segfault",
    _name("summarize", 4): "survived",
    _name("summarize", 5): "no tests",
    _name("summarize", 6): "survived",  # listed as equivalent below
    _name("clearance", 1): "not checked",  # the run was stopped before it
    _name("clearance", 2): "check was interrupted by user",
    _name("clearance", 3): "caught by type check",  # not counted at all
    _name("clearance", 4): "killed",
}
EQUIVALENT = {"module": MODULE, "function": "summarize", "before": "x = 6", "after": "x = 7", "reason": "same"}


def test_a_stopped_runs_untested_mutants_are_neither_killed_nor_surviving(tool):
    report = tool.ModuleReport(module=MODULE, tests=[])
    tool.classify(report, VERDICTS, _diff, [EQUIVALENT])
    assert report.total == 10
    assert report.killed == 4  # killed, timeout, segfault; and clearance's killed one
    assert [m.name for m in report.survived] == [_name("summarize", 4), _name("summarize", 5)]
    assert [(m.before, m.after) for m in report.survived] == [("x = 4", "x = 5"), ("x = 5", "x = 6")]
    assert [m.name for m in report.equivalent] == [_name("summarize", 6)]
    assert report.equivalent[0].reason == "same"
    assert report.untested == [_name("clearance", 1), _name("clearance", 2)]
    assert report.counted == 6 and report.score == pytest.approx(4 / 6, abs=1e-15)
    assert report.killed_by_function == {"summarize": 3, "clearance": 1}
    assert report.total_by_function == {"summarize": 6, "clearance": 4}
    # not every mutant was tested: an equivalent that matched nothing is not known to be stale
    other = dict(EQUIVALENT, function="clearance")
    report = tool.ModuleReport(module=MODULE, tests=[])
    tool.classify(report, VERDICTS, _diff, [EQUIVALENT, other])
    assert report.stale_equivalents == []


def test_a_finished_run_reports_an_equivalent_that_matched_nothing_as_stale(tool):
    finished = {k: ("killed" if v in tool.NOT_TESTED else v) for k, v in VERDICTS.items()}
    other = dict(EQUIVALENT, function="clearance")
    report = tool.ModuleReport(module=MODULE, tests=[])
    tool.classify(report, finished, _diff, [EQUIVALENT, other])
    assert report.untested == [] and report.killed == 6
    assert report.stale_equivalents == ["clearance: x = 6 -> x = 7"]
    # re-testing some mutants only (--survivors) says nothing about the others' equivalents
    report = tool.ModuleReport(module=MODULE, tests=[])
    tool.classify(report, finished, _diff, [EQUIVALENT, other], every_mutant=False)
    assert report.stale_equivalents == []


def test_the_written_report_says_how_many_mutants_a_stopped_run_left(tool, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tool, "BUILD", tmp_path)
    report = tool.ModuleReport(module=MODULE, tests=[], stopped=True)
    tool.classify(report, VERDICTS, _diff, [EQUIVALENT])
    tool.print_report(report)
    out = capsys.readouterr().out
    assert "mutation score: 4/6 killed (66.7 %)" in out
    assert "NOT FINISHED: 2 of the 10 mutants not tested (stopped by Ctrl-C)" in out
    tool.write_reports([report])
    row = json.loads((tmp_path / "report.json").read_text())["modules"][MODULE]
    assert row["untested"] == report.untested and row["stopped"] is True and row["counted"] == 6
    assert f"| {MODULE} | 4/6 (2 of 10 not tested) | 66.7 % | 1 |" in (tmp_path / "report.md").read_text()


class _InterruptedMutmut:
    """A stand-in for mutmut's process: Ctrl-C arrives while the tool waits for it."""

    def __init__(self, *args, **kwargs):
        self.returncode = None
        self.waits = []

    def wait(self, timeout=None):
        self.waits.append(timeout)
        if len(self.waits) == 1:
            raise KeyboardInterrupt
        self.returncode = 1  # mutmut stops on the same Ctrl-C
        return self.returncode

    def kill(self):  # pragma: no cover - only if mutmut did not stop
        raise AssertionError("mutmut stopped by itself; it must not be killed")


def test_ctrl_c_during_mutmut_lets_it_stop_and_says_so(tool, tmp_path, monkeypatch):
    made = []
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: made.append(_InterruptedMutmut()) or made[-1])
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    (tmp_path / "mutmut").write_text("")
    assert tool._run_mutmut(tmp_path, [], 2) == (1, True)
    assert made[0].waits == [None, 60]  # mutmut is given a minute to stop its workers


def test_a_stopped_module_is_written_and_the_next_ones_are_not_started(tool, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tool, "BUILD", tmp_path)
    started = []

    def fake(module, *args, **kwargs):
        started.append(module)
        report = tool.ModuleReport(module=module, tests=[], stopped=True)
        tool.classify(report, VERDICTS, _diff, [])
        return report

    monkeypatch.setattr(tool, "mutate_module", fake)
    assert tool.main([]) == 130
    table, _ = tool.load_table()
    assert started == [next(iter(table))]
    assert json.loads((tmp_path / "report.json").read_text())["modules"][started[0]]["untested"]
    assert "stopped; wrote" in capsys.readouterr().err


def test_resume_needs_an_earlier_run_and_does_not_go_with_survivors(tool, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tool, "BUILD", tmp_path)
    assert tool.main([MODULE, "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {MODULE}: no earlier run in {tmp_path / 'metrics'} to resume; run it without --resume"
    with pytest.raises(SystemExit) as stop:
        tool.main([MODULE, "--resume", "--survivors"])
    assert stop.value.code == 2
    assert "--resume and --survivors do not go together" in capsys.readouterr().err


def test_resume_keeps_mutmuts_folder_and_renews_the_copies(tool, tmp_path):
    work = tmp_path / "metrics"
    (work / "mutants" / "mpcbook").mkdir(parents=True)
    (work / "mutants" / "mpcbook" / "metrics.py.meta").write_text("{}")
    (work / "mpcbook").mkdir()
    (work / "mpcbook" / "gone.py").write_text("")  # a file the package no longer has
    tool._prepare(work, MODULE, ["tests/test_metrics.py"], ["-m", "not slow"], resume=True)
    assert (work / "mutants" / "mpcbook" / "metrics.py.meta").read_text() == "{}"
    assert not (work / "mpcbook" / "gone.py").exists()
    assert (work / "mpcbook" / "metrics.py").read_bytes() == (ROOT / MODULE).read_bytes()
    assert (work / "tests" / "test_metrics.py").is_file()
    assert 'only_mutate = ["mpcbook/metrics.py"]' in (work / "pyproject.toml").read_text()
    # a fresh run starts from nothing
    tool._prepare(work, MODULE, ["tests/test_metrics.py"], ["-m", "not slow"])
    assert not (work / "mutants").exists()


def _scripted(tool, monkeypatch, verdicts):
    """Replace the mutmut run: ``verdicts(names, resume)`` gives each run's verdicts; the ``(names, resume)``
    each run was handed are recorded in the list returned. A run with untested mutants is a stopped one."""
    seen = []

    def fake(module, tests, pytest_args, equivalents, workers, names=None, resume=False):
        seen.append((names, resume))
        report = tool.ModuleReport(module=module, tests=tests, partial=names is not None, resumed=resume,
                                   function_sha=tool.function_shas(ROOT / module))
        tool.classify(report, verdicts(names, resume), _diff, [], every_mutant=names is None)
        report.stopped = bool(report.untested)
        return report

    monkeypatch.setattr(tool, "mutate_module", fake)
    return seen


def test_functions_mutates_only_the_named_functions_of_one_module(tool, tmp_path, monkeypatch, capsys):
    """``--functions a,Class.b`` hands mutmut those functions' mutants only and says so in the score line and
    the report; an unknown function, two modules, or with ``--survivors``: a one-line usage error, exit 2."""
    monkeypatch.setattr(tool, "BUILD", tmp_path)
    seen = _scripted(tool, monkeypatch, lambda names, resume: {_name("summarize", 1): "killed",
                                                               _name("summarize", 2): "survived"})
    assert tool.main([MODULE, "--functions", "summarize, PathMetrics.extend"]) == 0
    assert seen == [(["mpcbook.metrics.x_summarize__mutmut_*", "mpcbook.metrics.xǁPathMetricsǁextend__mutmut_*"],
                     False)]
    out = capsys.readouterr().out
    assert "mutation score: 1/2 killed (50.0 %) [only summarize, PathMetrics.extend];" in out
    row = json.loads((tmp_path / "report.json").read_text())["modules"][MODULE]
    assert row["functions"] == ["summarize", "PathMetrics.extend"] and row["partial"] is True
    assert "(only summarize, PathMetrics.extend)" in (tmp_path / "report.md").read_text()
    # its survivors re-tested: still a run over those functions only
    assert tool.main([MODULE, "--survivors"]) == 0
    assert seen[-1] == ([_name("summarize", 2)], False)
    assert json.loads((tmp_path / "report.json").read_text())["modules"][MODULE]["functions"] == [
        "summarize", "PathMetrics.extend"]
    assert "[only summarize, PathMetrics.extend]" in capsys.readouterr().out
    assert tool.main([MODULE, "--functions", "summarize,no_such"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {MODULE}: --functions: no function no_such (known: ") and "\n" not in err
    for argv in ([MODULE, "mpcbook/model.py", "--functions", "summarize"], [MODULE, "--functions", "x", "--survivors"]):
        with pytest.raises(SystemExit) as stop:
            tool.main(argv)
        assert stop.value.code == 2
        assert "--functions takes one module, without --resume or --survivors" in capsys.readouterr().err
    assert len(seen) == 2


def test_survivors_merge_counts_every_mutant_once(tool, tmp_path, monkeypatch, capsys):
    """``--survivors`` after a stopped run re-tests its survivors and its untested mutants; the merged report
    counts each of the module's mutants once: the kept verdicts, plus the re-tested ones."""
    monkeypatch.setattr(tool, "BUILD", tmp_path)
    runs = iter([{_name("summarize", 1): "killed", _name("summarize", 2): "survived",
                  _name("clearance", 1): "not checked", _name("clearance", 2): "killed"},
                 {_name("summarize", 2): "killed", _name("clearance", 1): "survived"}])
    seen = _scripted(tool, monkeypatch, lambda names, resume: next(runs))
    assert tool.main([MODULE]) == 130  # stopped with one mutant not tested
    assert tool.main([MODULE, "--survivors"]) == 0
    assert sorted(seen[-1][0]) == sorted([_name("summarize", 2), _name("clearance", 1)])
    row = json.loads((tmp_path / "report.json").read_text())["modules"][MODULE]
    assert (row["total"], row["killed"], row["counted"], row["untested"]) == (4, 3, 4, [])
    assert row["total_by_function"] == {"summarize": 2, "clearance": 2}
    assert row["killed_by_function"] == {"summarize": 2, "clearance": 1}
    assert "mutation score: 3/4 killed (75.0 %) [survivors re-tested only]; 0 equivalent excluded; 4 mutants;" in (
        capsys.readouterr().out)


def test_resume_of_a_run_over_some_functions_goes_on_over_those_functions(tool, tmp_path, monkeypatch, capsys):
    """``--resume`` after a stopped ``--functions`` run hands mutmut those functions' mutants again, and the
    report still says which; after a run over the whole module, the whole module."""
    monkeypatch.setattr(tool, "BUILD", tmp_path)
    seen = _scripted(tool, monkeypatch, lambda names, resume: {
        _name("summarize", 1): "killed", _name("summarize", 2): "killed" if resume else "not checked"})
    assert tool.main([MODULE, "--functions", "summarize"]) == 130
    assert tool.main([MODULE, "--resume"]) == 0
    assert seen[-1] == (["mpcbook.metrics.x_summarize__mutmut_*"], True)
    assert "mutation score: 2/2 killed (100.0 %) [only summarize];" in capsys.readouterr().out
    assert json.loads((tmp_path / "report.json").read_text())["modules"][MODULE]["functions"] == ["summarize"]
    assert tool.main([MODULE]) == 130  # a run over the whole module, stopped
    assert tool.main([MODULE, "--resume"]) == 0
    assert seen[-1] == (None, True)
