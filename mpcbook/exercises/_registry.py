"""The exercises of a chapter: one :class:`Exercise` per stub, in the chapter module's ``EXERCISES`` table.

A table entry is the one place that says, for an exercise: its number and title, the
function the student writes in the notebook, the check that grades it, its points, and
the package functions the answer may not call (module paths, see :mod:`._guard`). A check
function is decorated with :func:`exercise_check`, which finds its entry and switches the
guard on while the check runs.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ._guard import guarding
from ._results import CheckResult

__all__ = ["Exercise", "exercise_check", "exercise_of"]


@dataclass(frozen=True)
class Exercise:
    """One exercise of a chapter.

    Attributes
    ----------
    number : str
        ``"2.1"``: chapter and position, as printed in the chapter.
    title : str
        Short title, e.g. ``"the paper's matrices"``.
    answer : str
        Name of the function the student defines in the notebook, e.g. ``"my_lpv_matrices"``.
    check : str
        Name of the check function in the chapter's module, e.g. ``"check_lpv_matrices"``.
    points : int
        Points for a passing answer (the grader gives all or nothing per exercise).
    forbidden : tuple of str
        Module paths of the package functions, classes, modules or packages that compute the
        answer; calling any of them while the check runs the answer fails the check.
    """

    number: str
    title: str
    answer: str
    check: str
    points: int
    forbidden: tuple[str, ...]

    @property
    def chapter(self) -> str:
        """``"ch02"`` for exercise ``"2.1"``: the name of the module holding the check."""
        return f"ch{int(self.number.split('.')[0]):02d}"


def exercise_of(check: Callable[..., Any]) -> Exercise:
    """The table entry of a check function (looked up in its module's ``EXERCISES``)."""
    table = getattr(sys.modules[check.__module__], "EXERCISES", ())
    for exercise in table:
        if exercise.check == check.__name__:
            return exercise
    raise LookupError(f"{check.__module__}.EXERCISES has no entry for {check.__name__}")


def exercise_check(check: Callable[..., CheckResult]) -> Callable[..., CheckResult]:
    """Decorate a check: while it runs, its exercise's forbidden functions are switched off for the answer.

    The module's ``EXERCISES`` table must be defined above the check (it is looked up now).
    """
    exercise = exercise_of(check)

    @functools.wraps(check)
    def run(student_function: Callable[..., Any], *args: Any, **kwargs: Any) -> CheckResult:
        with guarding(exercise.number, exercise.forbidden):
            return check(student_function, *args, **kwargs)

    run.exercise = exercise  # type: ignore[attr-defined]
    return run
