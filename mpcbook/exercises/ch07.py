"""Checks for chapter 7, linearised stability with python-control.

* :func:`check_critical_euler_speed`: the speed below which forward Euler at ``ts`` makes the
  lateral modes unstable (docs/paper-notes.md, euler-low-speed), by a root finder.
* :func:`check_finite_horizon_gain`: the unconstrained MPC's gain ``K_0`` by backward Riccati
  recursion (``u_0 = -K_0 e_0``).
* :func:`check_understeer_gradient`: ``K_us`` of the bicycle model of eq. (3), for Table I and
  for seeded other cars, understeering and oversteering.

Where the expected values come from: the critical speed by its defining property (the
spectral radius of the Euler step matrix of the lateral block crosses 1 there, and is above
1 at every lower speed); the gain from the stacked least squares of the whole horizon, solved
by QR (a formulation without the recursion); the understeer
gradient from steady cornering of the linear lateral model (the change of the steady
steering angle with the lateral acceleration on a fixed circle).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..analysis import lateral_matrices, tracking_error_model
from ..params import MPCParams, VehicleParams
from ._checks import (
    TABLE_I,
    CheckResult,
    ExerciseFailure,
    as_array,
    assert_close,
    call_student,
    random_vehicles,
    seeded_rng,
    vehicle_text,
)
from ._registry import Exercise, exercise_check
from .ch01 import lateral_euler_factor

__all__ = ["check_critical_euler_speed", "check_finite_horizon_gain", "check_understeer_gradient"]

#: Chapter 7's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("7.1", "the critical Euler speed", "my_critical_euler_speed", "check_critical_euler_speed", points=2,
             forbidden=("mpcbook.analysis.discretization",)),
    Exercise("7.2", "the MPC gain", "my_finite_horizon_gain", "check_finite_horizon_gain", points=3,
             forbidden=("mpcbook.analysis.mpc_gain", "mpcbook.analysis.closed_loop")),
    Exercise("7.3", "understeer", "my_understeer_gradient", "check_understeer_gradient", points=2,
             forbidden=("mpcbook.analysis.modes", "mpcbook.analysis.linearization")),
)

_GRID = np.geomspace(0.05, 100.0, 300)  # m/s


def _has_crossing(ts: float, car: VehicleParams) -> bool:
    return bool(np.any(lateral_euler_factor(_GRID, ts, car) < 1.0))


@exercise_check
def check_critical_euler_speed(student_function: Callable, seed: int = 0, cases: int = 6) -> CheckResult:
    """Check ``student_function(ts, params) -> vx_c`` (m/s) on seeded sample times in [0.01, 0.1] s.

    ``vx_c`` is where the spectral radius of the lateral block ``I + ts A_lat(vx)`` first falls
    through 1: above 1 at every lower speed, below 1 just above ``vx_c``. Table I at
    ``ts = 0.05 s`` first, then seeded sample times with Table I and other cars (only cars
    for which Euler at ``ts`` is stable at some speed). Tolerance: 1e-6 relative.
    """
    rng = seeded_rng(seed)
    others = iter(random_vehicles(rng, 10 * cases))
    runs: list[tuple[float, VehicleParams]] = [(0.05, TABLE_I)]
    while len(runs) < cases:
        ts = float(rng.uniform(0.01, 0.1))
        car = TABLE_I if len(runs) % 2 == 0 else next(others)
        if _has_crossing(ts, car):
            runs.append((ts, car))
    for ts, car in runs:
        what = f"critical_euler_speed(ts={ts:.4g}, params) for {vehicle_text(car)}"
        got = float(as_array(call_student(student_function, ts, car, what=what), (), what))
        if not (np.isfinite(got) and got > 0.0):
            raise ExerciseFailure(f"{what} returned {got:.6g} m/s; a critical speed is a positive number.")
        below, above = lateral_euler_factor(got * (1 - 1e-6), ts, car), lateral_euler_factor(got * (1 + 1e-6), ts, car)
        lower = _GRID[_GRID < got * (1 - 1e-6)]
        stable_lower = lower[lateral_euler_factor(lower, ts, car) < 1.0] if lower.size else lower
        if below > 1.0 > above and not stable_lower.size:
            continue
        rho_below, rho_above = lateral_euler_factor(0.99 * got, ts, car), lateral_euler_factor(1.01 * got, ts, car)
        hint = (f"Around your answer the spectral radius of I + ts A_lat is {rho_below:.4f} at 1% below and "
                f"{rho_above:.4f} at 1% above; ")
        if stable_lower.size:
            hint += (f"but Euler is already stable at {stable_lower[0]:.4g} m/s, below your answer: the critical "
                     "speed is the lowest speed where the spectral radius falls through 1.")
        elif rho_below > 1.0 > rho_above:
            hint += ("the crossing is within 1% of your answer but not within the 1e-6 the check asks for: tighten "
                     "the root finder's tolerance.")
        elif rho_below < 1.0 and rho_above < 1.0:
            hint += "both are stable, so your speed is too high: search lower speeds."
        else:
            hint += "both are unstable, so your speed is too low: search higher speeds."
        hint += (" Use only the (vy, omega) block: X, Y and psi are integrators at 1 in any discretisation, so the "
                 "full 6 x 6 matrix never has a spectral radius below 1.")
        raise ExerciseFailure(f"{what} returned {got:.6g} m/s, which is not where forward Euler becomes stable. {hint}")
    return CheckResult("check_critical_euler_speed", len(runs), seed)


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


def _root(W: np.ndarray) -> np.ndarray:
    """A symmetric square root of a positive semidefinite weight."""
    values, vectors = np.linalg.eigh((W + W.T) / 2.0)
    return vectors @ np.diag(np.sqrt(np.clip(values, 0.0, None))) @ vectors.T


def _gain_by_least_squares(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
                           N: int) -> np.ndarray:
    """``K_0`` as the first block of the minimiser of the whole horizon's stacked least squares.

    With ``E = [e_1; ...; e_N] = S_x e_0 + S_u U`` the cost is
    ``|| blkdiag(Q, .., Q, P)^(1/2) (S_x e_0 + S_u U) ||^2 + || blkdiag(R, ..)^(1/2) U ||^2``
    (plus ``e_0' Q e_0``); ``U = -K e_0`` for every ``e_0``, ``K`` by NumPy's least squares (QR).
    """
    n, m = B.shape
    powers = [np.linalg.matrix_power(A, i) for i in range(N + 1)]
    Sx = np.vstack(powers[1:])
    Su = np.zeros((N * n, N * m))
    for i in range(N):
        for j in range(i + 1):
            Su[i * n:(i + 1) * n, j * m:(j + 1) * m] = powers[i - j] @ B
    Wq = np.kron(np.eye(N), _root(Q))
    Wq[-n:, -n:] = _root(P)
    M = np.vstack([Wq @ Su, np.kron(np.eye(N), _root(R))])
    rhs = np.vstack([Wq @ Sx, np.zeros((N * m, n))])
    return np.linalg.lstsq(M, rhs, rcond=None)[0][:m]


@exercise_check
def check_finite_horizon_gain(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(A, B, Q, R, P, N) -> K_0`` (m x n), the first-stage gain.

    ``u_0 = -K_0 e_0`` minimises ``e_N' P e_N + sum_{i<N} e_i' Q e_i + u_i' R u_i`` subject to
    ``e_{i+1} = A e_i + B u_i``. Seeded random systems (2-5 states, 1-2 inputs, N from 1 to 11)
    and the paper's LPV error model at 13 m/s; tolerance 1e-8 relative. The expected gain is
    the first block of the minimiser of the whole horizon's stacked least squares.
    """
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
        expected = _gain_by_least_squares(A, B, Q, R, P, N)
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


def _steady_steering(vx: float, radius: float, car: VehicleParams) -> float:
    """Steering angle (rad) that holds the linear lateral model on a circle of ``radius`` m at ``vx`` m/s."""
    A, B = lateral_matrices(vx, car)
    omega = vx / radius
    _, delta = np.linalg.solve(np.column_stack([A[:, 0], B[:, 0]]), -A[:, 1] * omega)  # vy_dot = omega_dot = 0
    return float(delta)


def _understeer_by_cornering(car: VehicleParams, radius: float = 50.0) -> float:
    """``d delta / d a_y`` on a fixed circle: steady steering at 5 and 20 m/s, ``a_y = vx^2 / radius``."""
    return (_steady_steering(20.0, radius, car) - _steady_steering(5.0, radius, car)) / ((20.0**2 - 5.0**2) / radius)


@exercise_check
def check_understeer_gradient(student_function: Callable, seed: int = 0, cases: int = 20) -> CheckResult:
    """Check ``student_function(params: VehicleParams) -> K_us`` (rad per m/s^2).

    Table I first, then seeded cars with the centre of gravity moved and the stiffnesses
    changed (some oversteer). Tolerance 1e-9 relative. The sign tells understeer (``> 0``)
    from oversteer. The expected value is measured: how much more steering the linear model
    needs on a circle of 50 m per m/s^2 of lateral acceleration.
    """
    rng = seeded_rng(seed)
    cars = [TABLE_I] + random_vehicles(rng, cases - 1)
    for i, car in enumerate(cars):
        what = "understeer_gradient(params)"
        case = f"car {i}: {vehicle_text(car)}"
        got = float(as_array(call_student(student_function, car, what=what), (), what))
        expected = _understeer_by_cornering(car)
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
