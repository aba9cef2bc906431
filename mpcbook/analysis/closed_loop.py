r"""Closed-loop eigenvalues of the unconstrained MPCs against speed.

Each design is the unconstrained controller, linearised about a straight reference at
speed ``v`` (error coordinates of :mod:`.mpc_gain`), closed around the **plant**: the
Jacobian of eq. (3) sampled exactly (ZOH), i.e. the accurate plant for small errors.

``"lpv-reference"``
    Problem 2 with the schedule frozen at the reference, ``p = (v, 0, 0, 0)``: the linear
    feedback ``u = -K_0 e`` of the frozen LPV model. It misses the heading-to-position
    coupling altogether.
``"lpv-algorithm1"``
    Problem 2 scheduled as Algorithm 1 does: the heading schedule of step ``k`` is the
    previous plan's ``psi_{1..N|k-1}`` (:func:`~.mpc_gain.scheduled_prediction_model`),
    optionally averaged with the previous schedule (``relaxation``, the LPVMPC's
    ``schedule_relaxation``). The
    controller is then *dynamic*: its state is the schedule, ``s_{k+1} = (psi_{1|k}, ...,
    psi_{N|k})``, and the closed loop is linear in ``(e_k, s_k)`` (dimension ``6 + N``).
``"nmpc"``
    Problem 1 for small errors: the Jacobian model with (11b)'s Euler (or ZOH), whose
    ``K_0`` is also compared with python-control's :func:`control.dlqr`.

The prediction's discretisation follows ``mpc.discretization`` (``"euler"`` as the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import MPCParams, VehicleParams
from .mpc_gain import finite_horizon_gain, lqr_gain, riccati_gains, scheduled_prediction_model, tracking_error_model

__all__ = ["DESIGNS", "algorithm1_gains", "mpc_closed_loop_matrix", "ClosedLoopSweep", "closed_loop_sweep",
           "stable_intervals"]

DESIGNS = ("lpv-reference", "lpv-algorithm1", "nmpc")


def _spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def algorithm1_gains(vx: float, mpc: MPCParams, params: VehicleParams | None = None,
                     horizon: int | None = None, relaxation: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Linearised Algorithm 1: ``u_k = -K [e_k; s_k]`` and ``s_{k+1} = S [e_k; s_k]``.

    Parameters
    ----------
    relaxation : float
        Weight ``w`` in ``[0, 1)`` of the previous schedule, as the package's LPVMPC
        option ``schedule_relaxation`` (:mod:`mpcbook.controllers.algorithm1`):
        ``s_{k+1} = w shift(s_k) + (1 - w) psi_{1..N|k}``, where ``shift`` drops the first
        entry and repeats the last. ``0`` is Algorithm 1 as the paper writes it.

    Returns
    -------
    K : numpy.ndarray, shape (2, 6 + N)
        First-input gain of the unconstrained Problem 2 with schedule ``s_k``.
    S : numpy.ndarray, shape (N, 6 + N)
        The next schedule as a linear map of ``(e_k, s_k)``.
    """
    if not 0.0 <= relaxation < 1.0:
        raise ValueError(f"relaxation must be in [0, 1), got {relaxation}")
    N = int(horizon or mpc.horizon)
    A, B = scheduled_prediction_model(vx, mpc.ts, N, mpc.discretization, params)
    n = A.shape[0]
    Q = np.zeros((n, n))
    Q[:6, :6] = mpc.Q_matrix  # the schedule is not a cost term
    P = np.zeros((n, n))
    P[:6, :6] = mpc.P_matrix
    K, _ = riccati_gains(A, B, Q, mpc.R_matrix, P, N)
    T = np.eye(n)
    rows = []
    for i in range(N):  # the plan x_{i+1|k} = (A - B K_i) x_{i|k}
        T = (A - B @ K[i]) @ T
        rows.append(T[4])  # psi row
    shift = np.zeros((N, n))
    shift[np.arange(N), 6 + np.minimum(np.arange(1, N + 1), N - 1)] = 1.0  # drop first, repeat last
    return K[0], relaxation * shift + (1.0 - relaxation) * np.array(rows)


