r"""Problem 2 assembled by hand as sparse matrices and solved with OSQP's own API.

This is the floor that the benchmark measures CVXPY's overhead against: the same QP as
:mod:`.lpvmpc` (same :class:`~.scheduling.QPData`, same solution), written directly in
OSQP's form

.. math::

    \min_x\ \tfrac12 x^\top P x + q^\top x \quad\text{s.t.}\quad l \le A_{qp} x \le u,

with the stacked decision vector ``x = [z_0, ..., z_N, u_0, ..., u_{N-1}, s]``
(``z_i`` 6 entries, ``u_i`` 2, then the obstacle slacks ``s_{j,i}`` step by step, soft
mode only). The rows of ``A_qp``, one block per line of Problem 2:

==========================  ==================================================  =============
rows                        block                                               bounds
==========================  ==================================================  =============
(14c) initial condition     ``z_0``                                             ``= z_k``
(14b) dynamics              ``z_{i+1} - A(p_i) z_i - B(p_i) u_i``               ``= 0``
(14d) state bounds          ``z_i``, ``i = 1..N``                               Table II box
(14d) road, eq. (6)         ``a_i X_i + b_i Y_i``                               ``[c_2, c_1]``
(14d) obstacle, eq. (8)     ``a X_i + b Y_i + s_{j,i}``                         ``>= c``
slack                       ``s``                                               ``>= 0``
(14e) inputs                ``u_i``                                             Table II box
rates (Sec. IV)             ``u_0``, ``u_i - u_{i-1}``                          ``u_{k-1} +- du``
==========================  ==================================================  =============

``P = 2 diag(Q, ..., Q, P, R, ..., R, rho_2)`` and ``q = [-2 Q z_ref_i ..., 0, rho_1]``
(the constant ``z_ref' Q z_ref`` is left out, as in the lean CVXPY form). The sparsity
pattern is fixed at construction (the ``A(p_i)`` and ``B(p_i)`` blocks are stored dense,
so the zero-order hold fits as well as Euler); every sample only rewrites the values
(``OSQP.update(Ax=..., q=..., l=..., u=...)``) and OSQP warm-starts from the previous
solution. Settings are the readable path's: ``eps_abs = eps_rel = mpc.solver_tolerance``,
polishing, at most 20000 iterations, one cold restart when a warm start hits the cap.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import osqp
import scipy.sparse as sp

from .base import ControlProblem
from .scheduling import QPData, RecedingHorizonQP, SolveResult, centred

__all__ = ["QPByHand", "HandQPMPC", "HandQP", "osqp_status", "solve_persistent", "OSQP_MAX_ITER"]

#: OSQP's iteration cap, the same on every path.
OSQP_MAX_ITER = 20_000

_OSQP_STATUS = {1: "optimal", 2: "optimal_inaccurate", 3: "infeasible", 4: "infeasible"}


def osqp_status(status_val: int) -> str:
    """Map OSQP's ``info.status_val`` to :data:`mpcbook.controllers.STATUSES` (others: solver_error)."""
    return _OSQP_STATUS.get(int(status_val), "solver_error")


