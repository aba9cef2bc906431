r"""Problem 2 assembled by hand as sparse matrices and solved by a persistent OSQP: the sparse backend.

The same QP as the readable CVXPY problem (:mod:`.cvxpy_qp`), in OSQP's form

.. math::

    \min_x\ \tfrac12 x^\top P x + q^\top x \quad\text{s.t.}\quad l \le A_{qp} x \le u,

with the stage-wise decision vector ``x = [z_0, ..., z_N, u_0, ..., u_{N-1}, s, t]`` (``z_i`` 6
entries, ``u_i`` 2, then the obstacle slacks ``s_{j,i}`` step by step in soft mode, then the
trust-region slacks with a soft trust region). One block of rows per line of Problem 2:

==============================  ==============================================  =====================
rows                            block                                           bounds
==============================  ==============================================  =====================
(14c) initial condition         ``z_0``                                         ``= z_k``
(14b) dynamics                  ``z_{i+1} - A_i z_i - B_i u_i``                 ``= c_i``
(14d) state bounds              ``z_i``, ``i = 1..N``                           Table II box
(14d) road, eq. (6)             ``n_i . (X_i, Y_i)``                            ``[c_2, c_1]``
(14d) obstacle, eq. (8)         ``a X_i + b Y_i + s_{j,i}``                     ``>= c``
slack                           ``s``                                           ``>= 0``
(14e) inputs                    ``u_i``                                         Table II box
rates (Sec. IV)                 ``u_0``, ``u_i - u_{i-1}``                      ``u_{k-1} +- du``
trust region (optional)         ``(vx, vy, psi)_i -+ t``, ``delta_i -+ t``      centre ``+- r``
slip bound (optional)           ``delta_i - (vy_i + l_f omega_i) / v_i``;       ``+- L``
                                ``(l_r omega_i - vy_i) / v_i`` (qp.py)
==============================  ==============================================  =====================

``P = 2 diag(W, R, rho_2, 0)`` and ``q = [-2 W z_ref, 0, rho_1, rho_tr]`` (the constant
``z_ref' W z_ref`` is left out, as in the lean CVXPY form). The sparsity pattern is fixed at
construction (the ``A_i`` and ``B_i`` blocks are stored dense, so the zero-order hold fits as
well as Euler); every sample only rewrites the values (``OSQP.update``) and OSQP warm-starts from
the previous solution. Settings are the readable backend's: ``eps_abs = eps_rel =
mpc.solver_tolerance``, polishing, at most 20000 iterations, one cold restart when a warm start
stalls or ends unpolished. Its cost per ADMM iteration is linear in ``N`` (a sparse factorisation of the KKT matrix);
chapter 5 compares it with the condensed form.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from ..qp import TRUST_STATES, QPLayout, QPSolution, StageQP, slip_speeds
from .cvxpy_qp import OSQP_MAX_ITER

__all__ = ["SparseQP", "SparseOSQPBackend", "osqp_status"]

_OSQP_STATUS = {1: "optimal", 2: "optimal_inaccurate", 3: "infeasible", 4: "infeasible"}


def osqp_status(status_val: int) -> str:
    """Map OSQP's ``info.status_val`` to :data:`mpcbook.controllers.STATUSES` (others: solver_error)."""
    return _OSQP_STATUS.get(int(status_val), "solver_error")


