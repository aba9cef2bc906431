"""The checks' stored values (mpcbook/exercises/data) equal the reference solutions and the package's own code."""

import importlib.util

import numpy as np

from mpcbook.course.solutions import SOLUTIONS_DIR, load_solutions
from mpcbook.exercises._data import stored_cases
from mpcbook.lpv import continuous_matrices
from mpcbook.params import VehicleParams


def _generator():
    spec = importlib.util.spec_from_file_location("make_check_data", SOLUTIONS_DIR / "make_check_data.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stored_lpv_matrices_are_eq_12_three_ways():
    solution = load_solutions("ch02")
    cases = stored_cases("lpv_matrices")
    assert len(cases) == 48 and sum(VehicleParams(**c["params"]) == VehicleParams() for c in cases) == 24
    for case in cases:
        p, car = np.array(case["p"]), VehicleParams(**case["params"])
        A, B = np.array(case["A_c"]), np.array(case["B_c"])
        for A_other, B_other in (solution.lpv_matrices(p, car), continuous_matrices(p, car)):
            assert np.allclose(A, A_other, rtol=1e-14, atol=1e-14) and np.allclose(B, B_other, rtol=1e-14, atol=1e-14)


def test_the_data_file_is_what_the_generator_writes():
    assert _generator().lpv_matrices_cases() == stored_cases("lpv_matrices")  # floats survive JSON exactly
