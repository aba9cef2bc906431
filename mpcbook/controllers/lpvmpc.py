r"""The LPVMPC of Problem 2 (eq. 14a-e) as one parametrised CVXPY problem, and Algorithm 1.

Problem 2, as the paper writes it, with the project's additions marked (*):

.. math::

    \min_{z, u, s}\ & \|z_{N|k} - z^{ref}_{N|k}\|_P^2
        + \sum_{i=0}^{N-1} \|z_{i|k} - z^{ref}_{i|k}\|_Q^2 + \|u_{i|k}\|_R^2
        \;(+\ \rho_1 \textstyle\sum s + \rho_2 \sum s^2)^* && (14a)\\
    \text{s.t.}\ & z_{i+1|k} = A(p_{i|k}) z_{i|k} + B(p_{i|k}) u_{i|k},\ i = 0..N-1 && (14b)\\
    & z_{0|k} = z_k && (14c)\\
    & z_{i|k} \in \bar{\mathcal Z}_{i|k},\ i = 1..N^*
        \text{: state bounds, road eq. (6), obstacle eq. (8)} && (14d)\\
    & u_{i|k} \in \mathcal U,\ |u_{i|k} - u_{i-1|k}| \le \Delta u_{max},
        \ u_{-1|k} = u_{k-1} && (14e)\text{, Sec. IV}

Decisions (documented here once):

* The problem is built **once** per controller; everything that changes from sample to
  sample is a ``cp.Parameter``: ``z_k``, the ``N`` pairs ``A(p_{i|k})``, ``B(p_{i|k})``,
  the reference window, the road and obstacle half-spaces and ``u_{k-1}``. The problem is
  DPP (``controller.problem.is_dpp()``), so CVXPY canonicalises it on the first solve only
  and afterwards just maps new parameter values into the solver's matrices.
* The state constraints (14d) are imposed for ``i = 1..N``: ``z_{0|k}`` is the measured
  state, fixed by (14c); constraining it as well can only make the QP infeasible (a
  measurement a hair outside a bound) and never changes the solution otherwise.
* ``obstacle_constraint = "soft"`` (default) relaxes each tangent row of eq. (8) by a slack
  ``s >= 0`` with the exact penalty ``rho_1 sum(s) + rho_2 sum(s^2)``
  (``MPCParams.slack_weight_l1/l2``); ``"hard"`` is the paper as written (no slack).
  Inactive rows are ``0 X + 0 Y >= -1`` (see :mod:`.scheduling`), so the sparsity never
  changes.
* ``heading_bound = "absolute"`` bounds ``|psi|`` (Table II); ``"relative"`` bounds
  ``|psi - psi_ref|``. ``problem.position_bounds`` is the box on ``(X, Y)``; infinite
  entries are left out.
* Two formulations of the same QP (same solution, chapter 5 compares them):
  ``"lean"`` (default) writes each square as a quadratic form of a decision variable with
  the reference in a linear term, ``\|z - z^{ref}\|_Q^2 = z^\top Q z - 2 (Q z^{ref})^\top z
  + \text{const}``, and each rate limit as two plain inequalities; CVXPY then canonicalises
  it to exactly the QP one would write by hand (:mod:`.qp_by_hand`). ``"literal"`` writes
  the weighted norms of residuals, ``sum_squares(sqrt(Q) (z - z_ref))``, and
  ``abs(u_i - u_{i-1}) <= du_max`` as the paper reads; CVXPY adds a helper variable per
  squared residual and per ``abs``, which makes the QP larger and slower. (Writing
  ``quad_form(z - z_ref, Q)`` instead is DCP but not DPP on CVXPY's QP path: it would be
  canonicalised again at every solve.)
* Solvers: ``"osqp"`` (default; warm start, ``eps_abs = eps_rel = mpc.solver_tolerance``,
  solution polishing, up to 20000 iterations, one cold restart when a warm start hits the
  cap) and ``"clarabel"`` (interior point, its
  default tolerances of 1e-8).
"""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np

from .base import ControlProblem
from .scheduling import QPData, RecedingHorizonQP, SolveResult, centred

__all__ = ["LPVMPC", "SOLVERS", "FORMULATIONS", "cvxpy_status"]

