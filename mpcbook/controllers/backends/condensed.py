r"""Problem 2 condensed (the states eliminated) and solved by DAQP: the condensed backend.

The stage-wise QP of :mod:`mpcbook.controllers.qp` has ``6 (N + 1) + 2 N`` variables (plus
slacks) tied by ``6 N + 6`` equalities. The prediction model fixes every state once the
inputs are chosen,

.. math::

    z_i = \Gamma_i u + g_i,\qquad \Gamma_{i+1} = A_i \Gamma_i + [0 \cdots B_i \cdots 0],\qquad
    g_{i+1} = A_i g_i + c_i,\quad \Gamma_0 = 0,\ g_0 = z_k,

so Problem 2 becomes a dense QP in ``x = [u, s, t]`` alone (``u`` the ``2 N`` inputs, ``s`` the
obstacle slacks in soft mode, ``t`` a soft trust region's slacks):

.. math::

    \min_x\ \tfrac12 x^\top H x + f^\top x \quad\text{s.t.}\quad
    \underline x \le x \le \overline x,\quad \underline b \le G x \le \overline b,

with ``H = 2 (\Gamma^\top W \Gamma + R) \oplus 2\rho_2 I \oplus 0``, ``f = 2 \Gamma^\top W (g - z^{ref})
\oplus \rho_1 \oplus \rho_{tr}``, the input box and ``s, t >= 0`` as simple bounds, and the rows of
``G``: the state box of (14d) (``\Gamma`` rows of ``vx, vy, psi, omega``, and of ``X, Y`` where the
position box is finite), the road rows of eq. (6), the obstacle rows of eq. (8) with their
slack, the rate limits of Sec. IV and the trust region. Every block is built with a few
vectorised NumPy operations per sample; the row layout is fixed, so DAQP's workspace
(``daqp.Model``) is set up once and updated in place.

**Why condensing wins here.** Condensed, the QP has ``2 N`` = 16 inputs plus the slacks; its
Hessian is dense, so an iteration of a dense solver costs ``O(N^2)`` to ``O(N^3)`` (a
factorisation of an ``n x n`` matrix), while the sparse form (:mod:`.osqp_sparse`) costs
``O(N)`` per iteration. At ``N = 8`` the dense problem is tiny and an active-set method
(DAQP: dual active set, recursive ``LDL'`` updates) solves it in a handful of iterations, each
a rank-one update; as ``N`` grows the cubic term takes over and the sparse form wins (chapter 5
measures where).

DAQP solves the QP exactly (to its feasibility tolerance, 1e-9 here); the tests check its plan
against the readable CVXPY problem's to 1e-6 on every step of the paper's scenarios and the
robustness suite. Its exit flags map to ``optimal`` (1, 2), ``infeasible`` (-1) and
``solver_error`` (every other: cycling, an iteration limit, a non-convex or degenerate start).
"""

from __future__ import annotations

import time

import numpy as np

from ..qp import TRUST_STATES, QPLayout, QPSolution, StageQP

__all__ = ["CondensedQP", "CondensedDAQPBackend", "daqp_status"]

#: DAQP's exit flags (``daqp`` documentation) -> :data:`mpcbook.controllers.STATUSES`.
_DAQP_STATUS = {1: "optimal", 2: "optimal", -1: "infeasible"}
#: Bounds at or beyond this magnitude are "none" for DAQP (it uses 1e30 for infinity).
_INF = 1e30
#: DAQP's primal feasibility tolerance.
DAQP_TOLERANCE = 1e-9


def daqp_status(exitflag: int) -> str:
    """Map DAQP's exit flag to :data:`mpcbook.controllers.STATUSES` (others: solver_error)."""
    return _DAQP_STATUS.get(int(exitflag), "solver_error")


