r"""LPVMPC beyond the paper: other prediction models, iterated scheduling, a scheduling trust region.

The same QP skeleton as :mod:`.lpvmpc` (Problem 2, eq. 14a-e), with three options read
from ``MPCParams`` (the scenario's ``[controller]`` table; the defaults are the paper):

.. math::

    \min\ & (14a) \;+\; \rho_{tr} \textstyle\sum t  &&\\
    \text{s.t.}\ & z_{i+1|k} = A_i z_{i|k} + B_i u_{i|k} + c_i,\ i = 0..N-1
        && (14b')\\
    & (14c),\ (14d),\ (14e) \text{ unchanged} &&\\
    & |z_{i|k} - \bar z_{i|k}|_j \le r_j + t,\ j \in \{v_x, v_y, \psi\},\ i = 1..N-1,\quad
      |\delta_{i|k} - \bar\delta_{i|k}| \le r_\delta + t,\ i = 0..N-1 && \text{(trust region)}

* ``embedding`` (``"paper"`` | ``"sinc"`` | ``"secant"`` | ``"ltv"``): which model gives
  ``(A_i, B_i, c_i)`` from the scheduled trajectory ``(z_bar_{i|k}, u_bar_{i|k})``
  (:mod:`mpcbook.lpv_variants`). ``"paper"`` is eq. (13) with ``c_i = 0``; the affine term
  ``c_i`` is a ``cp.Parameter``, so the problem stays DPP and the sparsity never changes.
  No model has an ``X`` or ``Y`` column, so the centred QP of :func:`.scheduling.centred`
  (positions relative to the car) uses the same ``c_i``.
  The secant's anchor headings are the reference headings ``psi_ref_{i|k}``.
* ``scheduling_iterations`` (``>= 1``; 1 = Algorithm 1): within one sample, solve, take a
  new schedule from the solution (``schedule_source = "plan"``) or from a rollout of its
  inputs through the nonlinear prediction model (``"rollout"``: Euler, eq. 11b, or the
  accurate plant integrator for ``"zoh"``), rebuild ``(A_i, B_i, c_i)`` and solve again,
  until the largest change of the schedule (``vx``, ``vy`` in m/s; ``psi``, ``delta``,
  ``omega`` in rad or rad/s) is below ``scheduling_tolerance`` or the cap is reached.
  ``ControlStep.info`` reports ``scheduling_iterations``, ``scheduling_converged``, the
  last ``scheduling_change`` and all of them (``scheduling_history``).
* ``trust_region`` (rad, ``> 0`` turns it on) with ``trust_region_speed`` (m/s): the
  *scheduling trust region* of Nezami et al. (2024, arXiv 2405.02030): the new plan may
  move its scheduling variables only this far from the schedule its matrices were built
  on, so that the model error stays small; ``trust_region_mode = "soft"`` relaxes the box
  with a slack ``t >= 0`` penalised by ``trust_region_weight`` (per unit of violation),
  ``"hard"`` does not (and may make the QP infeasible: the step then falls back).
* ``path_margin`` (bool): each active tangent row is moved out by how far the continuous path
  can leave the predicted chord within a sample (:meth:`VariantMixin._with_path_margin`). An
  accurate prediction rides the constraint at the samples; between them the plant's curved
  path can cut the disc by millimetres (measured on ``bend-obstacle``: 8 mm), which this closes.

Relation to SQP on Problem 1 (Karachalios and Abbas 2024, arXiv 2403.19195)
--------------------------------------------------------------------------
Write Problem 1 with the Euler model (11b) as ``min J(w)`` s.t. ``F(w) = 0`` plus the
linear constraints, ``w = (z, u)``. Its objective is already quadratic. One SQP iteration
with the Gauss-Newton Hessian (the objective's own; the curvature of the dynamics is
dropped) and a full step solves exactly the QP above with ``embedding = "ltv"``: the
dynamics replaced by their first-order expansion at the current iterate
``z_{i+1} = F_i(w_bar) + dF_i (w - w_bar)``, which is ``A_i z + B_i u + c_i`` with the
Jacobians of :func:`mpcbook.lpv_variants.jacobians`. Iterated scheduling with ``"ltv"`` is
therefore the SQP-GN method, and a trust region on the step ``w - w_bar`` is the classical
SQP globalisation; a converged iteration is a KKT point of Problem 1 with the tangent
half-space of eq. (8) in place of the circle of eq. (7). With an *exact embedding* the QP
uses ``A(p(w_bar))`` instead of the Jacobian: ``F(w) = A(p(w)) w`` differs from its
linearisation by ``(dA/dp . dp) w``. The iteration still converges, when it does, to a
point that satisfies the nonlinear dynamics (exactness at the schedule), but this fixed
point is in general not a KKT point of Problem 1: the gradient information of the
scheduling dependence is missing (Karachalios and Abbas make this precise and build the
SQP subproblem from the embedding by adding that term). The chapter measures both.

The schedule of the first QP of a sample is Algorithm 1's (:mod:`.scheduling`: the shifted
previous plan, with its schedule relaxation on ``(vx, vy, delta, psi)``); the yaw rate of
the schedule, needed only by ``"ltv"``, is the shifted plan's.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import cvxpy as cp
import numpy as np

from ..lpv_variants import EMBEDDINGS, prediction_models
from ..model import dynamics, euler_step, plant_step
from .base import ControlProblem
from .lpvmpc import LPVMPC
from .scheduling import SOLVED, QPData, SolveResult

__all__ = ["LPVMPCVariant", "make_fast_variant", "VariantMixin", "SCHEDULE_SOURCES", "TRUST_REGION_MODES",
           "uses_variants", "rollout", "solve_problem1_with_rows"]

SCHEDULE_SOURCES = ("plan", "rollout")
TRUST_REGION_MODES = ("soft", "hard")
#: Columns of the state trust region (vx, vy, psi) and of the schedule-change measure.
_TR_STATES = (2, 3, 4)
_CHANGE_STATES = (2, 3, 4, 5)


def uses_variants(mpc) -> bool:
    """Whether an ``MPCParams`` asks for anything beyond the paper's LPVMPC."""
    return (getattr(mpc, "embedding", "paper") != "paper" or getattr(mpc, "scheduling_iterations", 1) > 1
            or getattr(mpc, "trust_region", 0.0) > 0.0 or getattr(mpc, "path_margin", False))


