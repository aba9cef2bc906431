"""Checks for chapter 1, the dynamic bicycle model (eq. 3, Table I).

* :func:`check_slip_angles`: the tyre slip angles of Sec. II-A.
* :func:`check_dynamics`: the right-hand side ``f(z, u)`` of eq. (3).
* :func:`check_euler_amplification`: how much one forward Euler step of length ``ts``
  amplifies the lateral modes (docs/paper-notes.md, euler-low-speed; chapter 7 finds the critical speed).

Every check uses Table I's parameters and seeded random cases; see
:mod:`mpcbook.exercises._checks` for what a failure message contains.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..lpv import continuous_matrices
from ..model import dynamics, slip_angles
from ._checks import (
    DERIVATIVE_NAMES,
    INPUT_NAMES,
    STATE_NAMES,
    CheckResult,
    as_array,
    assert_close,
    call_student,
    describe,
    random_inputs,
    random_states,
    seeded_rng,
)

__all__ = ["check_slip_angles", "check_dynamics", "check_euler_amplification"]



def _case(z: np.ndarray, u: np.ndarray, i: int) -> str:
    return f"case {i}: z = [{describe(z, STATE_NAMES)}], u = [{describe(u, INPUT_NAMES)}]"


def check_slip_angles(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(z, u) -> (alpha_f, alpha_r)`` in rad, Table I parameters.

    ``alpha_f = delta - (vy + l_f omega) / vx`` and ``alpha_r = (l_r omega - vy) / vx``.
    """
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    for i, (z, u) in enumerate(zip(Z, U, strict=True)):
        got = call_student(student_function, z.copy(), u.copy(), what="slip_angles(z, u)")
        got = as_array(got, (2,), "slip_angles(z, u)", hint="Return two numbers (alpha_f, alpha_r).")
        expected = np.array(slip_angles(z, u), dtype=float)
        hint = ""
        if np.isclose(got[0], -expected[0]) or np.isclose(got[1], -expected[1]):
            hint = "The sign is reversed: a slip angle is (wheel direction) - (velocity direction)."
        elif np.isclose(got[0], expected[1]) and np.isclose(got[1], expected[0]):
            hint = "Front and rear are swapped: return (alpha_f, alpha_r)."
        assert_close(got, expected, what="(alpha_f, alpha_r)", row_names=("alpha_f", "alpha_r"),
                     case=_case(z, u, i), hint=hint)
    return CheckResult("check_slip_angles", cases, seed)


def check_dynamics(student_function: Callable, seed: int = 0, cases: int = 200) -> CheckResult:
    """Check ``student_function(z, u) -> z_dot`` (shape (6,)) against eq. (3), Table I."""
    rng = seeded_rng(seed)
    Z, U = random_states(rng, cases), random_inputs(rng, cases)
    for i, (z, u) in enumerate(zip(Z, U, strict=True)):
        got = call_student(student_function, z.copy(), u.copy(), what="dynamics(z, u)")
        expected = dynamics(z, u)
        hints = {
            3: "Check eq. (3d): -omega vx + (2/m)(F_yf cos(delta) + F_yr).",
            5: "Check eq. (3f): (2/I_z)(l_f F_yf - l_r F_yr); the paper has no cos(delta) here.",
            0: "Check eq. (3a): vx cos(psi) - vy sin(psi) (rotate body velocities to the world).",
            1: "Check eq. (3b): vx sin(psi) + vy cos(psi).",
            2: "Check eq. (3c): omega vy + a.",
            4: "Check eq. (3e): psi_dot = omega.",
        }
        got = as_array(got, (6,), "dynamics(z, u)")
        wrong = np.nonzero(np.abs(got - expected) > 1e-9 * (1.0 + np.abs(expected)))[0]
        hint = hints[int(wrong[0])] if wrong.size else ""
        assert_close(got, expected, what="dynamics(z, u)", row_names=DERIVATIVE_NAMES,
                     case=_case(z, u, i), hint=hint)
    return CheckResult("check_dynamics", cases, seed)


def euler_lateral_factor(vx: float, ts: float) -> float:
    """Largest ``|1 + ts lambda|`` over the lateral eigenvalues at speed ``vx`` (m/s), ``ts`` (s).

    The lateral block ``[[a44, a46], [a64, a66]]`` of eq. (12) at ``delta = 0``; its
    eigenvalues from the trace and determinant. Forward Euler is stable when the
    factor is at most 1.
    """
    A = continuous_matrices([vx, 0.0, 0.0, 0.0])[0][np.ix_([3, 5], [3, 5])]
    tr, det = np.trace(A), np.linalg.det(A)
    root = np.sqrt(complex(tr * tr / 4.0 - det))
    lam = np.array([tr / 2.0 + root, tr / 2.0 - root])
    return float(np.max(np.abs(1.0 + ts * lam)))


def check_euler_amplification(student_function: Callable, seed: int = 0, cases: int = 40) -> CheckResult:
    """Check ``student_function(vx, ts) -> rho``: the largest ``|1 + ts lambda|`` of the lateral modes.

    ``lambda`` are the eigenvalues of the lateral block ``[[a44, a46], [a64, a66]]`` of
    eq. (12) at ``delta = 0`` (Table I); one forward Euler step of length ``ts`` multiplies
    each lateral mode by ``1 + ts lambda``. Cases: ``(10 m/s, 0.05 s)`` and seeded speeds
    in [1, 40] m/s and sample times in [0.005, 0.1] s; tolerance 1e-9 relative.
    """
    rng = seeded_rng(seed)
    speeds = np.concatenate([[10.0, 1.0], rng.uniform(1.0, 40.0, cases - 2)])
    sample_times = np.concatenate([[0.05, 0.05], rng.uniform(0.005, 0.1, cases - 2)])
    for vx, ts in zip(speeds, sample_times, strict=True):
        what = f"euler_amplification(vx={vx:.4g}, ts={ts:.4g})"
        got = as_array(call_student(student_function, float(vx), float(ts), what=what), (), what)
        expected = euler_lateral_factor(float(vx), float(ts))
        lateral = continuous_matrices([vx, 0.0, 0.0, 0.0])[0][np.ix_([3, 5], [3, 5])]
        hint = ""
        if float(got) == 1.0 and expected < 1.0:
            hint = ("1 is the spectral radius of the full 6 x 6 matrix: X, Y and psi are integrators "
                    "at 1 in any discretisation. Use only the (vy, omega) block (rows and columns 3, 5).")
        elif np.isclose(float(got), ts * np.max(np.abs(np.linalg.eigvals(lateral))), rtol=1e-9):
            hint = "That is ts |lambda|; the factor of one Euler step is |1 + ts lambda|."
        assert_close(got, expected, what=what, rtol=1e-9, atol=0.0, hint=hint)
    return CheckResult("check_euler_amplification", cases, seed,
                       note=f"At ts = 0.05 s and 10 m/s one Euler step multiplies the worst lateral mode by "
                            f"{euler_lateral_factor(10.0, 0.05):.4f}.")
