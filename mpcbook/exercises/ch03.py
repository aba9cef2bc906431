"""Checks for chapter 3, references and constraints (eq. 4-10).

* :func:`check_heading_reference`: ``psi_ref`` of eq. (9) (atan2 reading, unwrapped,
  first-point convention of :mod:`mpcbook.reference`: ``psi_ref_0 = 2 psi_ref_1 - psi_ref_2``).
* :func:`check_road_halfspaces`: the two half-spaces of eq. (6) describing the band of eq. (5).
* :func:`check_tangent_halfspace`: the tangent half-space of eq. (8) on the free side.

Where the expected values come from: the heading is built a second way, as the first
segment's direction plus the running sum of the turning angles between segments (which is
continuous by construction); the half-spaces are tested on points whose lateral offset is
known because the check placed them; the tangent by its properties (it excludes the disc,
touches the circle, on the free side, on the lateral line through the reference point).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..constraints import Obstacle
from ._checks import CheckResult, ExerciseFailure, as_array, call_student, seeded_rng
from ._registry import Exercise, exercise_check

__all__ = ["check_heading_reference", "check_road_halfspaces", "check_tangent_halfspace"]

#: Chapter 3's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("3.1", "heading reference", "my_heading_reference", "check_heading_reference", points=2,
             forbidden=("mpcbook.reference",)),
    Exercise("3.2", "road half-spaces", "my_road_halfspaces", "check_road_halfspaces", points=2,
             forbidden=("mpcbook.constraints.road_halfspaces", "mpcbook.constraints.lateral_error",
                        "mpcbook.constraints.in_road_band", "mpcbook.controllers")),
    Exercise("3.3", "tangent half-space", "my_tangent_halfspace", "check_tangent_halfspace", points=3,
             forbidden=("mpcbook.constraints.tangent_halfspace", "mpcbook.constraints.tangent_halfspaces",
                        "mpcbook.constraints.TangentHalfspace", "mpcbook.controllers")),
)


def _test_roads(rng: np.random.Generator) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Seeded roads: straight lines in all four quadrants, a circle driven 1.5 times, a wiggle."""
    roads = []
    for angle in rng.uniform(-math.pi, math.pi, 3).tolist() + [0.75 * math.pi, -0.6 * math.pi]:
        s = np.cumsum(rng.uniform(0.3, 1.0, 30))
        roads.append((f"a straight road heading {math.degrees(angle):.1f} deg",
                      rng.uniform(-50, 50) + s * math.cos(angle), rng.uniform(-50, 50) + s * math.sin(angle)))
    theta = np.linspace(0.0, 3.0 * math.pi, 120)
    roads.append(("a counter-clockwise circle of radius 20 m driven 1.5 times",
                  20.0 * np.cos(theta), 20.0 * np.sin(theta)))
    x = np.cumsum(rng.uniform(0.5, 1.5, 80))
    roads.append(("a wiggly road", x, 5.0 * np.sin(0.2 * x) + rng.uniform(-0.2, 0.2, 80)))
    x = -np.cumsum(rng.uniform(0.5, 1.5, 60))
    roads.append(("a wiggly road driven towards -X", x, 4.0 * np.sin(0.3 * x)))
    return roads


