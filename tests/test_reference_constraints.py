"""References of eq. (9)-(10) and the constraints of eq. (4)-(8)."""

import math

import numpy as np
import pytest
from casadi_helpers import casadi_only, value_at
from hypothesis import given, settings
from hypothesis import strategies as st

from mpcbook.constraints import (
    Obstacle,
    free_side,
    in_road_band,
    lateral_error,
    meeting_point,
    obstacle_clearance,
    road_halfspaces,
    side_gaps,
    tangent_halfspace,
    tangent_halfspaces,
)
from mpcbook.reference import horizon_window, kinematic_reference, paper_sine_road

finite = dict(allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("heading", [0.0, 0.7, 2.5, -2.9, math.pi])
def test_straight_line_at_constant_spacing(heading):
    ts, spacing = 0.05, 0.6
    s = spacing * np.arange(50)
    ref = kinematic_reference(3 + s * math.cos(heading), -2 + s * math.sin(heading), ts)
    psi = math.atan2(math.sin(heading), math.cos(heading))
    np.testing.assert_allclose(ref[:, 4], psi, atol=1e-12)  # the quadrant is kept (atan2)
    np.testing.assert_allclose(ref[:, 5], 0.0, atol=1e-9)
    np.testing.assert_allclose(ref[:, 2], spacing / ts, rtol=1e-12)
    np.testing.assert_allclose(ref[:, 3], 0.0, atol=1e-9)


def test_circle_at_constant_spacing_gives_constant_yaw_rate():
    ts, radius, dtheta = 0.05, 20.0, 0.03
    th = dtheta * np.arange(400)  # more than one full turn: psi must be unwrapped
    ref = kinematic_reference(radius * np.cos(th), radius * np.sin(th), ts)
    np.testing.assert_allclose(ref[:, 5], dtheta / ts, rtol=1e-9)
    chord = 2 * radius * math.sin(dtheta / 2)
    np.testing.assert_allclose(ref[:, 2], chord / ts, rtol=1e-9)
    assert np.all(np.diff(ref[:, 4]) > 0)


def test_horizon_window_end_of_road_repeats_the_last_row():
    ref = kinematic_reference(np.arange(12.0), np.zeros(12), 0.05)
    w = horizon_window(ref, 8, 8)
    assert w.shape == (9, 6)
    np.testing.assert_array_equal(w[:4], ref[8:12])
    np.testing.assert_array_equal(w[4:], np.tile(ref[-1], (5, 1)))


def test_paper_sine_passes_through_the_obstacle_with_zero_start_slope():
    x, y = paper_sine_road()
    assert x[0] == 0.0 and y[0] == 0.0
    ref = kinematic_reference(x, y, 0.05)
    A, L = 17.4753, 4 * 29.4819
    k = 2 * math.pi / L
    # zero slope at the origin: the first chord's slope is that of the parabola A k^2 X^2 / 2
    assert math.tan(ref[1, 4]) == pytest.approx(A * k**2 * x[1] / 2, rel=1e-3)
    np.testing.assert_allclose(y, A * (1 - np.cos(k * x)), atol=1e-12)
    assert A * (1 - math.cos(2 * math.pi * 29.4819 / L)) == pytest.approx(17.4753)
    spacing = np.hypot(np.diff(x), np.diff(y))
    assert spacing.max() / spacing.min() > 1.3  # intentionally non-equidistant


@settings(max_examples=300, deadline=None)
@given(st.floats(-np.pi, np.pi, **finite), st.floats(0.2, 5, **finite), st.floats(0.2, 5, **finite),
       st.floats(-1, 1, **finite), st.floats(-30, 30, **finite))
def test_road_halfspaces_equal_the_band_on_a_straight_segment(psi, R1, R2, frac, along):
    """eq. (6) == eq. (5) on a straight reference: inside points satisfy, outside violate."""
    Xr, Yr = 4.0, -7.0
    G, h = road_halfspaces(Xr, Yr, psi, R1, R2)
    t, n = np.array([math.cos(psi), math.sin(psi)]), np.array([-math.sin(psi), math.cos(psi)])
    e_inside = frac * (R1 if frac < 0 else R2) * 0.999
    p_in = np.array([Xr, Yr]) + along * t + e_inside * n
    assert np.all(G @ p_in <= h + 1e-9)
    assert lateral_error(p_in[0], p_in[1], Xr, Yr, psi) == pytest.approx(e_inside, abs=1e-9)
    for e_out in (R2 + 0.01 + abs(frac), -R1 - 0.01 - abs(frac)):
        p_out = np.array([Xr, Yr]) + along * t + e_out * n
        assert np.any(G @ p_out > h)


@settings(max_examples=500, deadline=None)
@given(st.floats(-50, 50, **finite), st.floats(-50, 50, **finite), st.floats(0.1, 5, **finite),
       st.floats(-np.pi, np.pi, **finite), st.floats(-3, 3, **finite), st.floats(-3, 3, **finite),
       st.sampled_from([1, -1]), st.floats(0, 1, **finite))
def test_tangent_halfspace_excludes_the_disc_and_touches_it_once(cx, cy, r, psi, ds, de, side, margin):
    ob = Obstacle(cx, cy, r)
    t, n = np.array([math.cos(psi), math.sin(psi)]), np.array([-math.sin(psi), math.cos(psi)])
    ref = ob.center + ds * t + de * n
    hs = tangent_halfspace(ob, ref[0], ref[1], psi, side, margin)
    R = r + margin
    assert math.hypot(hs.a, hs.b) == pytest.approx(1.0)
    # the whole (enlarged) disc lies on the unsafe side: its farthest point reaches exactly the line
    th = np.linspace(0, 2 * np.pi, 721)
    circle = ob.center[:, None] + R * np.vstack([np.cos(th), np.sin(th)])
    vals = hs.value(circle[0], circle[1])
    assert vals.max() <= 1e-9 * (1 + R + abs(hs.c))
    # the touch point is on the circle and on the line, and it is the only one
    assert math.hypot(hs.touch[0] - cx, hs.touch[1] - cy) == pytest.approx(R)
    assert hs.value(*hs.touch) == pytest.approx(0.0, abs=1e-9 * (1 + abs(hs.c)))
    assert np.sum(vals > -1e-6 * R) <= 3  # one touch point (neighbouring samples of it at most)
    # the touch point is on the requested side of the road through the centre
    assert side * float(n @ (np.array(hs.touch) - ob.center)) > 0


@settings(max_examples=200, deadline=None)
@given(st.floats(-50, 50, **finite), st.floats(-50, 50, **finite), st.floats(0.1, 5, **finite),
       st.sampled_from([1, -1]), st.integers(1, 12), st.integers(0, 2**31 - 1))
def test_tangent_halfspaces_equal_the_scalar_construction_row_by_row(cx, cy, r, side, n, seed):
    """The horizon-at-once form used by the LPVMPC equals eq. (8) step by step, tilt cap included."""
    rng = np.random.default_rng(seed)
    ob = Obstacle(cx, cy, r)
    X = cx + rng.uniform(-3 * r - 5, 3 * r + 5, n)  # points beside, before and past the disc
    Y = cy + rng.uniform(-3 * r - 5, 3 * r + 5, n)
    psi = rng.uniform(-np.pi, np.pi, n)
    margin = rng.uniform(0, 1, n)
    a, b, c = tangent_halfspaces(ob, X, Y, psi, side, margin)
    for i in range(n):
        hs = tangent_halfspace(ob, X[i], Y[i], psi[i], side, margin[i])
        assert (a[i], b[i], c[i]) == pytest.approx((hs.a, hs.b, hs.c), rel=1e-12, abs=1e-12 * (1 + abs(hs.c)))
    with pytest.raises(ValueError, match="side"):
        tangent_halfspaces(ob, X, Y, psi, 0, margin)


@settings(max_examples=200, deadline=None)
@given(st.floats(-50, 50, **finite), st.floats(-50, 50, **finite), st.floats(0.1, 5, **finite),
       st.sampled_from([1, -1]), st.integers(1, 12), st.integers(0, 2**31 - 1))
def test_tangent_rows_lie_exactly_radius_plus_margin_from_the_centre(cx, cy, r, side, n, seed):
    """The geometry of eq. (8) measured directly: each row's line is at distance r + margin from the
    centre (to rounding), its normal is a unit vector pointing away from the disc, within the tilt cap
    of the free side's road normal, and the line touches the enlarged circle."""
    rng = np.random.default_rng(seed)
    ob = Obstacle(cx, cy, r)
    X, Y = cx + rng.uniform(-3 * r - 5, 3 * r + 5, n), cy + rng.uniform(-3 * r - 5, 3 * r + 5, n)
    psi, margin = rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n)
    a, b, c = tangent_halfspaces(ob, X, Y, psi, side, margin)
    np.testing.assert_allclose(np.hypot(a, b), 1.0, rtol=0, atol=1e-14)
    # signed distance of the centre to the line a X + b Y = c: exactly -(r + margin), on the unsafe side
    np.testing.assert_allclose(a * cx + b * cy - c, -(r + margin), rtol=0, atol=1e-12 * (1 + abs(cx) + abs(cy)))
    tilt = np.arccos(np.clip(side * (-a * np.sin(psi) + b * np.cos(psi)), -1, 1))  # angle to the free normal
    assert np.all(tilt <= math.radians(60.0) + 1e-9)
    for i in range(n):
        hs = tangent_halfspace(ob, X[i], Y[i], psi[i], side, margin[i])
        assert hs.value(cx, cy) == pytest.approx(-(r + margin[i]), abs=1e-12 * (1 + abs(cx) + abs(cy)))
        touch = np.array(hs.touch)
        assert math.hypot(*(touch - ob.center)) == pytest.approx(r + margin[i], rel=1e-12)


