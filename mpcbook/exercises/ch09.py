"""Checks for chapter 9, a moving obstacle.

* :func:`check_meeting_point`: where the car meets a moving obstacle on a timed reference
  (the reference row closest to the obstacle's centre at that row's time).
* :func:`check_moving_clearance`: the clearance of a path from a moving obstacle, between the
  path's points as well as at them (the relative path ``p(t) - c(t)`` is piecewise linear).

Where the expected values come from: cases built with a known answer. For the meeting point, a
straight road driven at constant speed and an obstacle on it at another constant speed, whose
meeting time is ``d / (v - v_o)`` (half the cases), and a curved road searched row by row with
scalar arithmetic (the other half). For the clearance, a relative path built around its closest
approach: one segment passes the centre at a chosen distance at a chosen interior point, every
other point is farther away, and the car's path is that relative path plus the moving centre.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..constraints import Obstacle
from ..reference import kinematic_reference
from ._checks import CheckResult, ExerciseFailure, as_array, call_student, seeded_rng
from ._registry import Exercise, exercise_check

__all__ = ["check_meeting_point", "check_moving_clearance"]

#: Chapter 9's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("9.1", "where the car meets it", "my_meeting_point", "check_meeting_point", points=2,
             forbidden=("mpcbook.constraints.meeting_point", "mpcbook.constraints.side_gaps",
                        "mpcbook.constraints.free_side", "mpcbook.blockage")),
    Exercise("9.2", "clearance to a moving disc", "my_moving_clearance", "check_moving_clearance", points=3,
             forbidden=("mpcbook.metrics", "mpcbook.constraints.obstacle_clearance")),
)

TS = 0.05


def _straight_case(rng: np.random.Generator) -> tuple[np.ndarray, Obstacle, int]:
    """A straight road at speed ``v`` and an obstacle starting ``d`` ahead on it at ``v_o < v``: they meet at
    ``t = d / (v - v_o)``, the row ``k = t / ts``, chosen here as a whole number of samples."""
    v, v_o = rng.uniform(8.0, 14.0), rng.uniform(-6.0, 6.0)
    k = int(rng.integers(40, 160))
    d = (v - v_o) * k * TS
    ang = rng.uniform(-math.pi, math.pi)
    e = np.array([math.cos(ang), math.sin(ang)])
    s = v * TS * np.arange(k + 80)
    ref = kinematic_reference(s * e[0], s * e[1], TS)
    start = d * e
    return ref, Obstacle(float(start[0]), float(start[1]), float(rng.uniform(0.5, 1.5)),
                         float(v_o * e[0]), float(v_o * e[1])), k


def _curved_case(rng: np.random.Generator) -> tuple[np.ndarray, Obstacle, int]:
    """A gently curved road and an obstacle crossing or following it; the row searched one by one."""
    n = int(rng.integers(120, 240))
    s = np.cumsum(np.full(n, rng.uniform(8.0, 14.0) * TS))
    ang, bend = rng.uniform(-math.pi, math.pi), rng.uniform(-0.002, 0.002)
    ref = kinematic_reference(s * math.cos(ang) - bend * s**2 * math.sin(ang),
                              s * math.sin(ang) + bend * s**2 * math.cos(ang), TS)
    j = int(rng.integers(20, n - 20))
    psi = ref[j, 4]
    tangent, normal = np.array([math.cos(psi), math.sin(psi)]), np.array([-math.sin(psi), math.cos(psi)])
    start = ref[j, :2] + rng.uniform(-2.0, 2.0) * normal
    vel = rng.uniform(-10.0, 8.0) * tangent + rng.uniform(-1.0, 1.0) * normal
    ob = Obstacle(float(start[0]), float(start[1]), float(rng.uniform(0.5, 1.5)), float(vel[0]), float(vel[1]))
    best, k_best = math.inf, -1
    for k in range(len(ref)):
        t = k * TS
        dist = math.hypot(ref[k, 0] - (ob.x + ob.vx * t), ref[k, 1] - (ob.y + ob.vy * t))
        if dist < best:
            best, k_best = dist, k
    return ref, ob, k_best


@exercise_check
def check_meeting_point(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(obstacle, reference, ts) -> (k, centre)``.

    ``k`` is the reference row minimising ``|r_k - c(k ts)|`` (row ``k`` is where the car should be
    at ``t = k ts``), ``centre`` the obstacle's centre ``c(k ts)`` (m). Exact row; centre to 1e-9 m.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        ref, ob, k_exp = (_straight_case if case % 2 == 0 else _curved_case)(rng)
        c_exp = np.array([ob.x + ob.vx * k_exp * TS, ob.y + ob.vy * k_exp * TS])
        what = (f"meeting_point (case {case}, obstacle at ({ob.x:.1f}, {ob.y:.1f}) m moving "
                f"({ob.vx:.1f}, {ob.vy:.1f}) m/s)")
        got = call_student(student_function, ob, ref.copy(), TS, what=what)
        try:
            k, centre = got
        except (TypeError, ValueError):
            raise ExerciseFailure(f"{what}: return two things, (k, centre)") from None
        centre = as_array(centre, (2,), f"{what}: the centre")
        if int(k) != k_exp:
            static = min(range(len(ref)), key=lambda i: math.hypot(ref[i, 0] - ob.x, ref[i, 1] - ob.y))
            hint = (" That is the row nearest to where the obstacle is at t = 0: compare row k with the obstacle's "
                    "centre at t = k ts." if int(k) == static and static != k_exp else "")
            raise ExerciseFailure(f"{what}: you returned row {int(k)}, expected row {k_exp}.{hint}")
        if not np.allclose(centre, c_exp, rtol=0, atol=1e-9):
            raise ExerciseFailure(f"{what}: row {k_exp} is right, but the centre ({centre[0]:.4f}, {centre[1]:.4f}) "
                                  f"m should be the obstacle's centre at t = {k_exp} ts: ({c_exp[0]:.4f}, "
                                  f"{c_exp[1]:.4f}) m")
    return CheckResult("check_meeting_point", cases, seed)


def _segment_distance(a: np.ndarray, b: np.ndarray, point: np.ndarray) -> float:
    """Distance from ``point`` to the segment ``a``-``b`` (scalar arithmetic)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    s = 0.0 if L2 == 0.0 else min(1.0, max(0.0, ((point[0] - a[0]) * dx + (point[1] - a[1]) * dy) / L2))
    return math.hypot(a[0] + s * dx - point[0], a[1] + s * dy - point[1])


