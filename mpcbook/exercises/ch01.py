"""Checks for chapter 1, the dynamic bicycle model (eq. 3, Table I).

* :func:`check_slip_angles`: the tyre slip angles of Sec. II-A.
* :func:`check_dynamics`: the right-hand side ``f(z, u)`` of eq. (3).
* :func:`check_euler_amplification`: how much one forward Euler step of length ``ts``
  amplifies the lateral modes (docs/paper-notes.md, euler-low-speed; chapter 7 finds the
  critical speed).

Each answer takes the vehicle parameters as its last argument; the checks try Table I and
seeded other cars. Where the expected values come from: the slip angles are recovered from
the package's eq. (3) by solving its two force equations for them; the model is compared
with the exact LPV form ``A_c(p) z + B_c(p) u`` of eq. (12); the amplification with the
spectral radius of the Euler step matrix of the package's lateral block.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..analysis import lateral_matrices
from ..lpv import continuous_matrices, scheduling
from ..model import dynamics, tyre_forces
from ..params import VehicleParams
from ._checks import (
    DERIVATIVE_NAMES,
    TABLE_I,
    CheckResult,
    as_array,
    assert_close,
    call_student,
    cars_for_cases,
    random_inputs,
    random_states,
    seeded_rng,
    state_case,
    vehicle_text,
)
from ._registry import Exercise, exercise_check

__all__ = ["check_slip_angles", "check_dynamics", "check_euler_amplification"]

#: Chapter 1's exercises; ``forbidden`` names the package code each answer may not call.
EXERCISES = (
    Exercise("1.1", "slip angles", "my_slip_angles", "check_slip_angles", points=1,
             forbidden=("mpcbook.model", "mpcbook.lpv", "mpcbook.prediction")),
    Exercise("1.2", "the model", "my_dynamics", "check_dynamics", points=2,
             forbidden=("mpcbook.model", "mpcbook.lpv", "mpcbook.prediction")),
    Exercise("1.3", "how much Euler amplifies", "my_euler_amplification", "check_euler_amplification", points=2,
             forbidden=("mpcbook.analysis.discretization",)),
)





def _slip_from_forces(z: np.ndarray, u: np.ndarray, car: VehicleParams) -> np.ndarray:
    """``(alpha_f, alpha_r)`` that make eq. (3d) and (3f) of the package's model hold: a 2 x 2 solve."""
    f = dynamics(z, u, car)
    lateral = f[3] + z[5] * z[2]  # (2/m)(C_af alpha_f cos(delta) + C_ar alpha_r)
    M = np.array([[2.0 * car.C_af * np.cos(u[0]) / car.m, 2.0 * car.C_ar / car.m],
                  [2.0 * car.l_f * car.C_af / car.I_z, -2.0 * car.l_r * car.C_ar / car.I_z]])
    return np.linalg.solve(M, np.array([lateral, f[5]]))