class HandQP:
    """The sparse matrices of Problem 2 with a fixed pattern, filled from :class:`QPData`.

    Parameters
    ----------
    problem : ControlProblem
        Fixes the sizes, weights, bounds and the obstacle mode.

    Attributes
    ----------
    n : int
        Number of decision variables.
    P : scipy.sparse.csc_matrix
        Upper triangle of the (constant) Hessian.
    """

    def __init__(self, problem: ControlProblem) -> None:
        mpc = problem.mpc
        self.problem = problem
        N = self.N = mpc.horizon
        self.n_obs = len(problem.obstacles)
        self.soft = mpc.obstacle_constraint == "soft" and self.n_obs > 0
        self.iz = lambda i: 6 * i  # first column of z_i
        self.iu = lambda i: 6 * (N + 1) + 2 * i  # first column of u_i
        n_s = self.n_obs * N if self.soft else 0
        self.i_s0 = 6 * (N + 1) + 2 * N
        self.n = self.i_s0 + n_s
        self._s_col = lambda j, i: self.i_s0 + i * self.n_obs + j  # slack of obstacle j, step i + 1

        # objective (14a) (+ exact penalty): constant Hessian
        W = np.concatenate([np.tile(np.asarray(mpc.Q, float), N), np.asarray(mpc.P, float)])
        self.W = W
        diag = np.concatenate([W, np.tile(np.asarray(mpc.R, float), N), np.full(n_s, mpc.slack_weight_l2)])
        self.P = sp.diags(2.0 * diag, format="csc")

        # constraint pattern, built as COO with a record of where each value goes
        rows, cols, self._row = [], [], 0
        self._blocks: dict[str, tuple[int, int]] = {}  # name -> (first entry, number of entries)

        def block(name: str, r: list, c: list) -> None:
            self._blocks[name] = (len(rows), len(r))
            rows.extend(r)
            cols.extend(c)

        def new_rows(m: int) -> int:
            first = self._row
            self._row += m
            return first

        self.r_init = new_rows(6)  # (14c)
        block("init", [self.r_init + a for a in range(6)], [self.iz(0) + a for a in range(6)])
        self.r_dyn = new_rows(6 * N)  # (14b): z_{i+1} - A z_i - B u_i = 0
        for i in range(N):
            r0 = self.r_dyn + 6 * i
            block(f"I{i}", [r0 + a for a in range(6)], [self.iz(i + 1) + a for a in range(6)])
            block(f"A{i}", [r0 + a for a in range(6) for _ in range(6)],
                  [self.iz(i) + b for _ in range(6) for b in range(6)])
            block(f"B{i}", [r0 + a for a in range(6) for _ in range(2)],
                  [self.iu(i) + b for _ in range(6) for b in range(2)])
        self.r_box = new_rows(6 * N)  # (14d) state bounds, i = 1..N
        block("box", [self.r_box + a for a in range(6 * N)], [self.iz(1) + a for a in range(6 * N)])
        self.r_road = new_rows(N)  # (14d) eq. (6)
        block("road", [self.r_road + i for i in range(N) for _ in range(2)],
              [self.iz(i + 1) + b for i in range(N) for b in range(2)])
        self.r_obs = new_rows(self.n_obs * N)  # (14d) eq. (8), row j * N + i
        block("obs", [self.r_obs + j * N + i for j in range(self.n_obs) for i in range(N) for _ in range(2)],
              [self.iz(i + 1) + b for j in range(self.n_obs) for i in range(N) for b in range(2)])
        if self.soft:
            block("obs_s", [self.r_obs + j * N + i for j in range(self.n_obs) for i in range(N)],
                  [self._s_col(j, i) for j in range(self.n_obs) for i in range(N)])
            self.r_slack = new_rows(n_s)
            block("slack", [self.r_slack + a for a in range(n_s)], [self.i_s0 + a for a in range(n_s)])
        self.r_inputs = new_rows(2 * N)  # (14e)
        block("inputs", [self.r_inputs + a for a in range(2 * N)], [self.iu(0) + a for a in range(2 * N)])
        self.r_rate = new_rows(2 * N)  # Sec. IV: u_0 and u_i - u_{i-1}
        block("rate+", [self.r_rate + a for a in range(2 * N)], [self.iu(0) + a for a in range(2 * N)])
        block("rate-", [self.r_rate + 2 + a for a in range(2 * (N - 1))],
              [self.iu(0) + a for a in range(2 * (N - 1))])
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
        self._set_constant_values()
        self._bounds_template()

    # ------------------------------------------------------------------ fill
    def _put(self, name: str, values) -> None:
        start, count = self._blocks[name]
        self._values[start:start + count] = np.ravel(values)

    def _set_constant_values(self) -> None:
        N = self.N
        self._put("init", np.ones(6))
        for i in range(N):
            self._put(f"I{i}", np.ones(6))
        self._put("box", np.ones(6 * N))
        if self.soft:
            self._put("obs_s", np.ones(self.n_obs * N))
            self._put("slack", np.ones(self.n_obs * N))
        self._put("inputs", np.ones(2 * N))
        self._put("rate+", np.ones(2 * N))
        self._put("rate-", -np.ones(2 * (N - 1)))

    def _bounds_template(self) -> None:
        mpc, N, p = self.problem.mpc, self.N, self.problem
        self.l = np.zeros(self.m)
        self.u = np.zeros(self.m)
        X_min, X_max, Y_min, Y_max = p.position_bounds
        lo = np.array([X_min, Y_min, mpc.vx_min, -mpc.vy_max, -mpc.psi_max, -mpc.omega_max])
        hi = np.array([X_max, Y_max, mpc.vx_max, mpc.vy_max, mpc.psi_max, mpc.omega_max])
        self._box_lo, self._box_hi = np.tile(lo, N), np.tile(hi, N)
        self.l[self.r_box:self.r_box + 6 * N] = self._box_lo
        self.u[self.r_box:self.r_box + 6 * N] = self._box_hi
        self.u[self.r_obs:self.r_obs + self.n_obs * N] = np.inf
        if self.soft:
            self.l[self.r_slack:self.r_slack + self.n_obs * N] = 0.0
            self.u[self.r_slack:self.r_slack + self.n_obs * N] = np.inf
        self.l[self.r_inputs:self.r_inputs + 2 * N] = np.tile(mpc.input_lower, N)
        self.u[self.r_inputs:self.r_inputs + 2 * N] = np.tile(mpc.input_upper, N)
        rate = np.tile(mpc.input_rate, N)
        self.l[self.r_rate:self.r_rate + 2 * N] = -rate
        self.u[self.r_rate:self.r_rate + 2 * N] = rate

    def fill(self, data: QPData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The sample's values: ``A_qp.data`` (CSC order), ``q``, ``l``, ``u``.

        Positions are relative to the measured one (:func:`.scheduling.centred`); add
        ``data.z0[:2]`` to the solution's positions.
        """
        mpc, N = self.problem.mpc, self.N
        _, data, box = centred(data, self.problem.position_bounds)
        for i in range(N):
            self._put(f"A{i}", -data.A[i])
            self._put(f"B{i}", -data.B[i])
        self._put("road", data.road_normal)
        if self.n_obs:
            self._put("obs", np.stack([data.obs_a, data.obs_b], axis=-1))
        Ax = np.empty_like(self._values)
        Ax[self.order] = self._values
        q = np.zeros(self.n)
        q[: 6 * (N + 1)] = -2.0 * self.W * data.z_ref.ravel()
        if self.soft:
            q[self.i_s0:] = mpc.slack_weight_l1
        l, u = self.l.copy(), self.u.copy()
        l[self.r_init:self.r_init + 6] = u[self.r_init:self.r_init + 6] = data.z0
        if mpc.heading_bound == "relative":  # |psi_i - psi_ref_i| <= psi_max
            psi_rows = self.r_box + 6 * np.arange(N) + 4
            l[psi_rows] = data.z_ref[1:, 4] - mpc.psi_max
            u[psi_rows] = data.z_ref[1:, 4] + mpc.psi_max
        pos_rows = self.r_box + 6 * np.arange(N)
        l[pos_rows], u[pos_rows] = box[0], box[1]
        l[pos_rows + 1], u[pos_rows + 1] = box[2], box[3]
        l[self.r_road:self.r_road + N] = data.road_lower
        u[self.r_road:self.r_road + N] = data.road_upper
        l[self.r_obs:self.r_obs + self.n_obs * N] = data.obs_c.ravel()
        l[self.r_rate:self.r_rate + 2] += data.u_prev
        u[self.r_rate:self.r_rate + 2] += data.u_prev
        return Ax, q, l, u

    def matrices(self, data: QPData) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
        """``P`` (upper triangle), ``q``, ``A_qp``, ``l``, ``u`` for one sample."""
        Ax, q, l, u = self.fill(data)
        A = self.A_pattern.copy()
        A.data = Ax
        return self.P, q, A, l, u

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``z`` (N+1, 6), ``u`` (N, 2) and ``s`` (n_obs, N) from the stacked solution."""
        N = self.N
        z = x[: 6 * (N + 1)].reshape(N + 1, 6)
        u = x[6 * (N + 1): self.i_s0].reshape(N, 2)
        s = x[self.i_s0:].reshape(N, self.n_obs).T if self.soft else np.zeros((self.n_obs, N))
        return z, u, s

    def objective_offset(self, data: QPData) -> float:
        """The constant ``sum z_ref' W z_ref`` (centred) left out of ``q``."""
        z_ref = data.z_ref.copy()
        z_ref[:, :2] -= data.z0[:2]
        return float(np.sum(self.W * z_ref.ravel() ** 2))


def osqp_settings(problem: ControlProblem) -> dict:
    """OSQP settings shared by the hand-built QP and the fast path (same as the readable path's)."""
    tol = problem.mpc.solver_tolerance
    return {"eps_abs": tol, "eps_rel": tol, "max_iter": OSQP_MAX_ITER, "polishing": True,
            "warm_starting": True, "verbose": False}


def solve_persistent(solver: osqp.OSQP | None, setup: Callable[[], osqp.OSQP], q: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, Ax: np.ndarray) -> tuple[osqp.OSQP, object, bool, float]:
    """Update and warm-solve a persistent OSQP object; set one up when there is none.

    A warm start that stalls (``solver_error``, e.g. the iteration cap after a large change
    of the data) is retried once on a fresh setup.

    Returns
    -------
    solver : osqp.OSQP
        The object to keep for the next sample.
    result
        OSQP's result of the last solve.
    cold : bool
        Whether that solve ran on a fresh setup.
    solver_time_s : float
        OSQP's own ``run_time`` summed over both solves, s.
    """
    cold = solver is None
    if cold:
        solver = setup()
    else:
        solver.update(q=q, l=lower, u=upper, Ax=Ax)
    res = solver.solve(raise_error=False)
    solver_time = float(res.info.run_time)
    if not cold and osqp_status(res.info.status_val) == "solver_error":  # stalled warm start: once cold
        solver = setup()
        res = solver.solve(raise_error=False)
        solver_time += float(res.info.run_time)
        cold = True
    return solver, res, cold, solver_time


class QPByHand(RecedingHorizonQP):
    """LPVMPC (Problem 2 + Algorithm 1) on the hand-assembled QP with a persistent ``osqp.OSQP``.

    Parameters
    ----------
    problem : ControlProblem
        Scenario data.
    activation_band, schedule_relaxation : float, optional
        As for :class:`mpcbook.controllers.lpvmpc.LPVMPC`.
    """

    name = "lpvmpc"
    solver = "osqp-hand"

    def __init__(self, problem: ControlProblem, activation_band: float | None = None,
                 schedule_relaxation: float | None = None) -> None:
        super().__init__(problem, activation_band, schedule_relaxation)
        self.qp = HandQP(problem)
        self._osqp: osqp.OSQP | None = None

    def solve_qp(self, data: QPData) -> SolveResult:
        """Fill the values, update (or set up, on the first call) OSQP and solve."""
        Ax, q, l, u = self.qp.fill(data)
        self._osqp, res, cold, solver_time = solve_persistent(self._osqp, lambda: self._setup(Ax, q, l, u),
                                                              q, l, u, Ax)
        out = result_from_osqp(res, self.qp, data)
        out.info["cold_restart"] = cold
        out.info["solver_time_s"] = solver_time
        return out

    def _setup(self, Ax, q, l, u) -> osqp.OSQP:
        A = self.qp.A_pattern.copy()
        A.data = Ax
        solver = osqp.OSQP()
        solver.setup(self.qp.P, q, A, l, u, **osqp_settings(self.problem))
        return solver


def result_from_osqp(res, qp: HandQP, data: QPData) -> SolveResult:
    """A :class:`SolveResult` from an OSQP result on the stacked variable of :class:`HandQP`."""
    status = osqp_status(res.info.status_val)
    info = {"solver_status": str(res.info.status), "iterations": int(res.info.iter),
            "solver_time_s": float(res.info.run_time)}
    if status not in ("optimal", "optimal_inaccurate") or res.x is None or not np.all(np.isfinite(res.x)):
        return SolveResult(status if status != "optimal" else "solver_error", None, None, info)
    z, u, s = qp.split(np.asarray(res.x))
    z = z.copy()
    z[:, :2] += data.z0[:2]
    info["objective"] = float(res.info.obj_val) + qp.objective_offset(data)
    info["max_slack"] = float(s.max()) if s.size else 0.0
    return SolveResult(status, z, u.copy(), info)


#: The name :mod:`mpcbook.bench` uses.
HandQPMPC = QPByHand
