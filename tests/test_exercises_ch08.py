"""Chapter 8's exercise checks: the reference solutions pass, wrong answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    check_closed_loop_cost,
    check_ltv_model,
    check_secant_embedding,
)
from mpcbook.exercises.solutions import ch02
from mpcbook.exercises.solutions import ch08 as solution
from mpcbook.prediction import continuous_model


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


def test_package_models_pass():
    assert check_secant_embedding(lambda z, u, a: tuple(vars(continuous_model("secant", z, u, a)).values()))
    assert check_ltv_model(lambda z, u: tuple(vars(continuous_model("ltv", z, u)).values()))


def test_stub_is_reported_as_not_attempted():
    def stub(*args):
        raise NotImplementedError

    for check in (check_secant_embedding, check_ltv_model, check_closed_loop_cost):
        with pytest.raises(ExerciseNotAttempted):
            check(stub)


def test_paper_embedding_is_told_it_has_no_heading_column():
    def paper(z, u, anchor):
        A, B = ch02.lpv_matrices(np.array([z[2], z[3], u[0], z[4]]))
        return A, B, np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"A_c\[0, 4\] = A_c\[1, 4\] = 0"):
        check_secant_embedding(paper)


def test_sinc_embedding_fails_the_rotation_test():
    def sinc(z, u, anchor):
        A = ch02.heading_coupled_matrices(np.array([z[2], z[3], u[0], z[4]]))[0]
        return A, ch02.lpv_matrices(np.array([z[2], z[3], u[0], z[4]]))[1], np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"rotated map.*psi - psi_anchor only"):
        check_secant_embedding(sinc)


def test_naive_quotient_fails_on_the_anchor():
    def naive(z, u, anchor):
        A, B, c = solution.secant_embedding(z, u, anchor)
        e = z[4] - anchor
        with np.errstate(invalid="ignore", divide="ignore"):
            q = np.sin(e) / e
        A[0:2, 4] = A[0:2, 4] / np.sinc(e / np.pi) * q
        return A, B, c

    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_secant_embedding(naive)


def test_ltv_without_the_affine_term_is_caught():
    def homogeneous(z, u):
        A, B, _ = solution.ltv_model(z, u)
        return A, B, np.zeros(6)

    with pytest.raises(ExerciseFailure, match=r"c_c.*makes the model exact"):
        check_ltv_model(homogeneous)


def test_ltv_with_the_embedding_instead_of_the_jacobian_is_caught():
    def embedding(z, u):
        A, B = ch02.lpv_matrices(np.array([z[2], z[3], u[0], z[4]]))
        return A, B, np.zeros(6)

    with pytest.raises(ExerciseFailure, match="df/dz"):
        check_ltv_model(embedding)


def test_cost_with_q_on_the_last_sample_is_caught():
    def all_q(states, inputs, reference, Q, R, P):
        e = states - reference
        return float(np.sum(e ** 2 @ Q) + np.sum(inputs ** 2 @ R))

    with pytest.raises(ExerciseFailure, match="weights it with P"):
        check_closed_loop_cost(all_q)
