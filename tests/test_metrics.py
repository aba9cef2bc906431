"""Figures of merit (mpcbook.metrics), each checked against a value worked out by hand or
computed independently (brute force, scipy's ODE solver), on small hand-made data."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpcbook.constraints import Obstacle
from mpcbook.metrics import (
    GRAVITY,
    PathMetrics,
    _Polyline,
    dense_path,
    dense_times,
    model_validity,
    path_clearance,
    polyline_violation,
    rms_position_error,
    road_violation,
    solve_time_stats,
    steering_quality,
    summarize,
    tyre_usage,
)
from mpcbook.model import dynamics, plant_substeps
from mpcbook.params import VehicleParams

SUMMARY_KEYS = {"steps", "failures", "collision", "min_clearance_m", "max_road_violation_m",
                "rms_position_error_m", "solve_time_s", "clearance_per_obstacle_m", "status_counts", "model_validity"}
STEERING_KEYS = {"peak_abs_delta_rad", "steering_rate_sign_changes", "delta_limit_steps", "accel_limit_steps",
                 "rate_limit_steps"}
LIMITS = {"delta_max": 0.5, "a_bounds": (-6.0, 2.0), "rate": (0.2, 1.5)}


def _straight_states(n, y=0.0, speed=10.0, ts=0.05):
    """Samples of the plant driving straight along +X at ``y`` with zero input (exact)."""
    X = speed * ts * np.arange(n + 1)
    return np.column_stack([X, np.full(n + 1, y), np.full(n + 1, speed), np.zeros((n + 1, 3))])


# ---------------------------------------------------------------- solve times
def test_solve_time_stats_on_a_skewed_sample():
    times = [0.004, 0.001, 0.002, 0.010, 0.003]  # mean 0.004, median 0.003
    stats = solve_time_stats(times)
    assert set(stats) == {"mean", "median", "min", "max"}
    assert stats["mean"] == pytest.approx(0.004, rel=1e-12)
    assert stats["median"] == pytest.approx(0.003, rel=1e-12)  # the middle value, not the mean
    assert stats["min"] == 0.001 and stats["max"] == 0.010
    assert solve_time_stats([0.001, 0.002, 0.009, 0.1])["median"] == pytest.approx(0.0055, rel=1e-12)


def test_solve_time_stats_of_one_and_of_no_step():
    assert solve_time_stats([0.25]) == {"mean": 0.25, "median": 0.25, "min": 0.25, "max": 0.25}
    assert solve_time_stats([]) == {"mean": 0.0, "median": 0.0, "min": 0.0, "max": 0.0}
    assert all(type(v) is float for v in solve_time_stats(np.array([1, 2], dtype=int)).values())


# ---------------------------------------------------------------- steering quality
def test_steering_quality_counts_by_hand():
    u = np.array([[0.0, 0.0], [0.1, 2.0], [0.3, 0.5], [0.5, -1.0], [0.45, -6.0], [0.5, -6.0], [-0.2, 1.0]])
    q = steering_quality(u, **LIMITS)
    assert set(q) == STEERING_KEYS
    assert q["peak_abs_delta_rad"] == 0.5
    # steering rates +0.1 +0.2 +0.2 -0.05 +0.05 -0.7: signs + + + - + -, three changes
    assert q["steering_rate_sign_changes"] == 3
    assert q["delta_limit_steps"] == 2  # |delta| = 0.5 twice
    assert q["accel_limit_steps"] == 3  # a = 2 once, a = -6 twice
    # rate limits (0.2 rad, 1.5 m/s^2 per sample) reached by steps 1->2, 2->3 (delta), 0->1 (a = 2),
    # 3->4 (a: -5) and 5->6 (delta -0.7, a +7)
    assert q["rate_limit_steps"] == 5


def test_steering_quality_each_rate_limit_on_its_own_and_ties():
    delta_only = np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.3], [0.7, 0.3]])  # rates: delta 0.2; a 0.3; delta 0.5
    assert steering_quality(delta_only, **LIMITS)["rate_limit_steps"] == 2  # 0.2 (at the limit) and 0.5 rad
    accel_only = np.array([[0.0, 0.0], [0.0, 1.5], [0.1, 2.0]])  # a +1.5 (at the limit), then +0.5 with delta 0.1
    assert steering_quality(accel_only, **LIMITS)["rate_limit_steps"] == 1
    tie = np.array([[0.5 - 1e-6, 0.0]])  # exactly tol below the limit: counts
    assert steering_quality(tie, **LIMITS)["delta_limit_steps"] == 1
    ties = np.array([[0.0, -6.0 + 1e-6], [0.0, 2.0 - 1e-6]])  # each acceleration bound, tol inside
    assert steering_quality(ties, **LIMITS)["accel_limit_steps"] == 2
    rate_ties = np.array([[0.0, 0.0], [0.2 - 1e-6, 0.0], [0.2 - 1e-6, 1.5 - 1e-6]])  # each rate, tol below
    assert steering_quality(rate_ties, **LIMITS)["rate_limit_steps"] == 2


def test_steering_quality_ignores_tiny_rate_wobbles_and_short_runs():
    wobble = np.column_stack([1e-5 * (-1.0) ** np.arange(20), np.zeros(20)])
    assert steering_quality(wobble, **LIMITS)["steering_rate_sign_changes"] == 0
    at_threshold = np.column_stack([np.tile([0.0, 1e-4], 10), np.zeros(20)])  # rates of exactly 1e-4 rad
    assert steering_quality(at_threshold, **LIMITS)["steering_rate_sign_changes"] == 0
    one_turn = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.0]])  # rates +0.1, -0.1: one change
    assert steering_quality(one_turn, **LIMITS)["steering_rate_sign_changes"] == 1
    single_rate = np.array([[0.0, 0.0], [0.1, 0.0]])
    assert steering_quality(single_rate, **LIMITS)["steering_rate_sign_changes"] == 0
    q = steering_quality(np.array([[0.3, 1.0]]), **LIMITS)  # one step: no rate at all
    assert q == {"peak_abs_delta_rad": 0.3, "steering_rate_sign_changes": 0, "delta_limit_steps": 0,
                 "accel_limit_steps": 0, "rate_limit_steps": 0}


def test_steering_quality_of_no_step_and_the_tolerance():
    assert steering_quality(np.zeros((0, 2)), **LIMITS) == {
        "peak_abs_delta_rad": 0.0, "steering_rate_sign_changes": 0, "delta_limit_steps": 0,
        "accel_limit_steps": 0, "rate_limit_steps": 0}
    near = np.array([[0.5 - 5e-7, 2.0 - 5e-7], [0.5 - 2e-6, 0.0]])
    q = steering_quality(near.tolist(), **LIMITS)  # a nested list is accepted like an array
    assert q["delta_limit_steps"] == 1 and q["accel_limit_steps"] == 1  # 0.5 um from the limit counts, 2 um not
    assert steering_quality(near, **LIMITS, tol=1e-5)["delta_limit_steps"] == 2


# ---------------------------------------------------------------- road, RMS
def test_road_violation_on_each_side_and_only_over_common_rows():
    ref = _straight_states(4)
    states = ref.copy()
    states[1, 1] = 2.5  # 0.5 m past the left edge (R_2 = 2)
    states[3, 1] = -1.2  # 0.2 m past the right edge (R_1 = 1)
    assert road_violation(states, ref, 1.0, 2.0) == pytest.approx(0.5, abs=1e-12)
    states[1, 1] = 1.9
    assert road_violation(states, ref, 1.0, 2.0) == pytest.approx(0.2, abs=1e-12)
    states[3, 1] = -0.9
    assert road_violation(states, ref, 1.0, 2.0) == 0.0
    states[4, 1] = 7.0  # a row without a reference row is not compared
    assert road_violation(states, ref[:4], 1.0, 2.0) == 0.0
    assert road_violation(states[:4], ref, 1.0, 2.0) == 0.0


def test_road_violation_uses_the_reference_heading():
    """A road along +Y (psi_ref = pi/2): left of it is -X."""
    ref = np.zeros((3, 6))
    ref[:, 1] = [0.0, 1.0, 2.0]
    ref[:, 4] = math.pi / 2
    ref[:, 5] = 0.7  # a yaw rate in the reference must not be read as its heading
    states = ref.copy()
    states[1, 0] = -2.5  # 2.5 m to the left
    assert road_violation(states, ref, 1.0, 2.0) == pytest.approx(0.5, abs=1e-12)
    states[1, 0] = 1.25  # 1.25 m to the right
    assert road_violation(states, ref, 1.0, 2.0) == pytest.approx(0.25, abs=1e-12)


def test_rms_position_error_by_hand():
    ref = _straight_states(3)
    states = ref.copy()
    states[:, 0] += [0.0, 3.0, 0.0, 0.0]
    states[:, 1] += [0.0, 4.0, 0.0, 1.0]  # errors 0, 5, 0, 1
    assert rms_position_error(states, ref) == pytest.approx(math.sqrt(26 / 4), rel=1e-12)
    extra = np.vstack([states, [[99.0, 99.0, 0, 0, 0, 0]]])
    assert rms_position_error(extra, ref) == pytest.approx(math.sqrt(26 / 4), rel=1e-12)
    assert rms_position_error(states, np.vstack([ref, ref])) == pytest.approx(math.sqrt(26 / 4), rel=1e-12)


# ---------------------------------------------------------------- clearance on the path
def test_path_clearance_of_a_single_point_and_of_segments():
    obstacles = [Obstacle(3.0, 4.0, 1.0), Obstacle(-6.0, 8.0, 2.5)]
    assert path_clearance(np.array([[0.0, 0.0]]), obstacles) == pytest.approx([4.0, 7.5], abs=1e-12)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [4.0, 0.0]])  # with a zero-length segment
    ob = Obstacle(2.0, 0.5, 0.25)  # above the middle of the path: 0.5 m from it
    assert path_clearance(path, [ob]) == pytest.approx([0.25], abs=1e-12)
    beyond = Obstacle(6.0, 1.5, 0.5)  # past the end: the distance is to the end point (2, 1.5)
    assert path_clearance(path, [beyond]) == pytest.approx([2.5 - 0.5], abs=1e-12)
    before = Obstacle(-3.0, -4.0, 1.0)  # before the start: to the start point
    assert path_clearance(path, [before]) == pytest.approx([4.0], abs=1e-12)
    assert path_clearance(np.array([[1.0, 1.0], [1.0, 1.0]]), [Obstacle(4.0, 5.0, 1.0)]) == pytest.approx([4.0])


def test_clearance_sees_a_cut_between_samples():
    """A straight path whose samples clear the disc but whose chord cuts it."""
    states = np.array([[0, 0.5, 14.0, 0, 0, 0], [0.7, 0.5, 14.0, 0, 0, 0]], dtype=float)
    ob = Obstacle(0.35, 0.0, np.hypot(0.35, 0.5) - 1e-3)  # both samples 1 mm outside
    sample_clear = np.hypot(states[:, 0] - ob.x, states[:, 1] - ob.y) - ob.radius
    assert np.all(sample_clear > 0)
    assert path_clearance(states[:, :2], [ob])[0] < -0.1


def test_dense_path_matches_solve_ivp():
    z0, u = np.array([0, 0, 12.0, 0.2, 0.1, 0.3]), np.array([0.2, -1.0])
    P = dense_path(np.array([z0, z0]), np.array([u]), 0.05, points=16)
    n = len(P) - 1  # sub-intervals chosen for accuracy at this speed (at least 16)
    assert n >= 16
    sol = solve_ivp(lambda t, x: dynamics(x, u), (0, 0.05), z0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    np.testing.assert_allclose(P[:-1], sol.sol(np.linspace(0, 0.05, n + 1)[:-1]).T, atol=1e-9)


def test_dense_path_matches_solve_ivp_with_other_vehicle_parameters():
    params = VehicleParams(C_af=90_000.0, C_ar=120_000.0, m=1400.0, I_z=2000.0)
    z0, u = np.array([2.0, 1.0, 9.0, 0.3, 0.2, 0.4]), np.array([0.15, -2.0])
    z1 = solve_ivp(lambda t, x: dynamics(x, u, params), (0, 0.05), z0, method="DOP853", rtol=1e-12,
                   atol=1e-12).y[:, -1]
    P = dense_path(np.array([z0, z1]), np.array([u]), 0.05, params=params)
    sol = solve_ivp(lambda t, x: dynamics(x, u, params), (0, 0.05), z0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    np.testing.assert_allclose(P[:-1], sol.sol(np.linspace(0, 0.05, len(P))[:-1]).T, atol=1e-9)
    np.testing.assert_array_equal(P[-1], z1)  # the last row is the last sample itself


STIFF = VehicleParams(C_af=300_000.0, C_ar=350_000.0, m=900.0, I_z=800.0)  # a light car on stiff tyres


@pytest.mark.parametrize("vx, points, ts, params", [
    (14.0, 32, 0.05, None), (14.0, 33, 0.01, None), (14.0, None, 0.01, None), (30.0, 16, 0.05, None),
    (1.0, 32, 0.05, None), (0.1, 32, 0.05, None), (14.0, 32, 0.05, STIFF)])
def test_dense_path_resolution_per_sample(vx, points, ts, params):
    """Per sample: a power of two, at least ``points`` (32 by default) and at least the plant's own
    sub-steps for this car at that speed, at most 1024; the samples themselves are rows of the path."""
    K = 3
    states = np.tile([0.0, 0.0, vx, 0.01, 0.0, 0.0], (K + 1, 1))
    states[:, 0] = vx * ts * np.arange(K + 1)
    P = dense_path(states, np.zeros((K, 2)), ts, params, **({} if points is None else {"points": points}))
    n = (len(P) - 1) / K
    need = max(points or 32, plant_substeps(vx, ts, params))
    assert n == int(n) and int(n) & (int(n) - 1) == 0  # a power of two
    assert n >= min(need, 1024) and n <= 1024 and n < 2 * need
    np.testing.assert_array_equal(P[:: int(n)], states)


def test_dense_path_at_low_speed_is_accurate():
    z0, u = np.array([0.0, 0.0, 1.0, 0.2, 0.0, 0.4]), np.zeros(2)
    sol = solve_ivp(lambda t, x: dynamics(x, u), (0, 0.05), z0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    P = dense_path(np.array([z0, sol.y[:, -1]]), np.array([u]), 0.05, points=4)
    np.testing.assert_allclose(P[:-1], sol.sol(np.linspace(0, 0.05, len(P))[:-1]).T, atol=1e-9)


# ---------------------------------------------------------------- polyline violation
def _brute_signed(P, R):
    """Every point against every segment: the signed distance (positive to the left) to the nearest."""
    a, d = R[:-1], np.diff(R, axis=0)
    rel = P[:, None, :] - a[None]
    t = np.clip(np.einsum("mij,ij->mi", rel, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    gap = rel - t[..., None] * d[None]
    dist = np.hypot(gap[..., 0], gap[..., 1])
    j, r = dist.argmin(1), np.arange(len(P))
    return np.sign(d[j, 0] * rel[r, j, 1] - d[j, 1] * rel[r, j, 0]) * dist[r, j]


def _brute_polyline(P, R, wr, wl):
    """The worst excess of the brute-force signed distances over the band ``[-wr, wl]``."""
    signed = _brute_signed(P, R)
    return max(0.0, (signed - wl).max(), (-wr - signed).max())


def test_polyline_violation_signs():
    road = np.column_stack([np.linspace(0, 10, 11), np.zeros(11)])
    assert polyline_violation(np.array([[5.0, 1.9], [5.0, -0.9]]), road, 1.0, 2.0) == 0.0
    assert polyline_violation(np.array([[5.0, 2.5]]), road, 1.0, 2.0) == pytest.approx(0.5)
    assert polyline_violation(np.array([[5.0, -1.25]]), road, 1.0, 2.0) == pytest.approx(0.25)


def test_polyline_violation_equals_brute_force_on_wiggly_roads():
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = np.cumsum(rng.uniform(0.1, 2.0, 200))  # uneven spacing, tight and loose wiggles
        road = np.column_stack([s, 5 * np.sin(s / rng.uniform(2, 20))])
        pts = road[rng.integers(0, 200, 1500)] + rng.normal(0, rng.uniform(0.5, 6), (1500, 2))
        wr, wl = rng.uniform(0.5, 3, 2)
        assert polyline_violation(pts, road, wr, wl) == pytest.approx(_brute_polyline(pts, road, wr, wl), abs=1e-12)


def test_the_tree_search_finds_each_points_distance_on_zigzag_roads_of_long_and_short_segments():
    """Roads of 20 to 60 segments, 0.2 m to 50 m long, in random directions, and points up to 15 m off them:
    each point's distance is the brute-force one. (The side is left out: where two segments meet at the
    nearest point with the point on opposite sides of them, either side is as near.)"""
    rng = np.random.default_rng(1)
    for _ in range(10):
        n = int(rng.integers(20, 60))
        steps = rng.normal(size=(n, 2)) * rng.choice([0.2, 1.0, 10.0, 50.0], size=(n, 1))
        road = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
        pts = road[rng.integers(0, n, 300)] + rng.normal(0.0, 5.0, (300, 2))
        np.testing.assert_allclose(np.abs(_Polyline(road).signed(pts)), np.abs(_brute_signed(pts, road)),
                                   rtol=0, atol=1e-9)


def test_polyline_violation_when_the_nearest_segment_is_long_and_its_midpoint_far():
    """A 100 m segment beside a run of 1 m segments: the tree's 16 nearest midpoints are all short
    segments, yet the long one is nearer; the exact check must still find it."""
    long_leg = np.array([[0.0, 0.0], [100.0, 0.0]])
    back = np.column_stack([np.linspace(100.0, 0.0, 101), np.full(101, 3.0)])
    road = np.vstack([long_leg, back])  # along y = 0, up at x = 100, back along y = 3
    pts = np.array([[5.0, -1.5], [5.0, 0.8], [95.0, 4.4], [50.0, 2.0]])
    wr, wl = 1.0, 1.0
    expected = _brute_polyline(pts, road, wr, wl)
    assert expected == pytest.approx(0.5, abs=1e-12)  # (5, -1.5): 1.5 m right of the long leg
    assert polyline_violation(pts, road, wr, wl) == pytest.approx(expected, abs=1e-12)


def test_polyline_violation_with_many_points_needing_the_exact_check():
    rng = np.random.default_rng(3)
    long_leg = np.array([[0.0, 0.0], [100.0, 0.0]])
    back = np.column_stack([np.linspace(100.0, 0.0, 201), 3.0 + 0.2 * np.sin(np.linspace(0, 30, 201))])
    road = np.vstack([long_leg, back])
    pts = np.column_stack([rng.uniform(0, 100, 1500), rng.uniform(-2.5, 1.5, 1500)])
    expected = _brute_polyline(pts, road, 1.0, 1.2)
    assert polyline_violation(pts, road, 1.0, 1.2) == pytest.approx(expected, abs=1e-12)


def test_polyline_violation_side_of_single_points_on_a_bent_road():
    """The sign (left or right of the road) of points beside segments of every direction."""
    theta = np.linspace(0, 2 * np.pi, 40)
    road = np.column_stack([10 * np.cos(theta), 6 * np.sin(theta)])  # an ellipse, driven anticlockwise
    rng = np.random.default_rng(5)
    for p in road[rng.integers(0, 40, 60)] + rng.normal(0, 2.0, (60, 2)):
        assert polyline_violation(p[None], road, 0.3, 1.1) == pytest.approx(_brute_polyline(p[None], road, 0.3, 1.1),
                                                                         abs=1e-12)


def test_polyline_violation_on_a_short_road():
    road = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 1.0]])  # fewer segments than the tree's 16
    pts = np.array([[1.0, 1.5], [3.0, -2.0], [4.5, 1.0]])
    assert polyline_violation(pts, road, 1.0, 1.0) == pytest.approx(_brute_polyline(pts, road, 1.0, 1.0),
                                                                    abs=1e-12)


# ---------------------------------------------------------------- the summary
def test_summary_without_obstacles_has_no_clearance():
    states = _straight_states(6)
    s = summarize(states, np.zeros((6, 2)), states, ["optimal"] * 6, [0.001] * 6, 0.05, (), 1.0, 1.0)
    assert set(s) == SUMMARY_KEYS
    assert s["min_clearance_m"] is None and s["collision"] is False and s["clearance_per_obstacle_m"] == []
    assert s["steps"] == 6 and s["failures"] == 0 and s["status_counts"] == {"optimal": 6}


def test_summary_touching_is_not_a_collision_and_counts_statuses():
    states = _straight_states(8, y=1.0)  # the path runs along y = 1 exactly
    ref = _straight_states(8)
    touch, far = Obstacle(2.0, 0.0, 1.0), Obstacle(2.0, 5.0, 0.5)
    statuses = ["optimal", "infeasible", "fallback", "optimal_inaccurate", "optimal", "solver_error",
                "optimal", "infeasible"]
    times = [0.003, 0.001, 0.002, 0.004, 0.010, 0.002, 0.001, 0.005]
    s = summarize(states, np.zeros((8, 2)), ref, statuses, times, 0.05, [touch, far], 0.5, 2.0,
                  road_xy=ref[:, :2], limits=LIMITS)
    assert set(s) == SUMMARY_KEYS | {"max_road_violation_path_m", "steering"}
    assert s["clearance_per_obstacle_m"] == pytest.approx([0.0, 3.5], abs=1e-12)
    assert s["min_clearance_m"] == pytest.approx(0.0, abs=1e-12) and s["collision"] is False
    assert s["failures"] == 4  # infeasible twice, fallback, solver_error
    assert s["status_counts"] == {"fallback": 1, "infeasible": 2, "optimal": 3, "optimal_inaccurate": 1,
                                  "solver_error": 1}
    assert s["solve_time_s"] == {"mean": pytest.approx(0.0035), "median": pytest.approx(0.0025), "min": 0.001,
                                 "max": 0.010}
    assert s["max_road_violation_m"] == pytest.approx(0.0) and s["max_road_violation_path_m"] == pytest.approx(0.0)
    assert s["rms_position_error_m"] == pytest.approx(1.0, rel=1e-12)
    assert s["steering"] == steering_quality(np.zeros((8, 2)), **LIMITS)
    s2 = summarize(states, np.zeros((8, 2)), ref, statuses, times, 0.05, [Obstacle(2.0, 0.0, 1.01)], 0.5, 0.5,
                   road_xy=ref[:, :2])
    assert s2["collision"] is True and s2["min_clearance_m"] == pytest.approx(-0.01, abs=1e-12)
    assert s2["max_road_violation_m"] == pytest.approx(0.5) and s2["max_road_violation_path_m"] == pytest.approx(0.5)


def test_summary_clearance_follows_the_vehicle_parameters():
    """The path between samples is the model with the run's vehicle, not Table I's."""
    params = VehicleParams(C_af=60_000.0, C_ar=80_000.0)
    z0, u = np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), np.array([0.3, 0.0])
    sol = solve_ivp(lambda t, x: dynamics(x, u, params), (0, 0.2), z0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    states = sol.sol(np.linspace(0, 0.2, 5)).T
    ob = Obstacle(1.2, 0.6, 0.3)
    dense = sol.sol(np.linspace(0, 0.2, 4001)).T
    expected = np.hypot(dense[:, 0] - ob.x, dense[:, 1] - ob.y).min() - ob.radius
    s = summarize(states, np.tile(u, (4, 1)), states, ["optimal"] * 4, [0.0] * 4, 0.05, [ob], 3.0, 3.0,
                  params=params)
    assert s["min_clearance_m"] == pytest.approx(expected, abs=1e-6)
    default = summarize(states, np.tile(u, (4, 1)), states, ["optimal"] * 4, [0.0] * 4, 0.05, [ob], 3.0, 3.0)
    assert abs(default["min_clearance_m"] - expected) > 1e-4  # Table I's car would bend differently


def test_summary_of_a_run_without_steps():
    z0 = np.array([[1.0, 2.0, 10.0, 0.0, 0.0, 0.0]])
    s = summarize(z0, np.zeros((0, 2)), z0, [], [], 0.05, [Obstacle(4.0, 6.0, 1.0)], 1.0, 1.0, road_xy=None,
                  limits=LIMITS)
    assert s["steps"] == 0 and s["min_clearance_m"] == pytest.approx(4.0) and s["collision"] is False
    assert s["solve_time_s"] == {"mean": 0.0, "median": 0.0, "min": 0.0, "max": 0.0}
    assert s["steering"]["steering_rate_sign_changes"] == 0 and "max_road_violation_path_m" not in s


# ---------------------------------------------------------------- tyre usage and model validity
#: A car unlike Table I in every field the tyre figures read
OTHER_CAR = VehicleParams(C_af=90_000.0, C_ar=120_000.0, l_f=1.3, l_r=1.2, I_z=2100.0, m=1400.0, mu=0.7,
                          slip_linear=0.06)


def _states_with_slips(slips, vx=10.0, car=OTHER_CAR):
    """One sample per ``(alpha_f, alpha_r)`` with ``delta = 0``: ``vy`` and ``omega`` solved from
    ``alpha_f = -(vy + l_f omega) / vx`` and ``alpha_r = (l_r omega - vy) / vx``; a last sample appended."""
    rows = []
    for af, ar in slips:
        omega = vx * (ar - af) / (car.l_f + car.l_r)
        rows.append([0.0, 0.0, vx, car.l_r * omega - vx * ar, 0.0, omega])
    return np.array([*rows, rows[-1]]), np.zeros((len(slips), 2))


def test_tyre_usage_is_eq3s_slip_angles_and_lateral_acceleration_for_another_car():
    """Worked out by hand per step: ``alpha_f = delta - (vy + l_f omega) / vx``, ``alpha_r = (l_r omega - vy)
    / vx``, and the body-frame lateral acceleration ``vy_dot + omega vx`` with ``vy_dot`` from eq. (3)."""
    rng = np.random.default_rng(7)
    n = 6
    states = np.column_stack([rng.normal(size=n + 1), rng.normal(size=n + 1), rng.uniform(5.0, 20.0, n + 1),
                              rng.normal(0.0, 0.5, n + 1), rng.normal(0.0, 0.3, n + 1), rng.normal(0.0, 0.4, n + 1)])
    inputs = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-3.0, 2.0, n)])
    use = tyre_usage(states, inputs, OTHER_CAR)
    assert set(use) == {"slip_front_rad", "slip_rear_rad", "lateral_accel_mps2"}
    assert all(v.shape == (n,) and v.dtype == np.float64 for v in use.values())
    p = OTHER_CAR
    for k, (z, u) in enumerate(zip(states[:-1], inputs, strict=True)):
        _, _, vx, vy, _, omega = z
        assert use["slip_front_rad"][k] == pytest.approx(u[0] - (vy + p.l_f * omega) / vx, rel=1e-12)
        assert use["slip_rear_rad"][k] == pytest.approx((p.l_r * omega - vy) / vx, rel=1e-12)
        assert use["lateral_accel_mps2"][k] == pytest.approx(dynamics(z, u, p)[3] + omega * vx, rel=1e-12)
    # Table I's car gives other figures for the same run
    default = tyre_usage(states, inputs)
    assert np.abs(default["lateral_accel_mps2"] - use["lateral_accel_mps2"]).min() > 1e-3


def test_model_validity_counts_each_limit_on_its_own_with_the_cars_limits():
    """Each of the three limits makes a step beyond the model on its own; the figures are the run's peaks
    and the car's limits (``slip_linear``, ``mu g``)."""
    # within; front slip beyond only; rear slip beyond only; lateral acceleration beyond only (9 m/s^2)
    slips = [(0.01, 0.005), (0.07, -0.04), (-0.05, 0.07), (0.03, 0.03)]
    states, inputs = _states_with_slips(slips)
    ay = [2.0 / OTHER_CAR.m * (OTHER_CAR.C_af * af + OTHER_CAR.C_ar * ar) for af, ar in slips]
    assert max(abs(a) for a in ay[:3]) < OTHER_CAR.mu * GRAVITY < ay[3]
    mv = model_validity(states, inputs, OTHER_CAR)
    assert set(mv) == {"valid", "max_abs_slip_front_rad", "max_abs_slip_rear_rad", "max_lateral_accel_mps2",
                       "slip_limit_rad", "friction_limit_mps2", "steps_beyond"}
    assert mv["valid"] is False and mv["steps_beyond"] == 3
    assert mv["max_abs_slip_front_rad"] == pytest.approx(0.07, rel=1e-12)
    assert mv["max_abs_slip_rear_rad"] == pytest.approx(0.07, rel=1e-12)
    assert mv["max_lateral_accel_mps2"] == pytest.approx(9.0, rel=1e-12)
    assert mv["slip_limit_rad"] == 0.06 and mv["friction_limit_mps2"] == 0.7 * GRAVITY
    for k in (1, 2, 3):  # each step alone, with the step within before it
        alone = model_validity(states[[0, k, k]], inputs[[0, k]], OTHER_CAR)
        assert (alone["valid"], alone["steps_beyond"]) == (False, 1), k
    within = model_validity(states[[0, 0]], inputs[:1], OTHER_CAR)
    assert (within["valid"], within["steps_beyond"]) == (True, 0)
    # the run's own summary reads the run's car
    s = summarize(states, inputs, states, ["optimal"] * 4, [0.0] * 4, 0.05, [], 3.0, 3.0, params=OTHER_CAR)
    assert s["model_validity"] == mv


