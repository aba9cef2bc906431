"""mpcbook assign: the student edition has no solutions and no outputs, carries the grader's metadata, and runs."""

import subprocess
import sys

import jupytext
import nbformat
import pytest

from mpcbook.book import SOLUTION_TAG, execute_chapter, find_chapters
from mpcbook.cli import main
from mpcbook.course.assign import KEY, AssignError, build_student_edition, source_hash, student_notebook
from mpcbook.exercises import EXERCISES

CHAPTERS = find_chapters()


@pytest.fixture(scope="module")
def edition(tmp_path_factory):
    out = tmp_path_factory.mktemp("edition")
    return out, build_student_edition(out)


def test_one_notebook_per_chapter_and_a_readme(edition):
    out, written = edition
    assert [p.name for p in written] == [c.stem + ".ipynb" for c in CHAPTERS]
    readme = (out / "README.md").read_text(encoding="utf-8")
    assert all(p.name in readme for p in written) and "switched off" in readme and "time limit" in readme


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_student_notebook_has_no_solution_and_no_output(chapter, edition):
    out, _ = edition
    notebook = nbformat.read(out / f"{chapter.stem}.ipynb", as_version=4)
    nbformat.validate(notebook)
    source = jupytext.read(chapter)
    n_solutions = sum(SOLUTION_TAG in c.metadata.get("tags", []) for c in source.cells)
    # markdown cells that only open or close a solution block ({solution-start}/{solution-end}) go too
    def fence_only(cell):
        lines = [line.strip() for line in cell.source.splitlines() if line.strip()]
        return cell.cell_type == "markdown" and all(
            line.startswith(("```{solution-start}", "```{solution-end}", ":class:")) or line == "```" for line in lines)

    fences = sum(fence_only(c) for c in source.cells)
    assert n_solutions >= 2 and fences >= n_solutions
    assert len(notebook.cells) == len(source.cells) - n_solutions - fences
    for cell in notebook.cells:
        assert SOLUTION_TAG not in cell.metadata.get("tags", [])
        assert not any(word in cell.source for word in ("load_solutions", "solutions/", "exercises.solutions"))
        assert not any(word in cell.source for word in ("{exercise}", "{solution-start}", "{solution-end}"))
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None
    assert notebook.metadata["kernelspec"]["name"] == "python3" and "jupytext" not in notebook.metadata
    markdown = "\n".join(c.source for c in notebook.cells if c.cell_type == "markdown")
    for number in notebook.metadata["mpcbook"]["exercises"]:  # the book's directive, as plain markdown
        assert f"**Exercise {number} (" in markdown


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_exercise_cells_carry_the_graders_metadata(chapter):
    notebook = student_notebook(chapter)
    numbers = [n for n, e in EXERCISES.items() if e.chapter == f"ch{chapter.name[:2]}"]
    assert notebook.metadata[KEY]["chapter"] == f"ch{chapter.name[:2]}"
    assert notebook.metadata[KEY]["exercises"] == numbers
    answers = {c.metadata[KEY]["exercise"]: c for c in notebook.cells
               if c.metadata.get(KEY, {}).get("role") == "answer"}
    checks = {c.metadata[KEY]["exercise"]: c for c in notebook.cells if c.metadata.get(KEY, {}).get("role") == "check"}
    assert sorted(answers) == sorted(checks) == numbers
    for number in numbers:
        assert f"def {EXERCISES[number].answer}(" in answers[number].source
        assert "raise NotImplementedError" in answers[number].source
        assert checks[number].metadata[KEY]["source_sha256"] == source_hash(checks[number].source)


@pytest.mark.slow
def test_the_student_edition_runs_top_to_bottom_with_its_stubs(edition, tmp_path):
    out, _ = edition
    run = execute_chapter(out / "03_references_constraints.ipynb", quick=True, timeout=600, workdir=tmp_path)
    outputs = [o for c in run.notebook.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    assert text.count("Not attempted yet (exercise 3.") == 3 and "switches off" in text


def test_a_reference_to_the_solutions_outside_a_solution_cell_is_refused(tmp_path):
    chapter = tmp_path / "09_leaky.md"
    leaky = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# Leaky"),
                                            nbformat.v4.new_code_cell("from mpcbook.course.solutions import "
                                                                      "load_solutions")])
    leaky.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    jupytext.write(leaky, chapter, fmt="md:myst")
    with pytest.raises(AssignError, match=r"09_leaky\.md: cell 1 mentions the reference solutions but is not tagged"):
        student_notebook(chapter)


def test_cli_writes_the_edition_and_rejects_bad_output(tmp_path, capsys):
    assert main(["assign", "--out", str(tmp_path / "ed"), "02"]) == 0
    assert (tmp_path / "ed" / "02_lpv_embedding.ipynb").is_file() and (tmp_path / "ed" / "README.md").is_file()
    assert "wrote 1 student notebooks" in capsys.readouterr().out
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv, message in ((["assign", "--out", str(blocker)], "exists and is not a folder"),
                          (["assign", "--out", str(tmp_path / "x"), "42"], "no chapter matches 42")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_usage_errors_exit_2_in_a_subprocess(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mpcbook.cli", "assign"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--out" in proc.stderr and "Traceback" not in proc.stderr
