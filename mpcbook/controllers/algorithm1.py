r"""Algorithm 1: the schedule and the constraint rows of Problem 2 at each sample.

Problem 2 (eq. 14a-e) has the same structure at every sample; only numbers change. This
module computes those numbers, a :class:`~.qp.StageQP`, from the measured state, the
reference window and the previous plan, and keeps the previous plan between samples
(:class:`Algorithm1`). What to do with a QP that fails (retry, backup, fallback) is the
receding-horizon policy's (:mod:`.receding`); how the QP is solved is a backend's
(:mod:`.backends`).

Scheduling (Algorithm 1; docs/paper-notes.md, schedule-contains-input and one-over-vx)
-----------------------------------------------------------------------------------
* ``k = 0``: ``p_{i|0} = (vx_0, vy_0, delta_0, psi_0)`` for every ``i = 0..N-1``, with
  ``delta_0`` the input applied before the start (``u_prev[0]``); or, with
  ``initial_schedule = "reference"``, the reference schedule below.
* ``k > 0``: ``p_{i|k} = p_{i+1|k-1}``, taken from the previous solution's states
  ``z_{i+1|k-1}`` *and* inputs ``u_{i+1|k-1}`` (``delta`` is an input); the last entry
  uses ``z_{N|k-1}`` with the last input ``u_{N-1|k-1}`` repeated.
* The scheduled speed is clipped to ``vx >= vx_min`` so ``1 / vx`` of eq. (12) is never
  taken at zero. When a step failed, the schedule continues from the fallback plan.
* **Schedule relaxation** (``w = schedule_relaxation``, default 0.5; ``w = 0`` is Algorithm 1
  exactly as written): ``p_{i|k} = w p_{i+1|k-1}^{used} + (1 - w) p_{i+1|k-1}^{plan}``, the
  shifted new schedule averaged with the shifted schedule the previous QP used. Why: the
  paper's embedding schedules the heading, so a plan's change of heading reaches the
  predicted *position* only one sample later, through the next schedule. On the paper's
  obstacle scenario this one-sample feedback oscillates with period two (the steering
  alternates and reaches the 34 degree limit, the plans need up to 0.5 m of slack);
  ``w = 0.5`` damps the mode and changes nothing on a steady trajectory, where the old and
  new schedules agree. Re-weighting ``Q``, ``R`` or the slack penalty does not remove the
  oscillation (chapter 5 shows the measurements).
* The **reference schedule** (``p_{0|k}`` from the measurement and ``u_{k-1}``,
  ``p_{i|k} = (vx_ref, vy_ref, delta_{k-1}, psi_ref)`` of step ``i`` for ``i >= 1``) is what the
  policy retries an infeasible QP on (``reference_retry``).

The embeddings of :mod:`mpcbook.prediction` other than the paper's need a scheduled
*trajectory* ``(z_bar, u_bar)``, not only ``p``: it is the shifted plan (or the measurement,
held, at ``k = 0``) with ``(vx, vy, psi)`` and ``delta`` replaced by the schedule above.

Obstacle rows (eq. 8)
---------------------
For every obstacle ``j`` and predicted step ``i = 1..N`` Problem 2 carries one row
``a_{j,i} X_i + b_{j,i} Y_i >= c_{j,i}`` (minus a slack in soft mode). A row is *active* when

1. the reference point of step ``i`` lies inside the enlarged disc (radius plus
   ``safety_margin``), the paper's rule; or
2. the *scheduled* position of step ``i`` (the previous plan, shifted) lies within
   ``radius + margin + band_i`` of the centre, with ``band_i = activation_band + vx_i ts``:
   a fixed band (default 1 m) plus one sample of travel at the scheduled speed, the longest
   chord to a neighbouring sample, so that no two consecutive samples can straddle the disc
   without a row on them. This covers a car that lags or leads its reference (the paper's
   rule alone then misses the obstacle).

An active row takes the tangent half-space of :func:`mpcbook.constraints.tangent_halfspaces`
at the reference point of step ``i`` on the obstacle's free side
(:func:`mpcbook.constraints.free_side`, decided once per obstacle), moved out by the chord
margin (``sampling_margin``: :func:`chord_margin` at the scheduled step length) and, with
``path_margin``, by the in-sample deviation of the path (:meth:`Algorithm1.stage_qp`).
**A blocked road** (both gaps of :func:`mpcbook.constraints.side_gaps` negative: the disc leaves
no room on either side) has no side tangent that the road band allows, and an exact penalty
on one would make the soft QP swerve at the steering limit for nothing. Its rows are the
*rear* tangent instead, ``t . (X_i - X_obs, Y_i - Y_obs) <= -r`` with ``t`` the road direction
at the obstacle: stay behind the disc. They are switched on for every step as soon as either
rule fires for any step, so the QP brakes in a straight line. An inactive row is
``0 X + 0 Y >= -1`` (always true), so the structure of the QP never changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..constraints import free_side, side_gaps, tangent_halfspaces
from ..lpv import discrete_matrices
from ..model import dynamics, euler_step, plant_step
from ..prediction import prediction_models
from .base import ControlProblem, admissible_input, fallback_input
from .qp import TRUST_STATES, QPLayout, StageQP

__all__ = ["Algorithm1", "Schedule", "Rows", "initial_schedule", "shifted_plan", "schedule_from_plan",
           "reference_schedule", "chord_margin", "rollout", "schedule_change"]

#: State columns whose change measures the convergence of iterated scheduling: vx, vy, psi, omega.
_CHANGE_STATES = (2, 3, 4, 5)


def initial_schedule(z0: np.ndarray, u_prev: np.ndarray, horizon: int, vx_min: float) -> np.ndarray:
    """Algorithm 1, line 1: ``p_{i|0} = (vx_0, vy_0, delta_0, psi_0)`` for all ``i``.

    Returns
    -------
    numpy.ndarray, shape (horizon, 4)
        The frozen schedule, speed clipped to ``>= vx_min`` (m/s).
    """
    p = np.array([max(float(z0[2]), vx_min), float(z0[3]), float(u_prev[0]), float(z0[4])])
    return np.tile(p, (horizon, 1))


def shifted_plan(states: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift a plan by one sample (Algorithm 1, line 8): drop the first entry, repeat the last.

    Parameters
    ----------
    states : numpy.ndarray, shape (N + 1, 6)
    inputs : numpy.ndarray, shape (N, 2)

    Returns
    -------
    states, inputs : numpy.ndarray, shapes (N + 1, 6) and (N, 2)
        ``z_{i+1|k}`` and ``u_{i+1|k}`` with the last row repeated.
    """
    return (np.concatenate((states[1:], states[-1:])), np.concatenate((inputs[1:], inputs[-1:])))


