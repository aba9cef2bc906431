"""The prediction models of mpcbook.prediction: exactness, first-order accuracy, discretisation."""

import math

import casadi as ca
import numpy as np
import pytest
from casadi_helpers import casadi_only, value_at
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from mpcbook.lpv import continuous_matrices, discrete_matrices, scheduling
from mpcbook.model import dynamics
from mpcbook.params import VehicleParams
from mpcbook.prediction import (
    EMBEDDINGS,
    EXACT_EMBEDDINGS,
    continuous_model,
    continuous_models,
    discrete_model,
    jacobians,
    model_entries,
    prediction_models,
)

finite = dict(allow_nan=False, allow_infinity=False)
states = st.tuples(st.floats(-200, 200, **finite), st.floats(-200, 200, **finite),
                   st.floats(0.5, 60, **finite), st.floats(-8, 8, **finite), st.floats(-7, 7, **finite),
                   st.floats(-3, 3, **finite))
inputs = st.tuples(st.floats(-0.6, 0.6, **finite), st.floats(-6, 2, **finite))
anchors = st.floats(-7, 7, **finite)


def _rel(a, b):
    return np.max(np.abs(a - b) / (1.0 + np.abs(b)))


@settings(max_examples=300, deadline=None)
@given(z=states, u=inputs, anchor=anchors)
def test_exact_embeddings_reproduce_eq3_at_the_schedule(z, u, anchor):
    z, u = np.array(z), np.array(u)
    f = dynamics(z, u)
    for name in EXACT_EMBEDDINGS:
        m = continuous_model(name, z, u, psi_anchor=anchor)
        assert _rel(m.A @ z + m.B @ u + m.c, f) < 1e-12, name


@settings(max_examples=200, deadline=None)
@given(z=states, u=inputs)
@example(z=(0.0, 0.0, 1.0, 0.3, 0.2, -0.4), u=(0.1, 0.0))  # vx = v_low, the low-speed model's kink
def test_ltv_is_exact_at_its_point_and_has_the_true_jacobian(z, u):
    z, u = np.array(z), np.array(u)
    m = continuous_model("ltv", z, u)
    assert _rel(m(z, u), dynamics(z, u)) < 1e-12
    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    f = dynamics(zs, us)
    jac = ca.Function("J", [zs, us], [ca.jacobian(f, zs), ca.jacobian(f, us)])
    J_z, J_u = (np.array(M) for M in jac(z, u))
    assert _rel(m.A, J_z) < 1e-12 and _rel(m.B, J_u) < 1e-12


def test_paper_embedding_is_eq12_and_eq13():
    rng = np.random.default_rng(0)
    for _ in range(50):
        z = np.array([*rng.uniform(-50, 50, 2), rng.uniform(1, 40), rng.uniform(-3, 3), rng.uniform(-3, 3),
                      rng.uniform(-1, 1)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-6, 2)])
        A_c, B_c = continuous_matrices(scheduling(z, u))
        m = continuous_model("paper", z, u)
        assert np.array_equal(m.A, A_c) and np.array_equal(m.B, B_c) and not m.c.any()
        for method in ("euler", "zoh"):
            A, B = discrete_matrices(scheduling(z, u), 0.05, method=method)
            d = discrete_model("paper", z, u, 0.05, method=method)
            assert np.allclose(d.A, A, rtol=1e-12, atol=1e-14) and np.allclose(d.B, B, rtol=1e-12, atol=1e-14)
            assert np.max(np.abs(d.c)) < 1e-14


def test_sinc_is_the_secant_from_heading_zero_and_has_no_affine_term():
    rng = np.random.default_rng(1)
    for _ in range(50):
        z = np.array([0.0, 0.0, rng.uniform(1, 30), rng.uniform(-2, 2), rng.uniform(-3, 3), 0.1])
        u = np.array([0.1, 0.0])
        s, q = continuous_model("sinc", z, u), continuous_model("secant", z, u, psi_anchor=0.0)
        assert np.array_equal(s.A, q.A) and not s.c.any() and not q.c.any()
        assert s.A[0, 4] != 0.0 or s.A[1, 4] != 0.0  # the heading reaches the position
    at_zero = continuous_model("sinc", np.array([0, 0, 10.0, 1.0, 0.0, 0.0]), np.zeros(2))
    assert at_zero.A[1, 4] == 10.0 and at_zero.A[0, 4] == -1.0  # sin(psi)/psi -> 1, no NaN


