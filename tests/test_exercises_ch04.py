"""Chapter 4's exercise checks: the reference solutions pass, wrong or borrowed answers fail helpfully."""

import re

import numpy as np
import pytest

from mpcbook.comparison import closed_loop_cost
from mpcbook.controllers.algorithm1 import chord_margin
from mpcbook.controllers.base import admissible_input
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import (
    CHECKS,
    ExerciseFailure,
    ExerciseNotAttempted,
    ForbiddenCall,
    check_admissible_input,
    check_chord_radius,
    check_nmpc_cost,
    run_check,
)
from mpcbook.params import MPCParams

solution = load_solutions("ch04")


def test_checks_are_listed():
    assert CHECKS["ch04"] == ("check_nmpc_cost", "check_chord_radius", "check_admissible_input")


@pytest.mark.parametrize("check, answer", [
    (check_nmpc_cost, solution.nmpc_cost),
    (check_chord_radius, solution.chord_radius),
    (check_admissible_input, solution.admissible_input),
])
@pytest.mark.parametrize("seed", [0, 3])
def test_solutions_pass(check, answer, seed):
    assert check(answer, seed=seed).passed


class _Run:
    def __init__(self, states, inputs, reference):
        self.states, self.inputs, self.reference = states, inputs, reference


def _package_cost(Z, U, Z_ref, Q, R, P):
    mpc = MPCParams(Q=tuple(np.diag(Q)), R=tuple(np.diag(R)), P=tuple(np.diag(P)))
    return closed_loop_cost(_Run(Z, U, Z_ref), mpc)


@pytest.mark.parametrize("check, borrowed, name", [
    (check_nmpc_cost, _package_cost, "mpcbook.comparison.closed_loop_cost"),
    (check_chord_radius, lambda r, L: r + chord_margin(r, L), "mpcbook.controllers.algorithm1.chord_margin"),
    (check_admissible_input, admissible_input, "mpcbook.controllers.base.admissible_input"),
])
def test_answers_calling_the_package_are_refused(check, borrowed, name):
    with pytest.raises(ForbiddenCall, match=rf"Exercise 4\.\d asks you to write this yourself: your function called "
                                            rf"{name}"):
        check(borrowed)


def _cost(Z, U, Z_ref, Q, R, P, terminal="P", inputs=True, upto=None, start=0, diagonal=False, square=True):
    E = Z - Z_ref
    N = len(U)
    if diagonal:
        Q, R, P = np.diag(np.diag(Q)), np.diag(np.diag(R)), np.diag(np.diag(P))
    norm = (lambda x, W: x @ W @ x) if square else (lambda x, W: np.sqrt(x @ W @ x))
    J = sum(norm(E[i], Q) + (norm(U[i], R) if inputs else 0.0) for i in range(start, N))
    W = {"P": P, "Q": Q, "none": 0 * P}[terminal]
    return J + norm(E[N], W) + (norm(E[N], Q) if upto == "N" else 0.0)


@pytest.mark.parametrize("wrong, message", [
    (lambda *a: _cost(*a, terminal="Q"), r"the terminal term \(i = N, weight P\) is wrong: it uses Q instead of P"),
    (lambda *a: _cost(*a, terminal="none"), r"the terminal term \(i = N, weight P\) is wrong: it is missing"),
    (lambda *a: _cost(*a, inputs=False), r"the input term of step i = 0 \(weight R\) is wrong: it is missing"),
    (lambda *a: _cost(*a, upto="N"), "the stage sum runs to i = N as well"),
    (lambda *a: _cost(*a, start=1), r"the state term of step i = 0 \(weight Q\) is wrong: it is missing: the sum "
                                    "starts at i = 0"),
    (lambda *a: _cost(*a, diagonal=True), "the off-diagonal entries of Q are missing"),
    (lambda *a: _cost(*a, square=False), "the norms are not squared"),
    (lambda *a: _cost(*a) + 1.0, "no constant term"),
    (lambda *a: 2.0 * _cost(*a), r"the state term of step i = 0 \(weight Q\) is wrong: with e_0\[X\] = 1"),
])
def test_wrong_costs_name_the_term(wrong, message):
    with pytest.raises(ExerciseFailure, match=message) as err:
        check_nmpc_cost(wrong)
    text = str(err.value)
    assert re.search(message, text).start() < text.index("Eq. (11a)")  # the term first, then the formula


def test_chord_radius_without_margin_fails_with_the_cut():
    with pytest.raises(ExerciseFailure, match=r"too small.*midpoint is only"):
        check_chord_radius(lambda r, L: r)  # the paper-exact circle


def test_chord_radius_too_conservative_fails():
    with pytest.raises(ExerciseFailure, match="larger than needed"):
        check_chord_radius(lambda r, L: r + L / 2)


def test_chord_radius_below_half_length_is_explained():
    with pytest.raises(ExerciseFailure, match="smaller than L / 2"):
        check_chord_radius(lambda r, L: 0.4 * L if L > 0 else r)


@pytest.mark.parametrize("wrong, message", [
    (lambda u, up, m: np.clip(u, up - m.input_rate, up + m.input_rate), r"outside Table II's input bounds"),
    (lambda u, up, m: np.clip(u, m.input_lower, m.input_upper), r"outside the rate limits around u_prev"),
    (lambda u, up, m: u, r"outside (Table II's input bounds|the rate limits)"),
    (lambda u, up, m: up.copy(), "clipped further than needed"),
])
def test_wrong_admissible_inputs_are_named(wrong, message):
    with pytest.raises(ExerciseFailure, match=message):
        check_admissible_input(wrong)


def test_stub_is_not_attempted(capsys):
    def stub(*args):
        raise NotImplementedError

    with pytest.raises(ExerciseNotAttempted):
        check_chord_radius(stub)
    assert run_check(check_chord_radius, stub) is None
    assert "Not attempted yet" in capsys.readouterr().out
