"""The dynamic bicycle model of eq. (3) and its integrators.

Equation numbers are those of the compiled paper (docs/paper-notes.md).

One definition, :func:`dynamics`, serves the plant (NumPy), the NMPC (CasADi
symbols) and the chapters. As in the paper (docs/paper-notes.md, yaw-equation), the yaw equation (3f)
has no ``cos(delta)`` on the front tyre force, a simplification of Rajamani's model;
the lateral equation (3d) keeps it.

The plant is the continuous model integrated accurately under a held input
(:func:`plant_step`: fixed-step RK4 with enough sub-steps for the current speed);
the paper's one forward Euler step per sample (:func:`euler_step`) is unstable at
``ts = 0.05 s`` below about 10 m/s (docs/paper-notes.md, euler-low-speed) and is offered for replication
only.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from .arrays import CASADI, NUMPY, is_casadi, is_symbolic
from .params import VehicleParams

__all__ = [
    "dynamics",
    "rhs",
    "tyre_forces",
    "slip_angles",
    "low_speed",
    "euler_step",
    "rk4_step",
    "plant_dynamics",
    "plant_step",
    "plant_substeps",
    "BRAKE_HOLD_SPEED",
    "rk4_function",
    "integrator",
    "simulate_inputs",
]

_DEFAULT = VehicleParams()


def slip_angles(z: Any, u: Any, params: VehicleParams | None = None) -> tuple[Any, Any]:
    r"""Front and rear tyre slip angles (Sec. II-A), rad.

    Parameters
    ----------
    z : array_like or casadi.SX/MX, shape (6,)
        State ``[X, Y, vx, vy, psi, omega]`` in m, m, m/s, m/s, rad, rad/s.
    u : array_like or casadi.SX/MX, shape (2,)
        Input ``[delta, a]`` in rad and m/s^2.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    alpha_f, alpha_r : float or symbol
        ``alpha_f = delta - (vy + l_f omega) / vx`` and ``alpha_r = (l_r omega - vy) / vx`` for
        ``vx >= v_low``; below it the low-speed model.

    Notes
    -----
    **The low-speed model** (not in the paper). Eq. (3) divides by ``vx`` and cannot describe a car
    that stops. With :math:`D = \max(v_x, v_{low})` (:attr:`VehicleParams.v_low`, 1 m/s)

    .. math::

        \alpha_f = \frac{v_x \delta - (v_y + l_f\omega)}{D}, \qquad
        \alpha_r = \frac{l_r\omega - v_y}{D}.

    For ``vx >= v_low`` this is Sec. II-A's slip to the last bit (:func:`low_speed` gives ``D = vx``
    and a steering factor of exactly 1 there). Below,
    the numerators are the lateral velocities of the axles (small angles), and the tyre forces
    drive them to zero with the time constant they have at ``v_low``: the car rolls like the
    kinematic bicycle (``omega -> vx delta / (l_f + l_r)``, ``vy -> l_r omega``), and at ``vx = 0``
    it neither drifts nor yaws, whatever the steering. Racing MPC stacks blend the dynamic
    bicycle into the kinematic one below a few m/s for the same reason; this form needs no
    second model and keeps eq. (12) exact (:func:`mpcbook.lpv.lpv_entries`).
    """
    p = params or _DEFAULT
    vx, vy, omega = z[2], z[3], z[5]
    delta = u[0]
    D, k = low_speed(vx, p.v_low)
    alpha_f = delta * k - (vy + p.l_f * omega) / D
    alpha_r = (p.l_r * omega - vy) / D
    return alpha_f, alpha_r


def low_speed(vx: Any, v_low: float) -> tuple[Any, Any]:
    """The low-speed model's speed ``D = max(vx, v_low)`` and steering factor ``k = min(vx / v_low, 1)``.

    Above ``v_low`` they are ``vx`` and 1 exactly, and their derivatives 1 and 0, so the values of
    eq. (3) and eq. (12) are the paper's to the last bit there (:func:`slip_angles`). CasADi's
    expression graphs around them differ, so the NMPC's and the compiled kernels' arithmetic can
    differ from the paper-only model by rounding (closed loops agree to about 1e-13).

    Parameters
    ----------
    vx : float, numpy.ndarray or casadi symbol
        Longitudinal speed(s), m/s.
    v_low : float
        :attr:`VehicleParams.v_low`, m/s (> 0).

    Returns
    -------
    D : like ``vx``
        m/s.
    k : like ``vx``
        Dimensionless, in ``[0, 1]`` for ``vx`` in ``[0, v_low]``.
    """
    if isinstance(vx, (int, float, np.floating)) and isinstance(v_low, (int, float)):
        return (float(vx), 1.0) if vx >= v_low else (float(v_low), float(vx) / v_low)
    xp = CASADI if is_casadi(vx) else NUMPY  # as rhs: a CasADi number is CasADi's
    # max and min, not a branch: exact above v_low (vx, and vx / v_low >= 1 gives 1), derivatives 1 and 0 there,
    # and a CasADi expression that SymPy reads (chapter 2)
    return xp.maximum(vx, v_low), xp.minimum(vx / v_low, 1.0)


def tyre_forces(z: Any, u: Any, params: VehicleParams | None = None) -> tuple[Any, Any]:
    """Linear lateral tyre forces ``F_yf = C_af alpha_f``, ``F_yr = C_ar alpha_r`` (Sec. II-A), N."""
    p = params or _DEFAULT
    alpha_f, alpha_r = slip_angles(z, u, p)
    return p.C_af * alpha_f, p.C_ar * alpha_r


def dynamics(z: Any, u: Any, params: VehicleParams | None = None) -> Any:
    r"""Right-hand side ``z_dot = f(z, u)`` of the dynamic bicycle model, eq. (3).

    Parameters
    ----------
    z : array_like or casadi.SX/MX, shape (6,)
        State ``[X, Y, vx, vy, psi, omega]`` (m, m, m/s, m/s, rad, rad/s); ``vx > 0``.
    u : array_like or casadi.SX/MX, shape (2,)
        Input ``[delta, a]`` (rad, m/s^2).
    params : VehicleParams, optional
        Vehicle parameters; Table I when ``None``.

    Returns
    -------
    numpy.ndarray or casadi symbol, shape (6,)
        ``[X_dot, Y_dot, vx_dot, vy_dot, psi_dot, omega_dot]``.

    Notes
    -----
    .. math::

        \dot X &= v_x \cos\psi - v_y \sin\psi                      && (3a)\\
        \dot Y &= v_x \sin\psi + v_y \cos\psi                      && (3b)\\
        \dot v_x &= \omega v_y + a                                 && (3c)\\
        \dot v_y &= -\omega v_x + \tfrac{2}{m}(F_{yf}\cos\delta + F_{yr}) && (3d)\\
        \dot\psi &= \omega                                         && (3e)\\
        \dot\omega &= \tfrac{2}{I_z}(l_f F_{yf} - l_r F_{yr})       && (3f)

    Equation (3f) has no ``cos(delta)``, as in the paper (docs/paper-notes.md, yaw-equation).
    """
    rows = rhs(z, u, params)
    if is_casadi(z) or is_symbolic(u):
        return ca.vertcat(*rows)
    return np.array(rows, dtype=float)


def rhs(z: Any, u: Any, params: VehicleParams | None = None) -> tuple:
    """The six rows of eq. (3) as a tuple, for any indexable ``z`` and ``u``.

    :func:`dynamics` packs them into one vector; the LPVMPC's compiled kernel
    (:mod:`mpcbook.controllers.kernel`) calls this with ``z`` a list of six vectors over the
    predicted steps (NumPy arrays or CasADi symbols), so eq. (3) is evaluated for a whole
    horizon at once and stays written in one place.
    """
    p = params or _DEFAULT
    lib = ca if is_casadi(z[4]) or is_casadi(u[0]) else np
    vx, vy, psi, omega = z[2], z[3], z[4], z[5]
    delta, a = u[0], u[1]
    F_yf, F_yr = tyre_forces(z, u, p)
    X_dot = vx * lib.cos(psi) - vy * lib.sin(psi)  # eq. (3a)
    Y_dot = vx * lib.sin(psi) + vy * lib.cos(psi)  # eq. (3b)
    vx_dot = omega * vy + a  # eq. (3c)
    vy_dot = -omega * vx + 2.0 / p.m * (F_yf * lib.cos(delta) + F_yr)  # eq. (3d)
    psi_dot = omega  # eq. (3e)
    omega_dot = 2.0 / p.I_z * (p.l_f * F_yf - p.l_r * F_yr)  # eq. (3f)
    return X_dot, Y_dot, vx_dot, vy_dot, psi_dot, omega_dot


def euler_step(z: Any, u: Any, ts: float, params: VehicleParams | None = None) -> Any:
    """One forward Euler step ``z + ts f(z, u)`` (footnote 1; eq. 11b of Problem 1).

    Unstable at ``ts = 0.05 s`` below about 10 m/s (docs/paper-notes.md, euler-low-speed); used by the
    paper's NMPC prediction and, for replication only, as a plant.
    """
    return z + ts * dynamics(z, u, params)


def rk4_step(z: Any, u: Any, h: float, params: VehicleParams | None = None, f: Any = None) -> Any:
    """One classical Runge-Kutta step of length ``h`` (s) under the held input ``u``.

    ``f(z, u, params)`` is the right-hand side, :func:`dynamics` when ``None`` (the plant's is
    :func:`plant_dynamics`).
    """
    f = f or dynamics
    k1 = f(z, u, params)
    k2 = f(z + 0.5 * h * k1, u, params)
    k3 = f(z + 0.5 * h * k2, u, params)
    k4 = f(z + h * k3, u, params)
    return z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


#: Below this speed the plant's brakes fade to zero, m/s: they hold a standing car and never drive it
#: backwards (:func:`plant_dynamics`).
BRAKE_HOLD_SPEED = 0.05


def plant_dynamics(z: Any, u: Any, params: VehicleParams | None = None) -> Any:
    """Eq. (3) as the plant integrates it: :func:`dynamics` with brakes that hold a standing car.

    A braking input ``a < 0`` acts in full above :data:`BRAKE_HOLD_SPEED` and fades linearly to zero
    as ``vx`` falls to 0, ``a_eff = max(a, a min(1, max(vx, 0) / v_hold))``: a real brake stops the
    wheels, it does not push the car backwards. Above ``v_hold``, and for ``a >= 0``, this is eq. (3)
    to the last bit. The controllers' predictions use :func:`dynamics` (their plans keep
    ``vx >= vx_min >= 0``, where the two agree except within ``v_hold`` of standing).

    Parameters
    ----------
    z : casadi.SX or numpy.ndarray, shape (6,)
        State (m, m, m/s, m/s, rad, rad/s).
    u : casadi.SX or numpy.ndarray, shape (2,)
        Input ``[delta, a]`` (rad, m/s^2).
    params : VehicleParams, optional
        Table I when ``None``.
    """
    if is_casadi(z) or is_symbolic(u):
        a = u[1]
        held = ca.fmax(a, a * ca.fmin(1.0, ca.fmax(z[2], 0.0) / BRAKE_HOLD_SPEED))
        return dynamics(z, ca.vertcat(u[0], held), params)
    a = float(u[1])
    held = max(a, a * min(1.0, max(float(z[2]), 0.0) / BRAKE_HOLD_SPEED))
    return dynamics(z, np.array([u[0], held], dtype=float), params)


def lateral_stiffness(vx: float, params: VehicleParams | None = None) -> float:
    """An upper bound on the magnitude of the lateral eigenvalues at speed ``vx``, 1/s.

    The trace of the (vy, omega) block of eq. (12) is
    ``-(beta_f + beta_r + gamma_f l_f + gamma_r l_r) / vx``; the magnitude of either
    eigenvalue is bounded by the sum of the absolute entries of that block (at ``delta = 0``):
    ``|a44| + |a66| = (beta_f + beta_r + gamma_f l_f + gamma_r l_r) / vx``,
    ``|a64| = |gamma_r - gamma_f| / vx`` and ``|a46| <= vx + |beta_f l_f - beta_r l_r| / vx``; below
    ``v_low`` every ``1 / vx`` is ``1 / v_low`` (the low-speed model) and ``vx`` is ``|vx|``.
    """
    p = params or _DEFAULT
    D = max(vx, p.v_low)  # below v_low the slip is taken against v_low (slip_angles)
    return (p.beta_f + p.beta_r + p.gamma_f * p.l_f + p.gamma_r * p.l_r + abs(p.gamma_r - p.gamma_f)
            + abs(p.beta_r * p.l_r - p.beta_f * p.l_f)) / D + abs(vx)


def plant_substeps(vx: float, ts: float, params: VehicleParams | None = None,
                   h_lambda: float = 0.05) -> int:
    """Number of RK4 sub-steps per sample so that ``h |lambda| <= h_lambda``.

    ``h_lambda = 0.05`` keeps the RK4 truncation error of the plant far below 1e-6 m
    per sample (checked against ``scipy.integrate.solve_ivp`` in the tests) and
    inside RK4's stability region (``|h lambda| < 2.78``) down to very low speeds.
    """
    return max(8, math.ceil(ts * lateral_stiffness(vx, params) / h_lambda))


@lru_cache(maxsize=8)
def _rk4_step_function(params: VehicleParams) -> ca.Function:
    """One RK4 step of the plant (:func:`plant_dynamics`), ``(z, u, h) -> z(h)``, as a CasADi function."""
    z, u, h = ca.SX.sym("z", 6), ca.SX.sym("u", 2), ca.SX.sym("h")
    return ca.Function("rk4_step", [z, u, h], [rk4_step(z, u, h, params, plant_dynamics)])


@lru_cache(maxsize=32)
def rk4_function(n_sub: int, params: VehicleParams, dense: bool = False) -> ca.Function:
    """A CasADi function ``(z, u, ts) -> z(ts)`` taking ``n_sub`` RK4 steps of ``ts / n_sub``.

    The one integrator of the package: the plant (:func:`plant_step`), the dense path of the
    metrics (``dense=True``: every intermediate state, shape (6, n_sub + 1)) and, through
    :func:`rk4_step`, the NMPC's ``"zoh"`` prediction. When a C compiler is found it is machine code:
    CasADi's ``mapaccum`` calls one RK4 step ``n_sub`` times, a loop compiled in under a second and
    cached (:func:`mpcbook.controllers.kernel.compiled_function`). Otherwise the ``n_sub`` steps are
    unrolled into one expression graph, which CasADi's virtual machine evaluates faster than a loop
    of calls. Both give the same numbers to the last bit (tested).
    """
    from .controllers.kernel import compiled_function, compiler

    step = _rk4_step_function(params)
    name = f"rk4_{n_sub}{'_dense' if dense else ''}"
    if compiler() is None:
        z, u, ts = ca.SX.sym("z", 6), ca.SX.sym("u", 2), ca.SX.sym("ts")
        states = [z]
        for _ in range(n_sub):
            states.append(step(states[-1], u, ts / n_sub))
        return ca.Function(name, [z, u, ts], [ca.horzcat(*states) if dense else states[-1]])
    z, u, ts = ca.MX.sym("z", 6), ca.MX.sym("u", 2), ca.MX.sym("ts")
    states = step.mapaccum("rk4_steps", n_sub)(z, ca.repmat(u, 1, n_sub), ca.repmat(ts / n_sub, 1, n_sub))
    return compiled_function(f"mpcbook_{name}", [z, u, ts], [ca.horzcat(z, states) if dense else states[:, -1]])


class _Buffered:
    """A function ``(z, u, ts) -> array`` called through CasADi's buffer interface (no conversions per call)."""

    def __init__(self, function: ca.Function) -> None:
        self.function = function  # keeps a compiled library loaded
        self._buffer, self._trigger = function.buffer()
        self.args = [np.zeros(6), np.zeros(2), np.zeros(1)]
        for i, a in enumerate(self.args):
            self._buffer.set_arg(i, memoryview(a))
        self.out = np.zeros(function.numel_out(0))
        self._buffer.set_res(0, memoryview(self.out))
        self.columns = function.size2_out(0)

    def __call__(self, z: np.ndarray, u: np.ndarray, ts: float) -> np.ndarray:
        """The output, a copy: shape (6,) for the final state, (columns, 6) for every state (rows)."""
        self.args[0][:], self.args[1][:], self.args[2][0] = z, u, ts
        self._trigger()
        return self.out.reshape(self.columns, 6).copy() if self.columns > 1 else self.out.copy()