def test_tangent_on_a_straight_road_by_hand():
    """Road along +X, disc of radius 1 (+ 0.25 margin) at the origin, pass on the left."""
    ob = Obstacle(0.0, 0.0, 1.0)
    beside = tangent_halfspace(ob, 0.0, -0.5, 0.0, +1, margin=0.25)  # reference point level with the centre
    assert (beside.a, beside.b, beside.c) == pytest.approx((0.0, 1.0, 1.25), abs=1e-15)  # Y >= 1.25
    assert beside.touch == pytest.approx((0.0, 1.25), abs=1e-15)
    a, b, c = tangent_halfspaces(ob, np.array([0.0, 0.625, 5.0]), np.zeros(3), np.zeros(3), +1, 0.25)
    # 0.625 m past the centre: sin(phi) = 0.625 / 1.25 = 1/2, the normal tilted 30 degrees forward
    np.testing.assert_allclose(a, [0.0, 0.5, math.sin(math.radians(60))], atol=1e-15)
    np.testing.assert_allclose(b, [1.0, math.cos(math.radians(30)), 0.5], atol=1e-15)
    np.testing.assert_allclose(c, [1.25, 1.25, 1.25], atol=1e-15)  # the centre is at the origin
    right = tangent_halfspace(ob, 0.0, 0.5, 0.0, -1)  # pass on the right: -Y >= 1
    assert (right.a, right.b, right.c) == pytest.approx((0.0, -1.0, 1.0), abs=1e-15)