class SparseQP:
    """The sparse matrices of Problem 2 with a fixed pattern, filled from a :class:`~..qp.StageQP`.

    Parameters
    ----------
    layout : QPLayout

    Attributes
    ----------
    n, m : int
        Numbers of decision variables and constraint rows.
    P : scipy.sparse.csc_matrix
        Upper triangle of the (constant) Hessian.
    """

    def __init__(self, layout: QPLayout) -> None:
        self.layout = L = layout
        N, n_obs = L.horizon, L.n_obs
        self.N = N
        iz = lambda i: 6 * i  # noqa: E731 - first column of z_i
        iu = lambda i: 6 * (N + 1) + 2 * i  # noqa: E731 - first column of u_i
        self.n_s = n_obs * N if L.soft else 0
        self.i_s0 = 6 * (N + 1) + 2 * N
        self.n_t = (4 * N - 3) if (L.has_trust_region and L.trust_soft) else 0
        self.i_t0 = self.i_s0 + self.n_s
        self.n = self.i_t0 + self.n_t
        s_col = lambda j, i: self.i_s0 + i * n_obs + j  # noqa: E731 - slack of obstacle j, step i + 1

        # objective (14a) (+ exact penalty): constant Hessian
        diag = np.concatenate([L.W.ravel(), L.Rw.ravel(), np.full(self.n_s, L.slack_l2), np.zeros(self.n_t)])
        self.P = sp.diags(2.0 * diag, format="csc")
        self.q_const = np.zeros(self.n)
        self.q_const[self.i_s0:self.i_t0] = L.slack_l1
        self.q_const[self.i_t0:] = L.trust_weight

        rows, cols = [], []
        self._blocks: dict[str, tuple[int, int]] = {}  # name -> (first entry, number of entries)
        self._row = 0

        def block(name: str, r: list, c: list) -> None:
            self._blocks[name] = (len(rows), len(r))
            rows.extend(r)
            cols.extend(c)

        def new_rows(m: int) -> int:
            first, self._row = self._row, self._row + m
            return first

        self.r_init = new_rows(6)  # (14c)
        block("init", [self.r_init + a for a in range(6)], [iz(0) + a for a in range(6)])
        self.r_dyn = new_rows(6 * N)  # (14b): z_{i+1} - A z_i - B u_i = c_i
        for i in range(N):
            r0 = self.r_dyn + 6 * i
            block(f"I{i}", [r0 + a for a in range(6)], [iz(i + 1) + a for a in range(6)])
            block(f"A{i}", [r0 + a for a in range(6) for _ in range(6)],
                  [iz(i) + b for _ in range(6) for b in range(6)])
            block(f"B{i}", [r0 + a for a in range(6) for _ in range(2)],
                  [iu(i) + b for _ in range(6) for b in range(2)])
        self.r_box = new_rows(6 * N)  # (14d) state bounds, i = 1..N
        block("box", [self.r_box + a for a in range(6 * N)], [iz(1) + a for a in range(6 * N)])
        self.r_road = new_rows(N)  # (14d) eq. (6)
        block("road", [self.r_road + i for i in range(N) for _ in range(2)],
              [iz(i + 1) + b for i in range(N) for b in range(2)])
        self.r_obs = new_rows(n_obs * N)  # (14d) eq. (8), row j * N + i
        block("obs", [self.r_obs + j * N + i for j in range(n_obs) for i in range(N) for _ in range(2)],
              [iz(i + 1) + b for j in range(n_obs) for i in range(N) for b in range(2)])
        if L.soft:
            block("obs_s", [self.r_obs + j * N + i for j in range(n_obs) for i in range(N)],
                  [s_col(j, i) for j in range(n_obs) for i in range(N)])
            self.r_slack = new_rows(self.n_s)
            block("slack", [self.r_slack + a for a in range(self.n_s)], [self.i_s0 + a for a in range(self.n_s)])
        self.r_inputs = new_rows(2 * N)  # (14e)
        block("inputs", [self.r_inputs + a for a in range(2 * N)], [iu(0) + a for a in range(2 * N)])
        self.r_rate = new_rows(2 * N)  # Sec. IV: u_0 and u_i - u_{i-1}
        block("rate+", [self.r_rate + a for a in range(2 * N)], [iu(0) + a for a in range(2 * N)])
        block("rate-", [self.r_rate + 2 + a for a in range(2 * (N - 1))], [iu(0) + a for a in range(2 * (N - 1))])
        if L.has_trust_region:  # state rows i = 1..N-1 on (vx, vy, psi), then delta_i, i = 0..N-1
            n_tz = 3 * (N - 1)
            tz_cols = [iz(i) + j for i in range(1, N) for j in TRUST_STATES]
            td_cols = [iu(i) for i in range(N)]
            n_pairs = 2 if L.trust_soft else 1  # soft: z - t <= centre + r and z + t >= centre - r
            self.r_trust = new_rows(n_pairs * (n_tz + N))
            block("trust", [self.r_trust + a for a in range(n_pairs * (n_tz + N))], (tz_cols + td_cols) * n_pairs)
            if L.trust_soft:
                m = n_tz + N
                block("trust_t", [self.r_trust + a for a in range(2 * m)], [self.i_t0 + a for a in range(m)] * 2)
                self.r_tpos = new_rows(m)
                block("tpos", [self.r_tpos + a for a in range(m)], [self.i_t0 + a for a in range(m)])
        if L.has_slip_limit:  # front rows i = 0..N-1 on (vy_i, omega_i, delta_i), then rear rows on (vy, omega)_{i+1}
            self.r_slip = new_rows(2 * N)
            block("slip_front_z", [self.r_slip + i for i in range(N) for _ in range(2)],
                  [iz(i) + b for i in range(N) for b in (3, 5)])
            block("slip_front_u", [self.r_slip + i for i in range(N)], [iu(i) for i in range(N)])
            block("slip_rear", [self.r_slip + N + i for i in range(N) for _ in range(2)],
                  [iz(i + 1) + b for i in range(N) for b in (3, 5)])
        self.m = self._row

        # COO -> CSC once; `order[k]` is the CSC position of COO entry k
        n_entries = len(rows)
        marker = sp.coo_matrix((np.arange(1, n_entries + 1, dtype=float), (rows, cols)), shape=(self.m, self.n))
        csc = marker.tocsc()
        csc.sort_indices()
        self.order = np.empty(n_entries, dtype=np.int64)
        self.order[csc.data.astype(np.int64) - 1] = np.arange(n_entries)
        self.A_pattern = sp.csc_matrix((np.zeros(n_entries), csc.indices, csc.indptr), shape=(self.m, self.n))
        self._values = np.zeros(n_entries)
        self._constant_values()
        self._bounds_template()

    def _put(self, name: str, values) -> None:
        start, count = self._blocks[name]
        self._values[start:start + count] = np.ravel(values)

    def _constant_values(self) -> None:
        L, N = self.layout, self.N
        for name in ("init", "box", "obs_s", "slack", "inputs", "rate+", "tpos"):
            if name in self._blocks:
                self._put(name, 1.0)
        for i in range(N):
            self._put(f"I{i}", 1.0)
        self._put("rate-", -1.0)
        if L.has_slip_limit:
            self._put("slip_front_u", 1.0)
        if L.has_trust_region:
            self._put("trust", 1.0)
            if L.trust_soft:
                m = self._blocks["trust_t"][1] // 2
                self._put("trust_t", np.concatenate([-np.ones(m), np.ones(m)]))

    def _bounds_template(self) -> None:
        L, N = self.layout, self.N
        self.l, self.u = np.zeros(self.m), np.zeros(self.m)
        lo = np.concatenate([[-np.inf, -np.inf], L.motion_lower])
        hi = np.concatenate([[np.inf, np.inf], L.motion_upper])
        self.l[self.r_box:self.r_box + 6 * N], self.u[self.r_box:self.r_box + 6 * N] = np.tile(lo, N), np.tile(hi, N)
        self.u[self.r_obs:self.r_obs + L.n_obs * N] = np.inf
        if L.soft:
            self.u[self.r_slack:self.r_slack + self.n_s] = np.inf
        self.l[self.r_inputs:self.r_inputs + 2 * N] = np.tile(L.input_lower, N)
        self.u[self.r_inputs:self.r_inputs + 2 * N] = np.tile(L.input_upper, N)
        rate = np.tile(L.input_rate, N)
        self.l[self.r_rate:self.r_rate + 2 * N], self.u[self.r_rate:self.r_rate + 2 * N] = -rate, rate
        if L.has_slip_limit:
            self.l[self.r_slip:self.r_slip + 2 * N] = -L.slip_limit
            self.u[self.r_slip:self.r_slip + 2 * N] = L.slip_limit
        if L.has_trust_region and L.trust_soft:
            m = self.n_t
            self.l[self.r_trust:self.r_trust + m] = -np.inf  # z - t <= centre + r (the upper bound per step)
            self.u[self.r_trust + m:self.r_trust + 2 * m] = np.inf  # z + t >= centre - r (the lower bound)
            self.u[self.r_tpos:self.r_tpos + m] = np.inf

    def fill(self, qp: StageQP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The sample's values: ``A_qp.data`` (CSC order), ``q``, ``l``, ``u``."""
        L, N = self.layout, self.N
        for i in range(N):
            self._put(f"A{i}", -qp.A[i])
            self._put(f"B{i}", -qp.B[i])
        self._put("road", qp.road_normal)
        if L.n_obs:
            self._put("obs", np.stack([qp.obs_a, qp.obs_b], axis=-1))
        if L.has_slip_limit:
            inv_v = 1.0 / slip_speeds(qp.trust_states, L.slip_floor)
            self._put("slip_front_z", np.outer(inv_v[:N], [-1.0, -L.l_f]))
            self._put("slip_rear", np.outer(inv_v[1:], [-1.0, L.l_r]))
        Ax = np.empty_like(self._values)
        Ax[self.order] = self._values
        q = self.q_const.copy()
        q[: 6 * (N + 1)] = -2.0 * L.W.ravel() * qp.z_ref.ravel()
        l, u = self.l.copy(), self.u.copy()
        l[self.r_init:self.r_init + 6] = u[self.r_init:self.r_init + 6] = qp.z0
        l[self.r_dyn:self.r_dyn + 6 * N] = u[self.r_dyn:self.r_dyn + 6 * N] = qp.c.ravel()
        psi_rows = self.r_box + 6 * np.arange(N) + 4
        l[psi_rows] += qp.heading_offset(L)
        u[psi_rows] += qp.heading_offset(L)
        pos_rows = self.r_box + 6 * np.arange(N)
        for j, rows in enumerate((pos_rows, pos_rows, pos_rows + 1, pos_rows + 1)):
            if L.box_finite[j]:
                (l if j % 2 == 0 else u)[rows] = qp.box[j]
        l[self.r_road:self.r_road + N], u[self.r_road:self.r_road + N] = qp.road_lower, qp.road_upper
        l[self.r_obs:self.r_obs + L.n_obs * N] = qp.obs_c.ravel()
        l[self.r_rate:self.r_rate + 2] += qp.u_prev
        u[self.r_rate:self.r_rate + 2] += qp.u_prev
        if L.has_trust_region:
            centre = np.concatenate([qp.trust_states[1:N].ravel(), qp.trust_inputs])
            radius = np.concatenate([np.tile(L.trust_radius, N - 1), np.full(N, L.trust_region)])
            m = len(centre)
            u[self.r_trust:self.r_trust + m] = centre + radius
            if L.trust_soft:
                l[self.r_trust + m:self.r_trust + 2 * m] = centre - radius
            else:
                l[self.r_trust:self.r_trust + m] = centre - radius
        return Ax, q, l, u

    def matrices(self, qp: StageQP) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
        """``P`` (upper triangle), ``q``, ``A_qp``, ``l``, ``u`` for one sample."""
        Ax, q, l, u = self.fill(qp)
        A = self.A_pattern.copy()
        A.data = Ax
        return self.P, q, A, l, u

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``z`` (N+1, 6), ``u`` (N, 2) and the obstacle slack ``s`` (n_obs, N) from the stacked solution."""
        N, n_obs = self.N, self.layout.n_obs
        z = x[: 6 * (N + 1)].reshape(N + 1, 6)
        u = x[6 * (N + 1): self.i_s0].reshape(N, 2)
        s = x[self.i_s0:self.i_t0].reshape(N, n_obs).T if self.n_s else np.zeros((n_obs, N))
        return z, u, s


class SparseOSQPBackend:
    """Problem 2 on :class:`SparseQP` with a persistent ``osqp.OSQP`` (``solver = "osqp-sparse"``).

    Parameters
    ----------
    layout : QPLayout
    tolerance : float
        ``eps_abs = eps_rel`` (``mpc.solver_tolerance``).
    """

    name = "osqp-sparse"

    def __init__(self, layout: QPLayout, tolerance: float = 1e-6) -> None:
        self.layout = layout
        self.qp = SparseQP(layout)
        self.settings = {"eps_abs": tolerance, "eps_rel": tolerance, "max_iter": OSQP_MAX_ITER, "polishing": True,
                         "warm_starting": True, "verbose": False}
        self._osqp: osqp.OSQP | None = None

    def _setup(self, Ax: np.ndarray, q: np.ndarray, l: np.ndarray, u: np.ndarray) -> osqp.OSQP:
        A = self.qp.A_pattern.copy()
        A.data = Ax
        solver = osqp.OSQP()
        solver.setup(self.qp.P, q, A, l, u, **self.settings)
        return solver

    def solve(self, qp: StageQP) -> QPSolution:
        """Fill the values, update (or set up, on the first call) OSQP and solve; one cold restart on a stall."""
        Ax, q, l, u = self.qp.fill(qp)
        warm, restarted = self._osqp is not None, False
        if warm:
            self._osqp.update(q=q, l=l, u=u, Ax=Ax)
        else:
            self._osqp = self._setup(Ax, q, l, u)
        res = self._osqp.solve(raise_error=False)
        solver_time = float(res.info.run_time)
        if warm and (osqp_status(res.info.status_val) == "solver_error" or res.info.status_polish == -1):
            # a warm start that stalled, or stopped unpolished (measured: 1.5 cm off in the inputs on
            # bend-obstacle): once more from a fresh setup
            self._osqp = self._setup(Ax, q, l, u)
            res = self._osqp.solve(raise_error=False)
            solver_time += float(res.info.run_time)
            restarted = True
        status = osqp_status(res.info.status_val)
        info = {"solver_status": str(res.info.status), "iterations": int(res.info.iter),
                "cold_restart": restarted, "solver_time_s": solver_time}
        if status not in ("optimal", "optimal_inaccurate") or res.x is None or not np.all(np.isfinite(res.x)):
            return QPSolution(status if status != "optimal" else "solver_error", None, None, info)
        z, u_plan, s = self.qp.split(np.asarray(res.x))
        info["objective"] = float(res.info.obj_val) + qp.objective_constant(self.layout)
        info["max_slack"] = float(s.max()) if s.size else 0.0
        return QPSolution(status, z.copy(), u_plan.copy(), info)
