"""Execute the chapters, and build the book from the executed notebooks.

::

    python -m mpcbook.book --out build/book     # execute every chapter, then build the HTML book
    python -m mpcbook.book --execute-only       # execute every chapter, write nothing
    python -m mpcbook.book --quick ...          # the same with MPCBOOK_QUICK=1 (shortened loops)

The chapters are jupytext MyST notebooks (``chapters/NN_*.md``) stored without outputs.
Each is read with jupytext and executed top to bottom by nbclient in a fresh ``python3``
kernel that runs *this* interpreter (:class:`ThisPythonKernelManager`, checked after every
run), in a fresh temporary working directory. The tests (``tests/test_chapters.py``) call
:func:`execute_chapter` with ``quick=True`` and build the book from those same runs, so no
chapter is executed twice; ``make chapters`` and ``make book`` run them unshortened.

The book itself is a Jupyter Book 1.x (Sphinx) project whose sources are ``docs/``: its
configuration (``docs/_config.yml``), its table of contents (``docs/_toc.yml``) and the
reference pages. :func:`stage_book` assembles ``docs/`` and the executed notebooks in one
folder, and :func:`build_html` renders it with warnings as errors; the book never executes
anything itself (docs/design.md, "The book").
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import jupytext
import nbformat
from jupyter_client.kernelspec import KernelSpec
from jupyter_client.manager import AsyncKernelManager
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

from .quick import ENV_VAR

__all__ = ["find_chapters", "execute_chapter", "write_notebook", "stage_book", "build_html", "build_book",
           "ChapterRun", "ChapterError", "BookError", "main"]

#: The checkout: the package sits beside ``chapters/`` and ``docs/``.
ROOT = Path(__file__).resolve().parents[1]
#: Where the chapters live in a checkout.
CHAPTERS_DIR = ROOT / "chapters"
#: The book's sources: configuration, table of contents, reference pages.
DOCS_DIR = ROOT / "docs"
#: Seconds a single cell may run before the chapter is declared failed.
CELL_TIMEOUT_S = 1200
#: Tag of the exercise solution cells (folded in the book by sphinx-exercise's solution directives).
SOLUTION_TAG = "solution"

_CHECK_SOURCE = "import os as _os, sys as _sys\nprint(_sys.executable)\nprint(_os.environ.get({var!r}, ''))"


class ThisPythonKernelManager(AsyncKernelManager):
    """A kernel manager whose ``python3`` kernel is always *this* interpreter.

    Jupyter would look ``python3`` up among the installed kernelspecs, where a user-wide one
    pointing at another Python takes precedence over this venv's; the book must run with the
    interpreter that has this mpcbook installed.
    """

    @property
    def kernel_spec(self) -> KernelSpec:
        return KernelSpec(argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                          display_name="Python 3 (mpcbook)", language="python", env={}, metadata={})


class ChapterError(RuntimeError):
    """A chapter failed to execute: the message names the chapter and the failing cell."""


class BookError(RuntimeError):
    """The book did not build: the message lists Sphinx's warnings and errors."""


@dataclass
class ChapterRun:
    """One executed chapter.

    Attributes
    ----------
    path : pathlib.Path
        The chapter's MyST file.
    title : str
        Its first heading.
    notebook : nbformat.NotebookNode
        The notebook with outputs.
    seconds : float
        Wall time of the execution, s.
    """

    path: Path
    title: str
    notebook: nbformat.NotebookNode
    seconds: float


