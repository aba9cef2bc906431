"""The wheel ships the checks but no solution: `pip wheel .` has no solution file, and a wheel install cannot
import one."""

import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from mpcbook.exercises import EXERCISES

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
                           "--quiet", "-w", str(out)], capture_output=True, text=True, cwd=out)
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("mpcbook-*.whl")
    return path


@pytest.mark.slow
def test_the_wheel_has_no_solution_file(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    solution_files = sorted(ROOT.joinpath("solutions").glob("ch*.py"))
    assert len(solution_files) == len({e.chapter for e in EXERCISES.values()})  # the checkout has one per chapter
    assert not [n for n in names if n.startswith("solutions/") or "/solutions/" in n or "exercises/solutions" in n]
    sources = [zipfile.ZipFile(wheel).read(n).decode("utf-8", "replace") for n in names if n.endswith(".py")]
    for path in solution_files:  # nor their code under any other name
        body = path.read_text(encoding="utf-8").split("\ndef ", 1)[1][:300]
        assert not any(body in source for source in sources), path.name
    assert "mpcbook/exercises/data/lpv_matrices.json" in names and "mpcbook/course/solutions.py" in names


@pytest.mark.slow
def test_a_wheel_install_imports_the_checks_but_no_solution(wheel, tmp_path):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(wheel)!r})
        import mpcbook, mpcbook.exercises as ex
        assert mpcbook.__file__.startswith({str(wheel)!r}), mpcbook.__file__
        try:
            import mpcbook.exercises.solutions
        except ModuleNotFoundError as err:
            print("no module:", err.name)
        else:
            raise SystemExit("mpcbook.exercises.solutions is importable")
        from mpcbook.course.solutions import load_solutions
        try:
            load_solutions("ch02")
        except FileNotFoundError as err:
            print("no solutions:", err)
        else:
            raise SystemExit("solutions found in a wheel install")
        import numpy as np
        from mpcbook.lpv import continuous_matrices
        try:
            ex.check_lpv_matrices(lambda p, params: continuous_matrices(p, params))
        except ex.ForbiddenCall:
            print("guard works")
        print(len(ex.EXERCISES), "exercises")
        """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "no module: mpcbook.exercises.solutions" in proc.stdout
    assert "not installed with mpcbook" in proc.stdout
    assert "guard works" in proc.stdout and f"{len(EXERCISES)} exercises" in proc.stdout  # every table ships