@exercise_check
def check_slip_angles(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(z, u, params) -> (alpha_f, alpha_r)`` in rad.

    ``z = [X, Y, vx, vy, psi, omega]`` (m, m, m/s, m/s, rad, rad/s), ``u = [delta, a]``
    (rad, m/s^2), ``params`` a :class:`~mpcbook.params.VehicleParams` (Table I or a seeded
    other car). Relative tolerance 1e-9.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    for i, (z, u, car) in enumerate(zip(Z, U, cars_for_cases(rng, cases), strict=True)):
        got = call_student(student_function, z.copy(), u.copy(), car, what="slip_angles(z, u, params)")
        got = as_array(got, (2,), "slip_angles(z, u, params)", hint="Return two numbers (alpha_f, alpha_r).")
        expected = _slip_from_forces(z, u, car)
        hint = ""
        if car != TABLE_I and np.allclose(got, _slip_from_forces(z, u, TABLE_I), rtol=1e-9, atol=1e-12):
            hint = "These are Table I's slip angles: use the lengths of the car passed in (params.l_f, params.l_r)."
        elif np.isclose(got[0], -expected[0]) or np.isclose(got[1], -expected[1]):
            hint = "The sign is reversed: a slip angle is (wheel direction) - (velocity direction)."
        elif np.isclose(got[0], expected[1]) and np.isclose(got[1], expected[0]):
            hint = "Front and rear are swapped: return (alpha_f, alpha_r)."
        assert_close(got, expected, what="(alpha_f, alpha_r)", row_names=("alpha_f", "alpha_r"), atol=1e-12,
                     case=state_case(z, u, car, i), hint=hint)
    return CheckResult("check_slip_angles", cases, seed)


#: What each row of eq. (3) is made of: said when that row is the first wrong one.
_ROW_HINTS = {
    0: "Row X_dot (eq. 3a) turns the body-frame velocity (vx, vy) into the world frame by the heading psi.",
    1: "Row Y_dot (eq. 3b) is the second row of the same rotation as X_dot.",
    2: "Row vx_dot (eq. 3c) has two terms: the acceleration input and one from the turning frame (omega, vy).",
    3: ("Row vy_dot (eq. 3d) has the turning-frame term in omega and vx and the two tyre forces times 2/m; only "
        "the front force carries cos(delta)."),
    4: "Row psi_dot (eq. 3e): the heading changes at the yaw rate.",
    5: ("Row omega_dot (eq. 3f) is the yaw moment of the two tyre forces (arms l_f and l_r, opposite signs) "
        "times 2/I_z; the paper puts no cos(delta) here."),
}


def _dynamics_hint(got: np.ndarray, z: np.ndarray, u: np.ndarray, car: VehicleParams, expected: np.ndarray) -> str:
    wrong = np.nonzero(np.abs(got - expected) > 1e-9 * (1.0 + np.abs(expected)))[0]
    if wrong.size == 0:
        return ""
    if car != TABLE_I:
        A, B = continuous_matrices(scheduling(z, u))
        if np.allclose(got, A @ z + B @ u, rtol=1e-9, atol=1e-12):
            return "This is Table I's car: use the parameters passed in (params.m, params.I_z, params.l_f, ...)."
    F_yf, _ = tyre_forces(z, u, car)
    with_cos = expected[5] - 2.0 / car.I_z * car.l_f * F_yf * (1.0 - np.cos(u[0]))
    if int(wrong[0]) == 5 and np.isclose(got[5], with_cos, rtol=1e-9, atol=1e-12):
        return ("Your omega_dot multiplies the front force by cos(delta); eq. (3f) of the paper has no cos(delta) "
                "(docs/paper-notes.md, yaw-equation).")
    return _ROW_HINTS[int(wrong[0])]


@exercise_check
def check_dynamics(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(z, u, params) -> z_dot`` (shape (6,)) against eq. (3).

    Table I and seeded other cars; relative tolerance 1e-9. The expected value is the exact
    LPV form of eq. (12), ``A_c(p) z + B_c(p) u`` with ``p`` scheduled from ``z, u``.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    for i, (z, u, car) in enumerate(zip(Z, U, cars_for_cases(rng, cases), strict=True)):
        got = call_student(student_function, z.copy(), u.copy(), car, what="dynamics(z, u, params)")
        A, B = continuous_matrices(scheduling(z, u), car)
        expected = A @ z + B @ u
        got = as_array(got, (6,), "dynamics(z, u, params)")
        assert_close(got, expected, what="dynamics(z, u, params)", row_names=DERIVATIVE_NAMES,
                     case=state_case(z, u, car, i), hint=_dynamics_hint(got, z, u, car, expected))
    return CheckResult("check_dynamics", cases, seed)


def lateral_euler_factor(vx: float | np.ndarray, ts: float, car: VehicleParams) -> float | np.ndarray:
    """Spectral radius of the Euler step matrix ``I + ts A_lat(vx)`` of the lateral (vy, omega) modes.

    ``vx`` in m/s (a number or an array of speeds), ``ts`` in s; ``A_lat`` is
    :func:`mpcbook.analysis.lateral_matrices` for the car ``car``. Chapter 7's critical-speed
    check uses it too.
    """
    speeds = np.atleast_1d(np.asarray(vx, dtype=float))
    steps = np.stack([np.eye(2) + ts * lateral_matrices(v, car)[0] for v in speeds])
    rho = np.max(np.abs(np.linalg.eigvals(steps)), axis=-1)
    return float(rho[0]) if np.ndim(vx) == 0 else rho


@exercise_check
def check_euler_amplification(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(vx, ts, params) -> rho``: the largest ``|1 + ts lambda|`` of the lateral modes.

    ``lambda`` are the eigenvalues of the lateral block ``[[a44, a46], [a64, a66]]`` of
    eq. (12) at ``delta = 0``; one forward Euler step of length ``ts`` multiplies each
    lateral mode by ``1 + ts lambda``. Cases: ``(10 m/s, 0.05 s)`` and ``(1 m/s, 0.05 s)``
    with Table I, then seeded speeds in [1, 40] m/s, sample times in [0.005, 0.1] s, Table I
    and other cars; tolerance 1e-9 relative.
    """
    rng = seeded_rng(seed)
    speeds = np.concatenate([[10.0, 1.0], rng.uniform(1.0, 40.0, cases - 2)])
    sample_times = np.concatenate([[0.05, 0.05], rng.uniform(0.005, 0.1, cases - 2)])
    cars = [TABLE_I, TABLE_I] + cars_for_cases(rng, cases - 2)
    for vx, ts, car in zip(speeds, sample_times, cars, strict=True):
        what = f"euler_amplification(vx={vx:.4g}, ts={ts:.4g}, params) for {vehicle_text(car)}"
        got = as_array(call_student(student_function, float(vx), float(ts), car, what=what), (), what)
        expected = lateral_euler_factor(float(vx), float(ts), car)
        lateral = continuous_matrices([vx, 0.0, 0.0, 0.0], car)[0][np.ix_([3, 5], [3, 5])]
        hint = ""
        if float(got) == 1.0 and expected < 1.0:
            hint = ("1 is the spectral radius of the full 6 x 6 matrix: X, Y and psi are integrators "
                    "at 1 in any discretisation. Use only the (vy, omega) block (rows and columns 3, 5).")
        elif np.isclose(float(got), ts * np.max(np.abs(np.linalg.eigvals(lateral))), rtol=1e-9):
            hint = "That is ts |lambda|; the factor of one Euler step is |1 + ts lambda|."
        elif car != TABLE_I and np.isclose(float(got), lateral_euler_factor(vx, ts, TABLE_I), rtol=1e-9):
            hint = "That is the factor of Table I's car: build the block from the parameters passed in."
        assert_close(got, expected, what=what, rtol=1e-9, atol=0.0, hint=hint)
    return CheckResult("check_euler_amplification", cases, seed,
                       note=f"At ts = 0.05 s and 10 m/s one Euler step multiplies the worst lateral mode of Table "
                            f"I's car by {lateral_euler_factor(10.0, 0.05, TABLE_I):.4f}.")