def find_chapters(directory: Path | str = CHAPTERS_DIR) -> list[Path]:
    """The chapters ``NN_*.md`` of ``directory``, in order."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"no chapters directory at {directory}")
    return sorted(p for p in directory.glob("*.md") if re.match(r"\d\d_", p.name))


def chapter_title(notebook: nbformat.NotebookNode, fallback: str) -> str:
    """The first Markdown heading of the notebook (without the leading ``#``)."""
    for cell in notebook.cells:
        if cell.cell_type == "markdown":
            match = re.search(r"^#+\s+(.+)$", cell.source, flags=re.MULTILINE)
            if match:
                return match.group(1).strip()
    return fallback


def _kernel_env(quick: bool) -> dict[str, str]:
    env = dict(os.environ)
    env.pop(ENV_VAR, None)
    if quick:
        env[ENV_VAR] = "1"
    # figures inline in the notebook, whatever MPLBACKEND the caller uses (make sets Agg)
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    return env


def execute_chapter(path: Path | str, quick: bool = False, timeout: int = CELL_TIMEOUT_S,
                    workdir: Path | str | None = None) -> ChapterRun:
    """Execute one chapter top to bottom and return it with outputs.

    Parameters
    ----------
    path : path-like
        The chapter's MyST markdown file.
    quick : bool
        Run with ``MPCBOOK_QUICK=1`` (shortened loops) instead of unset.
    timeout : int
        Seconds allowed per cell.
    workdir : path-like, optional
        The kernel's working directory; a fresh temporary folder when ``None``.

    Raises
    ------
    ChapterError
        When a cell raises (the message names the chapter and quotes the error) or the
        kernel is not this interpreter.
    """
    path = Path(path)
    notebook = jupytext.read(path)
    check = nbformat.v4.new_code_cell(_CHECK_SOURCE.format(var=ENV_VAR))
    notebook.cells.append(check)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mpcbook-chapter-") as tmp:
        cwd = str(workdir or tmp)
        client = NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                                kernel_manager_class=ThisPythonKernelManager,
                                # the kernel's own log (a TCP notice per start) would garble the progress lines
                                extra_arguments=["--IPKernelApp.log_level=ERROR"],
                                resources={"metadata": {"path": cwd}})
        try:
            client.execute(env=_kernel_env(quick))
        except CellExecutionError as err:
            message = re.sub(r"\x1b\[[0-9;]*m", "", str(err))  # drop the terminal colours
            raise ChapterError(f"{path.name}: a cell failed\n{message}") from err
        except CellTimeoutError as err:
            raise ChapterError(f"{path.name}: a cell ran longer than {timeout} s\n{err}") from err
        except DeadKernelError as err:
            raise ChapterError(f"{path.name}: the kernel died\n{err}") from err
    seconds = time.perf_counter() - start
    lines = "".join(o.get("text", "") for o in notebook.cells.pop().outputs).splitlines()
    if not lines or Path(lines[0]).resolve() != Path(sys.executable).resolve():
        raise ChapterError(f"{path.name}: the kernel ran {lines[:1]}, not this interpreter {sys.executable}")
    expected = "1" if quick else ""
    if (lines[1] if len(lines) > 1 else "") != expected:
        raise ChapterError(f"{path.name}: the kernel saw {ENV_VAR}={lines[1:2]}, expected {expected!r}")
    return ChapterRun(path, chapter_title(notebook, path.stem), notebook, seconds)


