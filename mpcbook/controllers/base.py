"""The interface shared by both controllers and the closed loop.

A controller is built once from a :class:`ControlProblem` (everything a scenario
fixes: parameters, the full reference, road widths, obstacles) and then asked for
one input per sample with :meth:`Controller.step`. The closed loop
(:mod:`mpcbook.simulate`) times each whole call with ``time.perf_counter``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..constraints import Obstacle
from ..params import MPCParams, VehicleParams
from ..reference import horizon_window

__all__ = ["ControlProblem", "ControlStep", "Controller", "STATUSES", "SOLVED", "LPVMPC_SOLVERS", "NMPC_SOLVERS",
           "admissible_input", "fallback_input"]

#: Per-step statuses written to ``result.json`` (docs/file-formats.md).
STATUSES = ("optimal", "optimal_inaccurate", "infeasible", "solver_error", "fallback")
#: Statuses of a solve whose solution a controller applies.
SOLVED = ("optimal", "optimal_inaccurate")
#: The LPVMPC's backends by ``solver`` name (:mod:`mpcbook.controllers.backends`): the readable CVXPY
#: problem with OSQP (default) or Clarabel, the hand-assembled sparse QP on a persistent OSQP, and the
#: condensed QP on DAQP.
LPVMPC_SOLVERS = ("osqp", "clarabel", "osqp-sparse", "daqp")
#: The NMPC's solvers: IPOPT to convergence, or the real-time iteration (one QP per sample, DAQP).
NMPC_SOLVERS = ("ipopt", "rti")


@dataclass(frozen=True)
class ControlProblem:
    """What a scenario fixes for a controller.

    Attributes
    ----------
    reference : numpy.ndarray, shape (n, 6)
        Kinematic reference ``z_ref`` for every road point (eq. 9-10).
    width_right, width_left : float
        ``R_1``, ``R_2`` of eq. (5), m.
    obstacles : tuple of Obstacle
        Zero or more circles (eq. 7); radii without the safety margin.
    mpc : MPCParams
        Table II / Sec. IV values and the project's options.
    vehicle : VehicleParams
        Table I values.
    position_bounds : tuple of float
        ``[X_min, X_max, Y_min, Y_max]`` actually used, m (Table II for the paper's map,
        the road band's bounding box otherwise).
    """

    reference: np.ndarray
    width_right: float
    width_left: float
    obstacles: tuple[Obstacle, ...] = ()
    mpc: MPCParams = field(default_factory=MPCParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    position_bounds: tuple[float, float, float, float] = (-np.inf, np.inf, -np.inf, np.inf)

    def window(self, k: int) -> np.ndarray:
        """Reference rows ``k .. k + N`` (end of road: last row repeated), shape (N + 1, 6), a copy."""
        return horizon_window(self.reference, k, self.mpc.horizon)


@dataclass
class ControlStep:
    """What a controller returns for one sample.

    Attributes
    ----------
    u : numpy.ndarray, shape (2,)
        Input ``[delta, a]`` to apply on ``[t_k, t_k+1)`` (rad, m/s^2); always finite
        and inside the input bounds and rate limits.
    status : str
        One of :data:`STATUSES`.
    predicted_states : numpy.ndarray, shape (N + 1, 6)
        The plan's states ``z_{i|k}`` (for plots and the animation).
    predicted_inputs : numpy.ndarray, shape (N, 2)
        The plan's inputs ``u_{i|k}``.
    info : dict
        Solver details (iterations, objective, slack, activated obstacle rows, ...).
    """

    u: np.ndarray
    status: str
    predicted_states: np.ndarray
    predicted_inputs: np.ndarray
    info: dict = field(default_factory=dict)


class Controller(Protocol):
    """A receding-horizon controller."""

    name: str
    solver: str

    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """Input for sample ``k`` given the measured state ``z`` and the input applied at
        ``k - 1`` (``u_prev``; zero at ``k = 0``) for the rate limits of Sec. IV."""
        ...


def admissible_input(u: np.ndarray, u_prev: np.ndarray, mpc: MPCParams) -> np.ndarray:
    """Clip ``u`` to the input bounds (Table II) and the rate limits around ``u_prev`` (Sec. IV).

    Parameters
    ----------
    u : numpy.ndarray, shape (2,)
        Input ``[delta, a]`` (rad, m/s^2); a non-finite entry is replaced by 0 before clipping.
    u_prev : numpy.ndarray, shape (2,)
        Input applied at the previous sample.
    mpc : MPCParams
        Bounds and rate limits.

    Returns
    -------
    numpy.ndarray, shape (2,)
        The admissible input; when ``u_prev`` lies outside the bounds, the bound wins.
    """
    # two entries: plain floats are several times faster than NumPy calls here (a step's hot path)
    bounds = ((-mpc.delta_max, mpc.delta_max, mpc.ddelta_max), (mpc.a_min, mpc.a_max, mpc.da_max))
    out = np.empty(2)
    for i, (lower, upper, rate) in enumerate(bounds):
        value, previous = float(u[i]), float(u_prev[i])
        lo = min(max(lower, previous - rate), upper)  # u_prev outside the bounds: the bound wins
        hi = max(lo, min(upper, previous + rate))
        out[i] = min(max(value if math.isfinite(value) else 0.0, lo), hi)
    return out


def fallback_input(u_prev: np.ndarray, mpc: MPCParams) -> np.ndarray:
    """The input when a controller has nothing better: keep the steering, brake as hard as the rate limit allows.

    Returns
    -------
    numpy.ndarray, shape (2,)
        ``[delta_{k-1}, a_min]`` made admissible (:func:`admissible_input`), rad and m/s^2.
    """
    u_prev = np.asarray(u_prev, dtype=float)
    return admissible_input(np.array([u_prev[0], mpc.a_min]), u_prev, mpc)
