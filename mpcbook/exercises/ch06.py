"""Checks for chapter 6, reproducing the paper: the figures of merit of ``result.json``.

* :func:`check_min_clearance`: the clearance along the **continuous** plant path, not only
  at the samples (``min_clearance_m`` of ``result.json``).
* :func:`check_road_violation`: how far eq. (4) at the samples leaves ``[-R_1, R_2]``.
* :func:`check_solve_time_table`: a row of Tables III/IV (average, maximum, minimum) and
  the NMPC / LPVMPC ratio the paper quotes.

Where the expected values come from: runs whose exact path is known in closed form (a
straight pass, and steady cornering, where the centre of gravity moves on a circle), so the
true clearance is geometry; lateral errors the check itself put into the states; Python's
:mod:`statistics` for the table.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable

import numpy as np

from ..analysis import steady_cornering
from ..constraints import Obstacle
from ..reference import kinematic_reference
from ._checks import CheckResult, ExerciseFailure, as_array, call_student, seeded_rng
from ._registry import Exercise, exercise_check

__all__ = ["check_min_clearance", "check_road_violation", "check_solve_time_table"]

#: Chapter 6's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("6.1", "clearance along the continuous path", "my_min_clearance", "check_min_clearance", points=3,
             forbidden=("mpcbook.metrics",)),
    Exercise("6.2", "road violation", "my_road_violation", "check_road_violation", points=2,
             forbidden=("mpcbook.metrics", "mpcbook.constraints.lateral_error", "mpcbook.constraints.in_road_band")),
    Exercise("6.3", "a row of Tables III/IV", "my_solve_time_table", "check_solve_time_table", points=1,
             forbidden=("mpcbook.metrics", "mpcbook.report")),
)

_TS = 0.05


def _straight_pass(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, Obstacle, float, str]:
    """A car driving straight past a disc whose samples clear it but whose path between them does not.

    The path is the line ``Y = y0``; the disc's centre is on ``Y = 0`` between two samples, so
    the true clearance is ``y0 - radius`` (negative: the path cuts the disc).
    """
    v, n = rng.uniform(10, 15), 12
    y0 = rng.uniform(0.2, 1.0)
    states = np.column_stack([v * _TS * np.arange(n + 1), np.full(n + 1, y0), np.full(n + 1, v),
                              np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)])
    k = int(rng.integers(3, n - 3))
    cx = 0.5 * (states[k, 0] + states[k + 1, 0])  # centre between two samples
    r = float(np.hypot(0.5 * v * _TS, y0) - rng.uniform(0.005, 0.02))  # both samples outside, the chord inside
    return states, np.zeros((n, 2)), Obstacle(float(cx), 0.0, r), y0 - r, f"a straight pass at {v:.1f} m/s"


def _cornering_pass(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, Obstacle, float, str]:
    """Steady cornering (constant inputs from the steady state): the centre of gravity moves on a circle.

    With body-frame speeds ``(vx, vy)`` and yaw rate ``omega`` constant, the world velocity turns at
    ``omega``: the path is a circle of radius ``V / omega`` (``V = |(vx, vy)|``). The disc's centre
    is put on the ray from the circle's centre through the path between two samples, so the true
    clearance is known.
    """
    n = 30
    point = steady_cornering(rng.uniform(8.0, 14.0), rng.choice([-1.0, 1.0]) * rng.uniform(0.02, 0.08))
    vx, vy, omega = point.z[2], point.z[3], point.z[5]
    psi0 = rng.uniform(-np.pi, np.pi)
    t = _TS * np.arange(n + 1)
    radius = np.hypot(vx, vy) / omega  # signed: negative for a right turn
    theta = psi0 + np.arctan2(vy, vx) + omega * t  # direction of travel
    centre = -radius * np.array([np.sin(theta[0]), -np.cos(theta[0])])  # the path starts at the origin
    xy = centre + radius * np.column_stack([np.sin(theta), -np.cos(theta)])
    states = np.column_stack([xy, np.full(n + 1, vx), np.full(n + 1, vy), psi0 + omega * t, np.full(n + 1, omega)])
    inputs = np.tile(point.u, (n, 1))
    k = int(rng.integers(8, n - 8))
    mid = centre + radius * np.array([np.sin(theta[k] + omega * _TS / 2), -np.cos(theta[k] + omega * _TS / 2)])
    ray = (mid - centre) / np.hypot(*(mid - centre))
    r, gap = float(rng.uniform(0.5, 1.2)), float(rng.uniform(-0.02, 0.04))
    side = rng.choice([-1.0, 1.0])  # outside or inside the circle
    obstacle_centre = centre + ray * (abs(radius) + side * (r + gap))
    return (states, inputs, Obstacle(float(obstacle_centre[0]), float(obstacle_centre[1]), r), gap,
            f"steady cornering at {vx:.1f} m/s on a circle of radius {abs(radius):.1f} m")


@exercise_check
def check_min_clearance(student_function: Callable, seed: int = 0, cases: int = 8) -> CheckResult:
    """Check ``student_function(states, inputs, ts, obstacle) -> clearance`` (m).

    ``states`` (K + 1, 6), ``inputs`` (K, 2), ``ts`` in s, ``obstacle`` with ``.x``, ``.y``,
    ``.radius`` (m). The clearance is the smallest distance from the obstacle centre to the
    plant path **between** the samples (each interval driven from its sample under its held
    input), minus the radius. Cases: straight passes and steady cornering, where the path is
    known exactly. Tolerance 2 mm.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        states, inputs, ob, expected, name = (_straight_pass if case % 2 == 0 else _cornering_pass)(rng)
        what = f"min_clearance on {name} (case {case})"
        got = as_array(call_student(student_function, states.copy(), inputs.copy(), _TS, ob, what=what), (), what)
        at_samples = float(np.min(np.hypot(states[:, 0] - ob.x, states[:, 1] - ob.y)) - ob.radius)
        if abs(float(got) - expected) <= 2e-3:
            continue
        if abs(float(got) - at_samples) <= 1e-6 and abs(at_samples - expected) > 2e-3:
            raise ExerciseFailure(
                f"{what}: you returned {float(got):.4f} m, the clearance at the samples only; between two samples "
                f"the car comes to {expected:.4f} m. Re-integrate each interval under its held input (e.g. "
                "scipy.integrate.solve_ivp with mpcbook.model.dynamics) and measure the distance to the path between "
                "the points.")
        raise ExerciseFailure(f"{what}: you returned {float(got):.4f} m, expected {expected:.4f} m "
                              "(distance from the centre to the path, minus the radius).")
    return CheckResult("check_min_clearance", cases, seed)


