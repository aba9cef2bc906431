"""Grade a class's notebooks: ``mpcbook grade SUBMISSION... --out DIR``.

Each submission (a notebook, or every ``*.ipynb`` under a folder) is graded by its own
process (:mod:`.runner`: its own kernel, its own time limit), ``--jobs`` at a time (the
machine's cores by default), with a progress line. A broken submission is a result, not a
stop: its row says why it got no points. As each submission finishes the grader writes

* ``DIR/runs/NAME.json``: everything recorded about it (and ``NAME.log``, the runner's output);
* ``DIR/feedback/NAME.md``: its score and every check's message, for the student;
* ``DIR/grades.csv``: all rows so far (:mod:`.feedback`), rewritten whole each time;
* with ``gradescope=True``, ``DIR/gradescope/NAME/results.json`` (and ``DIR/results.json`` when
  there is one submission, where Gradescope's autograder reads it).

``NAME`` is the submission's path relative to the common folder of all submissions,
without ``.ipynb`` (``alice/02_lpv_embedding``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from ..exercises import EXERCISES
from .feedback import feedback_markdown, grades_csv, gradescope_results, write_atomic
from .runner import ExerciseResult, SubmissionResult

__all__ = ["GradeError", "GradeRun", "collect_submissions", "grade_submissions", "HARD_LIMIT_GRACE_S"]

#: Seconds past ``timeout`` after which a runner (and its kernel) is killed.
HARD_LIMIT_GRACE_S = 90.0


class GradeError(Exception):
    """A usage error of the grader (one line: which path or option and what is wrong)."""


@dataclass
class GradeRun:
    """The outcome of one ``mpcbook grade``.

    Attributes
    ----------
    results : list of SubmissionResult
        One per submission, in the order given.
    internal_errors : int
        Submissions the grader itself failed on (no result from its runner).
    interrupted : bool
        Ctrl-C stopped the run; the rows written so far are kept.
    """

    results: list[SubmissionResult] = field(default_factory=list)
    internal_errors: int = 0
    interrupted: bool = False


def collect_submissions(paths: list[Path | str]) -> list[tuple[str, Path]]:
    """``(name, path)`` of every submission: the files given, and the ``*.ipynb`` under the folders given.

    Raises
    ------
    GradeError
        When a path does not exist, or no notebook is found.
    """
    files: list[Path] = []
    for given in map(Path, paths):
        if given.is_dir():
            found = sorted(p for p in given.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts)
            if not found:
                raise GradeError(f"{given}: no .ipynb notebook in this folder")
            files += found
        elif given.exists():
            files.append(given)
        else:
            raise GradeError(f"{given}: no such file or folder")
    if not files:
        raise GradeError("no submissions given")
    unique = list(dict.fromkeys(p.resolve() for p in files))
    root = Path(os.path.commonpath([p.parent for p in unique]))
    named, seen = [], set()
    for path in unique:
        name = path.relative_to(root).with_suffix("").as_posix() if path.suffix == ".ipynb" else \
            path.relative_to(root).as_posix()
        base, k = name, 2
        while name in seen:
            name, k = f"{base}-{k}", k + 1
        seen.add(name)
        named.append((name, path))
    return named


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


class _Runners:
    """The runner processes alive now, so that a Ctrl-C or a hard limit can end them (and their kernels)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.alive: dict[int, Path] = {}
        self.stopping = False

    def run(self, command: list[str], log: Path, pidfile: Path, limit: float) -> bool:
        """Run one runner; ``False`` when it had to be killed at ``limit`` seconds."""
        with open(log, "w", encoding="utf-8") as out:
            with self.lock:
                if self.stopping:
                    return False
                proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
                self.alive[proc.pid] = pidfile
            try:
                proc.wait(timeout=limit)
                return True
            except subprocess.TimeoutExpired:
                self.kill(proc.pid)
                proc.wait()
                return False
            finally:
                with self.lock:
                    self.alive.pop(proc.pid, None)

    def kill(self, pid: int) -> None:
        pidfile = self.alive.get(pid)
        _kill_group(pid)
        if pidfile is not None and pidfile.exists():  # the kernel runs in a session of its own
            try:
                _kill_group(int(pidfile.read_text(encoding="utf-8").strip()))
            except ValueError:
                pass

    def stop_all(self) -> None:
        with self.lock:
            self.stopping = True
            pids = list(self.alive)
        for pid in pids:
            self.kill(pid)


def _safe(name: str) -> str:
    return name.replace("/", "__")


def _complete(result: SubmissionResult, chapter: str | None) -> SubmissionResult:
    """Give an ungradable submission of a known chapter its exercises, at 0 points, so that its row is full."""
    if result.exercises or chapter is None:
        return result
    result.chapter = result.chapter or chapter
    for number, exercise in EXERCISES.items():
        if exercise.chapter == result.chapter:
            result.exercises[number] = ExerciseResult("not graded", 0.0, exercise.points,
                                                      f"Not graded: {result.status}.")
    return result


