"""Chapter 1's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_dynamics,
    check_euler_amplification,
    check_slip_angles,
    run_check,
)
from mpcbook.lpv import continuous_matrices
from mpcbook.model import dynamics, slip_angles
from mpcbook.params import VehicleParams

solution = load_solutions("ch01")
lpv_solution = load_solutions("ch02")
TABLE_I = VehicleParams()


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


@pytest.mark.parametrize("check, borrowed, name", [
    (check_slip_angles, lambda z, u, p: slip_angles(z, u, p), "mpcbook.model.slip_angles"),
    (check_dynamics, lambda z, u, p: dynamics(z, u, p), "mpcbook.model.dynamics"),
    (check_dynamics, lambda z, u, p: np.add(*[m @ v for m, v in zip(continuous_matrices([z[2], z[3], u[0], z[4]], p),
                                                                   (z, u), strict=True)]),
     "mpcbook.lpv.continuous_matrices"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 1\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


def test_euler_amplification_from_the_analysis_module_is_refused():
    from mpcbook.analysis import euler_lateral_matrix

    def borrowed(vx, ts, params):
        return max(abs(np.linalg.eigvals(euler_lateral_matrix(vx, ts, params))))

    with pytest.raises(ForbiddenCall, match="mpcbook.analysis.discretization.euler_lateral_matrix"):
        check_euler_amplification(borrowed)


def test_table_i_numbers_for_another_car_are_told_so():
    def table_i_only(z, u, params):
        return solution.slip_angles(z, u, TABLE_I)

    with pytest.raises(ExerciseFailure, match=r"Table I's slip angles: use the lengths of the car passed in"):
        check_slip_angles(table_i_only)
    with pytest.raises(ExerciseFailure, match=r"This is Table I's car: use the parameters passed in"):
        check_dynamics(lambda z, u, params: solution.dynamics(z, u, TABLE_I))


def test_swapped_slip_angles_fail_with_hint():
    def swapped(z, u, params):
        a_f, a_r = solution.slip_angles(z, u, params)
        return a_r, a_f

    with pytest.raises(ExerciseFailure, match="Front and rear are swapped"):
        check_slip_angles(swapped)


def test_sign_error_in_slip_angle_is_named():
    def wrong_sign(z, u, params):
        a_f, a_r = solution.slip_angles(z, u, params)
        return a_f, -a_r

    with pytest.raises(ExerciseFailure, match=r"alpha_r.*sign is reversed"):
        check_slip_angles(wrong_sign)


def test_dynamics_with_cos_delta_in_yaw_equation_points_at_3f():
    """docs/paper-notes.md, yaw-equation: the paper's eq. (3f) has no cos(delta); adding one is caught."""
    def rajamani(z, u, P):
        f = solution.dynamics(z, u, P)
        a_f, a_r = solution.slip_angles(z, u, P)
        f[5] = 2.0 / P.I_z * (P.l_f * P.C_af * a_f * np.cos(u[0]) - P.l_r * P.C_ar * a_r)
        return f

    with pytest.raises(ExerciseFailure, match=r"row omega_dot.*front force by cos\(delta\).*no cos\(delta\)") as err:
        check_dynamics(rajamani)
    assert "expected" in str(err.value) and "off by" in str(err.value) and "z = [X=" in str(err.value)


def test_wrong_row_names_its_terms_before_any_formula():
    def no_turning_term(z, u, params):
        f = solution.dynamics(z, u, params)
        f[2] = u[1]  # vx_dot without omega vy
        return f

    with pytest.raises(ExerciseFailure, match=r"row vx_dot.*Row vx_dot \(eq\. 3c\) has two terms") as err:
        check_dynamics(no_turning_term)
    assert "omega * vy" not in str(err.value)


def test_dynamics_wrong_shape_is_explained():
    with pytest.raises(ExerciseFailure, match=r"shape \(5,\), expected \(6,\)"):
        check_dynamics(lambda z, u, p: solution.dynamics(z, u, p)[:5])


def test_dynamics_nan_is_reported():
    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_dynamics(lambda z, u, p: np.full(6, np.nan))


