r"""Controllability of the linearised model and of the frozen LPV model.

Two tests that must agree: the rank of python-control's controllability matrix
:func:`control.ctrb` ``[B, AB, ..., A^5 B]``, and the Popov-Belevitch-Hautus test, which
is better conditioned: ``(A, B)`` is controllable iff ``rank [A - lambda I, B] = n`` at every
eigenvalue ``lambda`` of ``A``; a ``lambda`` where the rank drops is an uncontrollable mode.

**The frozen LPV model of eq. (12) is never controllable.** Its ``X``, ``Y`` and ``psi``
columns are zero for *every* schedule ``p`` (the heading enters ``X_dot``, ``Y_dot`` only
through the scheduled ``cos(psi_s)``, ``sin(psi_s)``), so ``rank A_c <= 3`` and
``rank [A_c - 0 I, B_c] <= 3 + 2 = 5``: one mode at ``lambda = 0`` (``1`` after Euler or ZOH)
is uncontrollable, whatever the speed or the point on the road. The Jacobian of eq. (3) keeps
``dY_dot/dpsi = vx cos(psi) - vy sin(psi)`` and is controllable at the operating points.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..lpv import continuous_matrices
from ..params import VehicleParams

__all__ = ["Controllability", "controllability", "schedule_controllability", "reference_schedule"]


@dataclass(frozen=True)
class Controllability:
    """Result of both controllability tests.

    Attributes
    ----------
    ctrb_rank : int
        Numerical rank of :func:`control.ctrb` of ``(A / ||A||, B / ||B||)`` (the same
        controllable subspace as ``(A, B)``, without ``A^5`` overflowing the tolerance),
        NumPy's default tolerance.
    pbh_rank : int
        ``min over lambda of rank [A - lambda I, B]`` at relative tolerance ``rtol``.
    uncontrollable : numpy.ndarray
        Distinct eigenvalues of ``A`` where the PBH rank drops.
    pbh_margin : float
        Smallest ``sigma_min / sigma_max`` of ``[A - lambda I, B]`` over the eigenvalues
        (0 for an exactly uncontrollable mode).
    """

    ctrb_rank: int
    pbh_rank: int
    uncontrollable: np.ndarray
    pbh_margin: float

    @property
    def controllable(self) -> bool:
        """The PBH test gives full rank at every eigenvalue."""
        return self.uncontrollable.size == 0


def controllability(A: np.ndarray, B: np.ndarray, rtol: float = 1e-9) -> Controllability:
    """Controllability of ``(A, B)`` by :func:`control.ctrb` and by the PBH test.

    Parameters
    ----------
    A, B : numpy.ndarray, shapes (n, n), (n, m)
    rtol : float
        A mode is uncontrollable when ``sigma_min([A - lambda I, B]) < rtol sigma_max``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    scale_A = max(np.linalg.norm(A, 2), 1e-300)
    scale_B = max(np.linalg.norm(B, 2), 1e-300)
    ctrb_rank = int(np.linalg.matrix_rank(ct.ctrb(A / scale_A, B / scale_B)))
    bad, ranks, margin = [], [], np.inf
    for lam in np.linalg.eigvals(A):
        s = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
        ranks.append(int(np.sum(s > rtol * s[0])))
        margin = min(margin, s[-1] / s[0] if s.size >= n else 0.0)
        if ranks[-1] < n and not any(abs(lam - b) <= 1e-9 * (1 + abs(b)) for b in bad):
            bad.append(lam)
    return Controllability(ctrb_rank, min(ranks), np.array(bad), float(margin))


def reference_schedule(reference: np.ndarray, params: VehicleParams | None = None) -> np.ndarray:
    """Scheduling vectors ``p_k = (vx_ref, vy_ref, delta_ss, psi_ref)`` along a reference.

    ``delta_ss = (L + K_us vx^2) omega_ref / vx`` is the steady-state steering of the linear
    bicycle model for the reference's yaw rate (:mod:`.modes`): the steering a car tracking the
    reference would hold. ``vx_ref`` is floored at 0.1 m/s (docs/paper-notes.md, one-over-vx).
    """
    from .modes import understeer_gradient

    p = params or VehicleParams()
    ref = np.asarray(reference, dtype=float)
    vx = np.maximum(ref[:, 2], 0.1)
    delta = (p.l_f + p.l_r + understeer_gradient(p) * vx ** 2) * ref[:, 5] / vx
    return np.column_stack([vx, ref[:, 3], delta, ref[:, 4]])


def schedule_controllability(schedule: np.ndarray, params: VehicleParams | None = None) -> list[Controllability]:
    """:func:`controllability` of the continuous LPV model ``(A_c(p_k), B_c(p_k))`` at each ``p_k``.

    (Euler's ``(I + ts A_c, ts B_c)`` and the ZOH have the same controllable subspace.)
    """
    out = []
    for p in np.asarray(schedule, dtype=float):
        A_c, B_c = continuous_matrices(p, params)
        out.append(controllability(A_c, B_c))
    return out
