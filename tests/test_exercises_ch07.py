"""Chapter 7's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.analysis import batch_gain, critical_euler_speed, finite_horizon_gain, understeer_gradient
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_critical_euler_speed,
    check_finite_horizon_gain,
    check_understeer_gradient,
)
from mpcbook.lpv import discrete_matrices

solution = load_solutions("ch07")


def test_checks_are_listed():
    assert CHECKS["ch07"] == ("check_critical_euler_speed", "check_finite_horizon_gain",
                              "check_understeer_gradient")


@pytest.mark.parametrize("check, answer", [
    (check_critical_euler_speed, solution.critical_euler_speed),
    (check_finite_horizon_gain, solution.finite_horizon_gain),
    (check_understeer_gradient, solution.understeer_gradient),
])
@pytest.mark.parametrize("seed", [0, 5])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


@pytest.mark.parametrize("check, borrowed, name", [
    (check_critical_euler_speed, lambda ts, p: critical_euler_speed(ts, p),
     "mpcbook.analysis.discretization.critical_euler_speed"),
    (check_finite_horizon_gain, finite_horizon_gain, "mpcbook.analysis.mpc_gain.finite_horizon_gain"),
    (check_finite_horizon_gain, batch_gain, "mpcbook.analysis.mpc_gain.batch_gain"),
    (check_understeer_gradient, understeer_gradient, "mpcbook.analysis.modes.understeer_gradient"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 7\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


def test_the_checks_gain_agrees_with_the_riccati_recursion():
    """The check's stacked least squares and the package's recursion give the same K_0 (1e-9 relative)."""
    from mpcbook.exercises.ch07 import _gain_by_least_squares, _random_system

    rng = np.random.default_rng(4)
    for _ in range(30):
        A, B, Q, R, P, N = _random_system(rng)
        K, ref = _gain_by_least_squares(A, B, Q, R, P, N), finite_horizon_gain(A, B, Q, R, P, N)
        assert np.allclose(K, ref, rtol=1e-9, atol=1e-11 * max(1.0, np.abs(ref).max()))


def test_the_checks_understeer_measurement_agrees_with_the_formula():
    from mpcbook.exercises._checks import random_vehicles
    from mpcbook.exercises.ch07 import _understeer_by_cornering

    for car in random_vehicles(np.random.default_rng(2), 20):
        assert np.isclose(_understeer_by_cornering(car), understeer_gradient(car), rtol=1e-12, atol=0.0)


def test_stub_is_reported_as_not_attempted():
    def stub(ts, params):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_critical_euler_speed(stub)


def test_full_matrix_spectral_radius_is_explained():
    """Using the 6 x 6 Euler matrix, rho >= 1 at every speed: a 'root' at the grid's end."""
    def whole_matrix(ts, params):
        v = np.geomspace(0.01, 100.0, 200)
        rho = [np.max(np.abs(np.linalg.eigvals(discrete_matrices((x, 0, 0, 0), ts, params)[0]))) for x in v]
        return float(v[int(np.argmin(rho))])

    with pytest.raises(ExerciseFailure, match=r"already stable at .* below your answer.*\(vy, omega\) block"):
        check_critical_euler_speed(whole_matrix)


def test_too_low_or_imprecise_speeds_are_explained():
    with pytest.raises(ExerciseFailure, match=r"both are unstable, so your speed is too low"):
        check_critical_euler_speed(lambda ts, p: 0.8 * solution.critical_euler_speed(ts, p))
    with pytest.raises(ExerciseFailure, match=r"within 1% of your answer but not within the 1e-6"):
        check_critical_euler_speed(lambda ts, p: (1 + 2e-5) * solution.critical_euler_speed(ts, p))


def test_table_i_for_another_car_fails():
    from mpcbook.params import VehicleParams

    with pytest.raises(ExerciseFailure, match=r"for a car with m = "):
        check_critical_euler_speed(lambda ts, p: solution.critical_euler_speed(ts, VehicleParams()))


def test_gain_with_wrong_sign_or_single_stage_is_explained():
    with pytest.raises(ExerciseFailure, match="opposite sign.*u = -K e"):
        check_finite_horizon_gain(lambda *args: -solution.finite_horizon_gain(*args))

    def one_stage(A, B, Q, R, P, N):
        return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)

    with pytest.raises(ExerciseFailure, match="last stage.*N times"):
        check_finite_horizon_gain(one_stage)


def test_gain_with_wrong_shape_is_explained():
    with pytest.raises(ExerciseFailure, match="one row per input"):
        check_finite_horizon_gain(lambda *args: solution.finite_horizon_gain(*args).T)


def test_understeer_factor_two_and_sign_are_explained():
    with pytest.raises(ExerciseFailure, match="factor of 2.*two tyres"):
        check_understeer_gradient(lambda p: 2.0 * solution.understeer_gradient(p))
    with pytest.raises(ExerciseFailure, match="wrong sign.*understeer"):
        check_understeer_gradient(lambda p: -solution.understeer_gradient(p))
    with pytest.raises(ExerciseFailure, match=r"K_us.*Table I"):
        check_understeer_gradient(lambda p: 1.1 * solution.understeer_gradient(p))
