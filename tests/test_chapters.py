"""Every chapter executes top to bottom (MPCBOOK_QUICK=1), and the chapter runner works.

One test per ``chapters/NN_*.md`` found, so a new chapter is picked up without an edit.
Each runs in a fresh ``python3`` kernel that is checked to be this interpreter, with a
temporary working directory (:func:`mpcbook.book.execute_chapter`), once per session: the
book's browser test builds the book from the same runs (``conftest.chapter_runs``).
"""

import re
import sys
import textwrap

import nbformat
import pytest

from mpcbook.book import BookError, ChapterError, build_book, execute_chapter, find_chapters, main, stage_book
from mpcbook.quick import is_quick

CHAPTERS = find_chapters()
HEADER = textwrap.dedent("""\
    ---
    jupytext:
      text_representation:
        extension: .md
        format_name: myst
    kernelspec:
      name: python3
      display_name: Python 3
      language: python
    ---
    """)


def test_chapters_are_found():
    assert CHAPTERS, "no chapters/NN_*.md found"
    assert [p.name[:2] for p in CHAPTERS] == sorted(p.name[:2] for p in CHAPTERS)


@pytest.mark.slow
@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_chapter_executes(chapter, chapter_runs):
    run = chapter_runs.get(chapter)
    errors = [o for c in run.notebook.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.output_type == "error"]
    assert not errors
    assert run.title and not run.title.startswith(chapter.stem)


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_chapter_is_a_clean_text_notebook(chapter):
    """Stored without outputs, MyST format, python3 kernel, imports mpcbook, no sys.path tricks."""
    import jupytext

    text = chapter.read_text(encoding="utf-8")
    assert text.startswith("---\njupytext:") and "format_name: myst" in text and "name: python3" in text
    notebook = jupytext.read(chapter)
    code = "\n".join(c.source for c in notebook.cells if c.cell_type == "code")
    assert "import mpcbook" in code or "from mpcbook" in code
    assert "sys.path" not in code
    nbformat.validate(notebook)  # opens in Jupyter as a valid notebook
    assert notebook.metadata["kernelspec"]["name"] == "python3"


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_chapter_ends_with_checked_exercises(chapter):
    """2-4 exercises: a stub, a run_check cell for it, a 'solution' cell running a check from the package."""
    import jupytext

    import mpcbook.exercises as exercises

    cells = [c for c in jupytext.read(chapter).cells if c.cell_type == "code"]
    solutions = [c for c in cells if "solution" in c.metadata.get("tags", [])]
    assert 2 <= len(solutions) <= 4
    checks = {name for names in exercises.CHECKS.values() for name in names}
    for cell in solutions:
        assert any(name + "(" in cell.source for name in checks), cell.source
    stubs = [c for c in cells if "raise NotImplementedError" in c.source]
    student_checks = [c for c in cells if "run_check(" in c.source and "solution" not in c.metadata.get("tags", [])]
    assert len(stubs) == len(solutions) and len(student_checks) >= len(solutions)
    assert cells.index(solutions[0]) > cells.index(stubs[0])  # exercises at the end: stub, check, solution


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_exercises_use_the_books_directives(chapter):
    """Each exercise is an ``exercise`` directive; its solution cell sits between its ``solution-start``
    (folded: ``:class: dropdown``) and a ``solution-end``, so the book folds exactly the reference solution."""
    text = chapter.read_text(encoding="utf-8")
    labels = re.findall(r"^```\{exercise\} .+\n:label: (ex-\d+-\d+)$", text, flags=re.MULTILINE)
    number = int(chapter.name[:2])
    assert labels == [f"ex-{number}-{i}" for i in range(1, len(labels) + 1)] and labels
    blocks = re.findall(r"^```\{solution-start\} (\S+)\n:class: dropdown\n```\n\n(.*?)^```\{solution-end\}$", text,
                        flags=re.MULTILINE | re.DOTALL)
    assert [label for label, _ in blocks] == labels
    for _, body in blocks:
        first = body.split("```{code-cell}")[1]
        assert "solution" in first[:first.index("\n```")]  # the block starts with the tagged solution cell
    assert "**Exercise" not in text  # no exercise left outside the directive


def _write(tmp_path, name, body):
    path = tmp_path / name
    path.write_text(HEADER + textwrap.dedent(body), encoding="utf-8")
    return path


