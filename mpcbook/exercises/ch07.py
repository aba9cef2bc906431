"""Checks for chapter 7, linearised stability with python-control.

* :func:`check_critical_euler_speed`: the speed below which forward Euler at ``ts`` makes the
  lateral modes unstable (docs/paper-notes.md, euler-low-speed), by a root finder.
* :func:`check_finite_horizon_gain`: the unconstrained MPC's gain ``K_0`` by backward Riccati
  recursion (``u_0 = -K_0 e_0``).
* :func:`check_understeer_gradient`: ``K_us`` of the bicycle model of eq. (3), for Table I and
  for seeded other cars, understeering and oversteering.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..analysis import critical_euler_speed, finite_horizon_gain, lateral_matrices, understeer_gradient
from ..params import VehicleParams
from ._checks import CheckResult, ExerciseFailure, as_array, assert_close, call_student, seeded_rng

__all__ = ["check_critical_euler_speed", "check_finite_horizon_gain", "check_understeer_gradient"]


def _euler_rho(vx: float, ts: float) -> float:
    A, _ = lateral_matrices(vx)
    return float(np.max(np.abs(np.linalg.eigvals(np.eye(2) + ts * A))))


def check_critical_euler_speed(student_function: Callable, seed: int = 0, cases: int = 6) -> CheckResult:
    """Check ``student_function(ts) -> vx_c`` (m/s) on seeded sample times in [0.01, 0.1] s.

    ``vx_c`` is where the spectral radius of the lateral block ``I + ts A_lat(vx)`` crosses 1:
    above 1 just below ``vx_c``, below 1 just above it. Tolerance: 1e-6 relative.
    """
    rng = seeded_rng(seed)
    sample_times = np.concatenate([[0.05], rng.uniform(0.01, 0.1, cases - 1)])
    for ts in sample_times:
        what = f"critical_euler_speed(ts={ts:.4g})"
        got = float(as_array(call_student(student_function, float(ts), what=what), (), what))
        expected = critical_euler_speed(float(ts))
        if got <= 0.0:
            raise ExerciseFailure(f"{what} returned {got:.6g} m/s; a critical speed is positive.")
        if not np.isclose(got, expected, rtol=1e-6):
            below, above = _euler_rho(0.99 * got, ts), _euler_rho(1.01 * got, ts)
            hint = (f"Around your answer the spectral radius of I + ts A_lat is {below:.4f} at 1% below and "
                    f"{above:.4f} at 1% above; ")
            if below < 1.0 and above < 1.0:
                hint += "both are stable, so your speed is too high: search lower speeds."
            elif below > 1.0 and above > 1.0:
                hint += "both are unstable, so your speed is too low: search higher speeds."
            else:
                hint += "the crossing is there but not found precisely: tighten the root finder's tolerance."
            hint += (" Use only the (vy, omega) block: X, Y and psi are integrators at 1 in any "
                     "discretisation, so the full 6 x 6 matrix never has a spectral radius below 1.")
            raise ExerciseFailure(f"{what} returned {got:.6g} m/s, expected {expected:.6g} m/s. {hint}")
    return CheckResult("check_critical_euler_speed", len(sample_times), seed)


def _random_system(rng: np.random.Generator) -> tuple:
    n, m = int(rng.integers(2, 6)), int(rng.integers(1, 3))
    A = rng.normal(size=(n, n)) * 0.6 + np.eye(n) * rng.uniform(0.5, 1.1)
    B = rng.normal(size=(n, m))
    Lq = rng.normal(size=(n, n))
    Q = Lq @ Lq.T + 0.1 * np.eye(n)
    R = np.diag(rng.uniform(0.05, 2.0, m))
    P = np.diag(rng.uniform(0.0, 20.0, n))
    N = int(rng.integers(1, 12))
    return A, B, Q, R, P, N


def check_finite_horizon_gain(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(A, B, Q, R, P, N) -> K_0`` (m x n), the first-stage gain.

    ``u_0 = -K_0 e_0`` minimises ``e_N' P e_N + sum_{i<N} e_i' Q e_i + u_i' R u_i`` subject to
    ``e_{i+1} = A e_i + B u_i``. Seeded random systems (2-5 states, 1-2 inputs, N from 1 to 11)
    and the paper's LPV error model at 13 m/s; tolerance 1e-8 relative.
    """
    from ..analysis import tracking_error_model
    from ..params import MPCParams

    rng = seeded_rng(seed)
    mpc = MPCParams()
    paper = tracking_error_model(13.0, mpc.ts)
    systems = [(paper.A, paper.B, mpc.Q_matrix, mpc.R_matrix, mpc.P_matrix, mpc.horizon)]
    systems += [_random_system(rng) for _ in range(cases - 1)]
    for i, (A, B, Q, R, P, N) in enumerate(systems):
        what = f"finite_horizon_gain(A, B, Q, R, P, N={N})"
        case = "the paper's LPV model at 13 m/s, N = 8, P = Q" if i == 0 else \
            f"random case {i} ({A.shape[0]} states, {B.shape[1]} input{'s' if B.shape[1] > 1 else ''})"
        got = as_array(call_student(student_function, A.copy(), B.copy(), Q.copy(), R.copy(), P.copy(), N,
                                    what=what), (B.shape[1], A.shape[0]), what,
                       hint="K_0 has one row per input and one column per state (u = -K_0 e).")
        expected = finite_horizon_gain(A, B, Q, R, P, N)
        scale = max(1.0, float(np.abs(expected).max()))
        if np.allclose(got, -expected, rtol=1e-8, atol=1e-10 * scale) and np.abs(expected).max() > 0:
            raise ExerciseFailure(f"{what} has the opposite sign for {case}: the convention is u = -K e.")
        last = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        if N > 1 and np.allclose(got, last, rtol=1e-8, atol=1e-10 * scale):
            raise ExerciseFailure(f"{what} returned the gain of the last stage (from P alone) for {case}; "
                                  "iterate the Riccati recursion N times, from P_N = P back to stage 0.")
        assert_close(got, expected, what="K_0", case=case, rtol=1e-8, atol=1e-10 * scale,
                     hint="Backward recursion: K_i = (R + B'P B)^-1 B'P A with P = P_{i+1}, then "
                          "P_i = Q + A'P (A - B K_i), starting from P_N = P.")
    return CheckResult("check_finite_horizon_gain", len(systems), seed)