@exercise_check
def check_road_violation(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(states, reference, R1, R2) -> violation`` (m, >= 0).

    ``e = -sin(psi_ref)(X - X_ref) + cos(psi_ref)(Y - Y_ref)`` (eq. 4) at each sample against
    the reference row of the same sample; the violation is how far ``e`` leaves ``[-R1, R2]``,
    0 when it never does. Tolerance 1e-9 m.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        n = 40
        s = np.cumsum(rng.uniform(0.4, 0.8, n))
        ang = rng.uniform(-np.pi, np.pi)
        curve = rng.uniform(-0.01, 0.01)
        x, y = s * np.cos(ang) - curve * s**2 * np.sin(ang), s * np.sin(ang) + curve * s**2 * np.cos(ang)
        ref = kinematic_reference(x, y, 0.05)
        R1, R2 = rng.uniform(0.5, 2), rng.uniform(1, 4)
        e = rng.uniform(-R1, R2, n) * (1.0 if case % 3 else 1.3)  # some cases leave the band
        states = ref.copy()
        states[:, 0] += -np.sin(ref[:, 4]) * e
        states[:, 1] += np.cos(ref[:, 4]) * e
        what = f"road_violation (case {case}, R1 = {R1:.2f}, R2 = {R2:.2f})"
        got = float(as_array(call_student(student_function, states.copy(), ref.copy(), R1, R2, what=what), (), what))
        expected = max(0.0, float(np.max(e - R2)), float(np.max(-R1 - e)))  # e is known: the check put it there
        if abs(got - expected) > 1e-9:
            hint = ""
            if got < 0:
                hint = " The violation is never negative: 0 when the car stays inside the band."
            elif expected == 0.0:
                hint = " The car never left the band here: check which side R1 (right, negative e) and R2 are on."
            raise ExerciseFailure(f"{what}: you returned {got:.6f} m, expected {expected:.6f} m.{hint}")
    return CheckResult("check_road_violation", cases, seed)


@exercise_check
def check_solve_time_table(student_function: Callable, seed: int = 0, cases: int = 10) -> CheckResult:
    """Check ``student_function(nmpc_times, lpvmpc_times) -> (nmpc_row, lpvmpc_row, ratio)``.

    Each row is ``(average, maximum, minimum)`` in s (Tables III/IV); ``ratio`` is the NMPC's
    average over the LPVMPC's (the paper: 39x and 109x). Tolerance 1e-12 relative.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        tn = rng.lognormal(np.log(0.01), 0.5, int(rng.integers(5, 300)))
        tl = rng.lognormal(np.log(0.002), 0.5, int(rng.integers(5, 300)))
        what = f"solve_time_table (case {case})"
        got = call_student(student_function, tn.copy(), tl.copy(), what=what)
        try:
            nrow, lrow, ratio = got
        except (TypeError, ValueError):
            raise ExerciseFailure(f"{what}: return three things, (nmpc_row, lpvmpc_row, ratio)") from None
        for label, row, t in (("NMPC", nrow, tn), ("LPVMPC", lrow, tl)):
            row = as_array(row, (3,), f"{what}: the {label} row")
            expected = np.array([statistics.fmean(t), max(t), min(t)])
            if not np.allclose(row, expected, rtol=1e-12, atol=0):
                if np.allclose(row, [statistics.median(t), max(t), min(t)], rtol=1e-12):
                    raise ExerciseFailure(f"{what}: the {label} 'average' is the median; Tables III/IV give the mean.")
                raise ExerciseFailure(f"{what}: the {label} row is {row}, expected (average, maximum, minimum) "
                                      f"= {expected}")
        exp_ratio = statistics.fmean(tn) / statistics.fmean(tl)
        if not np.isclose(float(ratio), exp_ratio, rtol=1e-12):
            hint = " (that is the inverse)" if np.isclose(float(ratio), 1 / exp_ratio, rtol=1e-9) else ""
            raise ExerciseFailure(f"{what}: ratio {float(ratio):.4g}, expected NMPC average / LPVMPC average "
                                  f"= {exp_ratio:.4g}{hint}")
    return CheckResult("check_solve_time_table", cases, seed)