def test_horizon_window_slices_inside_the_road_and_holds_the_last_row_past_it():
    ref = np.arange(60.0).reshape(10, 6)
    for k in range(12):
        w = horizon_window(ref, k, 3)
        assert w.shape == (4, 6)
        assert np.array_equal(w, ref[np.minimum(np.arange(k, k + 4), 9)])
        w[:] = -1.0  # a copy: writing into the window leaves the reference alone
    assert np.array_equal(ref, np.arange(60.0).reshape(10, 6))


def test_free_side_is_the_wider_gap_either_way():
    s = np.linspace(0, 40, 81)
    ref = kinematic_reference(s, np.zeros_like(s), 0.05)
    on_ref = Obstacle(20.0, 0.0, 1.0)
    assert side_gaps(on_ref, ref, 1.0, 4.0) == pytest.approx((3.0, 0.0))
    assert free_side(on_ref, ref, 1.0, 4.0) == 1  # the paper: pass on the left, 4 m side
    assert free_side(on_ref, ref, 4.0, 1.0) == -1  # mirrored road: pass on the right
    assert free_side(Obstacle(20.0, 2.5, 1.0), ref, 1.0, 4.0) == -1  # obstacle on the left half
    left, right = side_gaps(Obstacle(20.0, 0.0, 3.0), ref, 2.0, 2.0)
    assert left < 0 and right < 0  # blocked road


