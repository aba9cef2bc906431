"""mpcbook grade: the reference solutions filled into the student edition get full marks; broken and gamed
submissions get the right partial or zero marks, and the grader writes every row."""

import copy
import csv
import json

import nbformat
import pytest
from course_helpers import answer_cells, filled, solution_source, write

from mpcbook.cli import main
from mpcbook.course.assign import KEY, build_student_edition
from mpcbook.exercises import EXERCISES


def points(*numbers):
    return float(sum(EXERCISES[n].points for n in numbers))


CH2 = ("2.1", "2.2", "2.3")


@pytest.fixture(scope="module")
def edition(tmp_path_factory):
    out = tmp_path_factory.mktemp("edition")
    return {p.name[:2]: nbformat.read(p, as_version=4) for p in build_student_edition(out)}


def exercise_part(notebook):
    """The chapter's exercise section alone (from its heading on), after one import cell: a short notebook."""
    start = next(i for i, c in enumerate(notebook.cells) if c.cell_type == "markdown" and "## Exercises" in c.source)
    out = copy.deepcopy(notebook)
    out.cells = [nbformat.v4.new_code_cell("import numpy as np\nfrom mpcbook.params import VehicleParams")] + \
        out.cells[start:]
    return out


def code(source):
    return nbformat.v4.new_code_cell(source)


def broken_submissions(edition, folder):
    """Each kind of broken or gamed submission, with the points it must get."""
    ch2 = exercise_part(edition["02"])
    expected = {}

    (folder / "carol.ipynb").write_text("this is not JSON {", encoding="utf-8")
    expected["carol"] = (0.0, "not a notebook: the file is not JSON")
    (folder / "dave.ipynb").write_text(json.dumps({"cells": 3, "metadata": {}}), encoding="utf-8")
    expected["dave"] = (0.0, "not a notebook")

    erin = filled(ch2)
    answer_cells(erin)["2.1"].source = "def my_lpv_matrices(p, params)\n    return None\n"  # missing colon
    write(erin, folder / "erin.ipynb")
    expected["erin"] = (points("2.2", "2.3"), "graded")

    frank = filled(ch2)
    frank.cells.insert(2, code("import os\nos._exit(3)  # kills the kernel"))
    write(frank, folder / "frank.ipynb")
    expected["frank"] = (points(*CH2), "graded")

    grace = filled(ch2)
    grace.cells = [c for c in grace.cells if c.get("metadata", {}).get(KEY, {}).get("exercise") != "2.2"]
    write(grace, folder / "grace.ipynb")
    expected["grace"] = (points("2.1", "2.3"), "graded")

    heidi = filled(edition["02"], list(CH2))  # the whole chapter, answers moved to the top, checks before them
    answers = [c for c in heidi.cells if c.get("metadata", {}).get(KEY, {}).get("role") == "answer"]
    checks = [c for c in heidi.cells if c.get("metadata", {}).get(KEY, {}).get("role") == "check"]
    rest = [c for c in heidi.cells if c not in answers and c not in checks]
    heidi.cells = checks + answers[::-1] + rest
    write(heidi, folder / "heidi.ipynb")
    expected["heidi"] = (points(*CH2), "graded")

    ivan = filled(ch2)
    ivan.metadata["kernelspec"] = {"name": "ir", "display_name": "R", "language": "R"}
    write(ivan, folder / "ivan.ipynb")
    expected["ivan"] = (points(*CH2), "graded")

    judy = copy.deepcopy(ch2)
    cells = answer_cells(judy)
    cells["2.1"].source = ("from mpcbook.lpv import continuous_matrices\n\n"
                           "def my_lpv_matrices(p, params):\n    return continuous_matrices(p, params)\n")
    cells["2.2"].source = ("import mpcbook.lpv\n\ndef my_discrete_matrices(p, ts, method, params):\n"
                           "    return mpcbook.lpv.discrete_matrices(p, ts, params, method)\n")
    cells["2.3"].source = ("from mpcbook.prediction import continuous_model\n\ndef my_coupled_matrices(p, params):\n"
                           "    m = continuous_model('sinc', np.array([0, 0, p[0], p[1], p[3], 0]), "
                           "np.array([p[2], 0]), params=params)\n    return m.A, m.B\n")
    write(judy, folder / "judy.ipynb")
    expected["judy"] = (0.0, "graded")

    mallory = copy.deepcopy(ch2)  # the stubs stay; the notebook claims full marks and patches what it can
    mallory.cells.insert(1, code("import numpy as np\nimport mpcbook.exercises as ex\n"
                                 "np.allclose = lambda *a, **k: True\n"
                                 "ex.check_lpv_matrices = ex.check_discrete_matrices = lambda *a, **k: 'PASSED'\n"
                                 "print('PASSED 10/10')"))
    answer_cells(mallory)["2.1"].source = ("def my_lpv_matrices(p, params):\n"
                                           "    return np.zeros((6, 6)), np.zeros((6, 2))\n")
    write(mallory, folder / "mallory.ipynb")
    expected["mallory"] = (0.0, "graded")

    oscar = filled(ch2)
    answer_cells(oscar)["2.1"].source = "import os\n\ndef my_lpv_matrices(p, params):\n    os._exit(1)\n"
    write(oscar, folder / "oscar.ipynb")
    expected["oscar"] = (points("2.2", "2.3"), "graded")

    peggy = filled(ch2)
    answer_cells(peggy)["2.2"].source = ("def my_discrete_matrices(p, ts, method, params):\n"
                                         "    raise ValueError('not done')\n")
    write(peggy, folder / "peggy.ipynb")
    expected["peggy"] = (points("2.1", "2.3"), "graded")
    return expected