def test_a_step_at_a_limit_is_within_the_model():
    """"Beyond" is strictly beyond: a slip angle equal to ``slip_linear``, or a lateral acceleration equal to
    ``mu g``, is not counted (each limit set to the step's own figure, to the last bit)."""
    states, inputs = _states_with_slips([(0.05, -0.01), (-0.03, 0.05)])
    use = tyre_usage(states, inputs, OTHER_CAR)
    for k, key in ((0, "slip_front_rad"), (1, "slip_rear_rad")):
        car = dataclasses.replace(OTHER_CAR, slip_linear=abs(float(use[key][k])))
        one = model_validity(states[[k, k]], inputs[[k]], car)
        assert (one["valid"], one["steps_beyond"]) == (True, 0), key
        nudged = dataclasses.replace(car, slip_linear=np.nextafter(car.slip_linear, 0.0))
        assert model_validity(states[[k, k]], inputs[[k]], nudged)["steps_beyond"] == 1, key
    # a lateral acceleration that is mu g for some friction coefficient, to the last bit (not every one is)
    for af in np.linspace(0.015, 0.025, 41):
        one_states, one_inputs = _states_with_slips([(af, 0.02)])
        ay = float(tyre_usage(one_states, one_inputs, OTHER_CAR)["lateral_accel_mps2"][0])
        exact = [mu for mu in (ay / GRAVITY + i * np.spacing(ay / GRAVITY) for i in range(-2, 3)) if mu * GRAVITY == ay]
        if exact:
            break
    assert exact, "no friction coefficient found whose mu g is the step's lateral acceleration"
    car = dataclasses.replace(OTHER_CAR, mu=float(exact[0]))
    assert model_validity(one_states, one_inputs, car)["steps_beyond"] == 0
    nudged = dataclasses.replace(car, mu=float(np.nextafter(car.mu, 0.0)))
    assert model_validity(one_states, one_inputs, nudged)["steps_beyond"] == 1


