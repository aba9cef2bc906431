"""Chapter 2's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import numpy as np
import pytest

from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ForbiddenCall,
    check_discrete_matrices,
    check_heading_coupled_embedding,
    check_lpv_matrices,
)
from mpcbook.lpv import continuous_matrices, discrete_matrices
from mpcbook.prediction import continuous_model

solution = load_solutions("ch02")


def test_checks_are_listed():
    assert CHECKS["ch02"] == ("check_lpv_matrices", "check_discrete_matrices",
                              "check_heading_coupled_embedding")


@pytest.mark.parametrize("check, answer", [
    (check_lpv_matrices, solution.lpv_matrices),
    (check_discrete_matrices, solution.discrete_matrices),
    (check_heading_coupled_embedding, solution.coupled_matrices),
])
@pytest.mark.parametrize("seed", [0, 3])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


def _sinc_model(p, params):
    z = np.array([0.0, 0.0, p[0], p[1], p[3], 0.0])
    model = continuous_model("sinc", z, np.array([p[2], 0.0]), params=params)
    return model.A, model.B


@pytest.mark.parametrize("check, borrowed, name", [
    (check_lpv_matrices, lambda p, params: continuous_matrices(p, params), "mpcbook.lpv.continuous_matrices"),
    (check_discrete_matrices, lambda p, ts, method, params: discrete_matrices(p, ts, params, method),
     "mpcbook.lpv.discrete_matrices"),
    (check_heading_coupled_embedding, _sinc_model, "mpcbook.prediction.continuous_model"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 2\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


def test_discretising_the_package_matrices_yourself_is_allowed():
    """2.2 is about the discretisation: A_c and B_c may come from mpcbook.lpv.continuous_matrices."""
    from scipy.linalg import expm

    def own_discretisation(p, ts, method, params):
        A_c, B_c = continuous_matrices(p, params)
        if method == "euler":
            return np.eye(6) + ts * A_c, ts * B_c
        M = np.zeros((8, 8))
        M[:6, :6], M[:6, 6:] = A_c, B_c
        E = expm(ts * M)
        return E[:6, :6], E[:6, 6:]

    assert check_discrete_matrices(own_discretisation).passed


def test_paper_typo_2x2_B_is_explained():
    def paper_text(p, params):
        A, B = solution.lpv_matrices(p, params)
        return A, B[[3, 2], :]  # the "2 x 2" of the paper's text

    with pytest.raises(ExerciseFailure, match=r"shape \(2, 2\), expected \(6, 2\).*6 x 2.*typo"):
        check_lpv_matrices(paper_text)


def test_wrong_a46_sign_names_the_entry():
    def wrong(p, P):
        A, B = solution.lpv_matrices(p, P)
        vx = p[0]
        A[3, 5] = -vx - (P.beta_f * np.cos(p[2]) * P.l_f + P.beta_r * P.l_r) / vx  # + instead of -
        return A, B

    with pytest.raises(ExerciseFailure, match=r"A_c\(p\): entry \[3, 5\] \(row vy_dot, column omega\)") as err:
        check_lpv_matrices(wrong)
    assert "not the paper's" not in str(err.value)  # it is not exact, so no "another embedding" hint


def test_exact_but_different_embedding_is_told_so():
    with pytest.raises(ExerciseFailure, match=r"A_c\(p\): entry \[[01], [234]\] \(row [XY]_dot, column "
                                              r"(vx|vy|psi)\).*exact embedding but not the paper's"):
        check_lpv_matrices(solution.coupled_matrices)


def test_a_lookup_of_the_stored_cases_fails_the_exactness_cases():
    """Answering the stored cases from the data file and anything else with zeros: the seeded cases catch it."""
    from mpcbook.exercises._data import stored_cases

    table = {tuple(c["p"]): (np.array(c["A_c"]), np.array(c["B_c"])) for c in stored_cases("lpv_matrices")}

    def lookup(p, params):
        return table.get(tuple(p), (np.zeros((6, 6)), np.zeros((6, 2))))

    with pytest.raises(ExerciseFailure, match=r"not an exact embedding: \(A_c z \+ B_c u\)\[\d\]"):
        check_lpv_matrices(lookup)


def test_zoh_answered_with_euler_gets_hint():
    def euler_only(p, ts, method, params):
        return solution.discrete_matrices(p, ts, "euler", params)

    with pytest.raises(ExerciseFailure, match=r"A \(zoh\).*This is the Euler matrix"):
        check_discrete_matrices(euler_only)


def test_missing_ts_gets_the_ts_hint_not_the_shape_hint():
    def no_ts(p, ts, method, params):
        A, B = solution.discrete_matrices(p, ts, method, params)
        if method == "euler":
            return A, solution.lpv_matrices(p, params)[1]
        return A, B

    with pytest.raises(ExerciseFailure, match=r"B \(euler\): entry .*B is B_c itself: the sample time ts is missing") \
            as err:
        check_discrete_matrices(no_ts)
    assert "2 x 2" not in str(err.value)


def test_paper_embedding_fails_the_coupling_exercise():
    with pytest.raises(ExerciseFailure, match=r"like the paper's, has A_c\[0, 4\] = A_c\[1, 4\] = 0"):
        check_heading_coupled_embedding(solution.lpv_matrices)


def test_naive_sin_over_psi_fails_at_zero_heading():
    def naive(p, params):
        A, B = solution.lpv_matrices(p, params)
        vx, vy, _, psi = p
        with np.errstate(invalid="ignore", divide="ignore"):
            A[0, 3], A[0, 4] = 0.0, -vy * np.sin(psi) / psi
            A[1, 2], A[1, 4] = 0.0, vx * np.sin(psi) / psi
        return A, B

    with pytest.raises(ExerciseFailure, match="non-finite"):
        check_heading_coupled_embedding(naive)


def test_unnormalised_reading_of_np_sinc_is_not_exact():
    def sinc_trap(p, params):
        A, B = solution.lpv_matrices(p, params)
        vx, vy, _, psi = p
        A[0, 3], A[0, 4] = 0.0, -vy * np.sinc(psi)  # np.sinc(psi) is sin(pi psi) / (pi psi)
        A[1, 2], A[1, 4] = 0.0, vx * np.sinc(psi)
        return A, B

    with pytest.raises(ExerciseFailure, match=r"not an exact embedding: \(A_c z \+ B_c u\)\[[01]\] \([XY]_dot\)"):
        check_heading_coupled_embedding(sinc_trap)