def _heading_by_turns(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Heading of each point: first segment's direction plus the summed turns between segments."""
    d = np.diff(x) + 1j * np.diff(y)
    psi = np.angle(d[0]) + np.concatenate([[0.0], np.cumsum(np.angle(d[1:] / d[:-1]))])  # points 1 .. n-1
    return np.concatenate([[2.0 * psi[0] - psi[1]], psi])


@exercise_check
def check_heading_reference(student_function: Callable, seed: int = 0) -> CheckResult:
    """Check ``student_function(x, y) -> psi_ref`` (rad, shape (n,)) against eq. (9).

    ``psi_ref_k = atan2(Y_k - Y_{k-1}, X_k - X_{k-1})`` for ``k >= 1``, unwrapped so it is
    continuous, and ``psi_ref_0 = 2 psi_ref_1 - psi_ref_2`` (the heading sequence continued
    linearly, as :func:`mpcbook.reference.kinematic_reference` does). Tolerance 1e-9 rad.
    """
    roads = _test_roads(seeded_rng(seed))
    for name, x, y in roads:
        what = f"psi_ref(x, y) on {name}"
        got = as_array(call_student(student_function, x.copy(), y.copy(), what=what), x.shape, what)
        expected = _heading_by_turns(x, y)
        err = got - expected
        bad = np.abs(err) > 1e-9
        if not np.any(bad):
            continue
        k = int(np.argmax(bad))
        if k == 0 and not np.any(bad[1:]):
            hint = ("only the first point is wrong: there is no k - 1 there; the convention continues "
                    "the heading linearly, psi_ref_0 = 2 psi_ref_1 - psi_ref_2.")
        elif np.isclose(abs(err[k]), math.pi, atol=1e-6):
            hint = ("off by pi: arctan of the ratio loses the quadrant (and eq. (9)'s reversed differences "
                    "Y_{k-1} - Y_k flip the direction under atan2); use atan2(Y_k - Y_{k-1}, X_k - X_{k-1}).")
        elif np.isclose(abs(err[k]) / (2 * math.pi), round(abs(err[k]) / (2 * math.pi)), atol=1e-6):
            hint = ("off by a multiple of 2 pi: the heading must be continuous (np.unwrap), or the "
                    "controller sees a 2 pi jump in psi - psi_ref.")
        else:
            hint = "psi_ref_k is the direction of the segment from point k - 1 to point k."
        raise ExerciseFailure(f"{what}: psi_ref[{k}] is {got[k]:.6g} rad, expected {expected[k]:.6g} rad "
                              f"(off by {err[k]:+.3g}; {int(bad.sum())} of {x.size} wrong): {hint}")
    return CheckResult("check_heading_reference", len(roads), seed)


@exercise_check
def check_road_halfspaces(student_function: Callable, seed: int = 0, cases: int = 100,
                          points: int = 60) -> CheckResult:
    """Check ``student_function(X_ref, Y_ref, psi_ref, R1, R2) -> (G, h)`` of eq. (6).

    ``G [X, Y] <= h`` (G 2 x 2, h of length 2) must hold for every point of the straight
    band ``-R1 <= e_lat <= R2`` of eq. (4)-(5) around the reference line and fail for every
    point at least 1 cm outside it. Any positive scaling of a row is accepted.
    """
    rng = seeded_rng(seed)
    for i in range(cases):
        Xr, Yr = rng.uniform(-100, 100, 2)
        psir = rng.uniform(-math.pi, math.pi)
        R1, R2 = rng.uniform(0.5, 5.0, 2)
        case = (f"case {i}: reference ({Xr:.4g}, {Yr:.4g}) m, psi_ref = {psir:.4g} rad, "
                f"R1 = {R1:.3g} m (right), R2 = {R2:.3g} m (left)")
        got = call_student(student_function, float(Xr), float(Yr), float(psir), float(R1), float(R2),
                           what="road_halfspaces(...)")
        if not isinstance(got, (tuple, list)) or len(got) != 2:
            raise ExerciseFailure("road_halfspaces(...) must return (G, h)")
        G = as_array(got[0], (2, 2), "G")
        h = as_array(got[1], (2,), "h")
        t = np.array([math.cos(psir), math.sin(psir)])
        n = np.array([-math.sin(psir), math.cos(psir)])
        along = rng.uniform(-30, 30, points)
        inside = rng.uniform(-R1, R2, points)
        inside[:2] = (-R1, R2)  # the edges themselves belong to the band
        outside = np.where(rng.random(points) < 0.5, -R1 - rng.uniform(0.01, 5, points),
                           R2 + rng.uniform(0.01, 5, points))
        tol = 1e-9 * (1.0 + np.abs(h))
        for e_set, should_hold in ((inside, True), (outside, False)):
            P = np.array([Xr, Yr]) + np.outer(along, t) + np.outer(e_set, n)
            holds = np.all(P @ G.T <= h + tol, axis=1)
            wrong = np.nonzero(holds != should_hold)[0]
            if wrong.size:
                j = int(wrong[0])
                e = float(e_set[j])  # the lateral offset the check gave the point
                where = f"{abs(e):.3g} m to the {'left' if e > 0 else 'right'} of the reference line"
                verdict = "inside the band but violates" if should_hold else "outside the band but satisfies"
                raise ExerciseFailure(
                    f"The point ({P[j, 0]:.4g}, {P[j, 1]:.4g}), {where} (e_lat = {e:.3g} m), is {verdict} "
                    f"your G [X, Y] <= h ({case}). Eq. (5) is -R1 <= e_lat <= R2 with e_lat of eq. (4), "
                    "positive to the left.")
    return CheckResult("check_road_halfspaces", cases, seed)


@exercise_check
def check_tangent_halfspace(student_function: Callable, seed: int = 0, cases: int = 100) -> CheckResult:
    """Check ``student_function(obstacle, X_ref, Y_ref, psi_ref, side) -> (a, b, c)`` of eq. (8).

    ``a X + b Y >= c`` must exclude the whole disc, touch the circle at one point, and
    touch it where the lateral line through the reference point (perpendicular to
    ``psi_ref``) meets the circle on the free side (``side`` +1 left, -1 right). The
    reference points are inside the disc, at most ``radius sin(60 deg)`` along the road
    from the centre (so the tilt limit of :func:`mpcbook.constraints.tangent_halfspace`
    never applies). Any positive scaling of ``(a, b, c)`` is accepted.
    """
    rng = seeded_rng(seed)
    for i in range(cases):
        obs = Obstacle(float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)), float(rng.uniform(0.5, 3.0)))
        psir = float(rng.uniform(-math.pi, math.pi))
        side = int(rng.choice([1, -1]))
        t = np.array([math.cos(psir), math.sin(psir)])
        n_left = np.array([-math.sin(psir), math.cos(psir)])
        s = rng.uniform(-0.99, 0.99) * obs.radius * math.sin(math.radians(60.0))
        e = rng.uniform(-1, 1) * math.sqrt(obs.radius**2 - s**2) * 0.9
        ref = obs.center + s * t + e * n_left
        case = (f"case {i}: obstacle ({obs.x:.4g}, {obs.y:.4g}) m, radius {obs.radius:.3g} m; reference "
                f"({ref[0]:.4g}, {ref[1]:.4g}) m, psi_ref = {psir:.4g} rad; free side "
                f"{'left (+1)' if side == 1 else 'right (-1)'}")
        got = call_student(student_function, obs, float(ref[0]), float(ref[1]), psir, side,
                           what="tangent_halfspace(...)")
        abc = as_array(got, (3,), "(a, b, c)")
        norm = math.hypot(abc[0], abc[1])
        if norm < 1e-12:
            raise ExerciseFailure(f"(a, b) = (0, 0) is not a half-space ({case})")
        nu, c = abc[:2] / norm, abc[2] / norm
        margin = float(nu @ obs.center + obs.radius - c)  # > 0: the half-space cuts into the disc
        if float(nu @ obs.center) >= c:
            raise ExerciseFailure(f"Your half-space a X + b Y >= c contains the obstacle's centre ({case}): "
                                  "the safe side must be away from the disc; check the sign of (a, b, c).")
        if margin > 1e-9 * (1.0 + abs(c)):
            raise ExerciseFailure(f"Your half-space cuts {margin:.3g} m into the disc ({case}): a tangent line "
                                  "is at distance radius from the centre.")
        if margin < -1e-9 * (1.0 + abs(c)):
            raise ExerciseFailure(f"Your line stays {-margin:.3g} m away from the circle ({case}): a tangent "
                                  "touches it (distance from the centre = radius).")
        touch = obs.center + obs.radius * nu
        if side * float(n_left @ (touch - obs.center)) <= 0:
            raise ExerciseFailure(f"Your tangent touches the circle at ({touch[0]:.4g}, {touch[1]:.4g}), on the "
                                  f"wrong side of the road ({case}): the car must pass on the free side.")
        offset = float(t @ (touch - ref))  # along the road from the reference point: 0 on the lateral line
        if abs(offset) > 1e-7 * (1.0 + obs.radius):
            raise ExerciseFailure(
                f"Your tangent touches the circle at ({touch[0]:.4g}, {touch[1]:.4g}), {offset:+.3g} m along the "
                "road from the reference point; the construction touches it on the lateral line through the "
                f"reference point (perpendicular to psi_ref), on the free side ({case}).")
    return CheckResult("check_tangent_halfspace", cases, seed)
