"""Chapter 6's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_min_clearance,
    check_road_violation,
    check_solve_time_table,
)
from mpcbook.metrics import dense_path, path_clearance, road_violation, solve_time_stats

solution = load_solutions("ch06")


def test_checks_are_listed():
    assert CHECKS["ch06"] == ("check_min_clearance", "check_road_violation", "check_solve_time_table")


@pytest.mark.parametrize("seed", [0, 3])
def test_solutions_pass(seed):
    assert check_min_clearance(solution.min_clearance, seed=seed).passed
    assert check_road_violation(solution.road_violation, seed=seed).passed
    assert check_solve_time_table(solution.solve_time_table, seed=seed).passed


def _package_table(tn, tl):
    a, b = solve_time_stats(tn), solve_time_stats(tl)
    return [a["mean"], a["max"], a["min"]], [b["mean"], b["max"], b["min"]], a["mean"] / b["mean"]


@pytest.mark.parametrize("check, borrowed, name", [
    (check_min_clearance, lambda s, u, ts, ob: path_clearance(dense_path(s, u, ts)[:, :2], [ob])[0],
     "mpcbook.metrics.dense_path"),
    (check_road_violation, road_violation, "mpcbook.metrics.road_violation"),
    (check_solve_time_table, _package_table, "mpcbook.metrics.solve_time_stats"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 6\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_known_paths_agree_with_the_package(seed):
    """The check's closed-form clearances equal mpcbook.metrics on the same runs (its dense RK4 path)."""
    from mpcbook.constraints import Obstacle
    from mpcbook.exercises.ch06 import _cornering_pass, _straight_pass

    rng = np.random.default_rng(seed)
    for make in (_straight_pass, _cornering_pass):
        states, inputs, obstacle, expected, _ = make(rng)
        assert isinstance(obstacle, Obstacle)
        measured = path_clearance(dense_path(states, inputs, 0.05)[:, :2], [obstacle])[0]
        assert abs(measured - expected) < 1e-4
        at_samples = np.min(np.hypot(states[:, 0] - obstacle.x, states[:, 1] - obstacle.y)) - obstacle.radius
        assert at_samples > expected + 2e-3  # the samples alone would miss the closest approach


def test_clearance_at_samples_only_fails_with_the_reason():
    def at_samples(states, inputs, ts, obstacle):
        return float(np.min(np.hypot(states[:, 0] - obstacle.x, states[:, 1] - obstacle.y)) - obstacle.radius)

    with pytest.raises(ExerciseFailure, match="clearance at the samples only"):
        check_min_clearance(at_samples)


def test_swapped_road_widths_fail():
    def swapped(states, reference, R1, R2):
        return solution.road_violation(states, reference, R2, R1)

    with pytest.raises(ExerciseFailure, match="road_violation"):
        check_road_violation(swapped)


def test_median_instead_of_mean_and_inverted_ratio_fail():
    def median_rows(tn, tl):
        r = solution.solve_time_table(tn, tl)
        return np.array([np.median(tn), tn.max(), tn.min()]), r[1], r[2]

    with pytest.raises(ExerciseFailure, match="median"):
        check_solve_time_table(median_rows)

    def inverted(tn, tl):
        a, b, r = solution.solve_time_table(tn, tl)
        return a, b, 1 / r

    with pytest.raises(ExerciseFailure, match="inverse"):
        check_solve_time_table(inverted)


def test_unfilled_stub_is_reported_as_not_attempted():
    def stub(*args):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_road_violation(stub)
