"""Write the stored expected values of the checks (``mpcbook/exercises/data/*.json``) from the solutions.

Run from the repository root after changing a reference solution or a stored case::

    .venv/bin/python solutions/make_check_data.py

``tests/test_exercise_data.py`` proves the stored numbers equal the reference solutions and
the package's own implementation, so a stale file fails the tests.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from mpcbook.course.solutions import load_solutions
from mpcbook.exercises._checks import random_vehicles, seeded_rng
from mpcbook.params import VehicleParams

DATA = Path(__file__).resolve().parents[1] / "mpcbook" / "exercises" / "data"
#: Seed of the stored schedules (not the checks' seed: the stored cases are the same for every seed).
SEED = 20240612


def lpv_matrices_cases(n: int = 24) -> list[dict]:
    """``n`` schedules with Table I and ``n`` with other cars: ``p``, the car, eq. (12)'s ``A_c``, ``B_c``."""
    solution = load_solutions("ch02")
    rng = seeded_rng(SEED)
    cars = [VehicleParams()] * n + random_vehicles(rng, n)
    cases = []
    for car in cars:
        p = np.array([rng.uniform(1.0, 40.0), rng.uniform(-5.0, 5.0), rng.uniform(-0.59, 0.59),
                      rng.uniform(-2 * np.pi, 2 * np.pi)])
        A, B = solution.lpv_matrices(p, car)
        cases.append({"p": p.tolist(), "params": dataclasses.asdict(car), "A_c": A.tolist(), "B_c": B.tolist()})
    return cases


def main() -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    about = "eq. (12)'s A_c(p), B_c(p) at stored schedules (written by solutions/make_check_data.py)"
    cases = lpv_matrices_cases()
    lines = ",\n".join(json.dumps(case) for case in cases)  # one case per line: readable diffs
    path = DATA / "lpv_matrices.json"
    path.write_text(f'{{"about": {json.dumps(about)},\n"cases": [\n{lines}\n]}}\n', encoding="utf-8")
    print(f"wrote {path} ({len(cases)} cases)")


if __name__ == "__main__":
    main()