def test_road_band_membership_is_inclusive_at_both_edges():
    X = np.array([0.0, 0.0, 0.0, 0.0, 3.0])
    Y = np.array([2.0, -1.0, 2.0 + 1e-9, -1.0 - 1e-9, 0.5])
    inside = in_road_band(X, Y, np.zeros(5), np.zeros(5), np.zeros(5), 1.0, 2.0)
    assert inside.tolist() == [True, True, False, False, True]


def test_lateral_error_is_the_same_for_casadi_symbols():
    import casadi as ca

    X, Y, psi = ca.SX.sym("X"), ca.SX.sym("Y"), ca.SX.sym("psi")
    f = ca.Function("e", [X, Y, psi], [lateral_error(X, Y, 1.0, -2.0, psi)])
    for x, y, p in ((3.0, 4.0, 0.3), (-1.0, 0.5, -2.0), (0.0, 0.0, math.pi)):
        assert float(f(x, y, p)) == pytest.approx(lateral_error(x, y, 1.0, -2.0, p), abs=1e-14)
    assert lateral_error(1.0, 5.0, 1.0, 2.0, math.pi / 2) == pytest.approx(0.0, abs=1e-15)  # ahead, on the line
    assert lateral_error(0.0, 2.0, 1.0, 2.0, math.pi / 2) == pytest.approx(1.0)  # left of a road along +Y is -X


def test_obstacle_clearance_and_plain_form():
    ob = Obstacle(3.0, 4.0, 1.5)
    assert obstacle_clearance(0.0, 0.0, ob) == pytest.approx(3.5)
    np.testing.assert_allclose(obstacle_clearance(np.array([0.0, 3.0]), np.array([0.0, 4.0]), ob, margin=0.5),
                               [3.0, -2.0])
    assert ob.to_dict() == {"x": 3.0, "y": 4.0, "radius": 1.5, "vx": 0.0, "vy": 0.0}
    assert all(type(v) is float for v in Obstacle(np.int64(1), np.float32(2), 3).to_dict().values())
    np.testing.assert_array_equal(ob.center, [3.0, 4.0])


def test_side_gaps_with_a_margin_and_a_tie_passes_left():
    s = np.linspace(0, 40, 81)
    ref = kinematic_reference(s, np.zeros_like(s), 0.05)
    ob = Obstacle(20.0, 0.0, 1.0)
    assert side_gaps(ob, ref, 2.0, 2.0, margin=0.25) == pytest.approx((0.75, 0.75))
    assert free_side(ob, ref, 2.0, 2.0) == 1  # equal gaps: left
    assert free_side(Obstacle(20.0, -0.01, 1.0), ref, 2.0, 2.0) == 1  # a hair to the right: pass left
    assert free_side(Obstacle(20.0, 0.01, 1.0), ref, 2.0, 2.0) == -1
    # measured at the reference point nearest to the centre: a road along +Y with the disc to its left
    up = kinematic_reference(np.zeros_like(s), s, 0.05)
    assert side_gaps(Obstacle(-0.5, 20.0, 1.0), up, 1.0, 3.0) == pytest.approx((1.5, 1.5 - 1.0))