def _clearance_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, Obstacle, float]:
    """A path, its times and a moving obstacle whose clearance is ``gap - radius`` by construction.

    The relative path ``q = p - c`` passes the origin at distance ``gap`` at an interior point of
    segment ``j``; its other points keep at least ``gap + 0.5`` m away (a wobble is added only where
    that holds).
    """
    n = int(rng.integers(6, 40))
    dt = rng.uniform(0.05, 0.4)
    times = dt * np.arange(n)
    j = int(rng.integers(1, n - 2))
    speed = rng.uniform(3.0, 15.0)  # relative speed along the segment
    heading = rng.uniform(-math.pi, math.pi)
    d = np.array([math.cos(heading), math.sin(heading)])
    normal = np.array([-d[1], d[0]])
    gap = rng.uniform(0.2, 2.0)
    frac = rng.uniform(0.2, 0.8)  # where on segment j the closest approach is
    t_close = times[j] + frac * dt
    q = np.array([(t - t_close) * speed * d + gap * normal for t in times])
    for i in range(n):  # wobble the points away from the origin, never closer than gap + 0.5 m
        if i in (j, j + 1):
            continue
        moved = q[i] + rng.normal(0.0, 0.3, 2)
        if np.hypot(*moved) > gap + 0.5 and np.hypot(*q[i]) > gap + 0.5:
            q[i] = moved
    best = min(_segment_distance(q[i], q[i + 1], np.zeros(2)) for i in range(n - 1))
    vel = rng.uniform(-8.0, 8.0, 2)
    c0 = rng.uniform(-50.0, 50.0, 2)
    radius = float(rng.uniform(0.3, 1.5))
    ob = Obstacle(float(c0[0]), float(c0[1]), radius, float(vel[0]), float(vel[1]))
    path = q + c0 + times[:, None] * vel
    return path, times, ob, best - radius


@exercise_check
def check_moving_clearance(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(path_xy, times, obstacle) -> clearance`` (m).

    The path is piecewise linear between its points (positions ``path_xy`` at ``times``, s), and the
    obstacle's centre moves linearly too: the clearance is the smallest distance between the car and
    the centre at the same time, minus the radius. Tolerance 1e-9 m.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        path, times, ob, expected = _clearance_case(rng)
        what = f"moving_clearance (case {case})"
        got = float(as_array(call_student(student_function, path.copy(), times.copy(), ob, what=what), (), what))
        if abs(got - expected) <= 1e-9:
            continue
        centre0 = np.array([ob.x, ob.y])
        frozen = min(_segment_distance(path[i], path[i + 1], centre0) for i in range(len(path) - 1)) - ob.radius
        centres = np.column_stack([ob.x + ob.vx * times, ob.y + ob.vy * times])
        points = float(np.min(np.hypot(*(path - centres).T)) - ob.radius)
        if abs(got - frozen) <= 1e-9:
            hint = " That is the clearance from the centre at t = 0: the centre moves."
        elif abs(got - points) <= 1e-9:
            hint = (" That is the clearance at the path's points only: between two points the relative position "
                    "p - c moves along a segment; take its distance from the origin.")
        else:
            hint = ""
        raise ExerciseFailure(f"{what}: you returned {got:.6f} m, expected {expected:.6f} m.{hint}")
    return CheckResult("check_moving_clearance", cases, seed)
