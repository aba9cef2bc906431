"""The call guard: while a check runs the student's function, the package's own answer is switched off.

Each exercise names, in its chapter's ``EXERCISES`` table, the mpcbook functions, classes,
modules or packages that compute what the student is asked to write (by module path, e.g.
``"mpcbook.lpv.continuous_matrices"`` or ``"mpcbook.controllers"``). While the student's
function runs, any Python frame whose *code* belongs to one of them raises
:class:`ForbiddenCall` with a message naming the function.

How: a global trace function (:func:`sys.settrace`) is called for every new Python frame,
and a frame's code object tells where the code was written: its file (``co_filename``) and
its qualified name (``co_qualname``). (The trace function asks for no line events, so it
costs one call per Python function call; :func:`sys.setprofile` would be called for every
C call too, several times slower on NumPy code.)
Matching on those, not on module attributes, catches every way of reaching the code: the
module attribute, a function imported before the check ran
(``from mpcbook.lpv import continuous_matrices``), a copy of the function object, a call
through another mpcbook function, and the same module imported a second time. A student
who catches the error and calls again still fails: the guard remembers the first call.
The caches of ``functools.lru_cache`` functions in a forbidden module are cleared when
the guard is switched on, so a cached result cannot be fetched without running the code.

Always forbidden, whatever the exercise: the checks themselves (``mpcbook.exercises``) and
the grader (``mpcbook.course``). While the grader runs a check it also forbids the
instructors' ``solutions/`` folder (:func:`forbid_folders`), which exists in the
instructors' checkout where grading happens; the tests and the chapters' solution cells
run the reference solutions through the same checks, so outside grading it is allowed.

Limits (say so in the course rules, and see ``docs/instructors.md``): code that never runs
a Python frame of mpcbook is not seen, e.g. a CasADi function built from the package's
model *before* the check ran. The checks that could be answered that way also try other
vehicle parameters, which such a prebuilt function cannot answer.
"""

from __future__ import annotations

import contextvars
import functools
import importlib
import inspect
import os
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import CodeType, FrameType
from typing import Any

from ._results import ExerciseFailure

__all__ = ["ForbiddenCall", "GuardTampered", "CallRules", "compile_rules", "forbid_folders", "guarding", "remote_calls",
           "watch"]

#: Packages no answer may call into (the checks, the grader), by module path.
ALWAYS_FORBIDDEN: tuple[str, ...] = ("mpcbook.exercises", "mpcbook.course")



class ForbiddenCall(ExerciseFailure):
    """The student's function called a package function the exercise asks them to write."""


class GuardTampered(ExerciseFailure):
    """The student's function switched off or replaced the guard's trace function."""


def _real(path: str) -> str:
    return os.path.normcase(os.path.realpath(path))


@dataclass
class CallRules:
    """Where forbidden code lives: whole files, whole folders, and (file, qualified name) pairs.

    Attributes
    ----------
    files : set of str
        Modules forbidden as a whole (real paths of their source files).
    folders : tuple of str
        Packages forbidden as a whole (real paths of their folders, with a trailing separator).
    names : set of (str, str)
        Single functions or classes: ``(file, qualified name)``; a class or function also
        forbids everything defined inside it (``"Name."`` prefixes).
    labels : dict
        The table entry each rule came from, for the message.
    """

    files: set[str] = field(default_factory=set)
    folders: tuple[str, ...] = ()
    names: set[tuple[str, str]] = field(default_factory=set)
    labels: dict[Any, str] = field(default_factory=dict)
    _verdicts: dict[CodeType, str | None] = field(default_factory=dict, repr=False)

    def verdict(self, code: CodeType) -> str | None:
        """The table entry that forbids ``code``, or ``None`` (cached per code object)."""
        try:
            return self._verdicts[code]
        except KeyError:
            pass
        result = None
        path = _real(code.co_filename) if code.co_filename and not code.co_filename.startswith("<") else ""
        if path:
            if path in self.files:
                result = self.labels[path]
            else:
                folder = next((f for f in self.folders if path.startswith(f)), None)
                if folder is not None:
                    result = self.labels[folder]
                else:
                    qualname = code.co_qualname
                    for file, name in self.names:
                        if file == path and (qualname == name or qualname.startswith(name + ".")):
                            result = self.labels[(file, name)]
                            break
        self._verdicts[code] = result
        return result


def _resolve(path: str) -> Any:
    """The module, package, class or function at a dotted module path (e.g. ``mpcbook.lpv.scheduling``)."""
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            try:
                obj = getattr(obj, attr)
            except AttributeError:
                raise ImportError(f"the exercise table names {path!r}, but {'.'.join(parts[:cut])} has no "
                                  f"{attr!r}: update the table to where the function lives now") from None
        return obj
    raise ImportError(f"the exercise table names {path!r}, which is not an importable module path")


def _clear_caches(obj: Any) -> None:
    """Empty the ``functools.lru_cache`` of a function, or of every cached function of a module or package."""
    if not inspect.ismodule(obj):
        if callable(getattr(obj, "cache_clear", None)):
            obj.cache_clear()
        return
    modules = [m for n, m in list(sys.modules.items())
               if m is not None and (n == obj.__name__ or n.startswith(obj.__name__ + "."))]
    for module in modules if hasattr(obj, "__path__") else [obj]:
        for value in list(vars(module).values()):
            if callable(getattr(value, "cache_clear", None)) and getattr(value, "__module__", None) == module.__name__:
                value.cache_clear()


#: Folders forbidden on top of every exercise's table (set by the grader, :func:`forbid_folders`).
_EXTRA_FOLDERS: tuple[str, ...] = ()


