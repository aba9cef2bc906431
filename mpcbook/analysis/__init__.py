"""Linearised stability analysis of eq. (3) and of the unconstrained MPCs, with python-control.

One small module per question:

* :mod:`.linearization` -- eq. (3) as a ``control.nlsys``; ``control.linearize`` against
  CasADi's exact Jacobian at straight driving and steady cornering;
* :mod:`.modes` -- the lateral modes against speed, damping, natural frequency, the
  understeer gradient, steering-to-yaw-rate / lateral-acceleration systems;
* :mod:`.discretization` -- forward Euler, RK4 with sub-steps and ZOH of the lateral block;
  :func:`critical_euler_speed` (a stable name, docs/api.md) and :func:`critical_rk4_speed`;
* :mod:`.controllability` -- ``control.ctrb`` and the PBH test, at operating points and
  along a frozen LPV schedule;
* :mod:`.mpc_gain` -- the unconstrained finite-horizon MPC gain (Riccati and batch), error
  coordinates about a straight reference, python-control's ``dlqr``;
* :mod:`.closed_loop` -- closed-loop eigenvalues against speed for the LPVMPC (frozen at the
  reference, or scheduled as Algorithm 1) and the NMPC;
* :mod:`.plots` -- the figures.
"""

from .closed_loop import DESIGNS, ClosedLoopSweep, closed_loop_sweep, mpc_closed_loop_matrix, stable_intervals
from .controllability import Controllability, controllability, reference_schedule, schedule_controllability
from .discretization import (
    critical_euler_speed,
    critical_rk4_speed,
    critical_speed,
    euler_lateral_matrix,
    rk4_lateral_matrix,
    spectral_radius,
    stable_rk4_substeps,
    stable_speed_range,
    zoh_lateral_matrix,
)
from .linearization import (
    OperatingPoint,
    bicycle_system,
    casadi_jacobians,
    linearize,
    steady_cornering,
    straight_line,
)
from .modes import (
    LateralModes,
    characteristic_speed,
    critical_oversteer_speed,
    lateral_matrices,
    lateral_modes,
    lateral_system,
    understeer_gradient,
    yaw_rate_gain,
)
from .mpc_gain import (
    batch_gain,
    finite_horizon_gain,
    lqr_gain,
    riccati_gains,
    scheduled_prediction_model,
    tracking_error_model,
)

__all__ = [
    "DESIGNS", "ClosedLoopSweep", "closed_loop_sweep", "mpc_closed_loop_matrix", "stable_intervals",
    "Controllability", "controllability", "reference_schedule", "schedule_controllability",
    "critical_euler_speed", "critical_rk4_speed", "critical_speed", "euler_lateral_matrix",
    "rk4_lateral_matrix", "spectral_radius", "stable_rk4_substeps", "stable_speed_range", "zoh_lateral_matrix",
    "OperatingPoint", "bicycle_system", "casadi_jacobians", "linearize", "steady_cornering", "straight_line",
    "LateralModes", "characteristic_speed", "critical_oversteer_speed", "lateral_matrices", "lateral_modes",
    "lateral_system", "understeer_gradient", "yaw_rate_gain",
    "batch_gain", "finite_horizon_gain", "lqr_gain", "riccati_gains", "scheduled_prediction_model",
    "tracking_error_model",
]
