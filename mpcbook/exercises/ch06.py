"""Checks for chapter 6, reproducing the paper: the figures of merit of ``result.json``.

* :func:`check_min_clearance`: the clearance along the **continuous** plant path, not only
  at the samples (``min_clearance_m`` of ``result.json``, docs/file-formats.md).
* :func:`check_road_violation`: how far eq. (4) at the samples leaves ``[-R_1, R_2]``.
* :func:`check_solve_time_table`: a row of Tables III/IV (average, maximum, minimum) and
  the NMPC / LPVMPC ratio the paper quotes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..constraints import Obstacle
from ..metrics import dense_path, path_clearance, road_violation
from ..reference import kinematic_reference
from ._checks import CheckResult, ExerciseFailure, as_array, call_student, seeded_rng

__all__ = ["check_min_clearance", "check_road_violation", "check_solve_time_table"]


def _straight_pass(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, Obstacle, str]:
    """A car driving straight past a disc whose samples clear it but whose path between them may not."""
    v, ts = rng.uniform(10, 15), 0.05
    n = 12
    y0 = rng.uniform(0.2, 1.0)
    states = np.column_stack([v * ts * np.arange(n + 1), np.full(n + 1, y0), np.full(n + 1, v),
                              np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)])
    k = int(rng.integers(3, n - 3))
    cx = 0.5 * (states[k, 0] + states[k + 1, 0])  # centre between two samples
    half = 0.5 * v * ts
    r = float(np.hypot(half, y0) - rng.uniform(0.005, 0.02))  # both samples outside, the chord inside
    return states, np.zeros((n, 2)), Obstacle(float(cx), 0.0, r), f"a straight pass at {v:.1f} m/s, y = {y0:.2f} m"


def _curved_pass(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, Obstacle, str]:
    from ..model import simulate_inputs

    n = 30
    u = np.column_stack([rng.uniform(-0.1, 0.1) + 0.05 * np.sin(np.arange(n) / 4.0), rng.uniform(-1, 1, n)])
    states = simulate_inputs(np.array([0.0, 0.0, rng.uniform(8, 14), 0.0, 0.0, 0.0]), u, 0.05)
    j = int(rng.integers(5, n - 5))
    ob = Obstacle(float(states[j, 0] + rng.uniform(-0.5, 0.5)), float(states[j, 1] + rng.uniform(0.8, 2.0)),
                  float(rng.uniform(0.5, 1.2)))
    return states, u, ob, "a curved path under changing inputs"


def check_min_clearance(student_function: Callable, seed: int = 0, cases: int = 8) -> CheckResult:
    """Check ``student_function(states, inputs, ts, obstacle) -> clearance`` (m).

    The clearance is the smallest distance from the obstacle centre to the plant path
    **between** the samples (re-integrated from each sample under its held input), minus the
    radius. Tolerance 2 mm.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        states, inputs, ob, name = (_straight_pass if case % 2 == 0 else _curved_pass)(rng)
        what = f"min_clearance on {name} (case {case})"
        got = as_array(call_student(student_function, states.copy(), inputs.copy(), 0.05, ob, what=what), (), what)
        expected = path_clearance(dense_path(states, inputs, 0.05)[:, :2], [ob])[0]
        at_samples = float(np.min(np.hypot(states[:, 0] - ob.x, states[:, 1] - ob.y)) - ob.radius)
        if abs(float(got) - expected) <= 2e-3:
            continue
        if abs(float(got) - at_samples) <= 1e-6 and abs(at_samples - expected) > 2e-3:
            raise ExerciseFailure(
                f"{what}: you returned {float(got):.4f} m, the clearance at the samples only; between two samples "
                f"the car comes to {expected:.4f} m. Re-integrate each interval (e.g. mpcbook.metrics.dense_path "
                "or solve_ivp under the held input) and measure the distance to the segments between the points.")
        raise ExerciseFailure(f"{what}: you returned {float(got):.4f} m, expected {expected:.4f} m "
                              "(distance from the centre to the path, minus the radius).")
    return CheckResult("check_min_clearance", cases, seed)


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
        expected = road_violation(states, ref, R1, R2)
        if abs(got - expected) > 1e-9:
            hint = ""
            if got < 0:
                hint = " The violation is never negative: 0 when the car stays inside the band."
            elif expected == 0.0:
                hint = " The car never left the band here: check which side R1 (right, negative e) and R2 are on."
            raise ExerciseFailure(f"{what}: you returned {got:.6f} m, expected {expected:.6f} m.{hint}")
    return CheckResult("check_road_violation", cases, seed)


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
            expected = np.array([t.mean(), t.max(), t.min()])
            if not np.allclose(row, expected, rtol=1e-12, atol=0):
                if np.allclose(row, [np.median(t), t.max(), t.min()], rtol=1e-12):
                    raise ExerciseFailure(f"{what}: the {label} 'average' is the median; Tables III/IV give the mean.")
                raise ExerciseFailure(f"{what}: the {label} row is {row}, expected (average, maximum, minimum) "
                                      f"= {expected}")
        exp_ratio = tn.mean() / tl.mean()
        if not np.isclose(float(ratio), exp_ratio, rtol=1e-12):
            hint = " (that is the inverse)" if np.isclose(float(ratio), 1 / exp_ratio, rtol=1e-9) else ""
            raise ExerciseFailure(f"{what}: ratio {float(ratio):.4g}, expected NMPC average / LPVMPC average "
                                  f"= {exp_ratio:.4g}{hint}")
    return CheckResult("check_solve_time_table", cases, seed)
