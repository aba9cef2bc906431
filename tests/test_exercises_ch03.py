"""Chapter 3's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import math

import numpy as np
import pytest

from mpcbook.constraints import road_halfspaces, tangent_halfspace
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ForbiddenCall,
    check_heading_reference,
    check_road_halfspaces,
    check_tangent_halfspace,
)
from mpcbook.reference import kinematic_reference

solution = load_solutions("ch03")


def test_checks_are_listed():
    assert CHECKS["ch03"] == ("check_heading_reference", "check_road_halfspaces", "check_tangent_halfspace")


@pytest.mark.parametrize("check, answer", [
    (check_heading_reference, solution.heading_reference),
    (check_road_halfspaces, solution.road_halfspaces),
    (check_tangent_halfspace, solution.tangent_halfspace),
])
@pytest.mark.parametrize("seed", [0, 5])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


def _package_tangent(obstacle, X, Y, psi, side):
    h = tangent_halfspace(obstacle, X, Y, psi, side)
    return h.a, h.b, h.c


@pytest.mark.parametrize("check, borrowed, name", [
    (check_heading_reference, lambda x, y: kinematic_reference(x, y, 0.05)[:, 4],
     "mpcbook.reference.kinematic_reference"),
    (check_road_halfspaces, road_halfspaces, "mpcbook.constraints.road_halfspaces"),
    (check_tangent_halfspace, _package_tangent, "mpcbook.constraints.tangent_halfspace"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 3\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


def test_the_obstacle_object_may_be_used():
    """Obstacle.center is a property of mpcbook.constraints: reading it is not calling the answer."""
    def with_center(obstacle, X, Y, psi, side):
        assert np.array_equal(obstacle.center, [obstacle.x, obstacle.y])
        return solution.tangent_halfspace(obstacle, X, Y, psi, side)

    assert check_tangent_halfspace(with_center).passed


def test_heading_by_turns_agrees_with_the_package():
    """The check's second construction of eq. (9) equals mpcbook.reference on its test roads."""
    from mpcbook.exercises.ch03 import _heading_by_turns, _test_roads

    for _, x, y in _test_roads(np.random.default_rng(3)):
        assert np.allclose(_heading_by_turns(x, y), kinematic_reference(x, y, 0.05)[:, 4], rtol=0, atol=1e-12)


def test_plain_arctan_fails_with_quadrant_hint():
    def arctan_ratio(x, y):
        psi = np.arctan(np.diff(y) / np.diff(x))
        return np.concatenate([2 * psi[:1] - psi[1:2], psi])

    with pytest.raises(ExerciseFailure, match="off by pi: arctan of the ratio loses the quadrant"):
        check_heading_reference(arctan_ratio)


def test_papers_reversed_differences_under_atan2_fail():
    def reversed_atan2(x, y):
        psi = np.unwrap(np.arctan2(-np.diff(y), -np.diff(x)))
        return np.concatenate([2 * psi[:1] - psi[1:2], psi])

    with pytest.raises(ExerciseFailure, match="off by pi"):
        check_heading_reference(reversed_atan2)


def test_missing_unwrap_fails_with_unwrap_hint():
    def no_unwrap(x, y):
        psi = np.arctan2(np.diff(y), np.diff(x))
        return np.concatenate([2 * psi[:1] - psi[1:2], psi])

    with pytest.raises(ExerciseFailure, match=r"multiple of 2 pi.*np\.unwrap"):
        check_heading_reference(no_unwrap)


def test_first_point_convention_is_named():
    def copy_first(x, y):  # psi_0 = psi_1: wrong on every curved road
        psi = solution.heading_reference(x, y)
        psi[0] = psi[1]
        return psi

    with pytest.raises(ExerciseFailure, match="only the first point is wrong"):
        check_heading_reference(copy_first)


def test_swapped_road_widths_fail():
    def swapped(X, Y, psi, R1, R2):
        return solution.road_halfspaces(X, Y, psi, R2, R1)

    with pytest.raises(ExerciseFailure, match=r"(inside the band but violates|outside the band but satisfies)"):
        check_road_halfspaces(swapped)


def test_scaled_rows_are_accepted():
    def scaled(X, Y, psi, R1, R2):
        G, h = solution.road_halfspaces(X, Y, psi, R1, R2)
        return 3.0 * G, 3.0 * h

    assert check_road_halfspaces(scaled).passed


def test_tangent_with_flipped_sign_contains_centre():
    def flipped(obstacle, X, Y, psi, side):
        a, b, c = solution.tangent_halfspace(obstacle, X, Y, psi, side)
        return -a, -b, -c

    with pytest.raises(ExerciseFailure, match="contains the obstacle's centre"):
        check_tangent_halfspace(flipped)


def test_tangent_on_wrong_side_is_caught():
    def wrong_side(obstacle, X, Y, psi, side):
        return solution.tangent_halfspace(obstacle, X, Y, psi, -side)

    with pytest.raises(ExerciseFailure, match="wrong side of the road"):
        check_tangent_halfspace(wrong_side)


def test_tangent_at_the_road_normal_point_is_not_the_construction():
    """Always touching at centre + radius n (ignoring where the reference point is) fails."""
    def normal_only(obstacle, X, Y, psi, side):
        n = side * np.array([-math.sin(psi), math.cos(psi)])
        return n[0], n[1], float(n @ obstacle.center + obstacle.radius)

    with pytest.raises(ExerciseFailure, match=r"m along the road from the reference point.*lateral line through the "
                                              r"reference point \(perpendicular to psi_ref\), on the free side"):
        check_tangent_halfspace(normal_only)


def test_line_through_centre_distance_is_reported():
    def too_far(obstacle, X, Y, psi, side):
        a, b, c = solution.tangent_halfspace(obstacle, X, Y, psi, side)
        return a, b, c + 0.5

    with pytest.raises(ExerciseFailure, match=r"stays 0\.5 m away from the circle"):
        check_tangent_halfspace(too_far)