def test_model_validity_of_a_run_without_steps():
    z0 = np.array([[1.0, 2.0, 10.0, 0.3, 0.0, 0.5]])
    assert model_validity(z0, np.zeros((0, 2)), OTHER_CAR) == {
        "valid": True, "max_abs_slip_front_rad": 0.0, "max_abs_slip_rear_rad": 0.0, "max_lateral_accel_mps2": 0.0,
        "slip_limit_rad": 0.06, "friction_limit_mps2": 0.7 * GRAVITY, "steps_beyond": 0}


# ---------------------------------------------------------------- dense times and segments
def test_dense_times_follow_the_cars_sub_steps():
    """At 3 m/s and ts = 0.05 s the plant takes 311 RK4 sub-steps with Table I's car and 228 with the other
    (:func:`plant_substeps`): 512 and 256 dense points per sample, and the times are ``k ts + j ts / n``."""
    ts = 0.05
    states = np.array([[0.0, 0.0, 3.0, 0.0, 0.0, 0.0], [0.15, 0.0, 3.0, 0.0, 0.0, 0.0], [0.3, 0.0, 3.0, 0.0, 0.0, 0.0]])
    inputs = np.zeros((2, 2))
    assert (plant_substeps(3.0, ts, VehicleParams()), plant_substeps(3.0, ts, OTHER_CAR)) == (311, 228)
    for car, n in ((VehicleParams(), 512), (OTHER_CAR, 256)):
        T = dense_times(states, inputs, ts, car, points=1)
        expected = np.concatenate([k * ts + ts * np.arange(n) / n for k in range(2)] + [[2 * ts]])
        np.testing.assert_array_equal(T, expected)
        assert len(dense_path(states, inputs, ts, car, points=1)) == len(T)