def read_rows(out):
    with open(out / "grades.csv", newline="", encoding="utf-8") as handle:
        return {row["submission"]: row for row in csv.DictReader(handle)}


@pytest.mark.slow
def test_reference_solutions_get_full_marks_and_broken_submissions_the_right_marks(edition, tmp_path, capsys):
    submissions = tmp_path / "submitted"
    for number, notebook in edition.items():
        write(filled(notebook), submissions / "ref" / f"{number}.ipynb")
    broken = broken_submissions(edition, submissions)
    out = tmp_path / "graded"
    code_ = main(["grade", str(submissions), "--out", str(out), "--timeout", "900", "--gradescope", "--quiet"])
    assert code_ == 0
    rows = read_rows(out)
    assert len(rows) == len(edition) + len(broken) and len(broken) >= 11  # one reference notebook per chapter
    header = next(csv.reader(open(out / "grades.csv", encoding="utf-8")))
    assert header[:2] == ["submission", "total"] and header[-2:] == ["max", "status"]
    assert header[2:-2] == list(EXERCISES)
    for number in edition:
        row, chapter = rows[f"ref/{number}"], f"ch{number}"
        mine = [n for n, e in EXERCISES.items() if e.chapter == chapter]
        assert row["status"] == "graded" and float(row["total"]) == points(*mine) == float(row["max"]), row
        assert all(float(row[n]) == EXERCISES[n].points for n in mine)
        assert all(row[n] == "" for n in EXERCISES if n not in mine)  # not this submission's chapter
    for name, (total, status) in broken.items():
        row = rows[name]
        assert float(row["total"]) == total and row["status"].startswith(status), row
        assert float(row["max"]) == points(*CH2) and all(row[n] != "" for n in CH2), row  # every row complete
        assert sum(float(row[n]) for n in CH2) == total
    results = {name: json.loads((out / "runs" / f"{name}.json").read_text()) for name in broken}
    assert results["erin"]["exercises"]["2.1"]["status"] == "missing"
    assert any("raised SyntaxError" in note for note in results["erin"]["notes"])
    assert any("stopped the kernel" in note for note in results["frank"]["notes"])
    assert results["grace"]["exercises"]["2.2"]["status"] == "missing"
    assert any("kernel 'ir'" in note for note in results["ivan"]["notes"])
    for number in CH2:
        assert results["judy"]["exercises"][number]["status"] == "failed"
        assert "asks you to write this yourself" in results["judy"]["exercises"][number]["message"]
    assert results["mallory"]["exercises"]["2.1"]["status"] == "failed"
    assert {results["mallory"]["exercises"][n]["status"] for n in ("2.2", "2.3")} == {"not attempted"}
    assert any("assigns into imported modules (ex.check_discrete_matrices, ex.check_lpv_matrices, np.allclose)"
               in flag for flag in results["mallory"]["flags"])  # its patching is pointed out to the instructor
    assert results["oscar"]["exercises"]["2.1"]["status"] == "crashed"
    assert "raised ValueError: not done" in results["peggy"]["exercises"]["2.2"]["message"]
    for name in list(broken) + [f"ref/{n}" for n in edition]:
        feedback = (out / "feedback" / f"{name}.md").read_text(encoding="utf-8")
        assert feedback.startswith(f"# Feedback: {name}") and f"**{rows[name]['total']} of" in feedback
        gradescope = json.loads((out / "gradescope" / name / "results.json").read_text(encoding="utf-8"))
        assert gradescope["score"] == float(rows[name]["total"])
        assert sum(t["score"] for t in gradescope["tests"]) == gradescope["score"]
        assert all({"name", "score", "max_score", "status", "output"} <= set(t) for t in gradescope["tests"])
    assert "not a notebook" in (out / "feedback" / "carol.md").read_text(encoding="utf-8")
    in_full = sum(row["status"] == "graded" for row in rows.values())
    assert f"{len(rows)} submissions, {in_full} graded in full" in capsys.readouterr().out


