"""The student edition of the chapters: ``mpcbook assign --out DIR``.

Each chapter ``chapters/NN_*.md`` becomes ``DIR/NN_*.ipynb``: its cells without the ones
tagged ``solution`` (the reference solutions), with no outputs, and with metadata the
grader reads (``metadata.mpcbook``: the chapter and its exercises; on the answer and check
cells: the exercise number, the cell's role and, for check cells, a hash of the source so
the grader can skip an unchanged one). ``DIR/README.md`` tells students how to work and
what to hand in. The chapters live in a checkout of the repository, not in the installed
package.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import jupytext
import nbformat

from .. import __version__
from ..book import CHAPTERS_DIR, SOLUTION_TAG, find_chapters
from ..exercises import EXERCISES, Exercise

__all__ = ["AssignError", "chapter_id", "source_hash", "student_notebook", "build_student_edition", "README"]

#: Key of the grader's metadata, on the notebook and on exercise cells.
KEY = "mpcbook"


class AssignError(Exception):
    """The student edition cannot be built (one line: which file and what is wrong)."""


def chapter_id(path: Path | str) -> str:
    """``"ch02"`` for ``02_lpv_embedding.md`` (or ``.ipynb``)."""
    return f"ch{Path(path).name[:2]}"


def source_hash(source: str) -> str:
    """A short SHA-256 of a cell's source (whitespace at the ends ignored)."""
    return hashlib.sha256(source.strip().encode("utf-8")).hexdigest()[:16]


def _defines(source: str, name: str) -> bool:
    return re.search(rf"^def {re.escape(name)}\s*\(", source, flags=re.MULTILINE) is not None


def _checks(source: str, exercise: Exercise) -> bool:
    return re.search(rf"run_check\(\s*{re.escape(exercise.check)}\s*,\s*{re.escape(exercise.answer)}\s*\)",
                     source) is not None


_EXERCISE = re.compile(r"^```\{exercise\}[ \t]*(?P<title>[^\n]*)\n(?P<options>(?::[^\n]*\n)*)(?P<body>.*?)^```[ \t]*$",
                       flags=re.MULTILINE | re.DOTALL)
_SOLUTION_FENCE = re.compile(r"^```\{solution-(?:start|end)\}[^\n]*\n(?::[^\n]*\n)*```[ \t]*\n?", flags=re.MULTILINE)
_LABEL = re.compile(r"^:label:\s*ex-(\d+)-(\d+)\s*$", flags=re.MULTILINE)


def _plain_markdown(source: str) -> str:
    """The book's exercise directives as Jupyter shows them: plain markdown.

    ``{exercise}`` blocks (sphinx-exercise) become ``**Exercise N.M (title).** text`` and the
    ``{solution-start}``/``{solution-end}`` fences around the (removed) solution cells go.
    """
    def exercise(match: re.Match) -> str:
        label = _LABEL.search(match["options"])
        number = f" {label[1]}.{label[2]}" if label else ""
        title = f" ({match['title'].strip()})" if match["title"].strip() else ""
        return f"**Exercise{number}{title}.** {match['body'].strip()}"

    return _SOLUTION_FENCE.sub("", _EXERCISE.sub(exercise, source)).strip()