def mpc_closed_loop_matrix(vx: float, mpc: MPCParams | None = None, params: VehicleParams | None = None,
                           design: str = "lpv-algorithm1", horizon: int | None = None,
                           relaxation: float = 0.0) -> np.ndarray:
    """Closed-loop transition matrix of an unconstrained MPC design on the sampled plant.

    Parameters
    ----------
    vx : float
        Reference speed, m/s.
    mpc : MPCParams, optional
        ``ts, horizon, Q, R, P, discretization`` (Sec. IV when ``None``).
    design : {"lpv-reference", "lpv-algorithm1", "nmpc"}
        See the module docstring.
    horizon : int, optional
        Overrides ``mpc.horizon``.
    relaxation : float
        Schedule relaxation of ``"lpv-algorithm1"`` (:func:`algorithm1_gains`); 0 is the paper.

    Returns
    -------
    numpy.ndarray
        ``(6, 6)`` (``e_{k+1} = M e_k``), or ``(6 + N, 6 + N)`` for ``"lpv-algorithm1"``.
    """
    mpc = mpc or MPCParams()
    if design not in DESIGNS:
        raise ValueError(f"design must be one of {DESIGNS}, not {design!r}")
    plant = tracking_error_model(vx, mpc.ts, "jacobian", "zoh", params)
    N = int(horizon or mpc.horizon)
    if design == "lpv-algorithm1":
        K, S = algorithm1_gains(vx, mpc, params, N, relaxation)
        top = np.hstack([plant.A, np.zeros((6, N))]) - plant.B @ K
        return np.vstack([top, S])
    model = "lpv" if design == "lpv-reference" else "jacobian"
    d = tracking_error_model(vx, mpc.ts, model, mpc.discretization, params)
    K = finite_horizon_gain(d.A, d.B, mpc.Q_matrix, mpc.R_matrix, mpc.P_matrix, N)
    return plant.A - plant.B @ K


@dataclass(frozen=True)
class ClosedLoopSweep:
    """Closed-loop spectral radii over a speed grid.

    Attributes
    ----------
    speeds : numpy.ndarray, shape (n,)
        Reference speed, m/s.
    design : str
        One of :data:`DESIGNS`.
    horizon : int
        N.
    rho : numpy.ndarray, shape (n,)
        Spectral radius of :func:`mpc_closed_loop_matrix` (``< 1``: stable).
    poles : list of numpy.ndarray
        Its eigenvalues at each speed.
    rho_lqr : numpy.ndarray, shape (n,)
        The same loop with python-control's infinite-horizon ``dlqr`` gain of the design's
        model (``"nmpc"`` and ``"lpv-reference"``; NaN where no LQR gain exists or for
        ``"lpv-algorithm1"``).
    gain_gap : numpy.ndarray, shape (n,)
        ``||K_0 - K_dlqr|| / ||K_dlqr||`` (2-norm; NaN where ``rho_lqr`` is).
    """

    speeds: np.ndarray
    design: str
    horizon: int
    rho: np.ndarray
    poles: list
    rho_lqr: np.ndarray
    gain_gap: np.ndarray


def closed_loop_sweep(speeds: np.ndarray, mpc: MPCParams | None = None, params: VehicleParams | None = None,
                      design: str = "lpv-algorithm1", horizon: int | None = None,
                      relaxation: float = 0.0) -> ClosedLoopSweep:
    """Spectral radius of each design's closed loop against speed (and of the ``dlqr`` loop).

    Arguments as :func:`mpc_closed_loop_matrix`.
    """
    mpc = mpc or MPCParams()
    N = int(horizon or mpc.horizon)
    speeds = np.asarray(speeds, dtype=float).ravel()
    rho, poles, rho_lqr, gap = [], [], [], []
    for v in speeds:
        M = mpc_closed_loop_matrix(v, mpc, params, design, N, relaxation)
        eig = np.linalg.eigvals(M)
        rho.append(float(np.max(np.abs(eig))))
        poles.append(eig)
        K_inf = None
        if design != "lpv-algorithm1":
            model = "lpv" if design == "lpv-reference" else "jacobian"
            d = tracking_error_model(v, mpc.ts, model, mpc.discretization, params)
            K_inf = lqr_gain(d.A, d.B, mpc.Q_matrix, mpc.R_matrix, mpc.ts)
        if K_inf is None:
            rho_lqr.append(np.nan)
            gap.append(np.nan)
            continue
        plant = tracking_error_model(v, mpc.ts, "jacobian", "zoh", params)
        K = finite_horizon_gain(d.A, d.B, mpc.Q_matrix, mpc.R_matrix, mpc.P_matrix, N)
        rho_lqr.append(_spectral_radius(plant.A - plant.B @ K_inf))
        gap.append(float(np.linalg.norm(K - K_inf, 2) / np.linalg.norm(K_inf, 2)))
    return ClosedLoopSweep(speeds, design, N, np.array(rho), poles, np.array(rho_lqr), np.array(gap))


def stable_intervals(speeds: np.ndarray, rho: np.ndarray, margin: float = 1e-9) -> list[tuple[float, float]]:
    """Maximal runs of grid speeds where ``rho < 1 - margin``, as ``[(first, last), ...]`` in m/s.

    ``margin`` keeps an eigenvalue at 1 up to rounding (an uncontrollable integrator) out.
    """
    speeds = np.asarray(speeds, dtype=float)
    ok = np.asarray(rho, dtype=float) < 1.0 - margin
    runs, start = [], None
    for i, flag in enumerate(ok):
        if flag and start is None:
            start = i
        if start is not None and (not flag or i == len(ok) - 1):
            end = i if flag else i - 1
            runs.append((float(speeds[start]), float(speeds[end])))
            start = None
    return runs