def grade_submissions(paths: list[Path | str], out: Path | str, timeout: float = 600.0, jobs: int | None = None,
                      gradescope: bool = False, chapter: str | None = None, progress: bool = True) -> GradeRun:
    """Grade every submission in ``paths`` into ``out`` (see the module notes).

    Parameters
    ----------
    paths : list of path-like
        Notebooks, or folders searched for ``*.ipynb``.
    out : path-like
        Output folder (created).
    timeout : float
        Wall-time limit per notebook, s.
    jobs : int, optional
        Notebooks graded at once; ``os.cpu_count()`` when ``None``.
    gradescope : bool
        Also write Gradescope's ``results.json`` files.
    chapter : str, optional
        ``"chNN"``: grade every submission as this chapter.
    progress : bool
        Show a progress line on stderr.

    Raises
    ------
    GradeError
        For a usage error (nothing is graded then).
    """
    from ..simulate import _Progress

    if not timeout > 0:
        raise GradeError(f"--timeout must be a positive number of seconds, got {timeout}")
    if jobs is not None and jobs < 1:
        raise GradeError(f"--jobs must be a positive integer, got {jobs}")
    chapters = {e.chapter for e in EXERCISES.values()}
    if chapter is not None:
        chapter = f"ch{int(chapter.removeprefix('ch')):02d}" if chapter.removeprefix("ch").isdigit() else chapter
        if chapter not in chapters:
            raise GradeError(f"--chapter {chapter}: no such chapter (choose one of {', '.join(sorted(chapters))})")
    submissions = collect_submissions(paths)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise GradeError(f"{out}: exists and is not a folder")
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    runners = _Runners()
    done: dict[str, SubmissionResult] = {}
    run = GradeRun()
    bar = _Progress(len(submissions), "grading", progress)

    def grade_one(name: str, path: Path) -> SubmissionResult:
        stem = runs / _safe(name)
        result_file, pidfile = stem.with_suffix(".json"), stem.with_suffix(".pid")
        result_file.unlink(missing_ok=True)
        command = [sys.executable, "-m", "mpcbook.course.runner", str(path), "--out", str(result_file), "--name",
                   name, "--timeout", str(timeout), "--pidfile", str(pidfile)]
        if chapter:
            command += ["--chapter", chapter]
        finished = runners.run(command, stem.with_suffix(".log"), pidfile, timeout + HARD_LIMIT_GRACE_S)
        pidfile.unlink(missing_ok=True)
        if result_file.exists():
            return SubmissionResult.from_dict(json.loads(result_file.read_text(encoding="utf-8")))
        if runners.stopping:
            return SubmissionResult(name, str(path), status="not graded: the grader was interrupted")
        why = (f"not graded: it ran past its limit of {timeout:g} s by more than {HARD_LIMIT_GRACE_S:g} s and was "
               "stopped" if not finished else f"grader error: no result (see runs/{_safe(name)}.log)")
        return SubmissionResult(name, str(path), status=why)

    def rows() -> list[SubmissionResult]:
        majority = {r.chapter for r in done.values() if r.chapter}
        assumed = chapter or (majority.pop() if len(majority) == 1 else None)
        return [_complete(done[name], assumed) for name, _ in submissions if name in done]

    def write(results: list[SubmissionResult]) -> None:
        write_atomic(out / "grades.csv", grades_csv(rows()))
        for r in results:
            write_atomic(out / "feedback" / f"{r.submission}.md", feedback_markdown(r))
            if gradescope:
                write_atomic(out / "gradescope" / r.submission / "results.json", gradescope_results(r))

    workers = jobs or os.cpu_count() or 1
    pool = ThreadPoolExecutor(max_workers=workers)
    futures = {pool.submit(grade_one, name, path): name for name, path in submissions}
    try:
        for k, future in enumerate(as_completed(futures)):
            result = future.result()
            if result.status.startswith("grader error"):
                run.internal_errors += 1
            done[result.submission] = result
            write([result])  # the row and the feedback are on disk as soon as the submission is graded
            bar.update(k, f"{result.submission[-12:]} {result.total:g}/{result.max_total:g}")
    except KeyboardInterrupt:
        run.interrupted = True
        runners.stop_all()
        for name, path in submissions:
            if name not in done:
                done[name] = SubmissionResult(name, str(path), status="not graded: the grader was interrupted")
    finally:
        pool.shutdown(wait=not run.interrupted, cancel_futures=True)
        bar.close()
    run.results = rows()
    write(run.results)  # every row again: a chapter learnt from later submissions completes earlier broken ones
    if gradescope and len(run.results) == 1:
        write_atomic(out / "results.json", gradescope_results(run.results[0]))
    return run