def forbid_folders(*folders: str | Path) -> None:
    """Forbid all code under these folders in every check from now on (the grader passes ``solutions/``)."""
    global _EXTRA_FOLDERS
    _EXTRA_FOLDERS = tuple(str(Path(f).resolve()) for f in folders)


def compile_rules(entries: Iterable[str], folders: Iterable[str] = ()) -> CallRules:
    """Resolve table entries (module paths) and extra folders to :class:`CallRules`, with
    :data:`ALWAYS_FORBIDDEN` added.

    Raises
    ------
    ImportError
        When an entry does not name an importable module, package, class or function.
    """
    rules = CallRules()
    extra_folders, found = tuple(folders), []
    for entry in (*ALWAYS_FORBIDDEN, *entries):
        obj = _resolve(entry)
        if inspect.ismodule(obj):
            if hasattr(obj, "__path__"):  # a package: every module in its folder
                for folder in obj.__path__:
                    key = _real(folder) + os.sep
                    found.append(key)
                    rules.labels[key] = entry
            else:
                key = _real(obj.__file__)
                rules.files.add(key)
                rules.labels[key] = entry
            continue
        target = inspect.unwrap(obj) if callable(obj) else obj
        try:
            file = inspect.getsourcefile(target)
        except TypeError:
            file = None
        if file is None:
            raise ImportError(f"the exercise table names {entry!r}, which is not Python code the guard can watch")
        key = (_real(file), target.__qualname__)
        rules.names.add(key)
        rules.labels[key] = entry
    for extra in extra_folders:
        key = _real(extra) + os.sep
        found.append(key)
        rules.labels[key] = f"code under {extra}"
    rules.folders = tuple(found)
    return rules


@functools.cache
def _rules_for(entries: tuple[str, ...], folders: tuple[str, ...]) -> CallRules:
    return compile_rules(entries, folders)


#: The rules of the exercise whose check is running (set by :func:`guarding`).
_ACTIVE: contextvars.ContextVar[tuple[str, CallRules] | None] = contextvars.ContextVar("mpcbook_guard",
                                                                                       default=None)


@contextmanager
def guarding(exercise: str, entries: tuple[str, ...]) -> Iterator[None]:
    """Switch the guard's rules on for the duration of one check (:func:`watch` applies them)."""
    rules = _rules_for(tuple(entries), _EXTRA_FOLDERS)
    for entry in entries:  # a cached result must be recomputed, so that the guard sees the call
        _clear_caches(_resolve(entry))
    token = _ACTIVE.set((exercise, rules))
    try:
        yield
    finally:
        _ACTIVE.reset(token)


#: Set while the grader runs a check whose "student function" is a stand-in for a kernel's (the guard is there).
_REMOTE: contextvars.ContextVar[bool] = contextvars.ContextVar("mpcbook_guard_remote", default=False)


@contextmanager
def remote_calls() -> Iterator[None]:
    """Within this block :func:`watch` calls directly: the function runs elsewhere, under that side's guard.

    The grader (:mod:`mpcbook.course.runner`) runs a check in its own process on a stand-in
    whose calls go to the student's kernel, where :mod:`mpcbook.course.harness` applies the guard.
    """
    token = _REMOTE.set(True)
    try:
        yield
    finally:
        _REMOTE.reset(token)


def _describe(frame: FrameType) -> str:
    module = frame.f_globals.get("__name__", "?")
    name = frame.f_code.co_qualname
    return f"imported {module}" if name == "<module>" else f"called {module}.{name}"


def watch(function: Callable[..., Any], *args: Any) -> Any:
    """Call ``function(*args)`` with the active exercise's rules enforced (plain call if none is active).

    Raises
    ------
    ForbiddenCall
        When the call reached forbidden code, even if the student's function caught the error.
    GuardTampered
        When the function switched the trace function off or replaced it.
    """
    active = _ACTIVE.get()
    if active is None or _REMOTE.get():
        return function(*args)
    exercise, rules = active
    seen: list[str] = []

    def hook(frame: FrameType, event: str, arg: Any) -> None:
        # a global trace function is called once per new Python frame ("call"); returning None
        # asks for no line events inside it, so the student's code runs nearly at full speed
        if (label := rules.verdict(frame.f_code)) is not None:
            seen.append(f"{_describe(frame)} ({label})")
            raise ForbiddenCall(_forbidden_message(exercise, seen[0]))

    previous, previous_threads = sys.gettrace(), threading.gettrace()
    sys.settrace(hook)
    threading.settrace(hook)
    try:
        result = function(*args)
    except BaseException as err:
        # restore the tracers with C calls only: any Python call of the check's own would be traced
        current = sys.gettrace()
        sys.settrace(previous)
        threading.settrace(previous_threads)
        if seen and isinstance(err, Exception):  # whatever the student's code made of the ForbiddenCall
            raise ForbiddenCall(_forbidden_message(exercise, seen[0])) from None
        raise
    current = sys.gettrace()
    sys.settrace(previous)
    threading.settrace(previous_threads)
    if seen:  # the student caught the error and carried on
        raise ForbiddenCall(_forbidden_message(exercise, seen[0]))
    if current is not hook:
        raise GuardTampered(f"Exercise {exercise}: your function changed Python's trace function (sys.settrace), "
                            "which the check uses to make sure the answer is your own code. Remove that (and any "
                            "debugger call) and run the check again.")
    return result


def _forbidden_message(exercise: str, what: str) -> str:
    return (f"Exercise {exercise} asks you to write this yourself: your function {what}, which the check "
            "switches off while it runs your answer (directly or through another mpcbook function). Build the "
            "answer from the chapter's formulas with NumPy and SciPy instead.")
