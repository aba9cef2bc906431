"""Checks for chapter 9, a moving obstacle.

* :func:`check_meeting_point`: where the car meets a moving obstacle on a timed reference
  (the reference row closest to the obstacle's centre at that row's time).
* :func:`check_moving_clearance`: the clearance of a path from a moving obstacle, between the
  path's points as well as at them (the relative path ``p(t) - c(t)`` is piecewise linear).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..constraints import Obstacle, meeting_point
from ..metrics import path_clearance
from ..reference import kinematic_reference
from ._checks import CheckResult, ExerciseFailure, as_array, call_student, seeded_rng

__all__ = ["check_meeting_point", "check_moving_clearance"]

TS = 0.05


def _reference(rng: np.random.Generator) -> np.ndarray:
    """A gently curved road, one point per sample at 8-14 m/s."""
    n = int(rng.integers(120, 240))
    s = np.cumsum(np.full(n, rng.uniform(8.0, 14.0) * TS))
    ang, bend = rng.uniform(-np.pi, np.pi), rng.uniform(-0.002, 0.002)
    x = s * np.cos(ang) - bend * s**2 * np.sin(ang)
    y = s * np.sin(ang) + bend * s**2 * np.cos(ang)
    return kinematic_reference(x, y, TS)


def _moving_obstacle(rng: np.random.Generator, reference: np.ndarray) -> Obstacle:
    j = int(rng.integers(20, len(reference) - 20))
    psi = reference[j, 4]
    speed = rng.uniform(-10.0, 8.0)  # along the road: slower car, or oncoming
    lateral = rng.uniform(-1.0, 1.0)
    start = reference[j, :2] + rng.uniform(-2.0, 2.0) * np.array([-np.sin(psi), np.cos(psi)])
    v = speed * np.array([np.cos(psi), np.sin(psi)]) + lateral * np.array([-np.sin(psi), np.cos(psi)])
    return Obstacle(float(start[0]), float(start[1]), float(rng.uniform(0.5, 1.5)), float(v[0]), float(v[1]))


def check_meeting_point(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(obstacle, reference, ts) -> (k, centre)``.

    ``k`` is the reference row minimising ``|r_k - c(k ts)|`` (row ``k`` is where the car should be
    at ``t = k ts``), ``centre`` the obstacle's centre ``c(k ts)`` (m). Exact row; centre to 1e-9 m.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        ref = _reference(rng)
        ob = _moving_obstacle(rng, ref)
        what = (f"meeting_point (case {case}, obstacle at ({ob.x:.1f}, {ob.y:.1f}) m moving "
                f"({ob.vx:.1f}, {ob.vy:.1f}) m/s)")
        got = call_student(student_function, ob, ref.copy(), TS, what=what)
        try:
            k, centre = got
        except (TypeError, ValueError):
            raise ExerciseFailure(f"{what}: return two things, (k, centre)") from None
        k_exp, c_exp = meeting_point(ob, ref, TS)
        centre = as_array(centre, (2,), f"{what}: the centre")
        if int(k) != k_exp:
            static = int(np.argmin(np.hypot(ref[:, 0] - ob.x, ref[:, 1] - ob.y)))
            hint = (" That is the row nearest to where the obstacle is at t = 0: compare row k with the obstacle's "
                    "centre at t = k ts." if int(k) == static and static != k_exp else "")
            raise ExerciseFailure(f"{what}: you returned row {int(k)}, expected row {k_exp}.{hint}")
        if not np.allclose(centre, c_exp, rtol=0, atol=1e-9):
            raise ExerciseFailure(f"{what}: row {k_exp} is right, but the centre {centre} should be the obstacle's "
                                  f"centre at t = {k_exp} ts: {c_exp}")
    return CheckResult("check_meeting_point", cases, seed)


def check_moving_clearance(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(path_xy, times, obstacle) -> clearance`` (m).

    The path is piecewise linear between its points (positions ``path_xy`` at ``times``, s), and the
    obstacle's centre moves linearly too: the clearance is the smallest distance between the car and
    the centre at the same time, minus the radius. Tolerance 1e-9 m.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        n = int(rng.integers(5, 40))
        dt = rng.uniform(0.05, 0.4)
        times = dt * np.arange(n)
        heading = rng.uniform(-np.pi, np.pi)
        v = rng.uniform(5.0, 15.0)
        path = np.column_stack([np.cos(heading), np.sin(heading)]) * (v * times)[:, None]
        path += rng.normal(0.0, 0.3, path.shape)  # a wobbly path
        j = int(rng.integers(1, n - 1))
        vel = rng.uniform(-8.0, 8.0, 2)
        # put the obstacle so that its centre passes close to the car between two points
        meet = 0.5 * (path[j] + path[j + 1]) + rng.uniform(-1.0, 1.0, 2)
        t_meet = 0.5 * (times[j] + times[j + 1])
        ob = Obstacle(*(meet - vel * t_meet), float(rng.uniform(0.3, 1.5)), *vel)
        what = f"moving_clearance (case {case})"
        got = float(as_array(call_student(student_function, path.copy(), times.copy(), ob, what=what), (), what))
        expected = path_clearance(path, [ob], times)[0]
        if abs(got - expected) <= 1e-9:
            continue
        frozen = path_clearance(path, [Obstacle(ob.x, ob.y, ob.radius)])[0]
        points = float(np.min(np.hypot(*(path - ob.center_at(times)).T)) - ob.radius)
        if abs(got - frozen) <= 1e-9:
            hint = " That is the clearance from the centre at t = 0: the centre moves."
        elif abs(got - points) <= 1e-9:
            hint = (" That is the clearance at the path's points only: between two points the relative position "
                    "p - c moves along a segment; take its distance from the origin.")
        else:
            hint = ""
        raise ExerciseFailure(f"{what}: you returned {got:.6f} m, expected {expected:.6f} m.{hint}")
    return CheckResult("check_moving_clearance", cases, seed)