@pytest.mark.parametrize("theta", [0.3, 1.5707963, 3.0, -2.2])
def test_secant_is_invariant_under_a_rotation_of_the_map_and_sinc_is_not(theta):
    z = np.array([3.0, -2.0, 12.0, 0.4, 0.25, 0.1])
    u = np.array([0.05, 0.5])
    anchor = 0.1
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    zr = z.copy()
    zr[:2], zr[4] = R @ z[:2], z[4] + theta
    m, mr = continuous_model("secant", z, u, anchor), continuous_model("secant", zr, u, anchor + theta)
    dz = np.array([0.0, 0.0, -0.5, 0.2, 0.15, -0.05])  # a state away from the schedule
    rot = np.eye(6)
    rot[:2, :2] = R
    lhs = mr(zr + rot @ dz, u)  # rotated problem, rotated perturbation (psi shifts with the map)
    rhs = m(z + dz, u)
    assert np.allclose(lhs[:2], R @ rhs[:2], atol=1e-12) and np.allclose(lhs[2:], rhs[2:], atol=1e-12)
    s, sr = continuous_model("sinc", z, u), continuous_model("sinc", zr, u)
    assert not np.allclose(sr(zr + rot @ dz, u)[:2], R @ s(z + dz, u)[:2], atol=1e-6)


