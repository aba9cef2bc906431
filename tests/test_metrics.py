"""Figures of merit (mpcbook.metrics), each checked against a value worked out by hand or
computed independently (brute force, scipy's ODE solver), on small hand-made data."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpcbook.constraints import Obstacle
from mpcbook.metrics import (
    dense_path,
    path_clearance,
    polyline_violation,
    rms_position_error,
    road_violation,
    solve_time_stats,
    steering_quality,
    summarize,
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
def _brute_polyline(P, R, wr, wl):
    """Every point against every segment: the signed distance to the nearest, then the worst excess."""
    a, d = R[:-1], np.diff(R, axis=0)
    rel = P[:, None, :] - a[None]
    t = np.clip(np.einsum("mij,ij->mi", rel, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    gap = rel - t[..., None] * d[None]
    dist = np.hypot(gap[..., 0], gap[..., 1])
    j, r = dist.argmin(1), np.arange(len(P))
    signed = np.sign(d[j, 0] * rel[r, j, 1] - d[j, 1] * rel[r, j, 0]) * dist[r, j]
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
