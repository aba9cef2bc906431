r"""The LPVMPC fast path: CVXPY's own parameter-to-data map driving a persistent OSQP.

The CVXPY problem of :class:`~mpcbook.controllers.lpvmpc.LPVMPC` stays the single
source of truth: this module never writes a matrix by hand. What it skips is CVXPY's
per-solve Python work (building scipy matrices from the map, the reduction chain's
inverse, the solution objects). Because Problem 2 is DPP, CVXPY canonicalises it once
into an affine map from the stacked parameter vector ``theta`` (with a trailing 1) to the
solver's data,

.. math::

    \operatorname{vec}_{nz}\,[A_{qp}\;b] = T_A \theta, \qquad [q;\ d] = T_q \theta, \qquad
    \operatorname{vec}_{nz} P = T_P \theta,

on a sparsity pattern that does not depend on the values (``problem.get_problem_data``,
its ``param_prob``). Here ``A_{qp} x + b`` stacks the equality rows (``= 0``) before the
inequality rows (``>= 0``). Each sample therefore costs: fill ``theta`` from
:class:`~.scheduling.QPData` (the very values the readable path assigns to its
``cp.Parameter``\ s), two sparse mat-vecs, ``OSQP.update(Ax=..., q=..., l=..., u=...)`` and
a warm-started solve with the readable path's settings. ``P`` is constant here (weights
only) and is set once. The solution is read back through CVXPY's variable-to-column map.
The test suite checks the result equals the readable path's to 1e-6.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp

from .base import ControlProblem
from .lpvmpc import LPVMPC
from .qp_by_hand import osqp_settings, osqp_status, solve_persistent
from .scheduling import QPData, SolveResult

__all__ = ["LPVMPCFast", "FastLPVMPC"]


class LPVMPCFast(LPVMPC):
    """LPVMPC on CVXPY's canonical data with a persistent ``osqp.OSQP`` (``solver = "osqp-fast"``).

    Parameters
    ----------
    problem : ControlProblem
        Scenario data.
    activation_band, schedule_relaxation : float, optional
        As for :class:`~mpcbook.controllers.lpvmpc.LPVMPC`.

    Notes
    -----
    Only the lean formulation is offered: the literal one solves the same QP through a
    larger canonical problem.
    """

    name = "lpvmpc"

    def __init__(self, problem: ControlProblem, activation_band: float | None = None,
                 schedule_relaxation: float | None = None) -> None:
        super().__init__(problem, solver="osqp", formulation="lean", activation_band=activation_band,
                         schedule_relaxation=schedule_relaxation)
        self.solver = "osqp-fast"
        self._extract_map()
        self._osqp: osqp.OSQP | None = None

    def _extract_map(self) -> None:
        """Read CVXPY's parameter-to-data map once (the canonicalisation of the readable problem)."""
        for p in self.problem_cp.parameters():
            if p.value is None:
                p.value = np.zeros(p.shape)
        data, _, _ = self.problem_cp.get_problem_data(cp.OSQP)
        prog = data[cp.settings.PARAM_PROB]
        if data.get(cp.settings.LOWER_BOUNDS) is not None or data.get(cp.settings.UPPER_BOUNDS) is not None:
            raise RuntimeError("CVXPY moved variable bounds out of the constraints; the fast path expects none")
        n = prog.x.size
        self.n = n
        self.n_eq = prog.cone_dims.zero
        self.theta = np.zeros(prog.total_param_size + 1)
        names = {par.id: name for name, par in self.params.items()}
        self._slots = []  # (parameter name, its block of theta as an array of the parameter's shape)
        for pid, col in prog.param_id_to_col.items():
            if pid in prog.id_to_param:
                par = prog.id_to_param[pid]
                # CVXPY stacks each parameter column-major; a Fortran-order reshape of the
                # slice is a view, so assigning a value writes straight into theta
                block = self.theta[col:col + par.size].reshape(par.shape, order="F")
                assert np.shares_memory(block, self.theta)
                self._slots.append((names[pid], block))
            else:  # CVXPY's constant column
                self.theta[col] = 1.0
        # constraints: T_A theta = nonzeros of [A_qp b] in CSC order on a fixed pattern
        prog.reduced_A.cache()
        T_A = sp.csr_matrix(prog.reduced_A.reduced_mat)
        indices, indptr, shape = prog.reduced_A.problem_data_index
        split = indptr[n]  # entries of the last column (the offset b) follow the matrix entries
        self.m = shape[0]
        self.T_Ax, self.T_b = T_A[:split], T_A[split:]
        self.b_rows = np.asarray(indices[split:])
        self.A_pattern = sp.csc_matrix((np.zeros(split), indices[:split], indptr[: n + 1]), shape=(self.m, n))
        # objective: [q; d] = T_q theta, P from its own map (constant for Problem 2)
        self.T_q = sp.csr_matrix(prog.q)
        prog.reduced_P.cache()
        self._prog = prog
        self.columns = dict(prog.var_id_to_col)

    def parameter_vector(self, data: QPData) -> np.ndarray:
        """``theta``: the readable path's parameter values stacked in CVXPY's column order."""
        values = self.parameter_values(data)
        for name, block in self._slots:
            block[...] = values[name]
        return self.theta

    def _variable(self, x: np.ndarray, var: cp.Variable) -> np.ndarray:
        col = self.columns[var.id]
        return x[col:col + var.size].reshape(var.shape, order="F")

    def _setup(self, theta: np.ndarray, Ax: np.ndarray, q: np.ndarray, lower: np.ndarray,
               upper: np.ndarray) -> osqp.OSQP:
        """A fresh OSQP object on the current data (first sample, or a cold restart)."""
        pvals = self._prog.reduced_P.reduced_mat @ theta
        p_idx, p_ptr, p_shape = self._prog.reduced_P.problem_data_index
        P = sp.triu(sp.csc_matrix((pvals, p_idx, p_ptr), shape=p_shape), format="csc")
        A = self.A_pattern.copy()
        A.data = Ax
        solver = osqp.OSQP()
        solver.setup(P, q, A, lower, upper, **osqp_settings(self.problem))
        return solver

    def solve_qp(self, data: QPData) -> SolveResult:
        """Map the parameters to OSQP's data with CVXPY's tensors, update OSQP, solve."""
        theta = self.parameter_vector(data)
        Ax = self.T_Ax @ theta
        b = np.zeros(self.m)
        b[self.b_rows] = self.T_b @ theta
        qd = self.T_q @ theta
        q = np.asarray(qd[: self.n]).ravel()
        lower = -b
        upper = np.full(self.m, np.inf)
        upper[: self.n_eq] = lower[: self.n_eq]
        self._osqp, res, cold, solver_time = solve_persistent(
            self._osqp, lambda: self._setup(theta, Ax, q, lower, upper), q, lower, upper, Ax)
        status = osqp_status(res.info.status_val)
        info = {"solver_status": str(res.info.status), "iterations": int(res.info.iter), "cold_restart": cold,
                "solver_time_s": solver_time}
        if status not in ("optimal", "optimal_inaccurate") or res.x is None or not np.all(np.isfinite(res.x)):
            return SolveResult(status if status != "optimal" else "solver_error", None, None, info)
        x = np.asarray(res.x)
        z = self._variable(x, self.z)
        u = self._variable(x, self.u)
        s = self._variable(x, self.s) if self.s is not None else np.zeros(0)
        info["objective"] = float(res.info.obj_val) + float(np.ravel(qd)[self.n]) + self.objective_offset(data)
        info["max_slack"] = float(s.max()) if s.size else 0.0
        return SolveResult(status, self.to_world(z.T, data), np.array(u.T), info)


#: The name :mod:`mpcbook.bench` uses.
FastLPVMPC = LPVMPCFast
