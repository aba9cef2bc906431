r"""Problem 2 as one parametrised CVXPY problem: the readable backend (OSQP or Clarabel).

The problem of :mod:`mpcbook.controllers.qp`, written line by line:

.. math::

    \min\ & \sum_i \|z_i - z^{ref}_i\|_{W_i}^2 + \|u_i\|_R^2 + \rho_1 \textstyle\sum s + \rho_2 \sum s^2
        \;(+\ \rho_{tr}\textstyle\sum t) && (14a)\\
    \text{s.t. } & z_{i+1} = A_i z_i + B_i u_i + c_i,\quad z_0 = z_k && (14b, c)\\
    & \text{state box, position box, road (eq. 6), obstacle tangents (eq. 8)},\ i = 1..N && (14d)\\
    & \text{input box and rates} && (14e)

Decisions (documented here once):

* The problem is built **once** per controller; everything that changes from sample to sample is
  a ``cp.Parameter``: ``z_k``, the ``N`` triples ``A_i, B_i, c_i``, the reference window, the road
  and obstacle half-spaces, ``u_{k-1}`` and the trust region's centre. The problem is DPP
  (``backend.problem.is_dpp()``), so CVXPY canonicalises it once (in the constructor, so the first
  step costs what every other does) and afterwards only maps new parameter values into the
  solver's matrices.
* Related numbers share one parameter (setting a ``cp.Parameter`` costs CVXPY a validation pass)
  and the problem reads them through named slices; each line below is one vectorised
  constraint, because CVXPY's per-solve cost grows with the number of constraint objects.
* Two formulations of the same QP (same solution; chapter 5 compares them): ``"lean"``
  (default) writes each square as a quadratic form of a decision variable with the reference in
  a linear term, ``\|z - z^{ref}\|_W^2 = z^\top W z - 2 (W z^{ref})^\top z + \text{const}``, and each
  rate limit as two plain inequalities; CVXPY then canonicalises it to exactly the QP one would
  write by hand (:mod:`.osqp_sparse`). ``"literal"`` writes the weighted norms of residuals and
  ``abs(u_i - u_{i-1}) <= du_max`` as the paper reads; CVXPY adds a helper variable per squared
  residual and per ``abs``. (``quad_form(z - z_ref, Q)`` is DCP but not DPP on CVXPY's QP path:
  it would be canonicalised again at every solve.)
* Solvers: ``"osqp"`` (warm start, ``eps_abs = eps_rel = mpc.solver_tolerance``, polishing, up to
  20000 iterations, one cold restart when a warm start stalls or ends unpolished) and ``"clarabel"`` (interior point,
  duality gap 1e-10 absolute and 1e-13 relative, :data:`CLARABEL_OPTIONS`: the lean objective leaves
  out the constant ``z_ref' W z_ref`` and Clarabel's gap is relative to the objective).
"""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np

from ..qp import QPLayout, QPSolution, StageQP, slip_speeds

__all__ = ["CvxpyBackend", "SOLVERS", "FORMULATIONS", "cvxpy_status", "OSQP_MAX_ITER"]

#: Solvers of the readable backend and the CVXPY names they map to.
SOLVERS = {"osqp": cp.OSQP, "clarabel": cp.CLARABEL}
FORMULATIONS = ("lean", "literal")
#: OSQP's iteration cap (its default, 4000, is not enough near the obstacle at 1e-6), on every path.
OSQP_MAX_ITER = 20_000
#: Clarabel's duality-gap and feasibility tolerances (its defaults are 1e-8). With a relative gap of
#: 1e-12 one QP of paper-obstacle (k = 262) ended 1.2e-6 from the solution OSQP and DAQP agree on
#: to 1e-8; at 1e-13 every QP is within 4e-8, at the same median of 13 iterations.
CLARABEL_OPTIONS = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-13, "tol_feas": 1e-10}

_STATUS = {cp.OPTIMAL: "optimal", cp.OPTIMAL_INACCURATE: "optimal_inaccurate", cp.INFEASIBLE: "infeasible",
           cp.INFEASIBLE_INACCURATE: "infeasible"}


