"""Chapter 1's exercise checks: the reference solutions pass, wrong answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    check_dynamics,
    check_euler_amplification,
    check_slip_angles,
    run_check,
)
from mpcbook.exercises.solutions import ch01 as solution
from mpcbook.lpv import continuous_matrices


def test_check_names_are_unique_across_chapters():
    names = [name for chapter in CHECKS.values() for name in chapter]
    assert len(names) == len(set(names))


def test_checks_are_listed():
    assert CHECKS["ch01"] == ("check_slip_angles", "check_dynamics", "check_euler_amplification")


@pytest.mark.parametrize("check, answer", [
    (check_slip_angles, solution.slip_angles),
    (check_dynamics, solution.dynamics),
    (check_euler_amplification, solution.euler_amplification),
])
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_solutions_pass(check, answer, seed):
    result = check(answer, seed=seed)
    assert result.passed and result.seed == seed and result.cases > 0


def test_swapped_slip_angles_fail_with_hint():
    def swapped(z, u):
        a_f, a_r = solution.slip_angles(z, u)
        return a_r, a_f

    with pytest.raises(ExerciseFailure, match="Front and rear are swapped"):
        check_slip_angles(swapped)


def test_sign_error_in_slip_angle_is_named():
    def wrong_sign(z, u):
        a_f, a_r = solution.slip_angles(z, u)
        return a_f, -a_r

    with pytest.raises(ExerciseFailure, match=r"alpha_r.*sign is reversed"):
        check_slip_angles(wrong_sign)


def test_dynamics_with_cos_delta_in_yaw_equation_points_at_3f():
    """docs/paper-notes.md, yaw-equation: the paper's eq. (3f) has no cos(delta); adding one is caught."""
    P = solution.P

    def rajamani(z, u):
        f = solution.dynamics(z, u)
        a_f, a_r = solution.slip_angles(z, u)
        f[5] = 2.0 / P.I_z * (P.l_f * P.C_af * a_f * np.cos(u[0]) - P.l_r * P.C_ar * a_r)
        return f

    with pytest.raises(ExerciseFailure, match=r"row omega_dot.*eq\. \(3f\).*no cos\(delta\)") as err:
        check_dynamics(rajamani)
    assert "expected" in str(err.value) and "off by" in str(err.value) and "z = [X=" in str(err.value)


def test_dynamics_wrong_shape_is_explained():
    with pytest.raises(ExerciseFailure, match=r"shape \(5,\), expected \(6,\)"):
        check_dynamics(lambda z, u: solution.dynamics(z, u)[:5])


def test_dynamics_nan_is_reported():
    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_dynamics(lambda z, u: np.full(6, np.nan))


def test_euler_factor_agrees_with_the_full_model_and_analysis():
    """The check's trace/determinant truth equals the spectral radius of I + ts A_c when it
    exceeds 1, and crosses 1 at mpcbook.analysis's critical Euler speed."""
    from mpcbook.analysis import critical_euler_speed
    from mpcbook.exercises.ch01 import euler_lateral_factor

    for vx in (1.0, 5.0, 9.0):
        full = max(abs(np.linalg.eigvals(np.eye(6) + 0.05 * continuous_matrices([vx, 0, 0, 0])[0])))
        assert abs(euler_lateral_factor(vx, 0.05) - full) < 1e-12 * full
    v = critical_euler_speed(0.05)
    assert abs(euler_lateral_factor(v, 0.05) - 1.0) < 1e-9
    assert euler_lateral_factor(1.0, 0.05) > 12.0  # docs/paper-notes.md, euler-low-speed


def test_full_matrix_spectral_radius_gets_the_integrator_hint():
    def full_matrix(vx, ts):
        return max(abs(np.linalg.eigvals(np.eye(6) + ts * continuous_matrices([vx, 0, 0, 0])[0])))

    with pytest.raises(ExerciseFailure, match=r"is 1, expected .*integrators at 1.*\(vy, omega\) block"):
        check_euler_amplification(full_matrix)


def test_continuous_eigenvalue_instead_of_factor_gets_hint():
    def ts_lambda(vx, ts):
        A = continuous_matrices([vx, 0, 0, 0])[0][np.ix_([3, 5], [3, 5])]
        return ts * max(abs(np.linalg.eigvals(A)))

    with pytest.raises(ExerciseFailure, match=r"euler_amplification\(vx=10, ts=0\.05\).*\|1 \+ ts lambda\|"):
        check_euler_amplification(ts_lambda)


def test_stub_is_not_attempted_and_run_check_prints_hint(capsys):
    def stub(z, u):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_dynamics(stub)
    assert run_check(check_dynamics, stub) is None
    assert "Not attempted yet" in capsys.readouterr().out
    assert run_check(check_dynamics, solution.dynamics).passed
    assert "PASSED check_dynamics" in capsys.readouterr().out


def test_student_exception_is_reported_not_raised_raw():
    with pytest.raises(ExerciseFailure, match="raised ZeroDivisionError"):
        check_slip_angles(lambda z, u: 1 / 0)


def test_odd_return_types_are_explained():
    with pytest.raises(ExerciseFailure, match=r"slip_angles\(z, u\) has shape \(3,\), expected \(2,\).*two numbers"):
        check_slip_angles(lambda z, u: (1.0, 2.0, 3.0))
    with pytest.raises(ExerciseFailure, match="should be a numeric array, got str"):
        check_euler_amplification(lambda vx, ts: "fast")
    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_euler_amplification(lambda vx, ts: float("nan"))
    # a column vector or a one-element list is accepted
    assert check_dynamics(lambda z, u: solution.dynamics(z, u).reshape(6, 1)).passed
    assert check_euler_amplification(lambda vx, ts: [solution.euler_amplification(vx, ts)]).passed
