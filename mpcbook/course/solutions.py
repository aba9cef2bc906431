"""The instructors' reference solutions, read from the ``solutions/`` folder of a checkout.

The solutions are deliberately outside the installed package: ``pip install mpcbook``
(and the wheel) contain no solution, so a student has none to import. In a checkout of
the repository the folder sits beside the package; the chapters' solution cells and the
tests load it from there with :func:`load_solutions`.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["SOLUTIONS_DIR", "load_solutions"]

#: ``<repository>/solutions``: one module ``chNN.py`` per chapter.
SOLUTIONS_DIR = Path(__file__).resolve().parents[2] / "solutions"


def load_solutions(chapter: str | int) -> ModuleType:
    """The reference solutions of one chapter (``"ch02"``, ``"02"`` or ``2``) as a module.

    Raises
    ------
    FileNotFoundError
        When this mpcbook is not a checkout with its ``solutions/`` folder (e.g. installed
        from the wheel), or the chapter has no solutions module.
    """
    match = re.fullmatch(r"(?:ch)?0*(\d+)", str(chapter))
    if match is None:
        raise ValueError(f"chapter must look like 'ch02', '02' or 2, got {chapter!r}")
    name = f"ch{int(match.group(1)):02d}"
    path = SOLUTIONS_DIR / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"no reference solutions at {path}: they are not installed with mpcbook and live "
                                "only in the solutions/ folder of the repository (the instructors' checkout)")
    module_name = f"mpcbook_solutions.{name}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses and inspect.getsource look the module up here
    spec.loader.exec_module(module)
    return module