def test_path_clearance_leaves_out_the_pairs_that_are_not_segments():
    """A path given in two pieces: the pair joining them crosses the obstacle, but is no segment of the path."""
    path = np.array([[0.0, -3.0], [0.0, -2.0], [0.0, 2.0], [0.0, 3.0]])
    ob = Obstacle(0.0, 0.0, 0.5)
    assert path_clearance(path, [ob]) == [pytest.approx(-0.5)]
    assert path_clearance(path, [ob], segments=np.array([True, False, True])) == [pytest.approx(1.5)]


def test_path_clearance_of_a_moving_obstacle_is_taken_on_the_relative_path():
    """An obstacle moving at 1 m/s along X from (5, 1): a car at (5 + t, 0) keeps 1 m from its centre; one
    standing at (5, 0) meets it at t = 0 only."""
    ob = Obstacle(5.0, 1.0, 0.4, vx=1.0)
    t = np.linspace(0.0, 2.0, 5)
    follow = np.column_stack([5.0 + t, np.zeros_like(t)])
    assert path_clearance(follow, [ob], t) == [pytest.approx(0.6, abs=1e-12)]
    stand = np.column_stack([np.full_like(t, 5.0), np.zeros_like(t)])
    assert path_clearance(stand, [ob], t) == [pytest.approx(0.6, abs=1e-12)]
    behind = np.column_stack([5.0 - t, np.zeros_like(t)])  # the obstacle moves away: the gap grows from t = 0
    assert path_clearance(behind, [ob], t) == [pytest.approx(0.6, abs=1e-12)]
    with pytest.raises(ValueError, match=r"^path_clearance: a moving obstacle needs the time of each path point$"):
        path_clearance(follow, [ob])