def rollout(z0: np.ndarray, inputs: np.ndarray, problem: ControlProblem) -> np.ndarray:
    """States of the nonlinear prediction model under ``inputs`` from ``z0``, shape (N + 1, 6).

    Euler (eq. 11b) for ``discretization = "euler"``, the accurate plant integrator for ``"zoh"``;
    the speed is kept ``>= vx_min`` (NOTES.md item 12).
    """
    mpc = problem.mpc
    out = [np.asarray(z0, dtype=float)]
    for u in np.asarray(inputs, dtype=float):
        z = out[-1].copy()
        z[2] = max(z[2], mpc.vx_min)
        if mpc.discretization == "euler":
            nxt = np.asarray(euler_step(z, u, mpc.ts, problem.vehicle), dtype=float)
        else:
            nxt = plant_step(z, u, mpc.ts, problem.vehicle)
        out.append(nxt)
    return np.array(out)


def _validate(mpc) -> None:
    if mpc.embedding not in EMBEDDINGS:
        choices = ", ".join(map(repr, EMBEDDINGS))
        raise ValueError(f"embedding: must be one of {choices}, got {mpc.embedding!r}")
    if not (isinstance(mpc.scheduling_iterations, int) and mpc.scheduling_iterations >= 1):
        raise ValueError(f"scheduling_iterations: must be an integer >= 1, got {mpc.scheduling_iterations!r}")
    if not (math.isfinite(mpc.scheduling_tolerance) and mpc.scheduling_tolerance > 0):
        raise ValueError(f"scheduling_tolerance: must be > 0, got {mpc.scheduling_tolerance}")
    if mpc.schedule_source not in SCHEDULE_SOURCES:
        raise ValueError(f"schedule_source: must be one of {SCHEDULE_SOURCES}, got {mpc.schedule_source!r}")
    if not (math.isfinite(mpc.trust_region) and mpc.trust_region >= 0):
        raise ValueError(f"trust_region: must be a number >= 0 rad, got {mpc.trust_region}")
    if not (math.isfinite(mpc.trust_region_speed) and mpc.trust_region_speed > 0):
        raise ValueError(f"trust_region_speed: must be > 0 m/s, got {mpc.trust_region_speed}")
    if mpc.trust_region_mode not in TRUST_REGION_MODES:
        raise ValueError(f"trust_region_mode: must be one of {TRUST_REGION_MODES}, "
                         f"got {mpc.trust_region_mode!r}")
    if not (math.isfinite(mpc.trust_region_weight) and mpc.trust_region_weight > 0):
        raise ValueError(f"trust_region_weight: must be > 0, got {mpc.trust_region_weight}")