def test_tangent_tilt_cap_and_side_are_parameters():
    ob = Obstacle(0.0, 0.0, 1.0)
    hs = tangent_halfspace(ob, 5.0, 0.0, 0.0, +1, max_tilt=math.radians(30.0))  # far past: the cap holds
    assert (hs.a, hs.b) == pytest.approx((0.5, math.cos(math.radians(30.0))), abs=1e-15)
    a, b, _ = tangent_halfspaces(ob, np.array([-5.0]), np.zeros(1), np.zeros(1), -1, max_tilt=math.radians(30.0))
    assert (a[0], b[0]) == pytest.approx((-0.5, -math.cos(math.radians(30.0))), abs=1e-15)
    for bad in (0, 2):
        with pytest.raises(ValueError, match=r"^side must be \+1 \(left\) or -1 \(right\)$"):
            tangent_halfspace(ob, 0.0, 0.0, 0.0, bad)
        with pytest.raises(ValueError, match=r"^side must be \+1 \(left\) or -1 \(right\)$"):
            tangent_halfspaces(ob, np.zeros(1), np.zeros(1), np.zeros(1), bad)


def _rotated(theta, x, y):
    c, s = math.cos(theta), math.sin(theta)
    return c * x - s * y, s * x + c * y


@pytest.mark.parametrize("side", [1, -1])
@pytest.mark.parametrize("theta, shift", [(0.0, (0.0, 0.0)), (0.7, (35.0, -12.0)), (-2.4, (-80.0, 64.0))])
def test_tangent_rows_move_with_the_map(side, theta, shift):
    """Eq. (8) is geometry: rotating and translating road and obstacle moves the rows with them."""
    obstacle = Obstacle(30.0, 0.4, 1.2)
    X_ref, Y_ref, psi_ref = np.array([24.0, 27.0, 29.5, 31.0]), np.array([0.1, -0.2, 0.3, 0.0]), np.zeros(4)
    a0, b0, c0 = tangent_halfspaces(obstacle, X_ref, Y_ref, psi_ref, side, margin=0.3)
    ox, oy = _rotated(theta, obstacle.x, obstacle.y)
    moved = Obstacle(ox + shift[0], oy + shift[1], obstacle.radius)
    Xm, Ym = _rotated(theta, X_ref, Y_ref)
    a, b, c = tangent_halfspaces(moved, Xm + shift[0], Ym + shift[1], psi_ref + theta, side, margin=0.3)
    ea, eb = _rotated(theta, a0, b0)
    assert np.allclose(a, ea, atol=1e-12) and np.allclose(b, eb, atol=1e-12)
    # the same half-plane: c moves by the normal's component of the shift
    assert np.allclose(c, c0 + a * shift[0] + b * shift[1], atol=1e-10)
    # the touch point is on the enlarged circle, and the normal tilts by the along-road offset
    r = obstacle.radius + 0.3
    assert np.allclose(a * moved.x + b * moved.y + r, c, atol=1e-10)
    s_along = X_ref - obstacle.x  # psi_ref = 0 before the move: along-road offset is the X offset
    sin_phi = np.clip(s_along / r, -math.sin(math.radians(60)), math.sin(math.radians(60)))
    assert np.allclose(a0, sin_phi, atol=1e-12) and np.allclose(b0, side * np.sqrt(1 - sin_phi**2), atol=1e-12)


def test_tangent_halfspaces_default_to_no_margin_and_the_single_step_matches():
    obstacle = Obstacle(30.0, 0.4, 1.2)
    X_ref, Y_ref, psi_ref = np.array([24.0, 29.5]), np.array([0.1, 0.3]), np.array([0.05, -0.1])
    a, b, c = tangent_halfspaces(obstacle, X_ref, Y_ref, psi_ref, 1)
    a0, b0, c0 = tangent_halfspaces(obstacle, X_ref, Y_ref, psi_ref, 1, margin=0.0)
    assert np.array_equal(a, a0) and np.array_equal(c, c0)
    for i in range(2):
        one = tangent_halfspace(obstacle, X_ref[i], Y_ref[i], psi_ref[i], 1)
        assert (one.a, one.b, one.c) == (a[i], b[i], c[i])


