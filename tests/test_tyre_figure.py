"""The tyre-usage figure (chapters 4 and 6) draws the slip angles and lateral acceleration of eq. (3)."""

import math

import matplotlib.pyplot as plt
import numpy as np

from mpcbook.metrics import model_validity
from mpcbook.params import VehicleParams
from mpcbook.plots import fig_tyre_usage


def _run(seed: int, steps: int = 40) -> dict:
    rng = np.random.default_rng(seed)
    states = np.column_stack([rng.uniform(-5, 5, (steps + 1, 2)), rng.uniform(3, 20, steps + 1),
                              rng.uniform(-1, 1, steps + 1), rng.uniform(-1, 1, steps + 1),
                              rng.uniform(-1, 1, steps + 1)])
    inputs = np.column_stack([rng.uniform(-0.4, 0.4, steps), rng.uniform(-3, 1, steps)])
    return {"states": states.tolist(), "inputs": inputs.tolist(), "ts": 0.05}


def test_lines_are_the_slip_angles_and_lateral_acceleration_by_hand():
    car = VehicleParams(mu=0.8, slip_linear=0.07, l_f=1.2, C_af=120000.0)
    runs = {"a": _run(1), "b": _run(2, 25)}
    fig = fig_tyre_usage(runs, car, "test")
    front, rear, accel = fig.axes
    for i, run in enumerate(runs.values()):
        S, U = np.asarray(run["states"])[:-1], np.asarray(run["inputs"])
        vx, vy, omega, delta = S[:, 2], S[:, 3], S[:, 5], U[:, 0]
        alpha_f = delta - (vy + car.l_f * omega) / vx  # Sec. II-A
        alpha_r = (car.l_r * omega - vy) / vx
        ay = 2.0 / car.m * (car.C_af * alpha_f * np.cos(delta) + car.C_ar * alpha_r)  # eq. (3d): vy_dot + omega vx
        t = np.arange(len(U)) * 0.05
        for ax, expected in ((front, np.degrees(alpha_f)), (rear, np.degrees(alpha_r)), (accel, ay)):
            np.testing.assert_allclose(ax.lines[i].get_xdata(), t, rtol=0, atol=1e-12)
            np.testing.assert_allclose(ax.lines[i].get_ydata(), expected, rtol=1e-12, atol=1e-12)
        mv = model_validity(np.asarray(run["states"]), U, car)  # the figure's maxima are the summary's
        assert np.isclose(np.max(np.abs(front.lines[i].get_ydata())), math.degrees(mv["max_abs_slip_front_rad"]),
                          rtol=1e-12, atol=0)
        assert np.isclose(np.max(np.abs(accel.lines[i].get_ydata())), mv["max_lateral_accel_mps2"], rtol=1e-12,
                          atol=0)
    limits = {id(front): math.degrees(0.07), id(rear): math.degrees(0.07), id(accel): 0.8 * 9.80665}
    for ax in fig.axes:
        levels = sorted(line.get_ydata()[0] for line in ax.lines[len(runs):])
        np.testing.assert_allclose(levels, [-limits[id(ax)], limits[id(ax)]], rtol=1e-12)
        assert "(deg)" in ax.get_ylabel() or "(m/s²)" in ax.get_ylabel()
    assert fig.axes[-1].get_xlabel() == "time (s)"
    plt.close(fig)