def schedule_from_plan(states: np.ndarray, inputs: np.ndarray, vx_min: float) -> np.ndarray:
    """``p_{i|k} = (vx_{i|k}, vy_{i|k}, delta_{i|k}, psi_{i|k})``, ``i = 0..N-1`` (Algorithm 1, line 4).

    Parameters
    ----------
    states : numpy.ndarray, shape (N + 1, 6)
        A (shifted) plan's states.
    inputs : numpy.ndarray, shape (N, 2)
        Its inputs; ``delta`` is part of the schedule.
    vx_min : float
        Lower clip of the scheduled speed, m/s.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
    """
    N = inputs.shape[0]
    p = np.empty((N, 4))
    p[:, :2] = states[:N, 2:4]  # vx, vy
    p[:, 2] = inputs[:, 0]  # delta
    p[:, 3] = states[:N, 4]  # psi
    np.maximum(p[:, 0], vx_min, out=p[:, 0])
    return p


def reference_schedule(z: np.ndarray, u_prev: np.ndarray, z_ref: np.ndarray, vx_min: float) -> np.ndarray:
    """``p_{0|k}`` from the measurement and ``u_{k-1}``; ``(vx_ref, vy_ref, delta_{k-1}, psi_ref)`` after.

    Parameters
    ----------
    z : numpy.ndarray, shape (6,)
        Measured state.
    u_prev : numpy.ndarray, shape (2,)
    z_ref : numpy.ndarray, shape (N + 1, 6)
        Reference window.
    vx_min : float
        Lower clip of the scheduled speed, m/s.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
    """
    N = len(z_ref) - 1
    p = np.empty((N, 4))
    p[:, 0], p[:, 1], p[:, 2], p[:, 3] = z_ref[:N, 2], z_ref[:N, 3], u_prev[0], z_ref[:N, 4]
    p[0] = [z[2], z[3], u_prev[0], z[4]]
    np.maximum(p[:, 0], vx_min, out=p[:, 0])
    return p


