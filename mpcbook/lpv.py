"""The exact LPV embedding of eq. (12) and its discretisation, eq. (13).

The paper schedules on ``p = (vx, vy, delta, psi)`` and writes eq. (3) as
``z_dot = A_c(p) z + B_c(p) u``. This is a quasi-LPV *rewriting*, not a
linearisation: for every state and every input the identity
``A_c(p) z + B_c(p) u == f(z, u)`` holds exactly (docs/paper-notes.md, exact-embedding;
tested to machine precision). Two things the paper's text gets wrong or leaves implicit:

* ``B_c`` is 6 x 2 (the text says 2 x 2), with columns ``u = [delta, a]``
  (docs/paper-notes.md, bc-shape);
* the scheduling vector contains an input, ``delta`` (docs/paper-notes.md,
  schedule-contains-input), so a controller schedules it from its previous plan (Algorithm 1).

Because the heading ``psi`` is scheduled, the columns of ``X`` and ``Y`` carry
``cos(psi)``, ``sin(psi)`` multiplying ``vx`` and ``vy``: the prediction keeps no
coupling from a change of heading to the position (chapter 2 shows this; the other
embeddings of :mod:`mpcbook.prediction` restore it).

This module is the one place where eq. (12) and the discretisations (forward Euler,
eq. 13, and the zero-order hold by matrix exponential) are written; every function
works on one schedule or on a stack of them (a whole horizon at once).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import expm

from .arrays import namespace
from .model import low_speed
from .params import VehicleParams

__all__ = ["scheduling", "lpv_entries", "assemble", "continuous_matrices", "discrete_matrices", "discretize",
           "VX_FLOOR", "DISCRETIZATIONS"]

_DEFAULT = VehicleParams()

#: Smallest speed ever used as a scheduling value, m/s (docs/paper-notes.md, one-over-vx).
VX_FLOOR = 1e-3
#: Discretisation methods of :func:`discretize`.
DISCRETIZATIONS = ("euler", "zoh")


def scheduling(z: Any, u: Any) -> np.ndarray:
    """Scheduling vector ``p = (vx, vy, delta, psi)`` of eq. (12).

    Parameters
    ----------
    z : array_like, shape (6,) or (K, 6)
        State(s) ``[X, Y, vx, vy, psi, omega]``.
    u : array_like, shape (2,) or (K, 2)
        Input(s) ``[delta, a]``; ``delta`` is part of the schedule.

    Returns
    -------
    numpy.ndarray, shape (4,) or (K, 4)
        ``(vx, vy, delta, psi)`` in m/s, m/s, rad, rad.
    """
    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    return np.stack([z[..., 2], z[..., 3], u[..., 0], z[..., 4]], axis=-1)


def lpv_entries(vx: Any, vy: Any, delta: Any, psi: Any,
                params: VehicleParams | None = None) -> tuple[dict, dict]:
    r"""The non-zero entries of ``A_c(p)`` and ``B_c(p)`` of eq. (12), by (row, column).

    The one place eq. (12) is written. Every argument is a number, an array (one schedule per
    entry) or a CasADi symbol (:mod:`mpcbook.arrays`); :func:`continuous_matrices` assembles the
    NumPy matrices, :mod:`mpcbook.controllers.kernel` the symbolic ones.

    Parameters
    ----------
    vx, vy, delta, psi : float, numpy.ndarray or casadi.SX
        The scheduling ``p = (vx, vy, delta, psi)``, m/s, m/s, rad, rad.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    A, B : dict of (int, int) to value
        ``A_c[r, c]`` and ``B_c[r, c]``; entries not listed are zero.

    Notes
    -----
    With :math:`\beta_f = 2C_{af}/m`, :math:`\beta_r = 2C_{ar}/m`,
    :math:`\gamma_f = 2 l_f C_{af}/I_z`, :math:`\gamma_r = 2 l_r C_{ar}/I_z`:

    .. math::

        a_{44} &= -(\beta_f\cos\delta + \beta_r)/v_x, &
        a_{46} &= -v_x - (\beta_f l_f \cos\delta - \beta_r l_r)/v_x,\\
        a_{64} &= (\gamma_r - \gamma_f)/v_x, &
        a_{66} &= -(\gamma_f l_f + \gamma_r l_r)/v_x,

    the first two rows rotate ``(vx, vy)`` by the scheduled ``psi`` (eq. 3a-b), the third row
    carries ``vy`` in the ``omega`` column (so ``omega vy`` of eq. 3c), and
    :math:`B_c = [0, 0, 0, \beta_f\cos\delta, 0, \gamma_f;\ 0, 0, 1, 0, 0, 0]^\top`.

    Below :attr:`VehicleParams.v_low` (the low-speed model, :func:`mpcbook.model.slip_angles`) every
    ``1 / v_x`` above is ``1 / v_{low}`` and the ``delta`` column is scaled by ``v_x / v_{low}``; the
    embedding stays exact, and finite at ``v_x = 0``. Above ``v_low`` the entries are eq. (12)'s to
    the last bit.
    """
    P = params or _DEFAULT
    xp = namespace(vx, vy, delta, psi)
    c, s, cd = xp.cos(psi), xp.sin(psi), xp.cos(delta)
    bf, br, gf, gr = P.beta_f, P.beta_r, P.gamma_f, P.gamma_r
    D, k = low_speed(vx, P.v_low)  # vx and 1 above v_low (the low-speed model, mpcbook.model.slip_angles)
    A = {
        (0, 2): c, (0, 3): -s,  # eq. (3a)
        (1, 2): s, (1, 3): c,  # eq. (3b)
        (2, 5): vy,  # eq. (3c): omega * vy
        (3, 3): -(bf * cd + br) / D,  # a44, eq. (3d)
        (3, 5): -vx - (bf * cd * P.l_f - br * P.l_r) / D,  # a46
        (4, 5): 1.0,  # eq. (3e)
        (5, 3): (gr - gf) / D,  # a64, eq. (3f)
        (5, 5): -(gf * P.l_f + gr * P.l_r) / D,  # a66
    }
    B = {
        (2, 1): 1.0,  # a enters eq. (3c)
        (3, 0): bf * cd * k,  # delta enters eq. (3d) through F_yf cos(delta)
        (5, 0): gf * k,  # delta enters eq. (3f) through l_f F_yf
    }
    return A, B


def assemble(entries: dict, shape: tuple[int, ...], batch: tuple[int, ...] = ()) -> np.ndarray:
    """A NumPy array of ``batch + shape`` from ``{index: value}`` (values broadcast over ``batch``)."""
    out = np.zeros(batch + shape)
    for index, value in entries.items():
        out[(...,) + tuple(index)] = value
    return out


def continuous_matrices(p: Any, params: VehicleParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""Continuous-time LPV matrices ``A_c(p)`` (6 x 6) and ``B_c(p)`` (6 x 2), eq. (12).

    Parameters
    ----------
    p : array_like, shape (4,) or (K, 4)
        Scheduling ``(vx, vy, delta, psi)``, m/s, m/s, rad, rad; finite.
    params : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    A_c : numpy.ndarray, shape (6, 6) or (K, 6, 6)
    B_c : numpy.ndarray, shape (6, 2) or (K, 6, 2)
        Columns ordered as ``u = [delta, a]``.

    Notes
    -----
    The entries are those of :func:`lpv_entries`.
    """
    p = np.asarray(p, dtype=float)
    if p.shape[-1:] != (4,):
        raise ValueError(f"p: the schedule must end in 4 entries (vx, vy, delta, psi), got shape {p.shape}")
    vx = p[..., 0]
    if not np.all(np.isfinite(vx)):
        bad = vx[~np.isfinite(vx)].ravel()[0]
        raise ValueError(f"p[0] (vx): the scheduled speed must be finite, got {float(bad):g} m/s")
    A, B = lpv_entries(vx, p[..., 1], p[..., 2], p[..., 3], params)
    return assemble(A, (6, 6), p.shape[:-1]), assemble(B, (6, 2), p.shape[:-1])