def cvxpy_status(status: str | None) -> str:
    """Map a CVXPY status to one of :data:`mpcbook.controllers.STATUSES` (unknown: solver_error)."""
    return _STATUS.get(status, "solver_error")


class CvxpyBackend:
    """Problem 2 as a parametrised, DPP CVXPY problem, solved by OSQP or Clarabel.

    Parameters
    ----------
    layout : QPLayout
        Sizes, weights, bounds and the optional groups of Problem 2.
    solver : {"osqp", "clarabel"}
    formulation : {"lean", "literal"}
        How the squares and rate limits are written (module notes); same solution.
    tolerance : float
        OSQP's ``eps_abs = eps_rel`` (``mpc.solver_tolerance``).

    Attributes
    ----------
    problem : cvxpy.Problem
        Problem 2, built once.
    z, u, s, t : cvxpy.Variable
        ``z`` (6 x N+1), ``u`` (2 x N), the obstacle slack (n_obs x N, soft mode only) and the
        trust-region slack (soft trust region only).
    params : dict of str to cvxpy.Parameter
        Every parameter by name: ``z_k``, ``A`` (6 x 6N), ``B`` (6 x 2N), ``c`` (6 x N), ``z_ref``
        (6 x N+1), ``u_prev``, ``position_box``, ``road`` (4 x N), ``obstacle`` (3 n_obs x N) and,
        with a trust region, ``z_bar`` (3 x N) and ``delta_bar`` (N).
    constraint_groups : dict of str to list
        The constraints by line of Problem 2.
    """

    def __init__(self, layout: QPLayout, solver: str = "osqp", formulation: str = "lean",
                 tolerance: float = 1e-6) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver: must be one of {', '.join(map(repr, SOLVERS))}, got {solver!r}")
        if formulation not in FORMULATIONS:
            raise ValueError(f"formulation: must be one of {', '.join(map(repr, FORMULATIONS))}, got {formulation!r}")
        self.layout, self.solver, self.formulation, self.tolerance = layout, solver, formulation, tolerance
        self.name = f"cvxpy-{solver}"
        self._build()
        self._warm = False  # whether OSQP has a previous solve to start from (CVXPY keeps its solver)
        self._equalities = None  # the last solve's z_k and c, the data of the equality rows (14b, 14c)
        for p in self.problem.parameters():  # DPP canonicalisation does not depend on the values
            p.value = np.zeros(p.shape)
        self.problem.get_problem_data(SOLVERS[solver])

    # ------------------------------------------------------------------ Problem 2
    def _build(self) -> None:
        L = self.layout
        N, n_obs = L.horizon, L.n_obs
        lean = self.formulation == "lean"

        # decision variables, named like the paper
        z = cp.Variable((6, N + 1), name="z")  # z_{i|k}, i = 0..N
        u = cp.Variable((2, N), name="u")  # u_{i|k}, i = 0..N-1
        s = cp.Variable((n_obs, N), name="s") if L.soft else None  # slack of eq. (8), m

        # parameters: everything that changes per sample
        z_k = cp.Parameter(6, name="z_k")  # measured state
        A_all = cp.Parameter((6, 6 * N), name="A")  # [A_0 ... A_{N-1}]
        B_all = cp.Parameter((6, 2 * N), name="B")  # [B_0 ... B_{N-1}]
        c_all = cp.Parameter((6, N), name="c")  # [c_0 ... c_{N-1}]
        A = [A_all[:, 6 * i:6 * (i + 1)] for i in range(N)]
        B = [B_all[:, 2 * i:2 * (i + 1)] for i in range(N)]
        z_ref = cp.Parameter((6, N + 1), name="z_ref")
        u_prev = cp.Parameter(2, name="u_prev")  # u_{k-1}
        box = cp.Parameter(4, name="position_box")  # [X_min, X_max, Y_min, Y_max]
        road_p = cp.Parameter((4, N), name="road")  # rows a, b, c_1, c_2 of eq. (6), i = 1..N
        road_a, road_b, road_upper, road_lower = road_p[0], road_p[1], road_p[2], road_p[3]
        params = {"z_k": z_k, "A": A_all, "B": B_all, "c": c_all, "z_ref": z_ref, "u_prev": u_prev,
                  "position_box": box, "road": road_p}

        # (14a) objective: Q on i = 0..N-1, P on i = N, R on the inputs
        W, Rw = L.W.T, L.Rw.T
        if lean:  # ||z - z_ref||_W^2 = z' W z - 2 (W z_ref)' z + const
            tracking = cp.sum(cp.multiply(W, cp.square(z))) - 2 * cp.sum(cp.multiply(cp.multiply(W, z_ref), z))
            effort = cp.sum(cp.multiply(Rw, cp.square(u)))
        else:
            tracking = cp.sum_squares(cp.multiply(np.sqrt(W), z - z_ref))
            effort = cp.sum_squares(cp.multiply(np.sqrt(Rw), u))
        objective = tracking + effort
        if s is not None:
            objective = objective + L.slack_l1 * cp.sum(s) + L.slack_l2 * cp.sum_squares(s)

        X, Y = z[0, 1:], z[1, 1:]  # positions of steps i = 1..N
        # (14b) prediction model: row i reads z_{i+1} = A_i z_i + B_i u_i + c_i
        dynamics = [z[:, 1:].T == cp.vstack([A[i] @ z[:, i] + B[i] @ u[:, i] for i in range(N)]) + c_all.T]
        # (14c) initial condition
        initial = [z[:, 0] == z_k]
        # (14d) state bounds (Table II) on (vx, vy, psi, omega), i = 1..N
        motion = z[2:, 1:]
        if L.heading_relative:  # |psi - psi_ref| <= psi_max
            heading_row = np.array([0.0, 0.0, 1.0, 0.0])[:, None]
            motion = motion - cp.multiply(np.tile(heading_row, (1, N)), z_ref[2:, 1:])
        state_bounds = [motion >= np.tile(L.motion_lower[:, None], (1, N)),
                        motion <= np.tile(L.motion_upper[:, None], (1, N))]
        # (14d) position box (Table II or the road's bounding box); infinite entries left out
        for j, (expr, lower) in enumerate(((X, True), (X, False), (Y, True), (Y, False))):
            if L.box_finite[j]:
                state_bounds.append(expr >= box[j] if lower else expr <= box[j])
        # (14d) road band, eq. (6): c_2 <= a X + b Y <= c_1
        lateral = cp.multiply(road_a, X) + cp.multiply(road_b, Y)
        road = [lateral <= road_upper, lateral >= road_lower]
        # (14d) obstacle tangent half-spaces, eq. (8): a X + b Y >= c (- s)
        obstacle = []
        if n_obs:
            obs_p = cp.Parameter((3 * n_obs, N), name="obstacle")  # rows a, b, c of eq. (8) per obstacle
            params["obstacle"] = obs_p
            X_j, Y_j = cp.vstack([X] * n_obs), cp.vstack([Y] * n_obs)  # row j: obstacle j
            side = cp.multiply(obs_p[0:n_obs], X_j) + cp.multiply(obs_p[n_obs:2 * n_obs], Y_j)
            obs_c = obs_p[2 * n_obs:3 * n_obs]
            obstacle = [side >= obs_c - s, s >= 0] if s is not None else [side >= obs_c]
        # (14e) input bounds (Table II)
        inputs = [u >= np.tile(L.input_lower[:, None], (1, N)), u <= np.tile(L.input_upper[:, None], (1, N))]
        # input-rate limits (Sec. IV); the first against the input applied at k - 1
        rate = L.input_rate
        if lean:
            rates = [u[:, 0] - u_prev <= rate, u_prev - u[:, 0] <= rate]
            if N > 1:
                d = u[:, 1:] - u[:, :-1]
                rates += [d <= np.tile(rate[:, None], (1, N - 1)), -d <= np.tile(rate[:, None], (1, N - 1))]
        else:
            rates = [cp.abs(u[:, 0] - u_prev) <= rate]
            if N > 1:
                rates.append(cp.abs(cp.diff(u, axis=1)) <= np.tile(rate[:, None], (1, N - 1)))
        groups = {"dynamics (14b)": dynamics, "initial (14c)": initial, "state bounds (14d)": state_bounds,
                  "road (14d, eq. 6)": road, "obstacle (14d, eq. 8)": obstacle, "inputs (14e)": inputs,
                  "input rates (Sec. IV)": rates}
        t = None
        if L.has_trust_region:
            # scheduling trust region (Nezami et al. 2024) around the schedule of this QP
            z_bar = cp.Parameter((3, N), name="z_bar")  # (vx, vy, psi) of the schedule
            delta_bar = cp.Parameter(N, name="delta_bar")
            params.update(z_bar=z_bar, delta_bar=delta_bar)
            steer = u[0, :] - delta_bar
            r_z = np.tile(L.trust_radius[:, None], (1, N - 1))
            moved = z[2:5, 1:N] - z_bar[:, 1:N]  # i = 1..N-1 (z_0 is the measurement)
            if L.trust_soft:
                t = cp.Variable(4 * N - 3, name="t", nonneg=True)  # 3 (N - 1) state rows, N steering rows
                t_u = t[3 * (N - 1):]
                rows = [steer <= L.trust_region + t_u, -steer <= L.trust_region + t_u]
                if N > 1:
                    t_z = cp.reshape(t[:3 * (N - 1)], (3, N - 1), order="F")
                    rows += [moved <= r_z + t_z, -moved <= r_z + t_z]
                objective = objective + L.trust_weight * cp.sum(t)
            else:
                rows = [steer <= L.trust_region, -steer <= L.trust_region]
                if N > 1:
                    rows += [moved <= r_z, -moved <= r_z]
            groups["scheduling trust region"] = rows
        if L.has_slip_limit:
            # slip-angle bound (qp.py): front at stages 0..N-1, rear at states 1..N, 1 / (scheduled speed) a parameter
            inv_v = cp.Parameter(N + 1, name="inv_v_bar", nonneg=True)
            params["inv_v_bar"] = inv_v
            front = u[0, :] - cp.multiply(inv_v[:N], z[3, :N] + L.l_f * z[5, :N])
            rear = cp.multiply(inv_v[1:], L.l_r * z[5, 1:] - z[3, 1:])
            groups["slip bound"] = [front <= L.slip_limit, -front <= L.slip_limit,
                                    rear <= L.slip_limit, -rear <= L.slip_limit]
        self.constraint_groups = groups
        self.problem = cp.Problem(cp.Minimize(objective), [c for group in groups.values() for c in group])
        self.z, self.u, self.s, self.t, self.params = z, u, s, t, params

    # ------------------------------------------------------------------ per step
    def parameter_values(self, qp: StageQP) -> dict[str, np.ndarray]:
        """One sample's value of every parameter of Problem 2, by parameter name."""
        N = self.layout.horizon
        # [A_0 ... A_{N-1}] side by side: (N, 6, 6) -> (6, 6N); the same for B
        values = {"z_k": qp.z0, "A": qp.A.transpose(1, 0, 2).reshape(6, 6 * N),
                  "B": qp.B.transpose(1, 0, 2).reshape(6, 2 * N), "c": qp.c.T, "z_ref": qp.z_ref.T,
                  "u_prev": qp.u_prev, "road": np.vstack([qp.road_normal.T, qp.road_upper, qp.road_lower]),
                  "position_box": np.where(np.isfinite(qp.box), qp.box, 0.0)}  # infinite entries are unused
        if "obstacle" in self.params:
            values["obstacle"] = np.vstack([qp.obs_a, qp.obs_b, qp.obs_c])
        if "z_bar" in self.params:
            values["z_bar"] = qp.trust_states[:N].T
            values["delta_bar"] = qp.trust_inputs
        if "inv_v_bar" in self.params:
            values["inv_v_bar"] = 1.0 / slip_speeds(qp.trust_states, self.layout.slip_floor)
        return values

    def set_parameters(self, qp: StageQP) -> None:
        """Write one sample's numbers into the parameters of Problem 2.

        The values are finite arrays of the right shapes by construction, so CVXPY's public
        ``project_and_assign`` is used: it skips the validation pass that ``.value = ...`` repeats
        on every assignment, which costs more than the OSQP solve.
        """
        for name, value in self.parameter_values(qp).items():
            self.params[name].project_and_assign(value)

    def solver_options(self) -> dict:
        """Keyword arguments of ``cvxpy.Problem.solve`` for the chosen solver."""
        if self.solver == "osqp":
            return {"solver": cp.OSQP, "warm_start": True, "eps_abs": self.tolerance, "eps_rel": self.tolerance,
                    "max_iter": OSQP_MAX_ITER, "polishing": True}
        return {"solver": cp.CLARABEL, **CLARABEL_OPTIONS}

    def solve(self, qp: StageQP) -> QPSolution:
        """Set the parameters and solve Problem 2 with CVXPY (never raises for a solver failure)."""
        self.set_parameters(qp)
        prob, options = self.problem, self.solver_options()
        # On a warm solve CVXPY hands OSQP only the bound vectors that changed. At the last solve's z_k and
        # c (a re-solve within one sample) the lower bounds, which hold only the equality rows' data, have
        # not changed, so OSQP gets new upper bounds alone. It checks them against its stored lower bounds,
        # rescaled at the last matrix update, and may refuse them for a rounding difference on an equality
        # row; it then keeps the previous bounds and cost vector, and the refusal does not reach CVXPY
        # (measured: at horizon 24 on paper-obstacle, a plan of the previous QP returned as optimal, 1.4 off
        # the condensed backend's). Such a re-solve is set up afresh, which costs no more here (2.3 s
        # against 2.8 s of OSQP over paper-obstacle at three scheduling iterations).
        equalities = np.concatenate([qp.z0, np.ravel(qp.c)])
        resolve = self._warm and np.array_equal(equalities, self._equalities)
        warm = self._warm and not resolve
        self._equalities = equalities
        if self.solver == "osqp" and resolve:
            options["warm_start"] = False
        cold, stalled_time = False, 0.0
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": recorded as optimal_inaccurate instead
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                prob.solve(**options)
                self._warm = True
                if self.solver == "osqp" and warm and (cvxpy_status(prob.status) == "solver_error"
                                                       or not _polished(prob)):
                    # OSQP carries its step size and iterate from the previous sample; after a large
                    # change of the data that start can stall at the iteration cap, or stop unpolished
                    # (measured: 1.5 cm off in the inputs on bend-obstacle), while a fresh setup
                    # converges and polishes: retry once cold
                    stalled_time = _solver_time(prob)
                    prob.solve(**{**options, "warm_start": False})
                    cold = True
        except cp.SolverError as exc:
            return QPSolution("solver_error", None, None, {"solver_status": "SolverError", "error": str(exc),
                                                           "solver_time_s": stalled_time})
        status = cvxpy_status(prob.status)
        info = {"solver_status": _solver_text(prob), "cvxpy_status": prob.status,
                "iterations": prob.solver_stats.num_iters, "cold_restart": cold,
                "solver_time_s": stalled_time + _solver_time(prob)}
        if status not in ("optimal", "optimal_inaccurate") or self.z.value is None:
            return QPSolution(status, None, None, info)
        constant = qp.objective_constant(self.layout) if self.formulation == "lean" else 0.0
        info["objective"] = float(prob.value) + constant
        info["max_slack"] = float(self.s.value.max()) if self.s is not None else 0.0
        return QPSolution(status, np.array(self.z.value.T), np.array(self.u.value.T), info)


def _solver_time(prob: cp.Problem) -> float:
    """The solver's own time for the last solve, s (CVXPY's ``solver_stats.solve_time``; 0 if unknown)."""
    t = prob.solver_stats.solve_time if prob.solver_stats is not None else None
    return 0.0 if t is None or not math.isfinite(t) else float(t)


def _polished(prob: cp.Problem) -> bool:
    """Whether OSQP's solution polishing failed (``status_polish == -1``); other statuses count as polished."""
    info = getattr(prob.solver_stats.extra_stats, "info", None)
    return getattr(info, "status_polish", 1) != -1


def _solver_text(prob: cp.Problem) -> str:
    """The solver's own status text: OSQP's ``info.status``; CVXPY's status for Clarabel, whose
    solver statistics CVXPY does not pass on (``extra_stats`` is ``None``)."""
    info = getattr(prob.solver_stats.extra_stats, "info", None)
    return str(info.status) if info is not None and hasattr(info, "status") else str(prob.status)