def chord_margin(radius: float, step_length: float | np.ndarray) -> float | np.ndarray:
    """Radius increase that keeps a chord of length ``step_length`` between two samples out of the disc.

    Two samples at distance ``>= r'`` from the centre, ``L`` apart, span a chord whose points
    are at distance ``>= sqrt(r'^2 - L^2 / 4)``; with ``r' = sqrt(r^2 + L^2 / 4)`` the chord
    cannot enter the disc of radius ``r``. Returns ``r' - r`` (m), element-wise.
    """
    return np.sqrt(radius**2 + 0.25 * np.asarray(step_length, dtype=float) ** 2) - radius


def rollout(z0: np.ndarray, inputs: np.ndarray, problem: ControlProblem) -> np.ndarray:
    """States of the nonlinear prediction model under ``inputs`` from ``z0``, shape (N + 1, 6).

    Euler (eq. 11b) for ``discretization = "euler"``, the accurate plant integrator for
    ``"zoh"``; the speed is kept ``>= vx_min``.
    """
    mpc = problem.mpc
    out = [np.asarray(z0, dtype=float)]
    for u in np.asarray(inputs, dtype=float):
        z = out[-1].copy()
        z[2] = max(z[2], mpc.vx_min)
        if mpc.discretization == "euler":
            out.append(np.asarray(euler_step(z, u, mpc.ts, problem.vehicle), dtype=float))
        else:
            out.append(plant_step(z, u, mpc.ts, problem.vehicle))
    return np.array(out)


def schedule_change(states_a: np.ndarray, inputs_a: np.ndarray, states_b: np.ndarray, inputs_b: np.ndarray) -> float:
    """Largest change of the scheduling variables between two trajectories (m/s, rad, rad/s)."""
    N = len(inputs_a)
    ds = np.abs(states_a[:N, list(_CHANGE_STATES)] - states_b[:N, list(_CHANGE_STATES)])
    return float(max(ds.max(), np.abs(inputs_a[:, 0] - inputs_b[:, 0]).max()))


@dataclass
class Schedule:
    """A scheduled trajectory of one sample.

    Attributes
    ----------
    p : numpy.ndarray, shape (N, 4)
        ``p_{i|k} = (vx, vy, delta, psi)`` (speed clipped to ``vx_min``).
    states : numpy.ndarray, shape (N + 1, 6)
        ``z_bar_{i|k}``: the shifted plan (the measurement, held, without one) with
        ``(vx, vy, psi)`` of ``p``.
    inputs : numpy.ndarray, shape (N, 2)
        ``u_bar_{i|k}`` with ``delta`` of ``p``.
    """

    p: np.ndarray
    states: np.ndarray
    inputs: np.ndarray


@dataclass
class Rows:
    """The constraint rows of one sample in world coordinates (eq. 6 and eq. 8), ``i = 1..N``."""

    road_normal: np.ndarray
    road_upper: np.ndarray
    road_lower: np.ndarray
    obs_a: np.ndarray
    obs_b: np.ndarray
    obs_c: np.ndarray
    obs_active: np.ndarray


