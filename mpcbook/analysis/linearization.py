"""The bicycle model of eq. (3) as a python-control system, and its linearisation.

Two independent linearisations of ``z_dot = f(z, u)`` (eq. 3) at an operating point
``(z*, u*)``:

* python-control's :func:`control.linearize` of the nonlinear I/O system
  :func:`bicycle_system` (forward differences of :func:`mpcbook.model.dynamics`);
* CasADi's exact, algorithmic Jacobian of the *same* function
  (:func:`casadi_jacobians`).

The state and input orderings are ``z = [X, Y, vx, vy, psi, omega]``
and ``u = [delta, a]`` (:data:`mpcbook.params.STATE_NAMES`, :data:`~mpcbook.params.INPUT_NAMES`).

Operating points
----------------
* :func:`straight_line`: driving straight along the X axis at speed ``vx``,
  ``z* = [0, 0, vx, 0, 0, 0]``, ``u* = 0``. It is not an equilibrium (``X`` grows), but
  the velocities are constant, and the linearisation is the error dynamics about that
  straight reference (nothing in eq. 3 depends on ``X`` or ``Y``).
* :func:`steady_cornering`: a circle at constant ``vx`` with steering ``delta``. The
  tyre forces are linear in ``(vy, omega)`` for fixed ``(vx, delta)``, so ``vy_dot = 0``
  and ``omega_dot = 0`` (eq. 3d, 3f) form a 2 x 2 linear system; ``vx_dot = 0`` (eq. 3c)
  then needs ``a = -omega vy``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import control as ct
import numpy as np

from ..model import dynamics
from ..params import INPUT_NAMES, STATE_NAMES, VehicleParams

__all__ = [
    "OperatingPoint",
    "straight_line",
    "steady_cornering",
    "bicycle_system",
    "linearize",
    "casadi_jacobians",
    "LINEARIZE_EPS",
]

_DEFAULT = VehicleParams()

#: Forward-difference step handed to :func:`control.linearize`. Its truncation error is
#: ``eps/2 |d^2 f|`` (for example ``eps vx / 2`` in the ``dX_dot/dpsi`` entry) and its
#: rounding error about ``1e-16 |f| / eps``; with 1e-8 both stay below 1e-6 for
#: ``vx <= 60 m/s`` and steering up to 0.5 rad (python-control's default, 1e-6, gives 3e-5).
LINEARIZE_EPS = 1e-8


@dataclass(frozen=True)
class OperatingPoint:
    """A state and input at which eq. (3) is linearised.

    Attributes
    ----------
    z : numpy.ndarray, shape (6,)
        ``[X, Y, vx, vy, psi, omega]`` in m, m, m/s, m/s, rad, rad/s.
    u : numpy.ndarray, shape (2,)
        ``[delta, a]`` in rad, m/s^2.
    label : str
        Human-readable description (for plots and tables).
    """

    z: np.ndarray
    u: np.ndarray
    label: str = ""


def _check_speed(vx: float) -> float:
    vx = float(vx)
    if not np.isfinite(vx) or vx <= 0.0:
        raise ValueError(f"vx must be a finite positive speed in m/s, got {vx}")
    return vx


def straight_line(vx: float) -> OperatingPoint:
    """Straight driving along X at constant speed ``vx`` (m/s), no steering, no acceleration."""
    vx = _check_speed(vx)
    return OperatingPoint(np.array([0.0, 0.0, vx, 0.0, 0.0, 0.0]), np.zeros(2),
                          f"straight, vx = {vx:g} m/s")


def steady_cornering(vx: float, delta: float, params: VehicleParams | None = None) -> OperatingPoint:
    """Steady circular driving at speed ``vx`` (m/s) with steering angle ``delta`` (rad).

    Solves ``vy_dot = 0`` and ``omega_dot = 0`` of eq. (3d, 3f) for ``(vy, omega)`` (a linear
    system for fixed ``vx, delta``) and sets ``a = -omega vy`` so that ``vx_dot = 0`` (3c).

    Returns
    -------
    OperatingPoint
        With ``psi = 0`` (the heading is irrelevant to the velocity dynamics).
    """
    vx = _check_speed(vx)
    delta = float(delta)
    if not np.isfinite(delta):
        raise ValueError(f"delta must be a finite steering angle in rad, got {delta}")
    p = params or _DEFAULT
    cd = np.cos(delta)
    # eq. (3d): 0 = -omega vx + (2/m) (C_af (delta - (vy + l_f omega)/vx) cos(delta) + C_ar (l_r omega - vy)/vx)
    # eq. (3f): 0 = (2/I_z) (l_f C_af (delta - (vy + l_f omega)/vx) - l_r C_ar (l_r omega - vy)/vx)
    M = np.array([
        [-(p.beta_f * cd + p.beta_r) / vx, -vx - (p.beta_f * cd * p.l_f - p.beta_r * p.l_r) / vx],
        [(p.gamma_r - p.gamma_f) / vx, -(p.gamma_f * p.l_f + p.gamma_r * p.l_r) / vx],
    ])
    rhs = -np.array([p.beta_f * cd * delta, p.gamma_f * delta])
    vy, omega = np.linalg.solve(M, rhs)
    z = np.array([0.0, 0.0, vx, vy, 0.0, omega])
    u = np.array([delta, -omega * vy])
    return OperatingPoint(z, u, f"cornering, vx = {vx:g} m/s, delta = {np.degrees(delta):.3g} deg")


def bicycle_system(params: VehicleParams | None = None) -> ct.NonlinearIOSystem:
    """The dynamic bicycle model of eq. (3) as a python-control nonlinear I/O system.

    States are named by :data:`~mpcbook.params.STATE_NAMES`, inputs by
    :data:`~mpcbook.params.INPUT_NAMES`; the outputs are the full state.
    """
    p = params or _DEFAULT

    def update(t, x, u, _params):  # python-control's argument order (t, x, u, params)
        return dynamics(x, u, p)

    return ct.nlsys(update, None, states=list(STATE_NAMES), inputs=list(INPUT_NAMES),
                    outputs=list(STATE_NAMES), name="bicycle")


def linearize(point: OperatingPoint, params: VehicleParams | None = None,
              eps: float = LINEARIZE_EPS) -> ct.StateSpace:
    """python-control's linearisation of eq. (3) at ``point``.

    Parameters
    ----------
    point : OperatingPoint
        Where to linearise (``vx > 0``).
    params : VehicleParams, optional
        Table I when ``None``.
    eps : float
        Forward-difference step (:data:`LINEARIZE_EPS`).

    Returns
    -------
    control.StateSpace
        ``A`` (6 x 6), ``B`` (6 x 2), ``C = I``, ``D = 0``, with the state and input
        labels of :data:`mpcbook.params.STATE_NAMES` and ``INPUT_NAMES``.
    """
    _check_speed(point.z[2])
    return ct.linearize(bicycle_system(params), point.z, point.u, eps=eps, copy_names=True,
                        name="bicycle_lin")


@lru_cache(maxsize=8)
def _jacobian_function(params: VehicleParams) -> ca.Function:
    z = ca.SX.sym("z", 6)
    u = ca.SX.sym("u", 2)
    f = dynamics(z, u, params)
    return ca.Function("jac_f", [z, u], [ca.jacobian(f, z), ca.jacobian(f, u)])


def casadi_jacobians(point: OperatingPoint,
                     params: VehicleParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Exact Jacobians ``df/dz`` (6 x 6) and ``df/du`` (6 x 2) of eq. (3) by CasADi.

    Parameters
    ----------
    point : OperatingPoint
        Where to differentiate (``vx > 0``).
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    A, B : numpy.ndarray
        Rows and columns ordered as :data:`mpcbook.params.STATE_NAMES` (``z = [X, Y, vx, vy, psi, omega]``,
        ``u = [delta, a]``).
    """
    _check_speed(point.z[2])
    A, B = _jacobian_function(params or _DEFAULT)(point.z, point.u)
    return np.asarray(A), np.asarray(B)