def write_notebook(run: ChapterRun, directory: Path | str, quick: bool) -> Path:
    """Save an executed chapter as ``directory/<stem>.ipynb``, with how it was run in its metadata."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    notebook = nbformat.from_dict(run.notebook)
    notebook.metadata["mpcbook"] = {"source": run.path.name, "quick": quick, "seconds": round(run.seconds, 1)}
    path = directory / f"{run.path.stem}.ipynb"
    nbformat.write(notebook, path)
    return path


def stage_book(notebooks: dict[str, Path], stage: Path | str, docs: Path | str = DOCS_DIR) -> Path:
    """Assemble the book's sources in ``stage``: a copy of ``docs/`` with the executed chapters.

    Parameters
    ----------
    notebooks : dict
        Chapter stem (``"01_bicycle_model"``) -> executed notebook (``.ipynb``).
    stage : path-like
        Emptied and filled: ``stage/_config.yml``, ``stage/_toc.yml``, the reference pages,
        and ``stage/chapters/<stem>.ipynb``.
    docs : path-like
        The book's sources.

    Raises
    ------
    BookError
        The table of contents names a chapter that has no executed notebook.
    """
    stage, docs = Path(stage), Path(docs)
    if stage.exists():
        shutil.rmtree(stage)
    shutil.copytree(docs, stage, ignore=shutil.ignore_patterns("_build", ".ipynb_checkpoints"))
    wanted = re.findall(r"file:\s*chapters/(\S+)", (docs / "_toc.yml").read_text(encoding="utf-8"))
    missing = [name for name in wanted if name not in notebooks]
    if missing:
        raise BookError(f"no executed notebook for {', '.join(missing)} (the table of contents lists them)")
    (stage / "chapters").mkdir()
    for name in wanted:
        notebook = nbformat.read(notebooks[name], as_version=4)
        for cell in notebook.cells:  # the book numbers its chapters: "# 1. Title" becomes "# Title"
            if cell.cell_type == "markdown" and re.search(r"^#\s", cell.source, flags=re.MULTILINE):
                cell.source = re.sub(r"^(#\s+)\d+\.\s+", r"\1", cell.source, count=1, flags=re.MULTILINE)
                break
        nbformat.write(notebook, stage / "chapters" / f"{name}.ipynb")
    return stage


def build_html(stage: Path | str, out: Path | str) -> Path:
    """Build the staged book with Jupyter Book, warnings as errors; returns the path of ``index.html``.

    The HTML lands in ``out/_build/html``. Nothing is executed (``execute_notebooks: off``).

    Raises
    ------
    BookError
        Sphinx reported a warning or an error; the message quotes them.
    """
    stage, out = Path(stage), Path(out)
    jb = Path(sys.executable).with_name("jupyter-book")
    if not jb.exists():
        raise BookError(f"{jb} not found: install the book extra (pip install -e '.[book]')")
    html_dir = out / "_build" / "html"
    if html_dir.exists():
        shutil.rmtree(html_dir)  # never serve a page of a previous build
    cmd = [str(jb), "build", str(stage), "--path-output", str(out), "--all", "-W", "--keep-going", "-q"]
    env = dict(os.environ, MPLBACKEND="Agg", PYDEVD_DISABLE_FILE_VALIDATION="1")
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    index = html_dir / "index.html"
    if done.returncode != 0 or not index.is_file():
        lines = [line for line in (done.stdout + done.stderr).splitlines()
                 if "WARNING" in line or "ERROR" in line or "Error" in line or "error" in line]
        raise BookError("the book did not build (warnings are errors):\n" + "\n".join(lines or
                        (done.stdout + done.stderr).splitlines()[-40:]))
    return index


def build_book(chapters: list[Path], out: Path | str | None, quick: bool = False,
               timeout: int = CELL_TIMEOUT_S, stream=None) -> list[str]:
    """Execute ``chapters`` in order and, when ``out`` is given, build the book into ``out``.

    Prints one line per chapter and the build's time. A failing chapter is reported and the
    others still run; the book is built only when every chapter executed.

    Returns
    -------
    list of str
        The failure messages (empty when every chapter executed and the book built).
    """
    stream = stream or sys.stdout
    failures: list[str] = []
    notebooks: dict[str, Path] = {}
    out_dir = Path(out) if out is not None else None
    executed = out_dir / "executed" if out_dir is not None else None
    for i, path in enumerate(chapters, start=1):
        print(f"[{i}/{len(chapters)}] {path.name} ...", end=" ", file=stream, flush=True)
        try:
            run = execute_chapter(path, quick=quick, timeout=timeout)
        except ChapterError as err:
            print("FAILED", file=stream, flush=True)
            failures.append(str(err))
            continue
        print(f"ok ({run.seconds:.1f} s)", file=stream, flush=True)
        if executed is not None:
            notebooks[path.stem] = write_notebook(run, executed, quick)
    if out_dir is not None and not failures:
        start = time.perf_counter()
        try:
            index = build_html(stage_book(notebooks, out_dir / "source"), out_dir)
        except BookError as err:
            failures.append(str(err))
        else:
            print(f"built the book in {time.perf_counter() - start:.0f} s: {index}", file=stream)
    for message in failures:
        print(f"\n{message}", file=sys.stderr)
    return failures


def main(argv: list[str] | None = None) -> int:
    """Command line of ``python -m mpcbook.book``; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m mpcbook.book", description=__doc__.split("\n\n")[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", type=Path, help="build the book into this folder (OUT/_build/html/index.html)")
    mode.add_argument("--execute-only", action="store_true", help="execute every chapter, write nothing")
    parser.add_argument("--quick", action="store_true", help=f"set {ENV_VAR}=1 (shortened loops)")
    parser.add_argument("--chapters", type=Path, default=CHAPTERS_DIR, help="folder of the chapters")
    parser.add_argument("--timeout", type=int, default=CELL_TIMEOUT_S, help="seconds allowed per cell")
    parser.add_argument("names", nargs="*", help="only these chapters (file names or NN prefixes)")
    args = parser.parse_args(argv)
    try:
        chapters = find_chapters(args.chapters)
    except FileNotFoundError as err:
        print(f"mpcbook.book: {err}", file=sys.stderr)
        return 2
    if args.names:
        chosen = [p for p in chapters if any(p.name == n or p.name.startswith(n) for n in args.names)]
        unknown = [n for n in args.names if not any(p.name == n or p.name.startswith(n) for p in chapters)]
        if unknown:
            print(f"mpcbook.book: no chapter matches {', '.join(unknown)}", file=sys.stderr)
            return 2
        chapters = chosen
    if not chapters:
        print(f"mpcbook.book: no chapters NN_*.md in {args.chapters}", file=sys.stderr)
        return 2
    failures = build_book(chapters, None if args.execute_only else args.out, quick=args.quick,
                          timeout=args.timeout)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