class Algorithm1:
    """The receding-horizon bookkeeping of Algorithm 1 for one closed loop.

    Parameters
    ----------
    problem : ControlProblem
        Scenario data; the options come from ``problem.mpc`` (``schedule_relaxation``,
        ``activation_band``, ``initial_schedule``, ``embedding``, ``discretization``,
        ``sampling_margin``, ``path_margin``, ``safety_margin``).

    Attributes
    ----------
    layout : QPLayout
        The fixed part of Problem 2.
    plan_states, plan_inputs : numpy.ndarray or None
        The previous plan, shifted (``None`` before the first step).
    used_schedule : numpy.ndarray or None, shape (N, 4)
        The schedule of the last solved QP (the relaxation's ``p^used``).
    """

    def __init__(self, problem: ControlProblem) -> None:
        self.problem = problem
        mpc = problem.mpc
        self.layout = QPLayout.from_problem(problem)
        self.margin = float(mpc.safety_margin)
        self.sides = tuple(free_side(ob, problem.reference, problem.width_right, problem.width_left, self.margin)
                           for ob in problem.obstacles)
        #: per obstacle: None, or the road direction (unit vector) at a blocking obstacle
        self.blocked: tuple[np.ndarray | None, ...] = tuple(
            _road_direction(ob, problem.reference)
            if max(side_gaps(ob, problem.reference, problem.width_right, problem.width_left, self.margin)) < 0.0
            else None for ob in problem.obstacles)
        self.reset()

    @property
    def horizon(self) -> int:
        return self.problem.mpc.horizon

    def reset(self) -> None:
        """Forget the previous plan (the next step is treated as ``k = 0``)."""
        self.plan_states: np.ndarray | None = None
        self.plan_inputs: np.ndarray | None = None
        self.used_schedule: np.ndarray | None = None
        self.failures_in_a_row = 0

    # ------------------------------------------------------------------ schedule
    def schedule(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> Schedule:
        """Algorithm 1's schedule of sample ``k`` (lines 1 and 4, with the relaxation)."""
        mpc = self.problem.mpc
        if self.plan_states is None and mpc.initial_schedule == "reference":
            p = reference_schedule(z, u_prev, self.problem.window(k), mpc.vx_min)
        elif self.plan_states is None:
            p = initial_schedule(z, u_prev, self.horizon, mpc.vx_min)
        else:
            p = schedule_from_plan(self.plan_states, self.plan_inputs, mpc.vx_min)
            w = mpc.schedule_relaxation
            if w > 0.0 and self.used_schedule is not None:
                previous = np.concatenate((self.used_schedule[1:], self.used_schedule[-1:]))
                p = w * previous + (1.0 - w) * p
        self.used_schedule = p
        return self.trajectory(p, z, u_prev)

    def reference_schedule(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> Schedule:
        """The reference schedule of sample ``k`` (module notes), for the policy's retry."""
        return self.trajectory(reference_schedule(z, u_prev, self.problem.window(k), self.problem.mpc.vx_min),
                               z, u_prev)

    def trajectory(self, p: np.ndarray, z: np.ndarray, u_prev: np.ndarray) -> Schedule:
        """The scheduled trajectory of ``p``: the shifted plan (or ``z``, held) with ``p``'s entries."""
        N = self.horizon
        if self.plan_states is None:
            states, inputs = np.tile(z, (N + 1, 1)), np.tile(u_prev, (N, 1))
        else:
            states, inputs = self.plan_states.copy(), self.plan_inputs.copy()
        states[:N, 2], states[:N, 3], states[:N, 4] = p[:, 0], p[:, 1], p[:, 3]
        inputs[:, 0] = p[:, 2]
        return Schedule(p=p, states=states, inputs=inputs)

    def rescheduled(self, states: np.ndarray, inputs: np.ndarray) -> Schedule:
        """The schedule of iterated scheduling: taken from a plan (its speed clipped to ``vx_min``)."""
        return Schedule(p=schedule_from_plan(states, inputs, self.problem.mpc.vx_min), states=states, inputs=inputs)

    # ------------------------------------------------------------------ constraint rows
    def rows(self, k: int, schedule: Schedule) -> Rows:
        """Road rows of eq. (6) and obstacle rows of eq. (8) of sample ``k`` (module notes)."""
        problem, mpc, N = self.problem, self.problem.mpc, self.horizon
        z_ref = problem.window(k)
        # road band of eq. (6) for i = 1..N: c_2 <= n_i . (X_i, Y_i) <= c_1
        sin_r, cos_r = np.sin(z_ref[1:, 4]), np.cos(z_ref[1:, 4])
        normal = np.stack((-sin_r, cos_r), axis=1)  # left normal (a, b)
        nr = cos_r * z_ref[1:, 1] - sin_r * z_ref[1:, 0]
        n_obs = len(problem.obstacles)
        a, b = np.zeros((n_obs, N)), np.zeros((n_obs, N))
        c, active = np.full((n_obs, N), -1.0), np.zeros((n_obs, N), dtype=bool)
        rows = Rows(normal, nr + problem.width_left, nr - problem.width_right, a, b, c, active)
        if not n_obs:
            return rows
        plan_xy = None if self.plan_states is None else self.plan_states[:, :2]
        # scheduled speed of step i (schedule row i-1 -> step i) and one sample of travel
        step_length = np.append(schedule.p[1:, 0], schedule.p[-1, 0]) * mpc.ts
        X_ref, Y_ref, psi_ref = z_ref[1:, 0], z_ref[1:, 1], z_ref[1:, 4]
        for j, (ob, side) in enumerate(zip(problem.obstacles, self.sides, strict=True)):
            disc = ob.radius + self.margin  # the disc as the scenario gives it
            margin = self.margin + (chord_margin(disc, step_length) if mpc.sampling_margin else 0.0)
            on = np.hypot(X_ref - ob.x, Y_ref - ob.y) < disc  # rule 1 (the paper)
            if plan_xy is not None:  # rule 2: the scheduled position is within the band
                band = mpc.activation_band + step_length
                on |= np.hypot(plan_xy[1:, 0] - ob.x, plan_xy[1:, 1] - ob.y) <= ob.radius + margin + band
            if not on.any():
                continue
            direction = self.blocked[j]
            if direction is not None:  # blocked road: the rear tangent on every step
                a[j], b[j] = -direction
                c[j] = -float(direction @ ob.center) + ob.radius + margin
                active[j] = True
                continue
            a_j, b_j, c_j = tangent_halfspaces(ob, X_ref, Y_ref, psi_ref, side, margin)
            a[j], b[j], c[j] = np.where(on, a_j, 0.0), np.where(on, b_j, 0.0), np.where(on, c_j, -1.0)
            active[j] = on
        return rows

    # ------------------------------------------------------------------ Problem 2
    def data(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> StageQP:
        """Algorithm 1's QP of sample ``k``: :meth:`schedule`, :meth:`rows` and :meth:`stage_qp` in one call."""
        schedule = self.schedule(k, z, u_prev)
        return self.stage_qp(k, z, u_prev, schedule, self.rows(k, schedule))

    def stage_qp(self, k: int, z: np.ndarray, u_prev: np.ndarray, schedule: Schedule, rows: Rows) -> StageQP:
        """Every number of Problem 2 at sample ``k`` for one schedule, centred on the measured position.

        The prediction model is ``problem.mpc.embedding`` at the scheduled trajectory
        (:func:`mpcbook.prediction.prediction_models`; the secant's anchors are the reference
        headings). With ``path_margin``, each active obstacle row is moved out by how far the
        continuous path under the held input can leave the predicted chord within a sample,
        ``ts^2/2 |acc_i|`` (Euler, whose chord is the tangent at ``z_i``) or ``ts^2/8 |acc_i|``
        (zero-order hold, whose chord joins two points of the path), ``acc_i`` the planar
        acceleration of eq. (3) at the schedule (longitudinal ``a``, lateral
        ``vy_dot + omega vx``); the row of step ``i`` takes the larger of its two intervals. The
        position of step 1 is fixed by the measurement (eq. 13 has ``X_1, Y_1`` independent of
        ``u_0``), so its rows are moved only as far as that position allows: a margin there can
        only make a hard QP infeasible, never move the car.
        """
        problem, mpc, N = self.problem, self.problem.mpc, self.horizon
        z_ref = problem.window(k)
        model = prediction_models(mpc.embedding, schedule.states, schedule.inputs, mpc.ts,
                                  anchors=z_ref[:N, 4], params=problem.vehicle, method=mpc.discretization,
                                  vx_min=mpc.vx_min)
        obs_c = rows.obs_c
        if mpc.path_margin and rows.obs_active.any():
            Z = np.array(schedule.states[:N])
            Z[:, 2] = np.maximum(Z[:, 2], mpc.vx_min)
            f = dynamics(Z.T, schedule.inputs.T, problem.vehicle)  # (6, N), eq. (3) row by row
            lateral = f[3] + Z[:, 5] * Z[:, 2]
            factor = 0.5 if mpc.discretization == "euler" else 0.125
            dev = factor * mpc.ts**2 * np.hypot(schedule.inputs[:, 1], lateral)  # interval i -> i+1
            per_step = np.maximum(dev, np.append(dev[1:], 0.0))  # step i = 1..N: intervals i-1 and i
            shift = np.hypot(rows.obs_a, rows.obs_b) * per_step[None, :]
            z1 = model.A[0] @ z + model.B[0] @ schedule.inputs[0] + model.c[0]
            slack_1 = rows.obs_a[:, 0] * z1[0] + rows.obs_b[:, 0] * z1[1] - rows.obs_c[:, 0]
            shift[:, 0] = np.clip(slack_1, 0.0, shift[:, 0])
            obs_c = np.where(rows.obs_active, rows.obs_c + shift, rows.obs_c)
        # centre on the measured position (module notes of .qp); inactive rows stay 0 >= -1
        o = np.array(z[:2], dtype=float)
        z0 = np.array(z, dtype=float)
        z0[:2] = 0.0
        ref = np.array(z_ref)
        ref[:, :2] -= o
        obs_c = np.where(rows.obs_active, obs_c - (rows.obs_a * o[0] + rows.obs_b * o[1]), obs_c)
        road_shift = rows.road_normal @ o
        box = np.asarray(problem.position_bounds, dtype=float) - np.array([o[0], o[0], o[1], o[1]])
        return StageQP(origin=o, z0=z0, A=model.A, B=model.B, c=model.c, z_ref=ref, u_prev=np.array(u_prev, float),
                       box=box, road_normal=rows.road_normal, road_upper=rows.road_upper - road_shift,
                       road_lower=rows.road_lower - road_shift, obs_a=rows.obs_a, obs_b=rows.obs_b, obs_c=obs_c,
                       obs_active=rows.obs_active, schedule=schedule.p,
                       trust_states=schedule.states[:, list(TRUST_STATES)].copy(),
                       trust_inputs=schedule.inputs[:, 0].copy())

    def trust_region_violation(self, qp: StageQP, states: np.ndarray, inputs: np.ndarray) -> float:
        """How far a plan leaves the trust region around the schedule it was built on (m/s or rad)."""
        layout, N = self.layout, self.horizon
        if not layout.has_trust_region:
            return 0.0
        moved = np.abs(states[1:N, list(TRUST_STATES)] - qp.trust_states[1:N]) - layout.trust_radius
        steer = np.abs(inputs[:, 0] - qp.trust_inputs) - layout.trust_region
        return float(max(0.0, moved.max(initial=0.0), steer.max(initial=0.0)))

    # ------------------------------------------------------------------ between samples
    def accept(self, states: np.ndarray, inputs: np.ndarray) -> None:
        """Store a plan ``z_{i|k}``, ``u_{i|k}`` and shift it for the next sample (Algorithm 1, line 8)."""
        self.failures_in_a_row = 0
        self.plan_states, self.plan_inputs = shifted_plan(np.asarray(states, float), np.asarray(inputs, float))

    def fallback(self, z: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The input and plan used when the QP gives no usable solution.

        The input is the shifted previous plan's first input made admissible, or, when there is
        no plan or ``N`` samples in a row have failed (the previous plan is used up), keep the
        steering and brake within the rate limit. The plan stored for the next schedule is the
        paper's prediction model rolled out *from the measured state* under the remaining planned
        inputs, self-scheduled (for ``"euler"`` the forward Euler step of eq. 11b), so the
        schedule and the obstacle activation follow the real car rather than a stale plan.

        Returns
        -------
        u : numpy.ndarray, shape (2,)
        states : numpy.ndarray, shape (N + 1, 6)
        inputs : numpy.ndarray, shape (N, 2)
        """
        N, mpc = self.horizon, self.problem.mpc
        z = np.asarray(z, dtype=float)
        self.failures_in_a_row += 1
        if self.plan_inputs is None or self.failures_in_a_row > N or not np.all(np.isfinite(self.plan_inputs[0])):
            u = fallback_input(u_prev, mpc)
            inputs = np.tile(u, (N, 1))
        else:
            u = admissible_input(self.plan_inputs[0], u_prev, mpc)
            inputs = self.plan_inputs.copy()
            inputs[0] = u
        states = np.empty((N + 1, 6))
        states[0] = z
        for i in range(N):
            p = schedule_from_plan(states[i:i + 2], inputs[i:i + 1], mpc.vx_min)
            A, B = discrete_matrices(p[0], mpc.ts, self.problem.vehicle, method=mpc.discretization)
            states[i + 1] = A @ states[i] + B @ inputs[i]
        failures = self.failures_in_a_row
        self.accept(states, inputs)
        self.failures_in_a_row = failures
        return u, states, inputs


def _road_direction(obstacle, reference: np.ndarray) -> np.ndarray:
    """Unit road direction at the reference point nearest to the obstacle's centre."""
    i = int(np.argmin(np.hypot(reference[:, 0] - obstacle.x, reference[:, 1] - obstacle.y)))
    return np.array([math.cos(reference[i, 4]), math.sin(reference[i, 4])])
