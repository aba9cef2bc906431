r"""The unconstrained MPC with a frozen schedule is a linear state feedback.

Error coordinates
-----------------
We analyse tracking of a **straight reference at constant speed** ``v``: along the X axis,
``z_ref(t) = [v t, 0, v, 0, 0, 0]`` and ``u_ref = 0`` (any straight road is this one after a
rotation and a shift, which eq. (3) does not see). The error is ``e = z - z_ref``, the
quantity Problems 1 and 2 weight with ``Q`` and ``P``; the input is weighted as it stands
(``||u||_R``, as in (11a) and (14a)).

* **LPV model frozen at** ``p = (v, 0, 0, 0)`` (what Problem 2 predicts with, eq. 13 or its
  ZOH). The reference satisfies ``z_ref_{k+1} = A z_ref_k`` exactly, so the error obeys
  the *same* linear model, ``e_{k+1} = A e_k + B u_k``: no approximation at all.
* **Jacobian of eq. (3)** at :func:`~.linearization.straight_line` (what the NMPC's (11b)
  reduces to for small errors, with Euler; and the sampled plant, with ZOH).

The two differ in one entry: the Jacobian has ``dY_dot/dpsi = v`` (a heading error moves the
car sideways); the scheduled LPV model has ``Y_dot = vy`` at ``psi = 0`` and drops it
(docs/paper-notes.md, exact-embedding holds because ``psi`` is scheduled, not because the coupling is absent).
With a single steering input, the frozen LPV model is then **not controllable**: a
combination of ``Y`` and ``psi`` sits at eigenvalue 1 that no input moves
(:mod:`.controllability`), so no infinite-horizon LQR exists for it; the LPVMPC recovers the
coupling only through the next step's re-scheduled ``psi``.

The MPC gain
------------
Without constraints, Problem 2 with horizon ``N``, weights ``Q``, ``R``, terminal ``P`` and a
frozen ``(A, B)`` is a least-squares problem in ``(u_0..u_{N-1})``; its first input is
``u_0 = -K_0 e_0``, where the backward Riccati recursion

.. math::

    P_N = P,\quad K_i = (R + B^\top P_{i+1} B)^{-1} B^\top P_{i+1} A,\quad
    P_i = Q + A^\top P_{i+1} (A - B K_i),\quad i = N-1, \dots, 0

gives ``K_0`` (:func:`finite_horizon_gain`); :func:`batch_gain` computes the same from the
stacked prediction matrices. The receding-horizon loop applies ``u = -K_0 e`` at every step.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..lpv import discrete_matrices
from ..params import INPUT_NAMES, STATE_NAMES, VehicleParams
from .linearization import casadi_jacobians, straight_line

__all__ = [
    "tracking_error_model",
    "riccati_gains",
    "finite_horizon_gain",
    "batch_gain",
    "lqr_gain",
    "scheduled_prediction_model",
]

MODELS = ("lpv", "jacobian")
METHODS = ("euler", "zoh")


def tracking_error_model(vx: float, ts: float, model: str = "lpv", method: str = "euler",
                         params: VehicleParams | None = None) -> ct.StateSpace:
    """Discrete error model ``e_{k+1} = A e_k + B u_k`` about a straight reference at ``vx``.

    Parameters
    ----------
    vx : float
        Reference speed, m/s, ``> 0``.
    ts : float
        Sample time, s.
    model : {"lpv", "jacobian"}
        ``"lpv"``: eq. (12) frozen at ``p = (vx, 0, 0, 0)`` (Problem 2's model);
        ``"jacobian"``: CasADi's Jacobian of eq. (3) at straight driving.
    method : {"euler", "zoh"}
        Forward Euler ``(I + ts A_c, ts B_c)`` (eq. 13, (11b)) or zero-order hold.

    Returns
    -------
    control.StateSpace
        Discrete (``dt = ts``), states and inputs labelled as :data:`mpcbook.params.STATE_NAMES`, ``C = I``.
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, not {model!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, not {method!r}")
    if model == "lpv":
        A, B = discrete_matrices((vx, 0.0, 0.0, 0.0), ts, params, method=method)
        sys = ct.ss(A, B, np.eye(6), np.zeros((6, 2)), ts)
    else:
        A_c, B_c = casadi_jacobians(straight_line(vx), params)
        sys_c = ct.ss(A_c, B_c, np.eye(6), np.zeros((6, 2)))
        if method == "euler":
            sys = ct.ss(np.eye(6) + ts * A_c, ts * B_c, np.eye(6), np.zeros((6, 2)), ts)
        else:
            sys = ct.c2d(sys_c, ts, method="zoh")
    return ct.ss(sys.A, sys.B, sys.C, sys.D, ts, states=list(STATE_NAMES), inputs=list(INPUT_NAMES),
                 outputs=list(STATE_NAMES), name=f"{model}_{method}_{vx:g}".replace(".", "p"))


def _weights(Q, R, P) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Q, R, P = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (Q, R, P))
    for name, M in (("Q", Q), ("P", P)):
        if np.min(np.linalg.eigvalsh((M + M.T) / 2)) < 0:
            raise ValueError(f"{name} must be positive semidefinite")
    if np.min(np.linalg.eigvalsh((R + R.T) / 2)) <= 0:
        raise ValueError("R must be positive definite")
    return Q, R, P


def riccati_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
                  N: int) -> tuple[np.ndarray, np.ndarray]:
    """Time-varying gains of the finite-horizon LQ problem by backward Riccati recursion.

    Parameters
    ----------
    A, B : numpy.ndarray, shapes (n, n), (n, m)
        Frozen prediction model.
    Q, R, P : numpy.ndarray
        Stage, input and terminal weights of (14a).
    N : int
        Horizon, samples, ``>= 1``.

    Returns
    -------
    K : numpy.ndarray, shape (N, m, n)
        ``u_i = -K[i] e_i`` is optimal at stage ``i``; ``K[0]`` is the MPC gain.
    P0 : numpy.ndarray, shape (n, n)
        Cost-to-go matrix: the optimal cost is ``e_0^T P0 e_0``.
    """
    if int(N) != N or N < 1:
        raise ValueError(f"horizon N must be a positive integer, got {N}")
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    Q, R, Pi = _weights(Q, R, P)
    K = np.empty((int(N), B.shape[1], A.shape[0]))
    for i in range(int(N) - 1, -1, -1):
        K[i] = np.linalg.solve(R + B.T @ Pi @ B, B.T @ Pi @ A)
        Pi = Q + A.T @ Pi @ (A - B @ K[i])
        Pi = (Pi + Pi.T) / 2
    return K, Pi


