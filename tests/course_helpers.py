"""Helpers of the course tests: student notebooks filled with the reference solutions, or broken on purpose."""

from __future__ import annotations

import copy
from pathlib import Path

import nbformat

from mpcbook.course.assign import KEY
from mpcbook.course.solutions import SOLUTIONS_DIR
from mpcbook.exercises import EXERCISES


def answer_cells(notebook: nbformat.NotebookNode) -> dict[str, nbformat.NotebookNode]:
    """Exercise number -> the student edition's answer cell."""
    return {c.metadata[KEY]["exercise"]: c for c in notebook.cells
            if KEY in c.get("metadata", {}) and c.metadata[KEY]["role"] == "answer"}


def solution_source(number: str) -> str:
    """A cell that defines exercise ``number``'s answer with the reference solution's own code."""
    exercise = EXERCISES[number]
    module = (SOLUTIONS_DIR / f"{exercise.chapter}.py").read_text(encoding="utf-8")
    return f"{module}\n\n{exercise.answer} = {exercise.answer.removeprefix('my_')}\n"


def filled(notebook: nbformat.NotebookNode, numbers: list[str] | None = None) -> nbformat.NotebookNode:
    """A copy of a student notebook whose answer cells (all, or those of ``numbers``) hold the solutions."""
    out = copy.deepcopy(notebook)
    for number, cell in answer_cells(out).items():
        if numbers is None or number in numbers:
            cell.source = solution_source(number)
    return out


def write(notebook: nbformat.NotebookNode, path: Path) -> Path:
    """Write a notebook and return its path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(notebook, path)
    return path
