"""Chapter 9's exercise checks: the reference solutions pass, wrong answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.constraints import meeting_point
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_meeting_point,
    check_moving_clearance,
)
from mpcbook.metrics import path_clearance

solution = load_solutions("ch09")


def test_checks_are_listed():
    assert CHECKS["ch09"] == ("check_meeting_point", "check_moving_clearance")


@pytest.mark.parametrize("seed", [0, 5])
def test_solutions_pass(seed):
    assert check_meeting_point(solution.meeting_point, seed=seed).passed
    assert check_moving_clearance(solution.moving_clearance, seed=seed).passed


def test_judging_the_obstacle_at_t0_fails_with_the_reason():
    def at_start(obstacle, reference, ts):
        k = int(np.argmin(np.hypot(reference[:, 0] - obstacle.x, reference[:, 1] - obstacle.y)))
        return k, np.array([obstacle.x, obstacle.y])

    with pytest.raises(ExerciseFailure, match="where the obstacle is at t = 0"):
        check_meeting_point(at_start)

    def frozen(path, times, obstacle):
        return solution.moving_clearance(path, 0 * times, obstacle)

    with pytest.raises(ExerciseFailure, match="centre at t = 0"):
        check_moving_clearance(frozen)


def test_clearance_at_the_points_only_fails_with_the_reason():
    def points(path, times, obstacle):
        c = np.column_stack([obstacle.x + obstacle.vx * times, obstacle.y + obstacle.vy * times])
        return float(np.min(np.hypot(*(path - c).T)) - obstacle.radius)

    with pytest.raises(ExerciseFailure, match="points only"):
        check_moving_clearance(points)


def test_unfilled_stub_is_reported_as_not_attempted():
    def stub(*args):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_meeting_point(stub)


@pytest.mark.parametrize("check, borrowed, name", [
    (check_meeting_point, meeting_point, "mpcbook.constraints.meeting_point"),
    (check_moving_clearance, lambda path, times, ob: path_clearance(path, [ob], times)[0],
     "mpcbook.metrics.path_clearance"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 9\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_cases_built_with_a_known_answer_agree_with_the_package(seed):
    """The check's constructed answers equal what mpcbook computes on the same cases."""
    from mpcbook.exercises.ch09 import _clearance_case, _curved_case, _straight_case

    rng = np.random.default_rng(seed)
    for make in (_straight_case, _curved_case):
        ref, ob, k = make(rng)
        assert meeting_point(ob, ref, 0.05)[0] == k
    path, times, ob, expected = _clearance_case(rng)
    assert path_clearance(path, [ob], times)[0] == pytest.approx(expected, abs=1e-9)
