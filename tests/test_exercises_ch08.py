"""Chapter 8's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import casadi as ca
import numpy as np
import pytest

from mpcbook.comparison import closed_loop_cost
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_closed_loop_cost,
    check_ltv_model,
    check_secant_embedding,
)
from mpcbook.model import dynamics
from mpcbook.params import MPCParams, VehicleParams
from mpcbook.prediction import continuous_model

ch02 = load_solutions("ch02")
solution = load_solutions("ch08")


def test_checks_are_listed():
    assert CHECKS["ch08"] == ("check_secant_embedding", "check_ltv_model", "check_closed_loop_cost")


@pytest.mark.parametrize("check, answer", [
    (check_secant_embedding, solution.secant_embedding),
    (check_ltv_model, solution.ltv_model),
    (check_closed_loop_cost, solution.closed_loop_cost),
])
@pytest.mark.parametrize("seed", [0, 4])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


def _jacobian_by_casadi(z, u, params):
    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    f = dynamics(zs, us, params)
    A = np.array(ca.Function("A", [zs, us], [ca.jacobian(f, zs)])(z, u))
    B = np.array(ca.Function("B", [zs, us], [ca.jacobian(f, us)])(z, u))
    return A, B, np.asarray(dynamics(z, u, params)) - A @ z - B @ u


def _weights(Q, R, P):
    return MPCParams(Q=tuple(Q), R=tuple(R), P=tuple(P))


class _Run:
    def __init__(self, states, inputs, reference):
        self.states, self.inputs, self.reference = states, inputs, reference


@pytest.mark.parametrize("check, borrowed, name", [
    (check_secant_embedding, lambda z, u, a, p: tuple(vars(continuous_model("secant", z, u, a, p)).values()),
     "mpcbook.prediction.continuous_model"),
    (check_ltv_model, lambda z, u, p: tuple(vars(continuous_model("ltv", z, u, params=p)).values()),
     "mpcbook.prediction.continuous_model"),
    (check_ltv_model, _jacobian_by_casadi, "mpcbook.model.dynamics"),
    (check_closed_loop_cost, lambda s, u, r, Q, R, P: closed_loop_cost(_Run(s, u, r), _weights(Q, R, P)),
     "mpcbook.comparison.closed_loop_cost"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 8\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


def test_a_jacobian_prebuilt_for_table_i_fails_on_the_other_cars():
    """A CasADi function built from the package's model before the check runs no mpcbook code when called,
    so the guard cannot see it; the other cars of the check can."""
    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    f = dynamics(zs, us, VehicleParams())
    jac = ca.Function("prebuilt", [zs, us], [ca.jacobian(f, zs), ca.jacobian(f, us), f])

    def prebuilt(z, u, params):
        A, B, value = (np.array(m) for m in jac(z, u))
        return A, B, value.ravel() - A @ z - B @ u

    with pytest.raises(ExerciseFailure, match=r"case 1: .*a car with m = "):
        check_ltv_model(prebuilt)


def test_stub_is_reported_as_not_attempted():
    def stub(*args):
        raise NotImplementedError

    for check in (check_secant_embedding, check_ltv_model, check_closed_loop_cost):
        with pytest.raises(ExerciseNotAttempted):
            check(stub)


def test_paper_embedding_is_told_it_has_no_heading_column():
    def paper(z, u, anchor, params):
        A, B = ch02.lpv_matrices(np.array([z[2], z[3], u[0], z[4]]), params)
        return A, B, np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"A_c\[0, 4\] = A_c\[1, 4\] = 0"):
        check_secant_embedding(paper)


def test_sinc_embedding_fails_the_rotation_test():
    def sinc(z, u, anchor, params):
        p = np.array([z[2], z[3], u[0], z[4]])
        return ch02.coupled_matrices(p, params)[0], ch02.lpv_matrices(p, params)[1], np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"rotated map.*psi - psi_anchor only"):
        check_secant_embedding(sinc)


def test_naive_quotient_fails_on_the_anchor():
    def naive(z, u, anchor, params):
        A, B, c = solution.secant_embedding(z, u, anchor, params)
        e = z[4] - anchor
        with np.errstate(invalid="ignore", divide="ignore"):
            q = np.sin(e) / e
        A[0:2, 4] = A[0:2, 4] / np.sinc(e / np.pi) * q
        return A, B, c

    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_secant_embedding(naive)


def test_ltv_without_the_affine_term_is_caught():
    def homogeneous(z, u, params):
        A, B, _ = solution.ltv_model(z, u, params)
        return A, B, np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"c_c.*makes the model exact"):
        check_ltv_model(homogeneous)


def test_ltv_with_the_embedding_instead_of_the_jacobian_is_caught():
    def embedding(z, u, params):
        A, B = ch02.lpv_matrices(np.array([z[2], z[3], u[0], z[4]]), params)
        return A, B, np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"df/dz.*heading column") as err:
        check_ltv_model(embedding)
    assert "-vx sin(psi)" not in str(err.value)  # the hint names the entries, not the formula


def test_cost_with_q_on_the_last_sample_is_caught():
    def all_q(states, inputs, reference, Q, R, P):
        e = states - reference
        return float(np.sum(e ** 2 @ Q) + np.sum(inputs ** 2 @ R))

    with pytest.raises(ExerciseFailure, match=r"the terminal term \(i = K, weight P\) is wrong: the stage sum runs to "
                                              "i = K|it uses Q instead of P"):
        check_closed_loop_cost(all_q)


def test_cost_without_inputs_is_caught():
    def no_inputs(states, inputs, reference, Q, R, P):
        return solution.closed_loop_cost(states, 0 * inputs, reference, Q, R, P)

    with pytest.raises(ExerciseFailure, match=r"the input term of step i = 0 \(weight R\) is wrong: it is missing"):
        check_closed_loop_cost(no_inputs)