def discretize(A_c: np.ndarray, B_c: np.ndarray, ts: float, method: str = "euler",
               c_c: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Discretise ``z_dot = A_c z + B_c u + c_c`` over one sample with the input held.

    Parameters
    ----------
    A_c : numpy.ndarray, shape (..., n, n)
    B_c : numpy.ndarray, shape (..., n, m)
    ts : float
        Sample time, s (> 0).
    method : {"euler", "zoh"}
        ``"euler"``: eq. (13), ``A = I + ts A_c``, ``B = ts B_c``, ``c = ts c_c``.
        ``"zoh"``: exact for a held input and frozen matrices, one (batched) matrix exponential
        :math:`\exp\left(t_s\begin{smallmatrix}A_c & B_c & c_c\\ 0 & 0 & 0\end{smallmatrix}\right)
        = \begin{smallmatrix}A & B & c\\ 0 & I & 0\\ 0 & 0 & 1\end{smallmatrix}`.
    c_c : numpy.ndarray, shape (..., n), optional
        Affine term (zero when ``None``).

    Returns
    -------
    A : numpy.ndarray, shape (..., n, n)
    B : numpy.ndarray, shape (..., n, m)
    c : numpy.ndarray, shape (..., n)
    """
    if not (np.isfinite(ts) and ts > 0):
        raise ValueError(f"ts: must be a finite sample time > 0 s, got {ts}")
    n, m = B_c.shape[-2], B_c.shape[-1]
    if c_c is None:
        c_c = np.zeros(A_c.shape[:-1])
    if method == "euler":  # eq. (13)
        return np.eye(n) + ts * A_c, ts * B_c, ts * c_c
    if method != "zoh":
        raise ValueError(f"method: must be one of {', '.join(map(repr, DISCRETIZATIONS))}, got {method!r}")
    M = np.zeros(A_c.shape[:-2] + (n + m + 1, n + m + 1))
    M[..., :n, :n], M[..., :n, n:n + m], M[..., :n, n + m] = A_c, B_c, c_c
    E = expm(M * ts)
    return E[..., :n, :n], E[..., :n, n:n + m], E[..., :n, n + m]


def discrete_matrices(p: Any, ts: float, params: VehicleParams | None = None,
                      method: str = "euler") -> tuple[np.ndarray, np.ndarray]:
    r"""Discrete-time LPV matrices ``A(p)``, ``B(p)`` of eq. (13) (or their zero-order hold).

    Parameters
    ----------
    p : array_like, shape (4,) or (K, 4)
        Scheduling ``(vx, vy, delta, psi)`` held over the sample.
    ts : float
        Sample time, s.
    params : VehicleParams, optional
        Table I when ``None``.
    method : {"euler", "zoh"}
        ``"euler"``: the paper's ``A = I + ts A_c``, ``B = ts B_c`` (eq. 13);
        ``"zoh"``: exact for a held input and frozen schedule (:func:`discretize`).

    Returns
    -------
    A : numpy.ndarray, shape (6, 6) or (K, 6, 6)
    B : numpy.ndarray, shape (6, 2) or (K, 6, 2)
    """
    A, B, _ = discretize(*continuous_matrices(p, params), ts, method)
    return A, B
