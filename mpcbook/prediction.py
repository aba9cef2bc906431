r"""The LPVMPC's prediction models: the paper's eq. (12), two other exact embeddings, and the LTV one.

Every model here is written in one common affine form, per predicted step ``i``,

.. math::

    \dot z = A_c z + B_c u + c_c \qquad\text{(continuous)}, \qquad
    z_{i+1} = A_i z_i + B_i u_i + c_i \qquad\text{(discrete)},

where ``A_c, B_c, c_c`` are functions of a *scheduled* state and input ``(z_bar, u_bar)``
(the previous plan, shifted, in Algorithm 1) and, for some models, of an *anchor heading*
``psi_bar`` (the reference heading of the step). Four embeddings:

``"paper"``
    Eq. (12): ``psi`` scheduled inside ``cos``/``sin``, ``c = 0``. A change of heading
    does not move the predicted position at all (its ``psi`` column is zero).
``"sinc"``
    Exact, homogeneous (``c = 0``): ``vx sin(psi) = (vx sin(psi) / psi) psi`` and
    ``vy sin(psi) = (vy sin(psi)/psi) psi`` moved into the heading column (chapter 2,
    exercise 2.3). It is the secant below with the anchor at heading 0, so it depends on the
    orientation of the map, which no physical model should. On a road along the X axis it
    behaves like the secant. On a road heading at 90 degrees, with ``vy = 0``, the velocity
    columns vanish (``cos(pi/2) = 0``) and the heading column is ``(2/pi) (0, vx)``: it
    points *along* the road, so a change of heading moves the predicted position forward
    instead of sideways (chapter 8 measures the horizon error this causes). At 180 degrees
    the heading column is zero.
``"secant"``
    Exact, affine: the same difference quotient taken from the anchor heading
    ``psi_bar`` (the reference heading) instead of from 0. With ``R(.)`` the planar
    rotation and ``psi_s`` the scheduled heading, ``e = psi_s - psi_bar``:

    .. math::

        \begin{pmatrix}\dot X\\ \dot Y\end{pmatrix}
        = R(\bar\psi)\Big[\cos e \begin{pmatrix}v_x\\ v_y\end{pmatrix}
          + \frac{\sin e}{e} \begin{pmatrix}-\bar v_y\\ \bar v_x\end{pmatrix}(\psi - \bar\psi)\Big],

    rows 3c-3f as in eq. (12). At ``(vx, vy, psi) = (vx_bar, vy_bar, psi_s)`` this is
    ``R(psi_s) (vx, vy)``, eq. (3a-b), exactly, whatever the anchor. ``c`` carries the
    ``- ... psi_bar`` part. The embedding is invariant under a rotation of the map
    (only ``psi - psi_bar`` enters the quotient) and the secant joins the two headings
    that matter, the road's and the scheduled one: the predicted lateral velocity is exact
    at both and, because ``sin`` is concave on ``[0, pi]``, in between it errs by at most
    ``|v| (1 - cos(e/2)) ~ |v| e^2 / 8`` (0.5% of the speed at ``e = 0.2 rad``). This is the
    embedding we recommend for prediction (chapter 8 compares them).
``"ltv"``
    Not an embedding: the Jacobian linearisation of eq. (3) at ``(z_bar, u_bar)``,
    ``A_c = df/dz``, ``B_c = df/du``, ``c_c = f(z_bar, u_bar) - A_c z_bar - B_c u_bar``.
    Exact at the scheduled point and to first order around it (the error is quadratic in
    the distance from it); every sensitivity is the true one, but away from the schedule
    the model is only as good as a tangent.

Discretisation (:func:`mpcbook.lpv.discretize`, written once): ``"euler"`` is eq. (13)
extended by the affine term, ``A = I + ts A_c``, ``B = ts B_c``, ``c = ts c_c``; ``"zoh"``
holds ``u`` and the schedule over the sample exactly (one batched matrix exponential).

Every function works on a whole horizon at once (arrays of ``N`` scheduled points); the
single-point :func:`continuous_model` and :func:`discrete_model` are the same code on one row.

Units: positions m, speeds m/s, angles rad, yaw rate rad/s, acceleration m/s^2, time s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .arrays import namespace
from .lpv import VX_FLOOR, assemble, discretize, lpv_entries
from .model import low_speed, rhs
from .params import EMBEDDINGS, VehicleParams

__all__ = [
    "EMBEDDINGS",
    "EXACT_EMBEDDINGS",
    "AffineModel",
    "jacobian_entries",
    "model_entries",
    "jacobians",
    "continuous_models",
    "continuous_model",
    "prediction_models",
    "discrete_model",
]

#: Those that reproduce eq. (3) exactly at the scheduled point for every state (``ltv`` also
#: does at the point itself, trivially, but is a linearisation).
EXACT_EMBEDDINGS: tuple[str, ...] = ("paper", "sinc", "secant")

_DEFAULT = VehicleParams()


@dataclass(frozen=True)
class AffineModel:
    """``z_next = A z + B u + c`` (discrete) or ``z_dot = A z + B u + c`` (continuous).

    Attributes
    ----------
    A : numpy.ndarray, shape (6, 6) or (N, 6, 6)
    B : numpy.ndarray, shape (6, 2) or (N, 6, 2)
    c : numpy.ndarray, shape (6,) or (N, 6)
        Affine term (zero for the homogeneous embeddings ``paper`` and ``sinc``).
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray

    def __call__(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``A z + B u + c``, row by row for a stacked model."""
        z, u = np.asarray(z, float), np.asarray(u, float)
        return np.einsum("...ij,...j->...i", self.A, z) + np.einsum("...ij,...j->...i", self.B, u) + self.c


def _checked(states: Any, inputs: Any) -> tuple[np.ndarray, np.ndarray]:
    """Scheduled states (N, 6) and inputs (N, 2), finite (every speed is usable: the low-speed model)."""
    Z = np.atleast_2d(np.asarray(states, dtype=float))
    U = np.atleast_2d(np.asarray(inputs, dtype=float))
    if Z.ndim != 2 or U.ndim != 2 or Z.shape[1] != 6 or U.shape[1] != 2 or len(Z) != len(U):
        raise ValueError(f"z_bar/u_bar: the schedule needs rows of 6 states and 2 inputs, got shapes "
                         f"{np.shape(states)} and {np.shape(inputs)}")
    if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(U))):
        raise ValueError("z_bar/u_bar: the scheduled state and input must be finite")
    return Z, U


def jacobian_entries(z: Any, u: Any, params: VehicleParams | None = None) -> tuple[dict, dict]:
    r"""The non-zero entries of ``df/dz`` and ``df/du`` of eq. (3), by (row, column).

    ``z`` and ``u`` are sequences of six and two values (numbers, arrays over the predicted steps or
    CasADi symbols, :mod:`mpcbook.arrays`). Eq. (12) gives every entry but those below
    (:func:`mpcbook.lpv.lpv_entries`): with :math:`\alpha_f = \delta - (v_y + l_f\omega)/v_x`,

    .. math::

        \partial \dot v_y/\partial v_x &= -\omega + (\beta_f\cos\delta\,(v_y + l_f\omega)
            - \beta_r (l_r\omega - v_y))/v_x^2,\\
        \partial \dot v_y/\partial \delta &= \beta_f(\cos\delta - \alpha_f\sin\delta),\\
        \partial \dot\omega/\partial v_x &= (\gamma_f (v_y + l_f\omega)
            + \gamma_r (l_r\omega - v_y))/v_x^2,

    the heading column :math:`\partial(\dot X, \dot Y)/\partial\psi = (-v_x\sin\psi - v_y\cos\psi,\
    v_x\cos\psi - v_y\sin\psi)` and :math:`\partial \dot v_x/\partial v_y = \omega`. Below
    ``v_low`` (the low-speed model) they are the derivatives of its slip angles,
    :math:`\partial\alpha_f/\partial v_x = \delta/v_{low}` and :math:`\partial\alpha_r/\partial v_x = 0`;
    at ``v_x = v_low`` exactly, the mean of the two sides (what CasADi's derivatives of ``max`` and
    ``min`` give there, so the NMPC's Jacobians and these agree everywhere).
    """
    P = params or _DEFAULT
    xp = namespace(*z, *u)
    vx, vy, psi, om, delta = z[2], z[3], z[4], z[5], u[0]
    J, Ju = lpv_entries(vx, vy, delta, psi, P)  # eq. (12): every entry but the ones below
    c, s, cd = xp.cos(psi), xp.sin(psi), xp.cos(delta)
    front, rear = vy + P.l_f * om, P.l_r * om - vy  # alpha_f = delta - front / vx, alpha_r = rear / vx
    D, k = low_speed(vx, P.v_low)  # vx and 1 above v_low (the low-speed model, mpcbook.model.slip_angles)

    def one_sided(above, below):  # at vx = v_low the mean, as the derivatives of max and min give there
        return xp.where(vx > P.v_low, above, xp.where(vx < P.v_low, below, 0.5 * (above + below)))

    J[(0, 4)], J[(1, 4)] = -vx * s - vy * c, vx * c - vy * s  # eq. (3a-b) in psi
    J[(2, 3)] = om  # eq. (3c) in vy
    J[(3, 2)] = -om + one_sided((P.beta_f * cd * front - P.beta_r * rear) / D**2,
                                P.beta_f * cd * delta / P.v_low)  # eq. (3d) in vx
    J[(5, 2)] = one_sided((P.gamma_f * front + P.gamma_r * rear) / D**2, P.gamma_f * delta / P.v_low)  # (3f) in vx
    Ju[(3, 0)] = P.beta_f * (cd * k - (delta * k - front / D) * xp.sin(delta))  # eq. (3d) in delta
    return J, Ju


def model_entries(embedding: str, z: Any, u: Any, anchor: Any = None,
                  params: VehicleParams | None = None) -> tuple[dict, dict, dict]:
    """``A_c``, ``B_c`` (by (row, column)) and ``c_c`` (by row) of one embedding (module notes).

    The one place the four prediction models are written. ``z`` and ``u`` are sequences of six and
    two values: numbers, arrays over the predicted steps, or CasADi symbols (:mod:`mpcbook.arrays`),
    any finite ``vx``; ``anchor`` is the secant's anchor heading (rad), ignored otherwise.

    Returns
    -------
    A, B : dict of (int, int) to value
    c : dict of int to value
        Entries not listed are zero; for the exact embeddings ``A z + B u + c == f(z, u)``.
    """
    if embedding not in EMBEDDINGS:
        raise ValueError(f"embedding: must be one of {', '.join(map(repr, EMBEDDINGS))}, got {embedding!r}")
    P = params or _DEFAULT
    if embedding == "ltv":
        J, Ju = jacobian_entries(z, u, P)
        f = rhs(z, u, P)  # eq. (3)
        c = {}
        for r in range(6):
            value = f[r]
            for (i, j), a in J.items():
                if i == r:
                    value = value - a * z[j]
            for (i, j), b in Ju.items():
                if i == r:
                    value = value - b * u[j]
            c[r] = value
        return J, Ju, c
    A, B = lpv_entries(z[2], z[3], u[0], z[4], P)  # eq. (12)
    if embedding == "paper":
        return A, B, {}
    xp = namespace(z[4], anchor)  # the only values the operations below act on
    if embedding == "sinc":
        anchor = 0.0
    elif anchor is None:
        raise ValueError("psi_anchor: the 'secant' embedding needs finite anchor headings (rad)")
    vx, vy, e = z[2], z[3], z[4] - anchor
    ca_, sa_ = xp.cos(anchor), xp.sin(anchor)
    ce, q = xp.cos(e), xp.sinc(e)  # q = sin(e) / e
    A[(0, 2)], A[(0, 3)] = ce * ca_, -ce * sa_  # cos(e) R(psi_bar) (vx, vy)
    A[(1, 2)], A[(1, 3)] = ce * sa_, ce * ca_
    hx, hy = q * (-ca_ * vy - sa_ * vx), q * (-sa_ * vy + ca_ * vx)  # (sin e / e) R(psi_bar) (-vy_bar, vx_bar)
    A[(0, 4)], A[(1, 4)] = hx, hy  # ... times psi
    return A, B, {0: -hx * anchor, 1: -hy * anchor}  # ... minus psi_bar: the affine term (0 for "sinc")


def jacobians(z: Any, u: Any, params: VehicleParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians ``df/dz`` (6 x 6) and ``df/du`` (6 x 2) of eq. (3) at ``(z, u)`` (:func:`jacobian_entries`).

    Parameters
    ----------
    z : array_like, shape (6,) or (N, 6)
        ``[X, Y, vx, vy, psi, omega]``.
    u : array_like, shape (2,) or (N, 2)
        ``[delta, a]``.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    J_z, J_u : numpy.ndarray
        Shapes (6, 6) and (6, 2) for one point, (N, 6, 6) and (N, 6, 2) for N points; units of
        eq. (3)'s derivatives (1/s for the kinematic rows, per input unit for ``J_u``).
    """
    single = np.ndim(z) == 1
    Z, U = _checked(z, u)
    J, Ju = jacobian_entries(list(Z.T), list(U.T), params)
    J, Ju = assemble(J, (6, 6), (len(Z),)), assemble(Ju, (6, 2), (len(Z),))
    return (J[0], Ju[0]) if single else (J, Ju)


def continuous_models(embedding: str, states: Any, inputs: Any, anchors: Any = None,
                      params: VehicleParams | None = None) -> AffineModel:
    """``(A_c, B_c, c_c)`` of one embedding at ``N`` scheduled points ``(z_bar_i, u_bar_i)`` (:func:`model_entries`).

    Parameters
    ----------
    embedding : {"paper", "sinc", "secant", "ltv"}
    states : array_like, shape (N, 6)
        Scheduled states (a controller clips ``vx`` to ``vx_min``).
    inputs : array_like, shape (N, 2)
        Scheduled inputs (``delta`` is part of every schedule).
    anchors : array_like, shape (N,), optional
        Anchor headings of ``"secant"``, rad (the reference heading of each step); required
        for ``"secant"``, ignored otherwise.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    AffineModel
        ``A`` (N, 6, 6), ``B`` (N, 6, 2), ``c`` (N, 6). For the exact embeddings
        ``A z_bar + B u_bar + c == f(z_bar, u_bar)`` to rounding.
    """
    if embedding not in EMBEDDINGS:
        raise ValueError(f"embedding: must be one of {', '.join(map(repr, EMBEDDINGS))}, got {embedding!r}")
    Z, U = _checked(states, inputs)
    anchor = None
    if embedding == "secant":
        anchor = None if anchors is None else np.broadcast_to(np.asarray(anchors, dtype=float), (len(Z),))
        if anchor is None or not np.all(np.isfinite(anchor)):
            raise ValueError("psi_anchor: the 'secant' embedding needs finite anchor headings (rad)")
    A, B, c = model_entries(embedding, list(Z.T), list(U.T), anchor, params)
    N = (len(Z),)
    c = assemble({(r,): v for r, v in c.items()}, (6,), N)
    return AffineModel(assemble(A, (6, 6), N), assemble(B, (6, 2), N), c)


def prediction_models(embedding: str, states: Any, inputs: Any, ts: float, anchors: Any = None,
                      params: VehicleParams | None = None, method: str = "euler",
                      vx_min: float = VX_FLOOR) -> AffineModel:
    """The ``N`` discrete models ``z_{i+1} = A_i z_i + B_i u_i + c_i`` of a horizon, stacked.

    Parameters
    ----------
    embedding : str
        One of :data:`EMBEDDINGS`.
    states : array_like, shape (N, 6) or (N + 1, 6)
        Scheduled states ``z_bar_{i|k}``; rows ``0..N-1`` are used.
    inputs : array_like, shape (N, 2)
        Scheduled inputs ``u_bar_{i|k}``.
    ts : float
        Sample time, s.
    anchors : array_like, shape (N,), optional
        Anchor headings (rad) of ``"secant"``: the reference heading of each step.
    params : VehicleParams, optional
    method : {"euler", "zoh"}
        Eq. (13) with the affine term, or the zero-order hold (:func:`mpcbook.lpv.discretize`).
    vx_min : float
        The scheduled speed is clipped to ``>= vx_min`` (m/s) first (docs/paper-notes.md, one-over-vx).

    Returns
    -------
    AffineModel
        ``A`` (N, 6, 6), ``B`` (N, 6, 2), ``c`` (N, 6).
    """
    U = np.atleast_2d(inputs)  # only its length here: continuous_models reads it
    Z = np.array(np.atleast_2d(np.asarray(states, dtype=float))[: len(U)])
    Z[:, 2] = np.maximum(Z[:, 2], vx_min)
    m = continuous_models(embedding, Z, U, anchors, params)
    return AffineModel(*discretize(m.A, m.B, ts, method, m.c))


def continuous_model(embedding: str, z_bar: Any, u_bar: Any, psi_anchor: float | None = None,
                     params: VehicleParams | None = None) -> AffineModel:
    """:func:`continuous_models` at one scheduled point (z_bar (6,), u_bar (2,)): A (6, 6), B (6, 2), c (6,)."""
    if np.ndim(z_bar) != 1 or np.ndim(u_bar) != 1:
        raise ValueError(f"z_bar/u_bar: one scheduled point has shapes (6,) and (2,), got "
                         f"{np.shape(z_bar)} and {np.shape(u_bar)}")
    m = continuous_models(embedding, z_bar, u_bar, psi_anchor, params)
    return AffineModel(m.A[0], m.B[0], m.c[0])


def discrete_model(embedding: str, z_bar: Any, u_bar: Any, ts: float, psi_anchor: float | None = None,
                   params: VehicleParams | None = None, method: str = "euler") -> AffineModel:
    """:func:`prediction_models` at one scheduled point (no speed clip): ``A``, ``B``, ``c`` of one sample."""
    m = continuous_model(embedding, z_bar, u_bar, psi_anchor, params)
    return AffineModel(*discretize(m.A, m.B, ts, method, m.c))
