"""What the grader writes from the results: ``grades.csv``, a feedback file per submission, Gradescope's JSON.

``grades.csv`` has one row per submission: ``submission``, ``total``, one column per
exercise with its points (empty when the exercise is not part of that submission's
chapter), then ``max`` (the points available) and ``status`` (``graded``, or why the
notebook could not be graded). Gradescope's format is the one of its autograder
specification (``score``, ``tests`` with ``name``, ``score``, ``max_score``, ``status``,
``output``).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable
from pathlib import Path

from ..exercises import EXERCISES
from .runner import SubmissionResult

__all__ = ["exercise_columns", "grades_csv", "feedback_markdown", "gradescope_results", "write_atomic"]


def write_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file, so a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


def _number_key(number: str) -> tuple[int, ...]:
    return tuple(int(part) for part in number.split("."))


def exercise_columns(results: Iterable[SubmissionResult]) -> list[str]:
    """The exercises of every chapter among ``results``, in order (all exercises if none is known)."""
    chapters = {r.chapter for r in results if r.chapter}
    numbers = [n for n, e in EXERCISES.items() if e.chapter in chapters] or list(EXERCISES)
    return sorted(numbers, key=_number_key)


def _points(value: float) -> str:
    return f"{value:g}"


def grades_csv(results: list[SubmissionResult]) -> str:
    """The text of ``grades.csv`` for ``results`` (in the given order)."""
    columns = exercise_columns(results)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["submission", "total", *columns, "max", "status"])
    for r in results:
        cells = [_points(r.exercises[n].points) if n in r.exercises else "" for n in columns]
        writer.writerow([r.submission, _points(r.total), *cells, _points(r.max_total), r.status])
    return buffer.getvalue()


def feedback_markdown(r: SubmissionResult) -> str:
    """One submission's feedback: the score, each exercise's result and message, the notes on its cells."""
    lines = [f"# Feedback: {r.submission}", ""]
    if r.status != "graded":
        lines += [f"**Not graded: {r.status}.** Every exercise gets 0 points.", ""]
    chapter = f"chapter {int(r.chapter[2:])}" if r.chapter else "no chapter recognised"
    lines += [f"{chapter}: **{_points(r.total)} of {_points(r.max_total)} points** "
              f"(graded in {r.seconds:.0f} s).", ""]
    if r.exercises:
        lines += ["| exercise | points | result |", "| --- | --- | --- |"]
        for number in sorted(r.exercises, key=_number_key):
            e, title = r.exercises[number], EXERCISES[number].title
            lines.append(f"| {number} ({title}) | {_points(e.points)} / {_points(e.max_points)} | {e.status} |")
        lines.append("")
        for number in sorted(r.exercises, key=_number_key):
            e = r.exercises[number]
            lines += [f"## Exercise {number} ({EXERCISES[number].title}): {e.status}", "", e.message, ""]
    if r.notes:
        lines += ["## Notes on the notebook", ""] + [f"- {note}" for note in r.notes] + [""]
    if r.flags:
        lines += ["## For the instructor", "", "The grader saw code that deserves a look (no points were taken):",
                  ""] + [f"- {flag}" for flag in r.flags] + [""]
    return "\n".join(lines).rstrip("\n") + "\n"


def gradescope_results(r: SubmissionResult) -> str:
    """Gradescope's ``results.json`` for one submission."""
    tests = [{"name": f"Exercise {n} ({EXERCISES[n].title})", "number": n, "score": e.points,
              "max_score": e.max_points, "status": "passed" if e.status == "passed" else "failed",
              "output": e.message, "visibility": "visible"}
             for n, e in sorted(r.exercises.items(), key=lambda item: _number_key(item[0]))]
    summary = "graded" if r.status == "graded" else f"not graded: {r.status}"
    output = "\n".join([f"{summary}; {_points(r.total)} of {_points(r.max_total)} points.", *r.notes])
    return json.dumps({"score": r.total, "execution_time": round(r.seconds), "output": output,
                       "stdout_visibility": "hidden", "tests": tests}, indent=1) + "\n"