def finite_horizon_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
                        N: int) -> np.ndarray:
    """The unconstrained MPC's gain ``K_0`` (``u_0 = -K_0 e_0``), shape (m, n)."""
    return riccati_gains(A, B, Q, R, P, N)[0][0]


def batch_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
               N: int) -> np.ndarray:
    r"""``K_0`` from the stacked (batch) least squares, independently of the recursion.

    With ``E = [e_1; ...; e_N] = S_x e_0 + S_u U`` the cost of (14a) is
    ``U^T H U + 2 e_0^T F^T U + const`` with ``H = S_u^T \bar Q S_u + \bar R`` and
    ``F = S_u^T \bar Q S_x``; ``U* = -H^{-1} F e_0`` and ``K_0`` is its first ``m`` rows.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    Q, R, P = _weights(Q, R, P)
    n, m = B.shape
    Sx = np.vstack([np.linalg.matrix_power(A, i) for i in range(1, N + 1)])
    Su = np.zeros((N * n, N * m))
    for i in range(N):
        for j in range(i + 1):
            Su[i * n:(i + 1) * n, j * m:(j + 1) * m] = np.linalg.matrix_power(A, i - j) @ B
    Qbar = np.kron(np.eye(N), Q)
    Qbar[-n:, -n:] = P
    H = Su.T @ Qbar @ Su + np.kron(np.eye(N), R)
    F = Su.T @ Qbar @ Sx
    return np.linalg.solve(H, F)[:m]


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, ts: float) -> np.ndarray | None:
    """python-control's infinite-horizon :func:`control.dlqr` gain, or ``None`` if none exists.

    ``None`` means ``(A, B)`` is not stabilisable with ``Q``'s detectability (for example the
    frozen LPV model, whose ``Y``/``psi`` combination is uncontrollable at eigenvalue 1).
    """
    try:
        K, _, _ = ct.dlqr(ct.ss(A, B, np.eye(A.shape[0]), np.zeros(B.shape), ts), Q, R)
    except (ValueError, np.linalg.LinAlgError, ct.ControlArgument):
        return None
    K = np.asarray(K)
    if np.max(np.abs(np.linalg.eigvals(A - B @ K))) >= 1.0 - 1e-9:
        return None
    return K


def scheduled_prediction_model(vx: float, ts: float, horizon: int, method: str = "euler",
                               params: VehicleParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""Problem 2's prediction with a *given* heading schedule, linearised, as an LTI system.

    To first order about the straight reference, the only scheduled quantity that matters
    is the heading: ``Y_dot = vx sin(psi_s) + vy cos(psi_s) ~ v psi_s + vy`` (eq. 3b in eq. 12's
    form); ``1/vx``, ``cos(delta)`` and ``omega vy`` only contribute products of small terms.
    With the schedule ``s = (psi_s0, ..., psi_s{N-1})`` carried by a shift register
    ``sigma`` (``sigma_{i+1}[j] = sigma_i[j+1]``, stage ``i`` reads ``sigma_i[0] = s_i``), the
    prediction is LTI in ``x = (e, sigma)`` of dimension ``6 + N``:

    .. math::

        e_{i+1} = A e_i + B u_i + t_s v\, \mathbf{1}_Y\, \sigma_i[0], \qquad
        \sigma_{i+1} = S\,\sigma_i.

    Both Euler and ZOH give ``t_s v`` for the held-heading term (nothing else feeds ``Y``).

    Returns
    -------
    A_aug : numpy.ndarray, shape (6 + N, 6 + N)
    B_aug : numpy.ndarray, shape (6 + N, 2)
    """
    A, B = discrete_matrices((vx, 0.0, 0.0, 0.0), ts, params, method=method)
    N = int(horizon)
    n = 6 + N
    A_aug = np.zeros((n, n))
    A_aug[:6, :6] = A
    A_aug[1, 6] = ts * vx  # Y gains ts v psi_s: the heading-to-position coupling, through the schedule
    A_aug[6:n - 1, 7:n] = np.eye(N - 1)  # shift register of the schedule
    B_aug = np.zeros((n, 2))
    B_aug[:6] = B
    return A_aug, B_aug