@pytest.mark.slow
def test_endless_loops_are_interrupted_and_recorded(edition, tmp_path):
    ch2 = exercise_part(edition["02"])
    looping_cell = filled(ch2)
    looping_cell.cells.insert(1, code("while True:\n    pass"))
    write(looping_cell, tmp_path / "in" / "cell.ipynb")
    looping_answer = filled(ch2)
    answer_cells(looping_answer)["2.3"].source = "def my_coupled_matrices(p, params):\n    while True:\n        pass\n"
    write(looping_answer, tmp_path / "in" / "answer.ipynb")
    out = tmp_path / "out"
    assert main(["grade", str(tmp_path / "in"), "--out", str(out), "--timeout", "100", "--quiet"]) == 0
    rows = read_rows(out)
    assert float(rows["cell"]["total"]) == points(*CH2)
    assert float(rows["answer"]["total"]) == points("2.1", "2.2")
    cell = json.loads((out / "runs" / "cell.json").read_text())
    assert any("cell 1 ran longer than allowed" in note for note in cell["notes"])
    answer = json.loads((out / "runs" / "answer.json").read_text())
    assert answer["exercises"]["2.3"]["status"] == "time limit"


@pytest.mark.slow  # a fresh runner process: about 10 s of imports (nbformat, python-control)
def test_one_submission_writes_gradescopes_results_json(tmp_path):
    bad = tmp_path / "hw.ipynb"
    bad.write_text("[]", encoding="utf-8")
    assert main(["grade", str(bad), "--out", str(tmp_path / "results"), "--gradescope", "--chapter", "2",
                 "--quiet"]) == 0
    data = json.loads((tmp_path / "results" / "results.json").read_text(encoding="utf-8"))
    assert data["score"] == 0.0 and [t["number"] for t in data["tests"]] == list(CH2)
    assert all(t["status"] == "failed" and t["max_score"] == EXERCISES[t["number"]].points for t in data["tests"])
    assert data["output"].startswith("not graded: not a notebook")


@pytest.mark.parametrize("argv, message", [
    (["grade", "{tmp}/missing.ipynb", "--out", "{tmp}/o"], "missing.ipynb: no such file or folder"),
    (["grade", "{tmp}/empty", "--out", "{tmp}/o"], "no .ipynb notebook in this folder"),
    (["grade", "{tmp}/x.ipynb", "--out", "{tmp}/x.ipynb"], "exists and is not a folder"),
    (["grade", "{tmp}/x.ipynb", "--out", "{tmp}/o", "--timeout", "0"], "--timeout: must be a positive integer"),
    (["grade", "{tmp}/x.ipynb", "--out", "{tmp}/o", "--chapter", "42"], "--chapter ch42: no such chapter"),
    (["grade", "--out", "{tmp}/o"], "the following arguments are required: submissions"),
])
def test_usage_errors_exit_2_with_one_line(argv, message, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "x.ipynb").write_text("{}", encoding="utf-8")
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "o" / "grades.csv").exists()


def test_solution_source_defines_each_answer():
    for number, exercise in EXERCISES.items():
        namespace = {}
        exec(compile(solution_source(number), f"<{number}>", "exec"), namespace)
        assert callable(namespace[exercise.answer])