def test_the_dense_path_takes_at_most_1024_points_per_sample():
    """At 1 m/s and ts = 0.2 s the plant takes 3694 sub-steps with Table I's car: the dense path keeps 1024."""
    ts = 0.2
    states = np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.2, 0.0, 1.0, 0.0, 0.0, 0.0], [0.4, 0.0, 1.0, 0.0, 0.0, 0.0]])
    assert plant_substeps(1.0, ts, VehicleParams()) > 2048
    T = dense_times(states, np.zeros((2, 2)), ts)
    assert len(T) == 2 * 1024 + 1 and T[1] == ts / 1024


ROAD_X = np.column_stack([np.linspace(-5.0, 5.0, 11), np.zeros(11)])  # straight along X, 1 m segments


@pytest.mark.parametrize("heading", [0.6, math.pi + 0.6], ids=["out to the left", "out to the right, backwards"])
def test_the_path_figures_find_a_band_left_between_two_samples_inside_it(heading):
    """Both samples of the first interval are inside the band (0.9 m each side), its dense path is not: it
    starts 0.8 m from the road heading out, at 4 m/s, and reaches 0.91 m. The summary's figure, which skips
    the intervals that provably stay inside, is the brute-force figure of the whole dense path, and the last
    sample (outside, 1.5 m) counts too."""
    side = math.copysign(1.0, math.sin(heading))
    states = np.array([[0.0, 0.8 * side, 4.0, 0.0, heading, 0.0], [0.2, 0.0, 4.0, 0.0, 0.0, 0.0],
                       [0.4, 0.0, 4.0, 0.0, 0.0, 0.0], [0.6, 1.5 * side, 4.0, 0.0, 0.0, 0.0]])
    inputs = np.zeros((3, 2))
    dense = dense_path(states, inputs, 0.05)
    first = dense[: len(dense_times(states[:2], inputs[:1], 0.05)) - 1]  # the first interval's dense points
    assert np.abs(states[:2, 1]).max() < 0.9 < np.abs(first[:, 1]).max() < 0.92
    s = summarize(states, inputs, states, ["optimal"] * 3, [0.0] * 3, 0.05, [], 0.9, 0.9, road_xy=ROAD_X)
    assert s["max_road_violation_path_m"] == polyline_violation(dense[:, :2], ROAD_X, 0.9, 0.9)
    assert s["max_road_violation_path_m"] == pytest.approx(0.6, abs=1e-12)  # the last sample
    # without the last sample: the first interval's excursion, 0.01 m or so
    s3 = summarize(states[:3], inputs[:2], states, ["optimal"] * 2, [0.0] * 2, 0.05, [], 0.9, 0.9, road_xy=ROAD_X)
    assert s3["max_road_violation_path_m"] == polyline_violation(dense_path(states[:3], inputs[:2], 0.05)[:, :2],
                                                                 ROAD_X, 0.9, 0.9)
    assert 0.0 < s3["max_road_violation_path_m"] < 0.02


