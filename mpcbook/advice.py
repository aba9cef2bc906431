"""Warnings that teach: a scenario whose speeds make its prediction or its LPVMPC unstable.

Forward Euler at ``ts`` makes the lateral modes of eq. (3) unstable below
``critical_euler_speed(ts)`` (about 10 m/s at 0.05 s, docs/paper-notes.md, euler-low-speed). The paper's
prediction model is Euler, so a scenario whose reference or initial speed lies below
that speed gets one line before the run, pointing at ``discretization = "zoh"``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["discretization_warning", "lpvmpc_speed_warning", "horizon_warning"]


def discretization_warning(scenario) -> str | None:
    """One line when the scenario's Euler prediction runs below the critical speed, else ``None``."""
    if scenario.mpc.discretization != "euler":
        return None
    try:
        from .analysis import critical_euler_speed
    except ImportError:  # the analysis module is optional for this check
        return None
    v_crit = float(critical_euler_speed(scenario.mpc.ts, scenario.vehicle))
    v_low = float(min(scenario.initial_state[2], np.min(scenario.reference[:, 2])))
    if v_low < v_crit:
        return (f"{scenario.source}: speeds down to {v_low:.2f} m/s lie below {v_crit:.2f} m/s, where the"
                f" forward Euler prediction (ts = {scenario.mpc.ts} s) is unstable for the lateral modes;"
                " consider [controller] discretization = \"zoh\"")
    return None


def lpvmpc_speed_warning(scenario) -> str | None:
    """One line when the paper's LPVMPC (Algorithm 1) is linearly unstable at the scenario's top speed.

    Chapter 7 linearises Algorithm 1 about a straight reference (``mpcbook.analysis.closed_loop``,
    design ``"lpv-algorithm1"``): with the paper's embedding, N = 8 and P = Q the closed loop is
    stable only up to about 26 m/s. Only the paper's embedding is checked; the variants of
    chapter 8 keep the heading-to-position coupling that this instability comes from.
    """
    mpc = scenario.mpc
    if getattr(mpc, "embedding", "paper") != "paper":
        return None
    from scipy.optimize import brentq

    from .analysis.closed_loop import mpc_closed_loop_matrix

    def rho(v: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(mpc_closed_loop_matrix(v, mpc, scenario.vehicle)))))

    v_top = float(max(scenario.initial_state[2], np.max(scenario.reference[:, 2])))
    if v_top <= 10.0 or rho(v_top) <= 1.0:
        return None
    v_crit = brentq(lambda v: rho(v) - 1.0, 10.0, v_top, xtol=0.05) if rho(10.0) < 1.0 else 10.0
    return (f"{scenario.source}: speeds up to {v_top:.1f} m/s; the paper's LPVMPC (Algorithm 1, eq. (12) embedding,"
            f" N = {mpc.horizon}) is linearly unstable above about {v_crit:.1f} m/s on a straight road (chapter 7);"
            " consider [controller] embedding = \"secant\" (chapter 8)")


def horizon_warning(scenario) -> str | None:
    """One line when the horizon's look-ahead is shorter than the stopping distance at the scenario's top speed.

    The look-ahead is ``N ts v`` and the stopping distance ``v^2 / (2 |a_min|)`` (Table II's braking
    limit), at the top speed ``v`` of the reference and the initial state. Only scenarios with
    obstacles are checked: there a short horizon sees an obstacle too late to stop for it, so the
    plan can only steer round it (a blocked road needs ``brake_for_blockage``, chapter 6), and the
    shorter the horizon, the harder the swerve (with ``horizon = 1``: infeasible steps).
    """
    mpc = scenario.mpc
    if not scenario.obstacles or mpc.a_min >= 0:
        return None
    v_top = float(max(scenario.initial_state[2], np.max(scenario.reference[:, 2])))
    look, stop = mpc.horizon * mpc.ts * v_top, v_top**2 / (2.0 * abs(mpc.a_min))
    if look >= stop:
        return None
    return (f"{scenario.source}: horizon N = {mpc.horizon} looks {look:.1f} m ahead at {v_top:.1f} m/s, less than"
            f" the {stop:.1f} m needed to stop at a_min = {mpc.a_min:g} m/s^2: an obstacle comes into view too late"
            " to stop for, only to steer round")