@pytest.mark.slow
def test_runner_reports_failures_and_keeps_going(tmp_path, capsys):
    chapters = tmp_path / "chapters"
    chapters.mkdir()
    _write(chapters, "01_first.md", """
        # 1. First chapter

        ```{code-cell} ipython3
        import os
        from mpcbook.quick import is_quick
        print("quick:", is_quick(), "cwd:", os.getcwd())
        ```
        """)
    _write(chapters, "02_broken.md", """
        # Broken chapter

        ```{code-cell} ipython3
        raise ValueError("deliberately broken")
        ```
        """)
    _write(chapters, "03_last.md", """
        # Last chapter

        ```{code-cell} ipython3
        print("still executed after a broken chapter")
        ```
        """)
    failures = build_book(find_chapters(chapters), None, quick=False, timeout=60)
    assert len(failures) == 1 and "02_broken.md" in failures[0] and "deliberately broken" in failures[0]
    printed = capsys.readouterr().out
    assert "[1/3] 01_first.md ... ok" in printed and "[2/3] 02_broken.md ... FAILED" in printed
    assert "[3/3] 03_last.md ... ok" in printed
    run = execute_chapter(chapters / "01_first.md", quick=False, timeout=60)
    assert "quick: False" in run.notebook.cells[1].outputs[0]["text"]
    assert "mpcbook-chapter-" in run.notebook.cells[1].outputs[0]["text"]  # a fresh temporary working directory
    assert main(["--chapters", str(chapters), "--execute-only", "--quick", "03"]) == 0
    assert main(["--chapters", str(chapters), "--execute-only", "02"]) == 1
    assert main(["--chapters", str(chapters), "--execute-only", "09"]) == 2


def test_stage_copies_the_docs_and_numbers_chapters_once(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "_toc.yml").write_text("format: jb-book\nroot: index\nchapters:\n  - file: chapters/01_a\n"
                                   "  - file: chapters/02_b\n")
    (docs / "index.md").write_text("# Index\n")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("(label)=\n# 1. A title\n\n## 1.1 A part")])
    nbformat.write(nb, tmp_path / "01_a.ipynb")
    with pytest.raises(BookError, match="no executed notebook for 02_b"):
        stage_book({"01_a": tmp_path / "01_a.ipynb"}, tmp_path / "stage", docs)
    stage = stage_book({"01_a": tmp_path / "01_a.ipynb", "02_b": tmp_path / "01_a.ipynb"}, tmp_path / "stage", docs)
    assert (stage / "index.md").read_text() == "# Index\n"
    staged = nbformat.read(stage / "chapters" / "01_a.ipynb", as_version=4)
    assert staged.cells[0].source == "(label)=\n# A title\n\n## 1.1 A part"  # the book adds "1." itself


@pytest.mark.slow
def test_kernel_is_this_interpreter_and_sees_the_switch(tmp_path, monkeypatch):
    # a higher-priority "python3" kernelspec pointing elsewhere must not be used
    bogus = tmp_path / "jupyter" / "kernels" / "python3"
    bogus.mkdir(parents=True)
    (bogus / "kernel.json").write_text('{"argv": ["/nonexistent/python", "-m", "ipykernel_launcher", "-f", '
                                       '"{connection_file}"], "display_name": "elsewhere", "language": "python"}')
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    from jupyter_client.kernelspec import KernelSpecManager

    assert KernelSpecManager().get_kernel_spec("python3").argv[0] == "/nonexistent/python"
    path = _write(tmp_path, "01_env.md", """
        # Env

        ```{code-cell} ipython3
        import os, sys
        print(sys.executable)
        print(os.environ.get("MPCBOOK_QUICK"))
        ```
        """)
    run = execute_chapter(path, quick=True, workdir=tmp_path)
    lines = run.notebook.cells[-1].outputs[0]["text"].split()
    assert lines == [sys.executable, "1"]
    broken = _write(tmp_path, "01_env.md", "# Env\n\n```{code-cell} ipython3\n1 / 0\n```\n")
    with pytest.raises(ChapterError, match=r"01_env.md: a cell failed(.|\n)*ZeroDivisionError"):
        execute_chapter(broken, quick=True)
    slow = _write(tmp_path, "01_slow.md", "# Slow\n\n```{code-cell} ipython3\nimport time\ntime.sleep(30)\n```\n")
    with pytest.raises(ChapterError, match="01_slow.md: a cell ran longer than 2 s"):
        execute_chapter(slow, quick=True, timeout=2)


@pytest.mark.slow
def test_figures_stay_inline_after_importing_mpcbook_plots(tmp_path):
    path = _write(tmp_path, "01_fig.md", """
        # Figures

        ```{code-cell} ipython3
        import matplotlib.pyplot as plt

        import mpcbook.plots  # selects a file backend on the command line, not in a kernel

        plt.plot([0, 1], [1, 0])
        plt.xlabel("X (m)")
        plt.show()
        ```
        """)
    run = execute_chapter(path, quick=True, workdir=tmp_path)
    outputs = run.notebook.cells[1].outputs
    assert any("image/png" in o.get("data", {}) for o in outputs)


@pytest.mark.parametrize("value, expected", [("1", True), ("true", True), ("YES", True), ("", False),
                                             ("0", False), ("off", False)])
def test_quick_switch(monkeypatch, value, expected):
    monkeypatch.setenv("MPCBOOK_QUICK", value)
    assert is_quick() is expected


def test_quick_switch_rejects_typos(monkeypatch):
    monkeypatch.setenv("MPCBOOK_QUICK", "ture")
    with pytest.raises(ValueError, match="MPCBOOK_QUICK='ture'"):
        is_quick()
    monkeypatch.delenv("MPCBOOK_QUICK")
    assert is_quick() is False