@pytest.mark.parametrize("name", EMBEDDINGS)
def test_the_error_away_from_the_schedule_is_first_order_for_embeddings_and_second_order_for_ltv(name):
    z = np.array([5.0, 1.0, 13.0, 0.5, 0.4, 0.2])
    u = np.array([0.08, 0.3])
    m = continuous_model(name, z, u, psi_anchor=0.25)
    direction_z = np.array([0.0, 0.0, 1.0, 0.5, 1.0, 0.5])
    direction_u = np.array([0.5, 1.0])
    errors = []
    for h in (1e-2, 1e-3, 1e-4):
        zh, uh = z + h * direction_z, u + h * direction_u
        errors.append(np.linalg.norm(m(zh, uh) - dynamics(zh, uh)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    if name == "ltv":
        assert np.all(ratios > 80) and np.all(ratios < 120), ratios  # O(h^2): 100x per decade
    else:
        assert np.all(ratios > 8) and np.all(ratios < 12), ratios  # O(h): 10x per decade


def test_secant_predicts_a_heading_change_better_than_paper_and_sinc_on_a_north_road():
    # a road heading north (psi_ref = pi/2), car turned 0.1 rad to the left of it; the schedule
    # (previous plan) had it aligned with the road
    psi_ref = np.pi / 2
    z_bar = np.array([0.0, 0.0, 15.0, 0.0, psi_ref, 0.0])
    z = z_bar.copy()
    z[4] += 0.1
    u = np.zeros(2)
    truth = dynamics(z, u)[:2]
    err = {n: np.linalg.norm(continuous_model(n, z_bar, u, psi_ref)(z, u)[:2] - truth) for n in EMBEDDINGS}
    assert err["secant"] < 0.1 * err["paper"] and err["secant"] < 0.1 * err["sinc"]
    assert err["ltv"] < 0.1 * err["paper"]


@pytest.mark.parametrize("name", EMBEDDINGS)
def test_zoh_is_the_exact_solution_of_the_frozen_affine_model(name):
    z = np.array([1.0, 2.0, 9.0, 0.3, 0.2, 0.15])
    u = np.array([0.1, -1.0])
    ts = 0.05
    m = continuous_model(name, z, u, psi_anchor=0.05)
    d = discrete_model(name, z, u, ts, psi_anchor=0.05, method="zoh")
    z0 = z + np.array([0.1, -0.1, 0.3, -0.1, 0.05, 0.02])
    sol = solve_ivp(lambda t, x: m(x, u), (0, ts), z0, rtol=1e-12, atol=1e-12, method="DOP853")
    assert np.allclose(d(z0, u), sol.y[:, -1], rtol=1e-9, atol=1e-10)
    e = discrete_model(name, z, u, ts, psi_anchor=0.05, method="euler")
    assert np.allclose(e.A, np.eye(6) + ts * m.A) and np.allclose(e.B, ts * m.B)
    assert np.allclose(e.c, ts * m.c)


def test_prediction_models_stack_and_clip_the_speed():
    states_ = np.tile([0.0, 0.0, 0.0, 0.0, 0.1, 0.0], (9, 1))  # vx = 0 in the schedule
    inputs_ = np.zeros((8, 2))
    models = prediction_models("secant", states_, inputs_, 0.05, anchors=np.zeros(8), vx_min=1.0)
    assert models.A.shape == (8, 6, 6) and models.B.shape == (8, 6, 2) and models.c.shape == (8, 6)
    assert np.all(np.isfinite(models.A))
    single = discrete_model("secant", np.array([0, 0, 1.0, 0, 0.1, 0]), np.zeros(2), 0.05, 0.0)
    assert np.array_equal(models.A[3], single.A) and np.array_equal(models.c[3], single.c)


@pytest.mark.parametrize("call, match", [
    (lambda: continuous_model("tangent", np.ones(6), np.zeros(2)), "embedding: must be one of"),
    (lambda: continuous_model("secant", np.ones(6), np.zeros(2)), "psi_anchor"),
    (lambda: continuous_model("paper", np.full(6, np.nan), np.zeros(2)), "must be finite"),
    (lambda: continuous_model("paper", np.ones(5), np.zeros(2)), "rows of 6 states and 2 inputs"),
    (lambda: discrete_model("paper", np.ones(6), np.zeros(2), 0.0), "ts: must be"),
    (lambda: discrete_model("paper", np.ones(6), np.zeros(2), 0.05, method="rk4"), "method: must be one of"),
    (lambda: continuous_matrices([np.nan, 0.0, 0.0, 0.0]), r"p\[0\] \(vx\)"),
])
def test_bad_input_gets_a_clear_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("vx", [1.2, 0.6, 0.0])  # above v_low, and the low-speed model below it
def test_jacobians_match_finite_differences_at_low_speed(vx):
    z = np.array([0.0, 0.0, vx, -0.4, 2.5, 0.8])
    u = np.array([-0.3, 1.0])
    J, Ju = jacobians(z, u)
    h = 1e-6
    for j in range(6):
        dz = np.zeros(6)
        dz[j] = h
        central = (dynamics(z + dz, u) - dynamics(z - dz, u)) / (2 * h)
        assert np.allclose(central, J[:, j], rtol=1e-6, atol=1e-5)
    for j in range(2):
        du = np.zeros(2)
        du[j] = h
        central = (dynamics(z, u + du) - dynamics(z, u - du)) / (2 * h)
        assert np.allclose(central, Ju[:, j], rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("name", EMBEDDINGS)
@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_each_row_of_a_horizon_is_the_model_of_that_row_alone(name, method):
    """No row of a stacked horizon leaks into another (broadcasting, the batched expm)."""
    rng = np.random.default_rng(5)
    Z = np.column_stack([rng.uniform(-50, 50, (8, 2)), rng.uniform(1, 30, 8), rng.uniform(-2, 2, 8),
                         rng.uniform(-4, 4, 8), rng.uniform(-1, 1, 8)])
    U = np.column_stack([rng.uniform(-0.5, 0.5, 8), rng.uniform(-6, 2, 8)])
    anchors_ = rng.uniform(-4, 4, 8)
    batch = prediction_models(name, Z, U, 0.05, anchors=anchors_, method=method)
    for i in range(8):
        one = discrete_model(name, Z[i], U[i], 0.05, psi_anchor=anchors_[i], method=method)
        assert np.allclose(batch.A[i], one.A, rtol=1e-13, atol=1e-14)
        assert np.allclose(batch.B[i], one.B, rtol=1e-13, atol=1e-14)
        assert np.allclose(batch.c[i], one.c, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", EMBEDDINGS)
def test_models_are_translation_invariant(name):
    """X, Y enter no model (their columns of A_c are zero): the centred QP keeps the same c."""
    z = np.array([3.0, -4.0, 11.0, 0.4, 0.3, 0.1])
    u = np.array([0.05, 0.2])
    moved = z + np.array([120.0, -75.0, 0, 0, 0, 0])
    a, b = continuous_model(name, z, u, 0.2), continuous_model(name, moved, u, 0.2)
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B) and np.allclose(a.c, b.c, atol=1e-12)
    assert not a.A[:, :2].any()
    d = discrete_model(name, z, u, 0.05, 0.2, method="zoh")
    assert np.allclose(d.A[:, :2], np.eye(6)[:, :2], atol=1e-15)


def test_model_entries_name_a_bad_embedding_and_use_the_given_car():
    z, u = [0.0, 0.0, 12.0, 0.3, 0.2, 0.1], [0.05, 0.5]
    message = r"^embedding: must be one of 'paper', 'sinc', 'secant', 'ltv', got 'tangent'$"
    with pytest.raises(ValueError, match=message):
        model_entries("tangent", z, u)
    car = VehicleParams(m=1000.0, C_af=90_000.0)
    cd = math.cos(u[0])
    alpha_f = u[0] - (z[3] + car.l_f * z[5]) / z[2]
    for name in EMBEDDINGS:
        A, B, _ = model_entries(name, z, u, 0.1, car)
        assert A[(3, 3)] == pytest.approx(-(car.beta_f * cd + car.beta_r) / z[2], rel=1e-14), name  # a44, eq. (12)
        b30 = car.beta_f * (cd - alpha_f * math.sin(u[0])) if name == "ltv" else car.beta_f * cd
        assert B[(3, 0)] == pytest.approx(b30, rel=1e-14), name


# a car unlike Table I's in every parameter the models use, with a wider low-speed band (2 m/s)
OTHER_CAR = VehicleParams(C_af=90_000.0, C_ar=120_000.0, l_f=1.3, l_r=1.2, I_z=2100.0, m=1200.0, v_low=2.0)


@pytest.mark.parametrize("name", EMBEDDINGS)
@pytest.mark.parametrize("vx", [12.0, 1.2])  # above the other car's v_low, and inside its band
def test_every_model_uses_the_given_car(name, vx):
    """Each public model function reproduces eq. (3) of the car it is given, not Table I's."""
    z = np.array([4.0, -2.0, vx, 0.3, 0.4, 0.2])
    u = np.array([0.08, -1.0])
    f = dynamics(z, u, OTHER_CAR)
    assert not np.allclose(f, dynamics(z, u), rtol=1e-3)  # the two cars differ at this point
    ts = 0.05
    one = continuous_model(name, z, u, 0.1, OTHER_CAR)
    assert np.allclose(one(z, u), f, rtol=1e-13, atol=1e-12)
    stacked = continuous_models(name, [z, z], [u, u], [0.1, 0.1], OTHER_CAR)
    assert np.allclose(stacked(np.array([z, z]), np.array([u, u])), [f, f], rtol=1e-13, atol=1e-12)
    step = discrete_model(name, z, u, ts, 0.1, OTHER_CAR)
    assert np.allclose(step(z, u), z + ts * f, rtol=1e-13, atol=1e-12)  # eq. (13) with the affine term
    horizon = prediction_models(name, [z, z], [u, u], ts, [0.1, 0.1], OTHER_CAR, vx_min=0.0)
    assert np.allclose(horizon(np.array([z, z]), np.array([u, u])), [z + ts * f] * 2, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("vx", [2.5, 1.2, 0.0])  # above the other car's v_low = 2 m/s, and below it
def test_jacobians_of_the_given_car_match_its_finite_differences(vx):
    z = np.array([0.0, 0.0, vx, -0.4, 2.5, 0.8])
    u = np.array([-0.3, 1.0])
    J, Ju = jacobians(z, u, OTHER_CAR)
    assert J.shape == (6, 6) and Ju.shape == (6, 2)
    h = 1e-6
    for j, dz in enumerate(np.eye(6) * h):
        central = (dynamics(z + dz, u, OTHER_CAR) - dynamics(z - dz, u, OTHER_CAR)) / (2 * h)
        assert np.allclose(J[:, j], central, rtol=1e-6, atol=1e-5), j
    for j, du in enumerate(np.eye(2) * h):
        central = (dynamics(z, u + du, OTHER_CAR) - dynamics(z, u - du, OTHER_CAR)) / (2 * h)
        assert np.allclose(Ju[:, j], central, rtol=1e-6, atol=1e-5), j


def test_jacobians_of_several_points_are_stacked_row_by_row():
    Z = np.array([[0.0, 0.0, 12.0, 0.3, 0.2, 0.1], [1.0, 2.0, 0.5, -0.2, 1.0, -0.3], [0, 0, 30.0, 0, -2.0, 0]])
    U = np.array([[0.05, 0.5], [-0.2, -3.0], [0.0, 1.0]])
    J, Ju = jacobians(Z, U)
    assert J.shape == (3, 6, 6) and Ju.shape == (3, 6, 2)
    for i in range(3):
        Ji, Jui = jacobians(Z[i], U[i])
        assert np.array_equal(J[i], Ji) and np.array_equal(Ju[i], Jui)


def test_the_schedule_may_be_any_real_numbers():
    """Integers and fractions are read as floats: the same models, float64, the speed clip not truncated."""
    from fractions import Fraction as F

    z = [F(3), F(-1, 2), F(25, 2), F(3, 10), F(1, 5), F(1, 10)]
    u = [F(1, 20), F(1, 2)]
    zf, uf = np.array(z, float), np.array(u, float)
    a, b = continuous_models("secant", [z], [u], [F(1, 10)]), continuous_models("secant", [zf], [uf], [0.1])
    assert a.A.dtype == np.float64 and np.array_equal(a.A, b.A) and np.array_equal(a.c, b.c)
    j = jacobians(z, u)
    assert j[0].dtype == np.float64 and np.array_equal(j[0], jacobians(zf, uf)[0])
    value = a(np.array([z], dtype=object), np.array([u], dtype=object))
    assert value.dtype == np.float64 and np.array_equal(value, b(zf[None], uf[None]))
    standing = [[0, 0, 0, 0, 0, 0]]  # integers, vx = 0: clipped to 0.5 m/s, not truncated back to 0
    clipped = prediction_models("paper", standing, [[0, 0]], 0.05, vx_min=0.5)
    expected = prediction_models("paper", [[0.0, 0.0, 0.5, 0.0, 0.0, 0.0]], [[0.0, 0.0]], 0.05, vx_min=0.5)
    assert np.array_equal(clipped.A, expected.A)


@pytest.mark.parametrize("call, message", [
    (lambda: continuous_models("paper", np.ones((3, 6)), np.ones((3, 3))),
     r"^z_bar/u_bar: the schedule needs rows of 6 states and 2 inputs, got shapes \(3, 6\) and \(3, 3\)$"),
    (lambda: continuous_models("paper", np.ones((3, 5)), np.ones((3, 2))),
     r"^z_bar/u_bar: the schedule needs rows of 6 states and 2 inputs, got shapes \(3, 5\) and \(3, 2\)$"),
    (lambda: continuous_models("paper", np.ones((3, 6)), np.ones((2, 2))), r"got shapes \(3, 6\) and \(2, 2\)$"),
    (lambda: continuous_models("paper", np.ones((2, 3, 6)), np.ones((2, 2))), r"got shapes \(2, 3, 6\)"),
    (lambda: jacobians(np.ones((3, 6)), np.ones((3, 2, 1))), r"and \(3, 2, 1\)$"),
    (lambda: continuous_models("paper", [[0, 0, 1, 0, np.inf, 0]], [[0, 0]]),
     r"^z_bar/u_bar: the scheduled state and input must be finite$"),
    (lambda: continuous_models("paper", [[0, 0, 1, 0, 0, 0]], [[np.nan, 0]]), "must be finite$"),
    (lambda: continuous_models("tangent", np.ones((1, 6)), np.ones((1, 2))),
     r"^embedding: must be one of 'paper', 'sinc', 'secant', 'ltv', got 'tangent'$"),
    (lambda: continuous_models("secant", np.ones((1, 6)), np.ones((1, 2))),
     r"^psi_anchor: the 'secant' embedding needs finite anchor headings \(rad\)$"),
    (lambda: continuous_models("secant", np.ones((1, 6)), np.ones((1, 2)), [np.nan]), r"^psi_anchor: the 'secant'"),
    (lambda: model_entries("secant", [0, 0, 1, 0, 0, 0], [0, 0]),
     r"^psi_anchor: the 'secant' embedding needs finite anchor headings \(rad\)$"),
    (lambda: continuous_model("paper", np.ones((1, 6)), np.ones(2)),
     r"^z_bar/u_bar: one scheduled point has shapes \(6,\) and \(2,\), got \(1, 6\) and \(2,\)$"),
    (lambda: discrete_model("paper", np.ones(6), np.ones((2, 1)), 0.05), r"got \(6,\) and \(2, 1\)$"),
])
def test_bad_schedules_get_their_exact_message(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@pytest.mark.parametrize("name", EMBEDDINGS)
@pytest.mark.parametrize("symbolic", range(9))  # z[0..5], u[0..1], the anchor
def test_one_symbol_among_numbers_gives_the_numeric_model(name, symbolic):
    """Any single entry may be a CasADi symbol: every operation then takes CasADi's namespace.

    A NumPy function called on a CasADi value only warns, so warnings are errors here (:func:`casadi_only`).
    """
    values = [5.0, -3.0, 1.4, 0.3, 0.6, 0.2, 0.07, 0.4, 0.25]  # z, u, anchor; vx inside the band of v_low = 2
    x = ca.SX.sym("x")
    mixed = [x if i == symbolic else v for i, v in enumerate(values)]
    with casadi_only():
        A, B, c = model_entries(name, mixed[:6], mixed[6:8], mixed[8], OTHER_CAR)
    An, Bn, cn = model_entries(name, values[:6], values[6:8], values[8], OTHER_CAR)
    for entries, numeric in ((A, An), (B, Bn), (c, cn)):
        assert entries.keys() == numeric.keys()
        for key, entry in entries.items():
            expected = pytest.approx(float(numeric[key]), rel=1e-14, abs=1e-14)
            assert value_at(entry, x, values[symbolic]) == expected, (name, key)