def test_euler_factor_agrees_with_the_full_model_and_analysis():
    """The check's factor equals the spectral radius of I + ts A_c when it exceeds 1, and crosses 1 at
    mpcbook.analysis's critical Euler speed."""
    from mpcbook.analysis import critical_euler_speed
    from mpcbook.exercises.ch01 import lateral_euler_factor

    for vx in (1.0, 5.0, 9.0):
        full = max(abs(np.linalg.eigvals(np.eye(6) + 0.05 * continuous_matrices([vx, 0, 0, 0])[0])))
        assert abs(lateral_euler_factor(vx, 0.05, TABLE_I) - full) < 1e-12 * full
    v = critical_euler_speed(0.05)
    assert abs(lateral_euler_factor(v, 0.05, TABLE_I) - 1.0) < 1e-9
    assert lateral_euler_factor(1.0, 0.05, TABLE_I) > 12.0  # docs/paper-notes.md, euler-low-speed
    speeds = np.array([1.0, 5.0, 9.0])
    assert np.array_equal(lateral_euler_factor(speeds, 0.05, TABLE_I),
                          [lateral_euler_factor(v, 0.05, TABLE_I) for v in speeds])


def test_full_matrix_spectral_radius_gets_the_integrator_hint():
    def full_matrix(vx, ts, params):
        return max(abs(np.linalg.eigvals(np.eye(6) + ts * solution_lpv(vx, params))))

    with pytest.raises(ExerciseFailure, match=r"is 1, expected .*integrators at 1.*\(vy, omega\) block"):
        check_euler_amplification(full_matrix)


def solution_lpv(vx, params):
    """The paper's A_c at straight driving, from chapter 2's reference solution (not the package)."""
    return lpv_solution.lpv_matrices(np.array([vx, 0.0, 0.0, 0.0]), params)[0]


def test_continuous_eigenvalue_instead_of_factor_gets_hint():
    def ts_lambda(vx, ts, params):
        A = solution_lpv(vx, params)[np.ix_([3, 5], [3, 5])]
        return ts * max(abs(np.linalg.eigvals(A)))

    with pytest.raises(ExerciseFailure, match=r"euler_amplification\(vx=10, ts=0\.05, params\).*\|1 \+ ts lambda\|"):
        check_euler_amplification(ts_lambda)


def test_stub_is_not_attempted_and_run_check_prints_one_paragraph(capsys):
    def stub(z, u, params):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_dynamics(stub)
    assert run_check(check_dynamics, stub) is None
    printed = capsys.readouterr().out
    words = " ".join(printed.split())
    assert words.startswith("Not attempted yet (exercise 1.2)") and "switches off mpcbook.model, mpcbook.lpv" in words
    assert "Traceback" not in printed
    assert run_check(check_dynamics, solution.dynamics).passed
    assert "PASSED check_dynamics" in capsys.readouterr().out


def test_run_check_prints_a_failure_as_a_paragraph_not_a_traceback(capsys):
    assert run_check(check_slip_angles, lambda z, u, p: (0.0, 0.0)) is None
    printed = capsys.readouterr().out
    assert printed.startswith("NOT YET (exercise 1.1): (alpha_f, alpha_r): entry")
    assert "Traceback" not in printed and max(len(line) for line in printed.splitlines()) <= 100


def test_a_failure_renders_as_a_paragraph_in_ipython():
    with pytest.raises(ExerciseFailure) as err:
        check_slip_angles(lambda z, u, p: (0.0, 0.0))
    lines = err.value._render_traceback_()
    assert lines[0].startswith("NOT YET: (alpha_f, alpha_r)") and "Traceback" not in "\n".join(lines)


def test_student_exception_is_reported_not_raised_raw():
    with pytest.raises(ExerciseFailure, match="raised ZeroDivisionError"):
        check_slip_angles(lambda z, u, p: 1 / 0)
    with pytest.raises(ExerciseFailure, match=r"raised TypeError.*arguments the exercise statement lists"):
        check_slip_angles(lambda z, u: (0.0, 0.0))  # the old signature, without params


def test_odd_return_types_are_explained():
    with pytest.raises(ExerciseFailure, match=r"slip_angles\(z, u, params\) has shape \(3,\), expected \(2,\).*two"):
        check_slip_angles(lambda z, u, p: (1.0, 2.0, 3.0))
    with pytest.raises(ExerciseFailure, match="should be a numeric array, got str"):
        check_euler_amplification(lambda vx, ts, p: "fast")
    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_euler_amplification(lambda vx, ts, p: float("nan"))
    # a column vector or a one-element list is accepted
    assert check_dynamics(lambda z, u, p: solution.dynamics(z, u, p).reshape(6, 1)).passed
    assert check_euler_amplification(lambda vx, ts, p: [solution.euler_amplification(vx, ts, p)]).passed