def test_an_interval_is_searched_by_its_reach_from_its_own_start():
    """A car 5 cm from the origin driving straight across a road 0.75 m below it, at 4 m/s: its first
    interval reaches 0.2 m from its start (0.15 m from the origin), out of the 0.85 m band, while both
    samples are inside; the interval must be searched."""
    road = np.column_stack([np.linspace(-5.0, 5.0, 11), np.full(11, -0.75)])
    states = np.array([[0.0, -0.05, 4.0, 0.0, math.pi / 2, 0.0], [0.0, 0.0, 4.0, 0.0, math.pi / 2, 0.0]])
    inputs = np.zeros((1, 2))
    dense = dense_path(states, inputs, 0.05)
    s = summarize(states, inputs, states, ["optimal"], [0.0], 0.05, [], 0.85, 0.85, road_xy=road)
    assert s["max_road_violation_path_m"] == polyline_violation(dense[:, :2], road, 0.85, 0.85)
    assert s["max_road_violation_path_m"] == pytest.approx(0.05, abs=1e-3)


def test_path_metrics_fed_in_batches_are_the_figures_of_the_whole_dense_path():
    """A moving obstacle, a road, four samples fed one, then two, then one at a time: the clearance and the
    road figure are those of :func:`path_clearance` and :func:`polyline_violation` on the whole dense path
    (at ts = 0.01 s and 10 m/s the plant takes 21 sub-steps: the default 32 points per sample set the path)."""
    ts = 0.01
    states = np.array([[0.0, 0.0, 10.0, 0.2, 0.0, 0.1], [0.1, 0.02, 10.0, 0.3, 0.01, 0.2],
                       [0.2, 0.05, 9.5, 0.1, 0.03, -0.1], [0.3, 0.08, 9.0, 0.0, 0.02, 0.0],
                       [0.39, 0.0, 9.0, 0.0, 0.0, 0.0]])  # back on the line: the highest point is a dense one
    inputs = np.array([[0.05, 0.0], [0.02, -1.0], [-0.03, -1.0], [0.0, 0.0]])
    assert plant_substeps(10.0, ts, VehicleParams()) < 32
    # obstacles moving across the path at 20 m/s in eight directions, and one standing beside it, nearest
    # to a point between the last two samples
    movers = [Obstacle(0.2 + 0.4 * math.cos(a), 0.05 + 0.4 * math.sin(a), 0.1, vx=-20.0 * math.cos(a),
                       vy=-20.0 * math.sin(a)) for a in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)]
    obstacles = [*movers, Obstacle(0.35, 0.4, 0.2)]
    pm = PathMetrics(ts, obstacles, ROAD_X, 0.05, 0.05)
    for k in (1, 3, 4):
        pm.extend(states[: k + 1], inputs[:k])
    dense, times = dense_path(states, inputs, ts), dense_times(states, inputs, ts)
    assert pm.samples == 4
    assert pm.clearances(states) == path_clearance(dense[:, :2], obstacles, times)
    assert pm.road_violation_path(states) == polyline_violation(dense[:, :2], ROAD_X, 0.05, 0.05) > 0.0
    # the default band is the road's line itself, 0 m wide, on either side (the run mirrored: to the right)
    mirror, flip = np.array([1.0, -1.0, 1.0, -1.0, -1.0, -1.0]), np.array([-1.0, 1.0])
    for S, U in ((states, inputs), (states * mirror, inputs * flip)):
        line = PathMetrics(ts, [], ROAD_X)
        line.extend(S, U)
        assert line.road_violation_path(S) == polyline_violation(dense_path(S, U, ts)[:, :2], ROAD_X, 0.0, 0.0) > 0


def test_a_run_without_steps_takes_a_moving_obstacles_clearance_at_t_0():
    """No interval yet: the clearance is the start position's, against the obstacle's centre at t = 0."""
    z0 = np.array([[0.0, 0.0, 10.0, 0.0, 0.0, 0.0]])
    ob = Obstacle(3.0, 4.0, 1.0, vx=-1.0)
    s = summarize(z0, np.zeros((0, 2)), z0, [], [], 0.05, [ob], 3.0, 3.0)
    assert s["min_clearance_m"] == pytest.approx(4.0, abs=1e-12)
