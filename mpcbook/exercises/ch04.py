"""Checks for chapter 4, the NMPC of Problem 1 (eq. 11a-e).

* :func:`check_nmpc_cost`: the objective (11a) of a plan.
* :func:`check_chord_radius`: the radius both ends of a predicted chord must clear so
  the chord cannot enter the obstacle's disc (the sampling margin).
* :func:`check_admissible_input`: an input clipped to the bounds of Table II and the rate
  limits of Sec. IV around the previously applied input (what every step returns).

Where the expected values come from: the objective is one block-diagonal quadratic form
of the stacked errors and inputs (:mod:`._quadratic`), and a wrong one is probed term by
term; the chord radius and the admissible input are checked by their defining properties
(the worst chord just touches the disc; the input satisfies every limit and no admissible
input is closer to the requested one).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..params import INPUT_NAMES, MPCParams
from ._checks import CheckResult, ExerciseFailure, as_array, call_student, random_inputs, random_states, seeded_rng
from ._quadratic import first_wrong_term, quadratic_cost
from ._registry import Exercise, exercise_check

__all__ = ["check_nmpc_cost", "check_chord_radius", "check_admissible_input"]

#: Chapter 4's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("4.1", "the objective", "my_nmpc_cost", "check_nmpc_cost", points=2,
             forbidden=("mpcbook.controllers", "mpcbook.comparison")),
    Exercise("4.2", "the chord radius", "my_chord_radius", "check_chord_radius", points=2,
             forbidden=("mpcbook.controllers",)),
    Exercise("4.3", "an admissible input", "my_admissible_input", "check_admissible_input", points=2,
             forbidden=("mpcbook.controllers",)),
)


def _spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """A random symmetric positive definite n x n weight with off-diagonal entries."""
    L = rng.normal(0.0, 1.0, (n, n))
    return scale * (L @ L.T / n + 0.2 * np.eye(n))


@exercise_check
def check_nmpc_cost(student_function: Callable, seed: int = 0, cases: int = 30) -> CheckResult:
    """Check ``student_function(Z, U, Z_ref, Q, R, P) -> J`` against eq. (11a).

    ``Z`` and ``Z_ref`` are (N + 1, 6) (rows ``z_{0|k} .. z_{N|k}``), ``U`` is (N, 2),
    ``Q``, ``P`` are 6 x 6 and ``R`` 2 x 2 (the paper's diagonal weights in case 0, full
    symmetric positive definite ones after). ``J = ||z_N - z_ref_N||_P^2 + sum_{i=0}^{N-1}
    ||z_i - z_ref_i||_Q^2 + ||u_i||_R^2`` with ``||x||_W^2 = x' W x``. Relative tolerance 1e-9.
    """
    rng = seeded_rng(seed)
    mpc = MPCParams()
    for case in range(cases):
        N = int(rng.integers(1, 12))
        Z = random_states(rng, N + 1, position=50.0)
        Z_ref = Z + rng.normal(0.0, 0.5, Z.shape)
        U = random_inputs(rng, N)
        if case == 0:  # the paper's weights
            Q, R, P = mpc.Q_matrix, mpc.R_matrix, mpc.P_matrix
        else:  # distinct full weights, so every mix-up shows
            Q, R, P = _spd(rng, 6, 3.0), _spd(rng, 2, 0.5), _spd(rng, 6, 20.0)
        what = "J(Z, U, Z_ref, Q, R, P)"

        def J(E: np.ndarray, inputs: np.ndarray, Q=Q, R=R, P=P, Z_ref=Z_ref, what=what) -> float:
            return float(as_array(call_student(student_function, Z_ref + E, inputs.copy(), Z_ref.copy(), Q.copy(),
                                               R.copy(), P.copy(), what=what), (), what))

        got = J(Z - Z_ref, U)
        expected = quadratic_cost(Z - Z_ref, U, Q, R, P)
        if abs(got - expected) <= 1e-9 * (1.0 + abs(expected)):
            continue
        reason = first_wrong_term(J, N, Q, R, P)
        msg = f"{what} is {got:.10g}, expected {expected:.10g} (case {case}, N = {N})"
        formula = ("Eq. (11a): the sum over i = 0..N-1 of (z_i - z_ref_i)' Q (z_i - z_ref_i) + u_i' R u_i, plus "
                   "(z_N - z_ref_N)' P (z_N - z_ref_N).")
        raise ExerciseFailure(f"{msg}: {reason} {formula}" if reason else f"{msg}. {formula}")
    return CheckResult("check_nmpc_cost", cases, seed)


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    d = b - a
    t = float(np.clip((c - a) @ d / (d @ d), 0.0, 1.0)) if d @ d > 0 else 0.0
    return float(np.hypot(*(a + t * d - c)))


@exercise_check
def check_chord_radius(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(r, L) -> R``: the sampling margin's enlarged radius.

    ``R`` must be the smallest radius such that *every* segment of length ``L`` whose two
    ends are at distance ``>= R`` from the centre stays at distance ``>= r`` from it. The
    check builds the worst chord (ends on the circle of radius ``R``, symmetric about the
    centre's foot point) and random ones, and demands ``R`` tight to 1e-9 m.
    """
    rng = seeded_rng(seed)
    for case in range(cases):
        r = float(rng.uniform(0.2, 5.0))
        L = float(rng.uniform(0.0, 3.0)) if case else 0.0
        what = f"R(r = {r:.4g} m, L = {L:.4g} m)"
        R = as_array(call_student(student_function, r, L, what=what), (), what)
        R = float(R)
        if R**2 < (L / 2) ** 2:  # a chord of length L fits through the centre: worst distance 0
            raise ExerciseFailure(f"{what} = {R:.6g} m is smaller than L / 2: a chord of length L with both "
                                  f"ends at distance R can pass through the centre (case {case}).")
        worst = math.sqrt(R**2 - (L / 2) ** 2)  # distance of the symmetric chord's midpoint
        if worst < r - 1e-9:
            ends = f"({-L / 2:.4g}, {worst:.4g}) and ({L / 2:.4g}, {worst:.4g})"
            raise ExerciseFailure(
                f"{what} = {R:.6g} m is too small: the chord from {ends} (centre at the origin) has both ends "
                f"at distance R but its midpoint is only {worst:.6g} m from the centre, inside the disc of "
                f"radius {r:.4g} m by {r - worst:.3g} m (case {case}). Both ends must clear the radius for "
                "which the midpoint of the worst chord is at exactly r.")
        if worst > r + 1e-9:
            raise ExerciseFailure(
                f"{what} = {R:.6g} m is larger than needed: even the worst chord (symmetric about the centre) "
                f"stays {worst - r:.3g} m outside the disc, so the margin rejects admissible plans (case {case}). "
                "Find the R for which the worst chord's midpoint is at exactly r (Pythagoras).")
        for _ in range(5):  # random chords with both ends at distance >= R never enter the disc
            angle, offset = rng.uniform(0, 2 * math.pi), rng.uniform(0, 1.5 * R + L)
            a = np.array([math.cos(angle), math.sin(angle)]) * max(R, offset)
            direction = rng.uniform(0, 2 * math.pi)
            b = a + L * np.array([math.cos(direction), math.sin(direction)])
            if np.hypot(*b) >= R and _segment_distance(a, b, np.zeros(2)) < r - 1e-9:
                raise ExerciseFailure(f"{what}: a chord with both ends outside R enters the disc (case {case}).")
    return CheckResult("check_chord_radius", cases, seed)