def test_single_steps_and_times_may_be_any_real_numbers():
    from fractions import Fraction

    obstacle = Obstacle(30.0, 0.4, 1.2, vx=2.0)
    one = tangent_halfspace(obstacle, Fraction(24), Fraction(1, 10), Fraction(1, 20), 1, margin=0.3)
    same = tangent_halfspace(obstacle, 24.0, 0.1, 0.05, 1, margin=0.3)
    assert (one.a, one.b, one.c) == (same.a, same.b, same.c)
    at = obstacle.center_at([Fraction(1, 2), 2])
    assert at.dtype == np.float64 and np.array_equal(at, [[31.0, 0.4], [34.0, 0.4]])
    margins = tangent_halfspaces(obstacle, np.array([24.0]), np.array([0.1]), np.array([0.0]), 1,
                                 margin=[Fraction(3, 10)])
    assert np.array_equal(margins[2], tangent_halfspaces(obstacle, np.array([24.0]), np.array([0.1]),
                                                         np.array([0.0]), 1, margin=0.3)[2])


@pytest.mark.parametrize("symbolic", ["x_obs", "y_obs", "radius", "X_ref", "Y_ref", "psi_ref", "side"])
def test_tangent_rows_with_one_symbol_among_numbers_are_the_numeric_rows(symbolic):
    import casadi as ca

    from mpcbook.constraints import tangent_rows

    values = dict(x_obs=30.0, y_obs=0.4, radius=1.5, X_ref=29.0, Y_ref=-0.3, psi_ref=0.2, side=-1)
    x = ca.SX.sym("x")
    mixed = {k: (x if k == symbolic else v) for k, v in values.items()}
    with casadi_only():
        rows = tangent_rows(**mixed)
        e = lateral_error(1.0, 2.0, 0.5, 0.0, x)
    numeric = tangent_rows(**values)
    for row, expected in zip(rows, numeric, strict=True):
        assert value_at(row, x, values[symbolic]) == pytest.approx(expected, rel=1e-14)
    assert value_at(e, x, 0.3) == pytest.approx(lateral_error(1.0, 2.0, 0.5, 0.0, 0.3), rel=1e-15)


def test_where_the_car_meets_an_obstacle_off_the_axes():
    """The meeting point uses both coordinates of the reference (not its speed column), static or moving."""
    ts = 0.05
    t = np.arange(400) * ts
    reference = np.column_stack([40.0 * np.cos(t / 4), 30.0 + 40.0 * np.sin(t / 4), np.full(400, 10.0),
                                 np.zeros(400), t / 4 + np.pi / 2, np.full(400, 0.25)])  # an arc at Y ~ 30..70
    target = 150
    still = Obstacle(reference[target, 0] * 1.02, reference[target, 1] * 1.02, 1.0)
    k, c = meeting_point(still, reference)
    expected = int(np.argmin(np.linalg.norm(reference[:, :2] - still.center, axis=1)))
    assert k == expected and abs(k - target) <= 2 and np.array_equal(c, still.center)
    # a moving obstacle crossing the arc: where the car is when the obstacle is nearest
    crossing = Obstacle(reference[target, 0] - 2.0 * target * ts, reference[target, 1] + 1.0 * target * ts, 1.0,
                        vx=2.0, vy=-1.0)
    k, c = meeting_point(crossing, reference, ts)
    assert k == target and np.allclose(c, reference[target, :2], atol=1e-9)
    with pytest.raises(ValueError, match=r"needs the reference's sample time ts > 0 .* got ts = 0\.0$"):
        meeting_point(crossing, reference, 0.0)


def test_clearance_of_a_moving_obstacle_off_the_axes():
    ob = Obstacle(10.0, 20.0, 1.5, vx=1.0, vy=-2.0)
    t = np.array([0.0, 1.0, 2.0])
    X, Y = np.array([14.0, 11.0, 12.0]), np.array([23.0, 18.0, 16.0])
    centre = np.column_stack([10.0 + t, 20.0 - 2.0 * t])
    distance = np.hypot(X - centre[:, 0], Y - centre[:, 1])
    assert np.allclose(obstacle_clearance(X, Y, ob, margin=0.25, t=t), distance - 1.75, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match=r"^obstacle_clearance: a moving obstacle needs the time t of each point$"):
        obstacle_clearance(X, Y, ob)