#: Solvers of the readable path and the CVXPY names they map to.
SOLVERS = {"osqp": cp.OSQP, "clarabel": cp.CLARABEL}
FORMULATIONS = ("lean", "literal")

#: OSQP's iteration cap (its default, 4000, is not enough near the obstacle at 1e-6).
OSQP_MAX_ITER = 20_000

#: Clarabel's duality-gap tolerances (its defaults are 1e-8).
CLARABEL_GAP_ABS = 1e-9
CLARABEL_GAP_REL = 1e-12

_STATUS = {
    cp.OPTIMAL: "optimal",
    cp.OPTIMAL_INACCURATE: "optimal_inaccurate",
    cp.INFEASIBLE: "infeasible",
    cp.INFEASIBLE_INACCURATE: "infeasible",
}


def cvxpy_status(status: str | None) -> str:
    """Map a CVXPY status to one of :data:`mpcbook.controllers.STATUSES` (unknown: solver_error)."""
    return _STATUS.get(status, "solver_error")


class LPVMPC(RecedingHorizonQP):
    """LPVMPC (Problem 2 + Algorithm 1) through a parametrised CVXPY problem.

    Parameters
    ----------
    problem : ControlProblem
        Scenario data (reference, road widths, obstacles, Table II parameters).
    solver : {"osqp", "clarabel"}
        QP solver called through CVXPY.
    formulation : {"lean", "literal"}
        How the squares and rate limits are written (module notes); same solution.
    activation_band : float, optional
        Fixed part of the obstacle-row activation band, m (:mod:`.scheduling`).
    schedule_relaxation : float, optional
        Weight of the previous schedule in ``[0, 1)`` (:mod:`.scheduling`; 0 = Algorithm 1
        as written, default 0.5).
    reference_retry : bool, optional
        Re-solve an infeasible QP once on the reference schedule before falling back
        (:class:`.scheduling.RecedingHorizonQP`; default on, off is the paper).

    Attributes
    ----------
    problem_cp : cvxpy.Problem
        Problem 2, built once (also available as :attr:`qp`).
    z, u, s : cvxpy.Variable
        ``z`` (6 x N+1), ``u`` (2 x N) and the obstacle slack (n_obs x N, soft mode only).
    params : dict of str to cvxpy.Parameter
        Every parameter by name: ``z_k``, ``A`` (6 x 6N), ``B`` (6 x 2N), ``z_ref``
        (6 x N+1), ``u_prev``, ``road`` (4 x N) and ``obstacle`` (3 n_obs x N).
    """

    name = "lpvmpc"

    def __init__(self, problem: ControlProblem, solver: str = "osqp", formulation: str = "lean",
                 activation_band: float | None = None, schedule_relaxation: float | None = None,
                 reference_retry: bool | None = None) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {sorted(SOLVERS)}, not {solver!r}")
        if formulation not in FORMULATIONS:
            raise ValueError(f"formulation must be one of {FORMULATIONS}, not {formulation!r}")
        mpc = problem.mpc
        if mpc.obstacle_constraint not in ("soft", "hard"):
            raise ValueError(f"obstacle_constraint must be 'soft' or 'hard', not {mpc.obstacle_constraint!r}")
        if mpc.heading_bound not in ("absolute", "relative"):
            raise ValueError(f"heading_bound must be 'absolute' or 'relative', not {mpc.heading_bound!r}")
        super().__init__(problem, activation_band, schedule_relaxation, reference_retry)
        self.solver = solver
        self.formulation = formulation
        self._build()
        self._canonicalise()

    def _canonicalise(self) -> None:
        """Canonicalise Problem 2 once, now, so the first :meth:`step` costs what every other does.

        DPP canonicalisation does not depend on the parameter values; zeros are placeholders.
        ``solve`` later finds the chain in CVXPY's cache (same solver key) and only applies
        the new parameter values.
        """
        for p in self.problem_cp.parameters():
            if p.value is None:
                p.value = np.zeros(p.shape)
        self.problem_cp.get_problem_data(SOLVERS[self.solver])

    # ------------------------------------------------------------------ Problem 2
    def _build(self) -> None:
        problem, mpc = self.problem, self.problem.mpc
        N, n_obs = mpc.horizon, len(problem.obstacles)
        soft = mpc.obstacle_constraint == "soft"
        lean = self.formulation == "lean"

        # decision variables, named like the paper
        z = cp.Variable((6, N + 1), name="z")  # z_{i|k}, i = 0..N
        u = cp.Variable((2, N), name="u")  # u_{i|k}, i = 0..N-1
        s = cp.Variable((n_obs, N), name="s") if (soft and n_obs) else None  # slack of eq. (8), m

        # parameters: everything that changes per sample. Setting a cp.Parameter costs
        # CVXPY a validation pass, so related numbers share one parameter and the
        # problem reads them through named slices.
        z_k = cp.Parameter(6, name="z_k")  # measured state
        A_all = cp.Parameter((6, 6 * N), name="A")  # [A(p_0) ... A(p_{N-1})]
        B_all = cp.Parameter((6, 2 * N), name="B")  # [B(p_0) ... B(p_{N-1})]
        A = [A_all[:, 6 * i:6 * (i + 1)] for i in range(N)]
        B = [B_all[:, 2 * i:2 * (i + 1)] for i in range(N)]
        z_ref = cp.Parameter((6, N + 1), name="z_ref")
        u_prev = cp.Parameter(2, name="u_prev")  # u_{k-1}
        box = cp.Parameter(4, name="position_box")  # [X_min, X_max, Y_min, Y_max]
        road_p = cp.Parameter((4, N), name="road")  # rows a, b, c_1, c_2 of eq. (6), i = 1..N
        road_a, road_b, road_upper, road_lower = road_p[0], road_p[1], road_p[2], road_p[3]
        if n_obs:
            obs_p = cp.Parameter((3 * n_obs, N), name="obstacle")  # rows a, b, c of eq. (8) per obstacle
            obs_a = obs_p[0:n_obs]
            obs_b = obs_p[n_obs:2 * n_obs]
            obs_c = obs_p[2 * n_obs:3 * n_obs]

        # (14a) objective: Q on i = 0..N-1, P on i = N, R on the inputs
        W = np.column_stack([np.tile(np.asarray(mpc.Q, float)[:, None], (1, N)), np.asarray(mpc.P, float)])
        Rw = np.tile(np.asarray(mpc.R, float)[:, None], (1, N))
        if lean:
            # ||z - z_ref||_W^2 = z' W z - 2 (W z_ref)' z + const
            tracking = cp.sum(cp.multiply(W, cp.square(z))) - 2 * cp.sum(cp.multiply(cp.multiply(W, z_ref), z))
            effort = cp.sum(cp.multiply(Rw, cp.square(u)))
        else:
            # ||z - z_ref||_W^2 with diagonal W. (Not quad_form(z - z_ref, Q): CVXPY's QP path
            # expands it into products of parameters, which is not DPP and recompiles per solve.)
            tracking = cp.sum_squares(cp.multiply(np.sqrt(W), z - z_ref))
            effort = cp.sum_squares(cp.multiply(np.sqrt(Rw), u))
        objective = tracking + effort
        if s is not None:
            objective = objective + mpc.slack_weight_l1 * cp.sum(s) + mpc.slack_weight_l2 * cp.sum_squares(s)

        X, Y = z[0, 1:], z[1, 1:]  # positions of steps i = 1..N
        # (Each line below is one vectorised constraint: CVXPY's per-solve cost grows with
        # the number of constraint objects, not with their size.)

        # (14b) LPV prediction model, eq. (13): row i reads z_{i+1} = A(p_i) z_i + B(p_i) u_i
        dynamics = [z[:, 1:].T == cp.vstack([A[i] @ z[:, i] + B[i] @ u[:, i] for i in range(N)])]
        # (14c) initial condition
        initial = [z[:, 0] == z_k]
        # (14d) state bounds (Table II) on (vx, vy, psi, omega), i = 1..N
        motion = z[2:, 1:]
        if mpc.heading_bound == "relative":  # |psi - psi_ref| <= psi_max
            heading_row = np.array([0.0, 0.0, 1.0, 0.0])[:, None]
            motion = motion - cp.multiply(np.tile(heading_row, (1, N)), z_ref[2:, 1:])
        lo_motion = np.array([mpc.vx_min, -mpc.vy_max, -mpc.psi_max, -mpc.omega_max])[:, None]
        hi_motion = np.array([mpc.vx_max, mpc.vy_max, mpc.psi_max, mpc.omega_max])[:, None]
        state_bounds = [motion >= np.tile(lo_motion, (1, N)), motion <= np.tile(hi_motion, (1, N))]
        # (14d) position box (Table II or the road's bounding box); infinite entries left out
        for j, (expr, lower) in enumerate(((X, True), (X, False), (Y, True), (Y, False))):
            if math.isfinite(problem.position_bounds[j]):
                state_bounds.append(expr >= box[j] if lower else expr <= box[j])
        # (14d) road band, eq. (6): c_2 <= a X + b Y <= c_1
        lateral = cp.multiply(road_a, X) + cp.multiply(road_b, Y)
        road = [lateral <= road_upper, lateral >= road_lower]
        # (14d) obstacle tangent half-spaces, eq. (8): a_3 X + b_3 Y >= c_3 (- s)
        obstacle = []
        if n_obs:
            X_j, Y_j = cp.vstack([X] * n_obs), cp.vstack([Y] * n_obs)  # row j: obstacle j
            side = cp.multiply(obs_a, X_j) + cp.multiply(obs_b, Y_j)
            obstacle = [side >= obs_c - s, s >= 0] if s is not None else [side >= obs_c]
        # (14e) input bounds (Table II)
        lo, hi = mpc.input_lower[:, None], mpc.input_upper[:, None]
        inputs = [u >= np.tile(lo, (1, N)), u <= np.tile(hi, (1, N))]
        # input-rate limits (Sec. IV); the first against the input applied at k - 1
        rate = mpc.input_rate
        if lean:
            rates = [u[:, 0] - u_prev <= rate, u_prev - u[:, 0] <= rate]
            if N > 1:
                d = u[:, 1:] - u[:, :-1]
                rates += [d <= np.tile(rate[:, None], (1, N - 1)), -d <= np.tile(rate[:, None], (1, N - 1))]
        else:
            rates = [cp.abs(u[:, 0] - u_prev) <= rate]
            if N > 1:
                rates.append(cp.abs(cp.diff(u, axis=1)) <= np.tile(rate[:, None], (1, N - 1)))

        self.constraint_groups = {"dynamics (14b)": dynamics, "initial (14c)": initial,
                                  "state bounds (14d)": state_bounds, "road (14d, eq. 6)": road,
                                  "obstacle (14d, eq. 8)": obstacle, "inputs (14e)": inputs,
                                  "input rates (Sec. IV)": rates}
        constraints = [c for group in self.constraint_groups.values() for c in group]
        self.problem_cp = cp.Problem(cp.Minimize(objective), constraints)
        self.z, self.u, self.s = z, u, s
        self.A_params, self.B_params = A, B  # A(p_i), B(p_i) as named slices, i = 0..N-1
        self.params = {"z_k": z_k, "A": A_all, "B": B_all, "z_ref": z_ref, "u_prev": u_prev, "road": road_p,
                       "position_box": box}
        if n_obs:
            self.params["obstacle"] = obs_p
        self._W = W

    @property
    def qp(self) -> cp.Problem:
        """Problem 2 as a ``cvxpy.Problem`` (the same object at every step)."""
        return self.problem_cp

    # ------------------------------------------------------------------ per step
    def parameter_values(self, data: QPData) -> dict[str, np.ndarray]:
        """One sample's value of every parameter of Problem 2, by parameter name.

        Positions are relative to the measured one (:func:`.scheduling.centred`).
        """
        _, d, box = centred(data, self.problem.position_bounds)
        N = len(d.A)
        # [A(p_0) ... A(p_{N-1})] side by side: (N, 6, 6) -> (6, 6N); the same for B
        values = {"z_k": d.z0, "A": d.A.transpose(1, 0, 2).reshape(6, 6 * N),
                  "B": d.B.transpose(1, 0, 2).reshape(6, 2 * N),
                  "z_ref": d.z_ref.T, "u_prev": d.u_prev,
                  "road": np.vstack([d.road_normal.T, d.road_upper, d.road_lower]),
                  "position_box": np.where(np.isfinite(box), box, 0.0)}  # infinite entries are unused
        if "obstacle" in self.params:
            values["obstacle"] = np.vstack([d.obs_a, d.obs_b, d.obs_c])
        return values

    def set_parameters(self, data: QPData) -> None:
        """Write one sample's numbers into the parameters of Problem 2."""
        # The values are finite arrays of the right shapes by construction (QPData), so
        # CVXPY's public ``project_and_assign`` is used: it skips the validation pass that
        # ``.value = ...`` repeats on every assignment, which costs more than the OSQP solve.
        for name, value in self.parameter_values(data).items():
            self.params[name].project_and_assign(value)

    def solver_options(self) -> dict:
        """Keyword arguments of ``cvxpy.Problem.solve`` for the chosen solver."""
        if self.solver == "osqp":
            tol = self.problem.mpc.solver_tolerance
            return {"solver": cp.OSQP, "warm_start": True, "eps_abs": tol, "eps_rel": tol,
                    "max_iter": OSQP_MAX_ITER, "polishing": True}
        # the lean objective leaves out the constant z_ref' W z_ref (about 1e5 on the paper's
        # map), and Clarabel's duality gap is relative to the objective: tighten it so the
        # solution is as accurate as on the literal form
        return {"solver": cp.CLARABEL, "tol_gap_abs": CLARABEL_GAP_ABS, "tol_gap_rel": CLARABEL_GAP_REL,
                "tol_feas": 1e-9}

    def solve_qp(self, data: QPData) -> SolveResult:
        """Set the parameters and solve Problem 2 with CVXPY."""
        self.set_parameters(data)
        prob = self.problem_cp
        options = self.solver_options()
        cold = False
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the step records it as optimal_inaccurate instead
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                prob.solve(**options)
                stalled_time = 0.0
                if self.solver == "osqp" and cvxpy_status(prob.status) == "solver_error":
                    stalled_time = _solver_time(prob) or 0.0
                    # OSQP carries its step size rho and iterate from the previous sample; after a
                    # large change of the data that start can stall at the iteration cap, while a
                    # fresh setup (about a millisecond) converges: retry once cold
                    prob.solve(**{**options, "warm_start": False})
                    cold = True
        except cp.SolverError as exc:
            return SolveResult("solver_error", None, None, {"solver_status": "SolverError", "error": str(exc)})
        status = cvxpy_status(prob.status)
        info = {"solver_status": _solver_text(prob), "cvxpy_status": prob.status,
                "iterations": prob.solver_stats.num_iters, "cold_restart": cold,
                "solver_time_s": stalled_time + (_solver_time(prob) or 0.0)}
        if status not in ("optimal", "optimal_inaccurate") or self.z.value is None:
            return SolveResult(status, None, None, info)
        info["objective"] = float(prob.value) + self.objective_offset(data)
        info["max_slack"] = float(self.s.value.max()) if self.s is not None else 0.0
        return SolveResult(status, self.to_world(self.z.value.T, data), np.array(self.u.value.T), info)

    @staticmethod
    def to_world(states: np.ndarray, data: QPData) -> np.ndarray:
        """Predicted states of the centred QP back in world coordinates."""
        out = np.array(states, dtype=float)
        out[:, :2] += data.z0[:2]
        return out

    def objective_offset(self, data: QPData) -> float:
        """The constant ``sum z_ref' W z_ref`` (centred) the lean form leaves out of (14a) (0 for literal)."""
        if self.formulation != "lean":
            return 0.0
        z_ref = data.z_ref.T.copy()
        z_ref[:2] -= data.z0[:2, None]
        return float(np.vdot(self._W, z_ref * z_ref))


def _solver_time(prob: cp.Problem) -> float | None:
    """The solver's own time for the last solve, s (CVXPY's ``solver_stats.solve_time``)."""
    t = prob.solver_stats.solve_time
    return None if t is None else float(t)


def _solver_text(prob: cp.Problem) -> str:
    """The solver's own status text (OSQP: ``info.status``; Clarabel: ``status``)."""
    stats = prob.solver_stats.extra_stats
    info = getattr(stats, "info", None)
    if info is not None and hasattr(info, "status"):
        return str(info.status)
    if hasattr(stats, "status"):
        return str(stats.status)
    return str(prob.status)
