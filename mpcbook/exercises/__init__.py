"""Checks for the chapters' exercises.

Each chapter ``chapters/NN_*.md`` ends with exercises: a stub the student fills in and a
cell calling a check from here, e.g. ``run_check(check_lpv_matrices, my_lpv_matrices)``. A
check runs the answer on seeded cases and either returns a :class:`CheckResult` or raises
:class:`ExerciseFailure` explaining in one paragraph what is wrong; :func:`run_check`
prints that paragraph (or a note when the stub is not filled in yet) instead of a
traceback. While a check runs the answer, the package functions that the exercise asks
the student to write are switched off (:mod:`mpcbook.exercises._guard`).

Every module ``chNN.py`` of this package is one chapter's checks: its ``EXERCISES`` table
(:class:`Exercise`: number, title, the student's function, the check, points, forbidden
package functions) and the checks, listed in its ``__all__`` (named ``check_*``; helpers
may sit beside them). They are re-exported here, so adding a chapter needs no edit to
this file. :data:`CHECKS` maps ``"chNN"`` to the names of that chapter's checks and
:data:`EXERCISES` maps ``"N.M"`` to its :class:`Exercise`.

The reference solutions are not part of the package: they live in the repository's
``solutions/`` folder (one module per chapter), which the tests run against every check.
"""

from __future__ import annotations

import importlib
import pkgutil

from ._checks import run_check
from ._guard import ForbiddenCall
from ._registry import Exercise
from ._results import CheckResult, ExerciseFailure, ExerciseNotAttempted

__all__ = ["CHECKS", "EXERCISES", "CheckResult", "Exercise", "ExerciseFailure", "ExerciseNotAttempted",
           "ForbiddenCall", "run_check"]

#: Chapter module name -> names of its check functions, in chapter order.
CHECKS: dict[str, tuple[str, ...]] = {}
#: Exercise number (``"2.1"``) -> its :class:`Exercise`, in chapter order.
EXERCISES: dict[str, Exercise] = {}

for _info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if not (_info.name.startswith("ch") and _info.name[2:].isdigit()):
        continue
    _module = importlib.import_module(f"{__name__}.{_info.name}")
    CHECKS[_info.name] = tuple(n for n in _module.__all__ if n.startswith("check_"))
    for _exercise in _module.EXERCISES:
        if _exercise.number in EXERCISES or _exercise.chapter != _info.name:
            raise ImportError(f"mpcbook.exercises.{_info.name}: exercise {_exercise.number} is defined twice or "
                              "belongs to another chapter")
        EXERCISES[_exercise.number] = _exercise
    for _name in _module.__all__:
        if _name in globals():  # two chapters must not shadow each other's checks
            raise ImportError(f"mpcbook.exercises.{_info.name} exports {_name!r}, which another chapter's "
                              "module (or the framework) already defines: rename one of them")
        globals()[_name] = getattr(_module, _name)
        __all__.append(_name)
del _info, _module, _name, _exercise