def student_notebook(path: Path | str) -> nbformat.NotebookNode:
    """One chapter as a student notebook: no solution cells, no outputs, grader metadata.

    Raises
    ------
    AssignError
        When a cell outside the solution cells mentions the reference solutions, or an
        exercise of the chapter has no answer cell.
    """
    path = Path(path)
    chapter = chapter_id(path)
    exercises = [e for e in EXERCISES.values() if e.chapter == chapter]
    notebook = jupytext.read(path)
    cells = []
    for index, cell in enumerate(notebook.cells):
        if SOLUTION_TAG in cell.get("metadata", {}).get("tags", []):
            continue
        if "load_solutions" in cell.source or "solutions/" in cell.source:
            raise AssignError(f"{path}: cell {index} mentions the reference solutions but is not tagged "
                              f"{SOLUTION_TAG!r}; tag it or remove the reference")
        if cell.cell_type == "code":
            cell = nbformat.v4.new_code_cell(cell.source, metadata=dict(cell.metadata))
            for exercise in exercises:
                if _defines(cell.source, exercise.answer):
                    cell.metadata[KEY] = {"exercise": exercise.number, "role": "answer"}
                elif _checks(cell.source, exercise):
                    cell.metadata[KEY] = {"exercise": exercise.number, "role": "check",
                                          "source_sha256": source_hash(cell.source)}
        else:
            source = _plain_markdown(cell.source)
            if not source:
                continue
            cell = nbformat.v4.new_markdown_cell(source, metadata=dict(cell.metadata))
        cells.append(cell)
    answered = {c.metadata[KEY]["exercise"] for c in cells if KEY in c.metadata and c.metadata[KEY]["role"] == "answer"}
    missing = [e.number for e in exercises if e.number not in answered]
    if missing:
        raise AssignError(f"{path}: no cell defines the answer of exercise {', '.join(missing)} "
                          f"({', '.join(EXERCISES[n].answer for n in missing)})")
    student = nbformat.v4.new_notebook(cells=cells)
    student.metadata = {
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"},
        KEY: {"chapter": chapter, "edition": "student", "source": path.name, "mpcbook_version": __version__,
              "exercises": [e.number for e in exercises]},
    }
    nbformat.validate(student)
    return student


#: The students' README of the edition (the list of notebooks is appended).
README = """# Assignments: the student edition of mpcbook's chapters

Each notebook is one chapter of the book, ending with exercises. An exercise has a stub
(`def my_...(...): raise NotImplementedError`) that you fill in, and a check cell below it
(`run_check(...)`) that tests your function on seeded cases and prints one paragraph:
passed, or which case and which entry or term is wrong, with a hint.

How to work

1. Install the toolkit (`pip install mpcbook`, or from the repository) and open a notebook
   in Jupyter with a Python 3 kernel that has it installed.
2. Run the notebook from the top (the exercises use names defined earlier, such as the
   vehicle parameters), fill in each stub, run it, then run its check cell.
3. Write the answer yourself, with NumPy and SciPy. While a check runs your function, the
   package's own code for that answer is switched off: calling it (directly, through
   another mpcbook function, or through a function you imported earlier) fails the check
   with a message saying so. The check cell's first message names what is switched off.

What to hand in

- The notebook file (`.ipynb`), with its name unchanged. Keep the names and arguments of
  the `my_...` functions exactly as given; you may add cells and helper functions.
- The grader runs your notebook from the top in a fresh kernel, with a time limit
  (10 minutes unless your instructor says otherwise), then runs its own copy of every
  check on your functions. Outputs saved in the notebook, and anything it prints, are not
  read: only the grader's own checks count. Make sure "Restart and run all" works.
- You get the points of an exercise when its check passes, and a feedback file with each
  check's message.

The notebooks

"""


def build_student_edition(out: Path | str, chapters: list[Path] | None = None) -> list[Path]:
    """Write the student notebooks and ``README.md`` into ``out``; return the notebooks' paths.

    Parameters
    ----------
    out : path-like
        Output folder (created; existing notebooks of the same names are replaced).
    chapters : list of Path, optional
        The chapters to convert; every ``chapters/NN_*.md`` of the checkout when ``None``.

    Raises
    ------
    AssignError
        When there are no chapters (mpcbook is not a checkout), ``out`` is a file, or a
        chapter cannot be converted.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AssignError(f"{out}: exists and is not a folder")
    if chapters is None:
        try:
            chapters = find_chapters(CHAPTERS_DIR)
        except FileNotFoundError:
            raise AssignError(f"no chapters at {CHAPTERS_DIR}: the student edition is built from a checkout of the "
                              "repository") from None
    notebooks = [(path, student_notebook(path)) for path in chapters]  # convert all before writing any
    out.mkdir(parents=True, exist_ok=True)
    written = []
    lines = []
    for path, notebook in notebooks:
        target = out / f"{path.stem}.ipynb"
        nbformat.write(notebook, target)
        written.append(target)
        numbers = notebook.metadata[KEY]["exercises"]
        lines.append(f"- `{target.name}`: exercises {', '.join(numbers)}")
    (out / "README.md").write_text(README + "\n".join(lines) + "\n", encoding="utf-8")
    return written