@lru_cache(maxsize=32)
def integrator(n_sub: int, params: VehicleParams, dense: bool = False) -> _Buffered:
    """:func:`rk4_function` as a fast callable: ``f(z, u, ts)`` returns ``z(ts)`` (6,), or with ``dense`` the
    ``n_sub + 1`` states ``z(j ts / n_sub)`` as rows, shape (n_sub + 1, 6)."""
    return _Buffered(rk4_function(n_sub, params, dense))


def plant_step(z: np.ndarray, u: np.ndarray, ts: float,
               params: VehicleParams | None = None) -> np.ndarray:
    """Advance the plant by one sample ``ts`` (s) under the held input ``u``.

    The continuous model eq. (3) is integrated with fixed-step RK4; the number of
    sub-steps follows the speed (:func:`plant_substeps`) and is rounded up to a
    power of two so that only a few compiled integrators exist; above 256 sub-steps
    (a car near standstill) the sample is split into equal chunks of 256.

    Parameters
    ----------
    z : numpy.ndarray, shape (6,)
        State at ``t_k``; ``vx > 0``.
    u : numpy.ndarray, shape (2,)
        Input held on ``[t_k, t_k + ts)``.
    ts : float
        Sample time, s.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    numpy.ndarray, shape (6,)
        State at ``t_k + ts``.
    """
    p = params or _DEFAULT
    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    n = plant_substeps(float(z[2]), ts, p)
    n = 1 << (n - 1).bit_length()
    chunks = 1
    while n > 256:  # very low speed: split the sample rather than build huge functions
        n //= 2
        chunks *= 2
    f = integrator(n, p)
    for _ in range(chunks):
        z = f(z, u, ts / chunks)
    return z


def simulate_inputs(z0: np.ndarray, inputs: np.ndarray, ts: float,
                    params: VehicleParams | None = None, method: str = "rk4") -> np.ndarray:
    """Simulate the plant from ``z0`` under a sequence of held inputs.

    Parameters
    ----------
    z0 : numpy.ndarray, shape (6,)
        Initial state.
    inputs : numpy.ndarray, shape (K, 2)
        Input applied on each sample interval.
    ts : float
        Sample time, s.
    params : VehicleParams, optional
        Table I when ``None``.
    method : {"rk4", "euler"}
        ``"rk4"``: the accurate plant (:func:`plant_step`); ``"euler"``: the paper's
        one forward Euler step per sample, for replication only.

    Returns
    -------
    numpy.ndarray, shape (K + 1, 6)
        States at every sample, starting with ``z0``.
    """
    z = np.asarray(z0, dtype=float)
    out = [z]
    for u in np.asarray(inputs, dtype=float):
        if method == "rk4":
            z = plant_step(z, u, ts, params)
        elif method == "euler":
            z = np.asarray(euler_step(z, u, ts, params), dtype=float)
        else:
            raise ValueError(f"method must be 'rk4' or 'euler', not {method!r}")
        out.append(z)
    return np.array(out)