def check_understeer_gradient(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(params: VehicleParams) -> K_us`` (rad per m/s^2).

    Table I first, then seeded cars with the centre of gravity moved and the stiffnesses
    changed (some oversteer). Tolerance 1e-9 relative. The sign tells understeer (``> 0``)
    from oversteer.
    """
    rng = seeded_rng(seed)
    table = VehicleParams()
    cars = [table]
    for _ in range(cases - 1):
        L = table.l_f + table.l_r
        l_f = rng.uniform(0.3, 0.7) * L
        cars.append(replace(table, l_f=l_f, l_r=L - l_f, C_af=rng.uniform(6e4, 2.5e5),
                            C_ar=rng.uniform(6e4, 2.5e5), m=rng.uniform(900.0, 2500.0)))
    for i, car in enumerate(cars):
        what = "understeer_gradient(params)"
        case = "Table I" if i == 0 else (f"car {i}: l_f = {car.l_f:.3f} m, l_r = {car.l_r:.3f} m, "
                                         f"C_af = {car.C_af:.4g}, C_ar = {car.C_ar:.4g} N/rad, m = {car.m:.4g} kg")
        got = float(as_array(call_student(student_function, car, what=what), (), what))
        expected = understeer_gradient(car)
        if np.isclose(got, 2.0 * expected, rtol=1e-9) or np.isclose(got, 0.5 * expected, rtol=1e-9):
            raise ExerciseFailure(f"{what} is off by a factor of 2 for {case}: eq. (3) puts two tyres on each "
                                  "axle (the 2/m and 2/I_z), so an axle's cornering stiffness is 2 C.")
        if np.sign(got) != np.sign(expected):
            raise ExerciseFailure(f"{what} = {got:.6g} has the wrong sign for {case} (expected {expected:.6g}): "
                                  "K_us > 0 means understeer, when the front axle saturates first "
                                  "(l_r / C_af > l_f / C_ar).")
        assert_close(got, expected, what="K_us", case=case, rtol=1e-9, atol=0.0,
                     hint="K_us = m / (2 L) (l_r / C_af - l_f / C_ar), L = l_f + l_r.")
    return CheckResult("check_understeer_gradient", len(cars), seed)