def _admissible_problem(u: np.ndarray, got: np.ndarray, u_prev: np.ndarray, mpc: MPCParams) -> str:
    """What is wrong with ``got`` as the admissible input closest to ``u`` (``""`` when nothing is)."""
    tol = 1e-12
    limits = {"Table II's input bounds": (mpc.input_lower, mpc.input_upper),
              "the rate limits around u_prev (Sec. IV)": (u_prev - mpc.input_rate, u_prev + mpc.input_rate)}
    for j, name in enumerate(INPUT_NAMES):
        for label, (lo, hi) in limits.items():
            if got[j] < lo[j] - tol or got[j] > hi[j] + tol:
                return (f"the applied {name} = {got[j]:.6g} lies outside {label}, [{lo[j]:.6g}, {hi[j]:.6g}]: "
                        f"apply both limits at once.")
        if abs(got[j] - u[j]) > tol:  # clipped: it must sit on a limit it could not pass towards u
            towards = np.sign(u[j] - got[j])
            blocked = any(got[j] + towards * 1e-9 > hi[j] if towards > 0 else got[j] + towards * 1e-9 < lo[j]
                          for lo, hi in limits.values())
            if not blocked:
                return (f"the applied {name} = {got[j]:.6g} is clipped further than needed: the requested "
                        f"{u[j]:.6g} is closer and still within both limits in that direction.")
    return ""


@exercise_check
def check_admissible_input(student_function: Callable, seed: int = 0, cases: int = 300) -> CheckResult:
    """Check ``student_function(u, u_prev, mpc) -> u_applied`` (rad, m/s^2), shape (2,).

    The applied input is ``u`` clipped to ``[input_lower, input_upper]`` (Table II) and to
    ``[u_prev - input_rate, u_prev + input_rate]`` (Sec. IV), both at once: it must satisfy
    every limit, and each entry must equal the requested one unless a limit stops it on the
    way (to 1e-12). ``u_prev`` is always admissible itself; ``u`` may be far outside (a failed
    solve's plan).
    """
    rng = seeded_rng(seed)
    mpc = MPCParams()
    for case in range(cases):
        u_prev = random_inputs(rng, 1)[0]
        u = u_prev + rng.normal(0.0, 1.5, 2) * np.array([mpc.ddelta_max, mpc.da_max])
        if case % 3 == 0:
            u = rng.uniform(-3, 3, 2) * np.array([mpc.delta_max, 6.0])  # far outside
        what = "admissible(u, u_prev, mpc)"
        got = as_array(call_student(student_function, u.copy(), u_prev.copy(), mpc, what=what), (2,), what)
        if problem := _admissible_problem(u, got, u_prev, mpc):
            raise ExerciseFailure(f"{what} (case {case}: u = [{u[0]:.4g} rad, {u[1]:.4g} m/s^2], u_prev = "
                                  f"[{u_prev[0]:.4g} rad, {u_prev[1]:.4g} m/s^2]): {problem}")
    return CheckResult("check_admissible_input", cases, seed)