class VariantMixin:
    """The options of this module on top of an LPVMPC class that builds Problem 2 in CVXPY.

    The host class must provide ``_build`` (creating ``self.z``, ``self.u``, ``self.A_params``,
    ``self.B_params``, ``self.constraint_groups``, ``self.problem_cp``), ``set_parameters`` and
    ``solve_qp`` as :class:`~mpcbook.controllers.lpvmpc.LPVMPC` does.
    """

    problem: ControlProblem

    # ------------------------------------------------------------- Problem 2 with (14b') and the trust region
    def _build(self) -> None:
        mpc = self.problem.mpc
        _validate(mpc)
        super()._build()
        N = mpc.horizon
        z, u = self.z, self.u
        # (14b') affine prediction model: z_{i+1} = A_i z_i + B_i u_i + c_i
        c_all = cp.Parameter((6, N), name="c", value=np.zeros((6, N)))  # [c_0 ... c_{N-1}]
        self.c_params = [c_all[:, i] for i in range(N)]
        self.constraint_groups["dynamics (14b)"] = [
            z[:, i + 1] == self.A_params[i] @ z[:, i] + self.B_params[i] @ u[:, i] + self.c_params[i]
            for i in range(N)]
        objective = self.problem_cp.objective.expr
        self.trust_slack = None
        if mpc.trust_region > 0.0:
            # scheduling trust region (Nezami et al. 2024) around the schedule of this QP
            z_bar = cp.Parameter((len(_TR_STATES), N), name="z_bar")  # vx, vy, psi of the schedule
            delta_bar = cp.Parameter(N, name="delta_bar")
            radius = np.array([mpc.trust_region_speed, mpc.trust_region_speed, mpc.trust_region])[:, None]
            moved = z[2:5, 1:N] - z_bar[:, 1:N]  # i = 1..N-1 (z_0 is the measurement)
            steer = u[0, :] - delta_bar
            r_z = np.tile(radius, (1, N - 1))
            if mpc.trust_region_mode == "soft":
                t = cp.Variable((len(_TR_STATES) + 1, N), name="t", nonneg=True)
                self.trust_slack = t
                rows = [moved <= r_z + t[:3, 1:N], -moved <= r_z + t[:3, 1:N],
                        steer <= mpc.trust_region + t[3], -steer <= mpc.trust_region + t[3]]
                objective = objective + mpc.trust_region_weight * cp.sum(t)
            else:
                rows = [moved <= r_z, -moved <= r_z, steer <= mpc.trust_region, -steer <= mpc.trust_region]
            if N == 1:
                rows = rows[2:]
            self.constraint_groups["scheduling trust region"] = rows
            self.params.update({"z_bar": z_bar, "delta_bar": delta_bar})
        self.params["c"] = c_all
        constraints = [c for group in self.constraint_groups.values() for c in group]
        self.problem_cp = cp.Problem(cp.Minimize(objective), constraints)
        self._schedule_states = None
        self._schedule_inputs = None
        # Algorithm 1's data() need not build eq. (13)'s matrices: solve_qp builds this model's own
        if hasattr(self.algorithm, "prediction_matrices"):
            self.algorithm.prediction_matrices = self._placeholder_matrices

    def _placeholder_matrices(self, schedule: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Zeros of the right shape; :meth:`solve_qp` replaces them with :meth:`_models` before any solve."""
        N = schedule.shape[0]
        return np.zeros((N, 6, 6)), np.zeros((N, 6, 2))

    def parameter_values(self, data: QPData) -> dict[str, np.ndarray]:
        """Problem 2's parameter values plus the affine terms ``c_i`` and the trust region's centre.

        Both the readable path (``set_parameters``) and the fast path (:mod:`.lpvmpc_fast`, which
        maps these values through CVXPY's canonical tensors) read this, so both solve the same QP.
        """
        values = super().parameter_values(data)
        values.update(self._variant_values(data))
        return values

    def set_parameters(self, data: QPData) -> None:
        """Problem 2's parameters (the host's) and this module's (affine terms, trust region)."""
        super().set_parameters(data)
        for name, value in self._variant_values(data).items():  # finite, right shapes by construction
            self.params[name].project_and_assign(value)

    def _variant_values(self, data: QPData) -> dict[str, np.ndarray]:
        N = self.problem.mpc.horizon
        values = {}
        c = getattr(data, "c", None)
        values["c"] = np.zeros((6, N)) if c is None else np.asarray(c, dtype=float).T
        if "z_bar" in self.params:
            states, inputs = self._schedule_states, self._schedule_inputs
            if states is None:  # before the first solve: the measurement, held
                states, inputs = np.tile(data.z0, (N + 1, 1)), np.tile(data.u_prev, (N, 1))
            values["z_bar"] = states[:N, list(_TR_STATES)].T
            values["delta_bar"] = inputs[:, 0]
        return values

    def trust_region_violation(self, states: np.ndarray, inputs: np.ndarray) -> float:
        """How far a plan leaves the trust region around the schedule it was built on (m/s or rad)."""
        mpc, N = self.problem.mpc, self.problem.mpc.horizon
        if mpc.trust_region <= 0.0 or self._schedule_states is None:
            return 0.0
        radius = np.array([mpc.trust_region_speed, mpc.trust_region_speed, mpc.trust_region])
        moved = np.abs(states[1:N, list(_TR_STATES)] - self._schedule_states[1:N, list(_TR_STATES)]) - radius
        steer = np.abs(inputs[:, 0] - self._schedule_inputs[:, 0]) - mpc.trust_region
        return float(max(0.0, moved.max(initial=0.0), steer.max(initial=0.0)))

    # ------------------------------------------------------------------ schedule
    def _first_schedule(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        """Algorithm 1's schedule as a trajectory ``(z_bar (N+1, 6), u_bar (N, 2))``."""
        N = self.problem.mpc.horizon
        alg = self.algorithm
        if alg.plan_states is None:
            states = np.tile(data.z0, (N + 1, 1))
            inputs = np.tile(data.u_prev, (N, 1))
        else:
            states, inputs = alg.plan_states.copy(), alg.plan_inputs.copy()
        p = data.schedule  # (vx, vy, delta, psi), relaxed (Algorithm 1)
        states[:N, 2], states[:N, 3], states[:N, 4] = p[:, 0], p[:, 1], p[:, 3]
        inputs[:, 0] = data.schedule[:, 2]
        return states, inputs

    def _models(self, data: QPData, states: np.ndarray, inputs: np.ndarray) -> QPData:
        mpc = self.problem.mpc
        m = prediction_models(mpc.embedding, states, inputs, mpc.ts, anchors=data.z_ref[:mpc.horizon, 4],
                              params=self.problem.vehicle, method=mpc.discretization, vx_min=mpc.vx_min)
        schedule = np.column_stack([np.maximum(states[:mpc.horizon, 2], mpc.vx_min), states[:mpc.horizon, 3],
                                    inputs[:, 0], states[:mpc.horizon, 4]])
        out = dataclasses.replace(data, A=m.A, B=m.B, schedule=schedule)
        out.c = m.c
        return out

    def _with_path_margin(self, data: QPData, states: np.ndarray, inputs: np.ndarray) -> QPData:
        """Active tangent rows moved out by the in-sample deviation of the path (``path_margin``).

        Within sample ``i`` the prediction moves along a chord (Euler: the tangent at ``z_i``);
        the continuous path under the held input leaves it by at most ``ts^2/2 |acc_i|``
        (``ts^2/8 |acc_i|`` for the zero-order hold, whose chord joins two points of the path),
        ``acc_i`` the planar acceleration of eq. (3) at the schedule: longitudinal ``a``, lateral
        ``vy_dot + omega vx``. The row at step ``i`` takes the larger of its two intervals.

        The position of step 1 is fixed by the measurement (``X_1, Y_1`` do not depend on ``u_0``
        in eq. 13), so its rows are tightened only as far as that position allows: a margin there
        can only make a hard QP infeasible, never move the car (measured on ``paper-obstacle``:
        one infeasible step without this cap). ``data`` must carry this schedule's model.
        """
        mpc, N = self.problem.mpc, self.problem.mpc.horizon
        if not data.obs_active.any():
            return data
        Z = np.array(states[:N])
        Z[:, 2] = np.maximum(Z[:, 2], mpc.vx_min)
        f = dynamics(Z.T, inputs.T, self.problem.vehicle)  # (6, N), eq. (3) row by row
        lateral = f[3] + Z[:, 5] * Z[:, 2]
        factor = 0.5 if mpc.discretization == "euler" else 0.125
        dev = factor * mpc.ts**2 * np.hypot(inputs[:, 1], lateral)  # interval i -> i+1, i = 0..N-1
        per_step = np.maximum(dev, np.append(dev[1:], 0.0))  # step i = 1..N: intervals i-1 and i
        norm = np.hypot(data.obs_a, data.obs_b)
        shift = norm * per_step[None, :]
        z1 = data.A[0] @ data.z0 + data.B[0] @ inputs[0] + getattr(data, "c", np.zeros((N, 6)))[0]
        slack_1 = data.obs_a[:, 0] * z1[0] + data.obs_b[:, 0] * z1[1] - data.obs_c[:, 0]
        shift[:, 0] = np.clip(slack_1, 0.0, shift[:, 0])
        out = dataclasses.replace(data, obs_c=np.where(data.obs_active, data.obs_c + shift, data.obs_c))
        out.c = getattr(data, "c", None)
        return out

    @staticmethod
    def _change(states_a, inputs_a, states_b, inputs_b, N: int) -> float:
        """Largest change of the scheduling variables between two trajectories (m/s, rad, rad/s)."""
        ds = np.abs(states_a[:N, list(_CHANGE_STATES)] - states_b[:N, list(_CHANGE_STATES)])
        return float(max(ds.max(), np.abs(inputs_a[:, 0] - inputs_b[:, 0]).max()))

    # ------------------------------------------------------------------ iterated scheduling
    def solve_qp(self, data: QPData) -> SolveResult:
        """Problem 2 with this module's model, re-scheduled and re-solved up to the iteration cap."""
        mpc = self.problem.mpc
        N = mpc.horizon
        states, inputs = self._first_schedule(data)
        best: SolveResult | None = None
        change, converged, iterations, total_qp_iterations = math.inf, False, 0, 0
        solver_time = 0.0  # the solver's own time, summed over the scheduling iterations
        history: list[float] = []
        for it in range(1, mpc.scheduling_iterations + 1):
            step_data = self._models(data, states, inputs)
            if mpc.path_margin:
                step_data = self._with_path_margin(step_data, states, inputs)
            self._schedule_states, self._schedule_inputs = states, inputs
            try:
                result = super().solve_qp(step_data)
            except Exception as exc:  # noqa: BLE001 - a later iteration failing keeps the last good plan
                if best is None:
                    raise  # the first QP: the caller's fallback handles it (RecedingHorizonQP.step)
                result = SolveResult("solver_error", None, None, {"error": str(exc)})
            iterations = it
            total_qp_iterations += int(result.info.get("iterations") or 0)
            solver_time += float(result.info.get("solver_time_s") or 0.0)
            if result.status not in SOLVED or result.states is None:
                if best is None:
                    best = result
                else:
                    best.info["scheduling_failed_iteration"] = it
                break
            best = result
            self.last_data = step_data
            self.algorithm.used_schedule = step_data.schedule
            if mpc.schedule_source == "rollout":
                new_states = rollout(data.z0, result.inputs, self.problem)
            else:
                new_states = np.array(result.states)
            new_inputs = np.array(result.inputs)
            change = self._change(new_states, new_inputs, states, inputs, N)
            history.append(change)
            states, inputs = new_states, new_inputs
            if change <= mpc.scheduling_tolerance:
                converged = True
                break
        info = dict(best.info)
        info.update(scheduling_iterations=iterations, scheduling_converged=converged,
                    scheduling_change=float(change), scheduling_history=history,
                    qp_iterations_total=total_qp_iterations, solver_time_s=solver_time,
                    embedding=mpc.embedding)
        if mpc.trust_region > 0.0 and best.status in SOLVED and best.states is not None:
            info["trust_region_violation"] = self.trust_region_violation(best.states, best.inputs)
        return SolveResult(best.status, best.states, best.inputs, info)


def solve_problem1_with_rows(problem: ControlProblem, data: QPData, guess: tuple[np.ndarray, np.ndarray],
                             tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, float]:
    """The NLP that iterated scheduling with ``"ltv"`` is SQP on, solved by IPOPT (for verification).

    Problem 1 (eq. 11a-e) with the Euler model (11b), and Problem 2's linear constraints of one
    sample taken from ``data``: state box, road rows of eq. (6), the *active tangent rows* of
    eq. (8) (hard) instead of the circle, input box and rates.

    Parameters
    ----------
    problem : ControlProblem
    data : QPData
        One sample's numbers (``z0``, ``z_ref``, ``u_prev``, road and obstacle rows).
    guess : (states (N+1, 6), inputs (N, 2))
        IPOPT's initial point.
    tol : float
        IPOPT's tolerance.

    Returns
    -------
    states : numpy.ndarray, shape (N + 1, 6)
    inputs : numpy.ndarray, shape (N, 2)
    objective : float
        Eq. (11a) at the solution.
    """
    import casadi as ca

    mpc, N = problem.mpc, problem.mpc.horizon
    opti = ca.Opti()
    Z, U = opti.variable(6, N + 1), opti.variable(2, N)
    W = np.column_stack([np.tile(np.asarray(mpc.Q)[:, None], (1, N)), np.asarray(mpc.P)])
    cost = sum(ca.sumsqr(np.sqrt(W[:, i]) * (Z[:, i] - data.z_ref[i])) for i in range(N + 1))
    cost += sum(ca.sumsqr(np.sqrt(mpc.R) * U[:, i]) for i in range(N))  # eq. (11a)
    opti.minimize(cost)
    opti.subject_to(Z[:, 0] == data.z0)  # (11c)
    X_min, X_max, Y_min, Y_max = problem.position_bounds
    for i in range(N):
        f_i = dynamics(Z[:, i], U[:, i], problem.vehicle)
        opti.subject_to(Z[:, i + 1] == Z[:, i] + mpc.ts * f_i)  # (11b)
        X, Y = Z[0, i + 1], Z[1, i + 1]
        lateral = data.road_normal[i, 0] * X + data.road_normal[i, 1] * Y  # eq. (6)
        opti.subject_to(opti.bounded(data.road_lower[i], lateral, data.road_upper[i]))
        for j in np.flatnonzero(data.obs_active[:, i]):  # eq. (8), active rows only (others read 0 >= -1)
            opti.subject_to(data.obs_a[j, i] * X + data.obs_b[j, i] * Y >= data.obs_c[j, i])
        heading = Z[4, i + 1] - (data.z_ref[i + 1, 4] if mpc.heading_bound == "relative" else 0.0)
        opti.subject_to(opti.bounded(mpc.vx_min, Z[2, i + 1], mpc.vx_max))  # (11d)
        opti.subject_to(opti.bounded(-mpc.vy_max, Z[3, i + 1], mpc.vy_max))
        opti.subject_to(opti.bounded(-mpc.psi_max, heading, mpc.psi_max))
        opti.subject_to(opti.bounded(-mpc.omega_max, Z[5, i + 1], mpc.omega_max))
        for expr, lo, hi in ((X, X_min, X_max), (Y, Y_min, Y_max)):
            if math.isfinite(lo):
                opti.subject_to(expr >= lo)
            if math.isfinite(hi):
                opti.subject_to(expr <= hi)
        opti.subject_to(opti.bounded(mpc.input_lower, U[:, i], mpc.input_upper))  # (11e)
        previous = data.u_prev if i == 0 else U[:, i - 1]
        opti.subject_to(opti.bounded(-mpc.input_rate, U[:, i] - previous, mpc.input_rate))  # Sec. IV
    opti.set_initial(Z, np.asarray(guess[0]).T)
    opti.set_initial(U, np.asarray(guess[1]).T)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": tol, "sb": "yes"})
    sol = opti.solve()
    return np.array(sol.value(Z)).T, np.array(sol.value(U)).T, float(sol.value(cost))


class LPVMPCVariant(VariantMixin, LPVMPC):
    """The readable CVXPY LPVMPC (:class:`~mpcbook.controllers.lpvmpc.LPVMPC`) with this module's options.

    Parameters are those of :class:`~mpcbook.controllers.lpvmpc.LPVMPC`; the options come from
    ``problem.mpc`` (``embedding``, ``scheduling_iterations``, ``scheduling_tolerance``,
    ``schedule_source``, ``trust_region``, ``trust_region_speed``, ``trust_region_mode``,
    ``trust_region_weight``).
    """


@functools.lru_cache(maxsize=1)
def _fast_class():
    from .lpvmpc_fast import LPVMPCFast

    class LPVMPCFastVariant(VariantMixin, LPVMPCFast):
        """The fast path (:class:`~mpcbook.controllers.lpvmpc_fast.LPVMPCFast`) with this module's options.

        The fast path reads CVXPY's canonical map of the problem this mixin builds, so the
        affine terms and the trust region carry over without a line of matrix code.
        """

    return LPVMPCFastVariant


def make_fast_variant(problem: ControlProblem, **kwargs):
    """An LPVMPC on the fast path with the options of ``problem.mpc`` (paper defaults included)."""
    return _fast_class()(problem, **kwargs)


def __getattr__(name: str):
    if name == "LPVMPCFastVariant":  # imported lazily: the fast path is optional for this module
        return _fast_class()
    raise AttributeError(name)