class CondensedQP:
    """The condensed matrices of Problem 2 for one :class:`~..qp.QPLayout` (module notes).

    Parameters
    ----------
    layout : QPLayout

    Attributes
    ----------
    n : int
        Decision variables ``[u, s, t]``.
    m : int
        General constraint rows (the simple bounds come first in DAQP's convention).
    """

    def __init__(self, layout: QPLayout) -> None:
        self.layout = L = layout
        N, n_obs = L.horizon, L.n_obs
        self.N, self.nu = N, 2 * N
        self.n_s = n_obs * N if L.soft else 0
        self.n_t = (4 * N - 3) if (L.has_trust_region and L.trust_soft) else 0
        self.n = self.nu + self.n_s + self.n_t
        # constant parts: the Hessian's slack blocks, the linear penalties, the simple bounds
        self.H = np.zeros((self.n, self.n))
        i_s = np.arange(self.nu, self.nu + self.n_s)
        self.H[i_s, i_s] = 2.0 * L.slack_l2
        self._u_diag = (np.arange(self.nu), np.arange(self.nu))
        self._R2 = 2.0 * L.Rw.ravel()
        self.f = np.zeros(self.n)
        self.f[self.nu:self.nu + self.n_s] = L.slack_l1
        self.f[self.nu + self.n_s:] = L.trust_weight
        self.x_lower = np.concatenate([np.tile(L.input_lower, N), np.zeros(self.n_s + self.n_t)])
        self.x_upper = np.concatenate([np.tile(L.input_upper, N), np.full(self.n_s + self.n_t, _INF)])
        # state rows of the box (14d): (vx, vy, psi, omega) of steps 1..N, then the finite X, Y bounds
        self.motion_index = (np.repeat(np.arange(1, N + 1), 4), np.tile([2, 3, 4, 5], N))
        self.box_axes = [a for a, (lo, hi) in enumerate(((0, 1), (2, 3)))
                         if L.box_finite[lo] or L.box_finite[hi]]
        self.position_index = (np.repeat(np.arange(1, N + 1), len(self.box_axes)), np.tile(self.box_axes, N))
        # rate rows (Sec. IV): u_0 and u_i - u_{i-1}, a constant block
        D = np.eye(self.nu)
        D[np.arange(2, self.nu), np.arange(0, self.nu - 2)] = -1.0
        rate = np.tile(L.input_rate, N)
        self.rate_lower, self.rate_upper = -rate, rate.copy()
        # trust region rows: (vx, vy, psi) of steps 1..N-1 and delta of steps 0..N-1
        blocks = [4 * N, len(self.position_index[0]), N, n_obs * N, self.nu]
        self.trust_index = (np.repeat(np.arange(1, N), 3), np.tile(list(TRUST_STATES), N - 1))
        n_tr = (3 * (N - 1) + N) if L.has_trust_region else 0
        blocks.append(n_tr * (2 if L.trust_soft else 1))
        starts = np.concatenate([[0], np.cumsum(blocks)])
        self.rows = dict(zip(("motion", "position", "road", "obstacle", "rate", "trust"),
                             (slice(a, b) for a, b in zip(starts[:-1], starts[1:], strict=True)), strict=True))
        self.m = int(starts[-1])
        self.G = np.zeros((self.m, self.n))
        self.G[self.rows["rate"], :self.nu] = D
        if L.soft:  # a X_i + b Y_i + s_{j,i} >= c: the slack of row (j, i) is column nu + j N + i
            r = self.rows["obstacle"]
            self.G[np.arange(r.start, r.stop), self.nu + np.arange(self.n_s)] = 1.0
        if n_tr:
            r = self.rows["trust"]
            first = np.arange(r.start, r.start + n_tr)
            delta_rows = first[3 * (N - 1):]
            self.G[delta_rows, 2 * np.arange(N)] = 1.0  # delta_i
            if L.trust_soft:  # z - t <= centre + r (first half), z + t >= centre - r (second half)
                self.G[first + n_tr, :] = self.G[first, :]
                self.G[delta_rows + n_tr, 2 * np.arange(N)] = 1.0
                t_cols = self.nu + self.n_s + np.arange(n_tr)
                self.G[first, t_cols] = -1.0
                self.G[first + n_tr, t_cols] = 1.0
            self._n_tr = n_tr
        self.lower = np.full(self.m, -_INF)
        self.upper = np.full(self.m, _INF)
        self._M = np.zeros((N + 1, 6, self.nu + 1))  # [Gamma_i | g_i] of every step

    def prediction(self, qp: StageQP) -> np.ndarray:
        """``[Gamma_i | g_i]`` for ``i = 0..N``, shape (N + 1, 6, 2N + 1): ``z_i = Gamma_i u + g_i``."""
        M, N = self._M, self.N
        M[0] = 0.0
        M[0, :, -1] = qp.z0
        for i in range(N):
            np.matmul(qp.A[i], M[i], out=M[i + 1])
            M[i + 1, :, 2 * i:2 * i + 2] += qp.B[i]
            M[i + 1, :, -1] += qp.c[i]
        return M

    def fill(self, qp: StageQP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """``H``, ``f``, ``G``, the stacked lower and upper bounds (simple bounds first) and the constant of (14a)."""
        L, N, nu = self.layout, self.N, self.nu
        M = self.prediction(qp)
        Gam, g = M[1:, :, :nu], M[1:, :, -1]  # steps 1..N (z_0 = z_k does not depend on u)
        e = g - qp.z_ref[1:]
        W = L.W[1:]
        WG = W[:, :, None] * Gam
        H, f = self.H, self.f
        H[:nu, :nu] = 2.0 * np.einsum("kij,kil->jl", Gam, WG)
        H[self._u_diag] += self._R2
        f[:nu] = 2.0 * np.einsum("kij,ki->j", WG, e)
        constant = float(np.vdot(W, e * e)) + float(np.vdot(L.W[0], (qp.z0 - qp.z_ref[0]) ** 2))
        G, lo, hi, rows = self.G, self.lower, self.upper, self.rows
        # (14d) state box on (vx, vy, psi or psi - psi_ref, omega)
        r = rows["motion"]
        G[r, :nu] = M[self.motion_index][:, :nu]
        free = M[self.motion_index][:, -1]
        offset = np.zeros((N, 4))
        offset[:, 2] = qp.heading_offset(L)
        lo[r] = (L.motion_lower + offset).ravel() - free
        hi[r] = (L.motion_upper + offset).ravel() - free
        # (14d) position box, finite entries only
        r = rows["position"]
        if r.stop > r.start:
            G[r, :nu] = M[self.position_index][:, :nu]
            free = M[self.position_index][:, -1]
            box_lo = np.where(np.isfinite(qp.box[[0, 2]]), qp.box[[0, 2]], -_INF)[self.box_axes]
            box_hi = np.where(np.isfinite(qp.box[[1, 3]]), qp.box[[1, 3]], _INF)[self.box_axes]
            lo[r] = np.tile(box_lo, N) - free
            hi[r] = np.tile(box_hi, N) - free
        # (14d) road band, eq. (6)
        r = rows["road"]
        n = qp.road_normal
        G[r, :nu] = n[:, 0, None] * Gam[:, 0] + n[:, 1, None] * Gam[:, 1]
        free = n[:, 0] * g[:, 0] + n[:, 1] * g[:, 1]
        lo[r], hi[r] = qp.road_lower - free, qp.road_upper - free
        # (14d) obstacle rows, eq. (8): a X_i + b Y_i (+ s) >= c
        if L.n_obs:
            r = rows["obstacle"]
            a, b = qp.obs_a[:, :, None], qp.obs_b[:, :, None]
            G[r, :nu] = (a * Gam[None, :, 0] + b * Gam[None, :, 1]).reshape(-1, nu)
            lo[r] = (qp.obs_c - qp.obs_a * g[:, 0] - qp.obs_b * g[:, 1]).ravel()
        # rate limits (Sec. IV), the first against u_{k-1}
        r = rows["rate"]
        lo[r], hi[r] = self.rate_lower, self.rate_upper
        lo[r.start:r.start + 2] += qp.u_prev
        hi[r.start:r.start + 2] += qp.u_prev
        # trust region around the schedule
        if L.has_trust_region:
            r, n_tr = rows["trust"], self._n_tr
            first = slice(r.start, r.start + 3 * (N - 1))
            G[first, :nu] = M[self.trust_index][:, :nu]
            centre = np.concatenate([qp.trust_states[1:N].ravel() - M[self.trust_index][:, -1], qp.trust_inputs])
            radius = np.concatenate([np.tile(L.trust_radius, N - 1), np.full(N, L.trust_region)])
            if L.trust_soft:
                G[r.start + n_tr:r.start + n_tr + 3 * (N - 1), :nu] = G[first, :nu]
                hi[r.start:r.start + n_tr] = centre + radius
                lo[r.start + n_tr:r.stop] = centre - radius
            else:
                lo[r], hi[r] = centre - radius, centre + radius
        return H, f, G, np.concatenate([self.x_lower, lo]), np.concatenate([self.x_upper, hi]), constant

    def states(self, u: np.ndarray) -> np.ndarray:
        """The plan's states ``z_i = Gamma_i u + g_i`` (QP frame), shape (N + 1, 6), for the last :meth:`fill`."""
        M = self._M
        return M[:, :, :self.nu] @ u + M[:, :, -1]


class CondensedDAQPBackend:
    """Problem 2 condensed (:class:`CondensedQP`), solved by DAQP's dual active-set method (``"daqp"``).

    Parameters
    ----------
    layout : QPLayout
    tolerance : float
        DAQP's primal feasibility tolerance (``mpc.solver_tolerance`` is OSQP's; DAQP is exact up to
        this tolerance, :data:`DAQP_TOLERANCE` by default).

    Notes
    -----
    A persistent ``daqp.Model`` keeps its workspace between samples (``update`` then ``solve``);
    DAQP warm-starts from the previous sample's active set.
    """

    name = "condensed-daqp"

    def __init__(self, layout: QPLayout, tolerance: float = DAQP_TOLERANCE) -> None:
        import daqp

        self._daqp = daqp
        self.layout = layout
        self.qp = CondensedQP(layout)
        # (DAQP regularises a singular Hessian, a soft trust region's slacks, by itself: eps_prox < 0)
        self.settings = {"primal_tol": tolerance, "iter_limit": 2000}
        self._model = None

    def solve(self, qp: StageQP) -> QPSolution:
        """Condense, update DAQP's workspace (set it up on the first call), solve; never raises for a failure."""
        H, f, G, lower, upper, constant = self.qp.fill(qp)
        t0 = time.perf_counter()
        try:
            if self._model is None:
                self._model = self._daqp.Model()
                self._model.setup(H, f, G, upper, lower)
                self._model.settings = self.settings
            else:
                self._model.update(H=H, f=f, A=G, bupper=upper, blower=lower)
            x, fval, exitflag, info = self._model.solve()
        except Exception as exc:  # noqa: BLE001 - a solver failure is a status, not a crash
            self._model = None
            return QPSolution("solver_error", None, None, {"solver_status": "exception", "error": str(exc),
                                                           "solver_time_s": time.perf_counter() - t0})
        status = daqp_status(exitflag)
        info_out = {"solver_status": f"daqp exitflag {int(exitflag)}", "iterations": int(info["iterations"]),
                    "solver_time_s": float(info["solve_time"]) + float(info.get("setup_time", 0.0))}
        x = np.asarray(x, dtype=float)
        if status != "optimal" or not np.all(np.isfinite(x)):
            if status != "infeasible":
                self._model = None  # a failed workspace is set up afresh on the next sample
            return QPSolution(status if status != "optimal" else "solver_error", None, None, info_out)
        n_u, n_s = self.qp.nu, self.qp.n_s
        u = x[:n_u]
        info_out["objective"] = float(fval) + constant
        info_out["max_slack"] = float(x[n_u:n_u + n_s].max()) if n_s else 0.0
        return QPSolution(status, self.qp.states(u), u.reshape(-1, 2).copy(), info_out)
