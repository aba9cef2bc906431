r"""Algorithm 1: the schedule and the constraint rows of Problem 2 at each sample.

Problem 2 (eq. 14a-e) has the same structure at every sample; only numbers change. This
module computes those numbers, a :class:`~.qp.StageQP`, from the measured state, the
reference window and the previous plan, and keeps the previous plan between samples
(:class:`Algorithm1`). What to do with a QP that fails (retry, backup, fallback) is the
receding-horizon policy's (:mod:`.receding`); how the QP is solved is a backend's
(:mod:`.backends`).

The numbers of a sample are written once, in :meth:`Algorithm1.numbers`, as operations on
vectors over the predicted steps (:mod:`mpcbook.arrays`): evaluated on NumPy arrays they are the
readable reference; evaluated on CasADi symbols they become one compiled function per controller
(:mod:`.kernel`), which is what a step runs (the tests check that both agree to rounding).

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

**A moving obstacle** (constant velocity ``v_o``) is taken where it will be: the rows of step
``i`` use its centre at ``t_k + i ts``; the free side, the blocked-road test and the road
direction of the rear tangent are taken where the car meets it
(:func:`mpcbook.constraints.meeting_point`); the chord margin and the activation band use one
sample of travel *relative* to it, ``|v_x (cos psi, sin psi) - v_o| ts`` at the schedule, the
chord of the relative path ``p - c`` (the centre moves linearly within a sample, so the path's
deviation from that chord is the car's own). For a static obstacle all of this is the rule above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..arrays import NUMPY, namespace
from ..constraints import free_side, meeting_point, side_gaps, tangent_rows
from ..lpv import assemble, discrete_matrices, discretize
from ..model import euler_step, plant_step, rhs
from ..prediction import model_entries
from .base import ControlProblem, admissible_input, fallback_input
from .qp import TRUST_STATES, QPLayout, StageQP

__all__ = ["Algorithm1", "Numbers", "initial_schedule", "shifted_plan", "schedule_from_plan",
           "reference_schedule", "chord_margin", "rollout", "schedule_change"]

#: Numbers per obstacle in :meth:`Algorithm1.scene`.
_OBSTACLE = 9


def _schedule(states: Any, inputs: Any, vx_min: float) -> tuple[Any, Any, Any, Any]:
    """``(vx, vy, delta, psi)`` of steps ``0..N-1`` of a plan, the speed clipped to ``vx_min``."""
    N = inputs.shape[0]
    xp = namespace(states)
    return xp.maximum(states[:N, 2], vx_min), states[:N, 3], inputs[:, 0], states[:N, 4]


def _reference(z: Any, u_prev: Any, z_ref: Any, vx_min: float) -> tuple[Any, Any, Any, Any]:
    """The reference schedule: ``p_{0|k}`` from the measurement and ``u_{k-1}``, the reference after."""
    N = z_ref.shape[0] - 1
    xp = namespace(z, z_ref)
    return (xp.maximum(xp.concat([z[2], z_ref[1:N, 2]]), vx_min), xp.concat([z[3], z_ref[1:N, 3]]),
            u_prev[0] + 0.0 * z_ref[:N, 2], xp.concat([z[4], z_ref[1:N, 4]]))


def initial_schedule(z0: np.ndarray, u_prev: np.ndarray, horizon: int, vx_min: float) -> np.ndarray:
    """Algorithm 1, line 1: ``p_{i|0} = (vx_0, vy_0, delta_0, psi_0)`` for all ``i``.

    Returns
    -------
    numpy.ndarray, shape (horizon, 4)
        The frozen schedule, speed clipped to ``>= vx_min`` (m/s).
    """
    return schedule_from_plan(np.tile(np.asarray(z0, float), (horizon + 1, 1)),
                              np.tile(np.asarray(u_prev, float), (horizon, 1)), vx_min)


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
    return np.column_stack(_schedule(np.asarray(states, float), np.asarray(inputs, float), vx_min))


def reference_schedule(z: np.ndarray, u_prev: np.ndarray, z_ref: np.ndarray, vx_min: float) -> np.ndarray:
    """``p_{0|k}`` from the measurement and ``u_{k-1}``; ``(vx_ref, vy_ref, delta_{k-1}, psi_ref)`` after.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        For ``z_ref`` of shape (N + 1, 6).
    """
    return np.column_stack(_reference(np.asarray(z, float), np.asarray(u_prev, float), np.asarray(z_ref, float),
                                      vx_min))


def chord_margin(radius: Any, step_length: Any) -> Any:
    """Radius increase that keeps a chord of length ``step_length`` between two samples out of the disc.

    Two samples at distance ``>= r'`` from the centre, ``L`` apart, span a chord whose points
    are at distance ``>= sqrt(r'^2 - L^2 / 4)``; with ``r' = sqrt(r^2 + L^2 / 4)`` the chord
    cannot enter the disc of radius ``r``. Returns ``r' - r`` (m), element-wise.
    """
    xp = namespace(step_length)
    if xp is NUMPY:
        step_length = np.asarray(step_length, dtype=float)
    return xp.sqrt(radius**2 + 0.25 * step_length**2) - radius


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


def schedule_change(states: np.ndarray, inputs: np.ndarray, qp: StageQP, vx_min: float) -> float:
    """Largest change of the schedule ``(vx, vy, delta, psi)`` from a QP's to a plan's (m/s, rad).

    The plan's schedule (:func:`schedule_from_plan`, clipped to ``vx_min`` as the QP's was) against
    the one the QP's model was built on (``qp.schedule``): iterated scheduling stops when it is
    below ``scheduling_tolerance``.
    """
    return float(np.abs(schedule_from_plan(states, inputs, vx_min) - qp.schedule).max())


@dataclass
class Numbers:
    """Every number of Problem 2 at one sample, as vectors over the steps (:meth:`Algorithm1.numbers`).

    NumPy arrays or CasADi symbols; ``A``, ``B`` and ``c`` are the *discrete* model's entries by index
    (Euler), or the continuous model's when ``discrete`` is false (the zero-order hold is applied
    afterwards, in NumPy). Positions are centred on the measured one.
    """

    p: tuple  # (vx, vy, delta, psi), steps 0..N-1
    A: dict
    B: dict
    c: dict
    discrete: bool
    z0: list
    u_prev: Any
    z_ref: Any
    origin: tuple
    box: list
    road: tuple  # (n_x, n_y, upper, lower), steps 1..N
    obstacles: list  # per obstacle (a, b, c, active), steps 1..N
    trust_states: tuple  # (vx, vy, psi), steps 0..N
    trust_inputs: Any  # delta, steps 0..N-1


class Algorithm1:
    """The receding-horizon bookkeeping of Algorithm 1 for one closed loop.

    Parameters
    ----------
    problem : ControlProblem
        Scenario data; the options come from ``problem.mpc`` (``schedule_relaxation``,
        ``activation_band``, ``initial_schedule``, ``embedding``, ``discretization``,
        ``sampling_margin``, ``path_margin``, ``safety_margin``).
    compiled : bool, optional
        Evaluate :meth:`numbers` through one compiled CasADi function (:mod:`.kernel`) instead of
        NumPy; default: whenever the discretisation is Euler (the zero-order hold's matrix
        exponential stays in NumPy).
    fused : object, optional
        A backend's form of the QP to compute in the same function (:class:`.kernel.StageKernel`).
    obstacle_rows : {"tangent", "linearized"}
        The rows of an active obstacle: the tangent half-space of eq. (8) (the LPVMPC), or the circle
        of eq. (7) linearised at the scheduled position (the real-time iteration of Problem 1,
        :mod:`.rti`; module notes).

    Attributes
    ----------
    layout : QPLayout
        The fixed part of Problem 2.
    plan_states, plan_inputs : numpy.ndarray or None
        The previous plan, shifted (``None`` before the first step).
    used_schedule : numpy.ndarray or None, shape (N, 4)
        The schedule of the last solved QP (the relaxation's ``p^used``).
    """

    def __init__(self, problem: ControlProblem, compiled: bool | None = None, fused=None,
                 obstacle_rows: str = "tangent") -> None:
        self.problem = problem
        mpc = problem.mpc
        if obstacle_rows not in ("tangent", "linearized"):
            raise ValueError(f"obstacle_rows: must be 'tangent' or 'linearized', got {obstacle_rows!r}")
        self.obstacle_rows = obstacle_rows
        self.layout = QPLayout.from_problem(problem)
        self.margin = float(mpc.safety_margin)
        road = (problem.reference, problem.width_right, problem.width_left, self.margin)
        self.sides = tuple(free_side(ob, *road, ts=mpc.ts) for ob in problem.obstacles)
        #: per obstacle: None, or the road direction (unit vector) where the car meets a blocking obstacle
        self.blocked: tuple[np.ndarray | None, ...] = tuple(
            _road_direction(ob, problem.reference, mpc.ts) if max(side_gaps(ob, *road, ts=mpc.ts)) < 0.0 else None
            for ob in problem.obstacles)
        self.scene = self._scene()
        self.reset()
        self.kernel = None
        if compiled is None:
            compiled = mpc.discretization == "euler"
        if compiled:
            from .kernel import StageKernel

            self.kernel = StageKernel(self, extra=fused)

    @property
    def horizon(self) -> int:
        return self.problem.mpc.horizon

    def _scene(self) -> np.ndarray:
        """The scenario's numbers :meth:`numbers` reads (inputs of the compiled kernel, so one kernel serves
        every scenario of the same size and settings): ``R_1``, ``R_2``, the position box, then per obstacle
        ``x, y, vx, vy, radius, side, blocked, t_x, t_y`` (``t`` the road direction at a blocking one)."""
        p = self.problem
        out = [p.width_right, p.width_left, *p.position_bounds]
        for ob, side, direction in zip(p.obstacles, self.sides, self.blocked, strict=True):
            t_x, t_y = (0.0, 0.0) if direction is None else (float(direction[0]), float(direction[1]))
            out += [ob.x, ob.y, ob.vx, ob.vy, ob.radius, float(side),
                    float(direction is not None), t_x, t_y]
        return np.array(out, dtype=float)

    def reset(self) -> None:
        """Forget the previous plan (the next step is treated as ``k = 0``)."""
        self.plan_states: np.ndarray | None = None
        self.plan_inputs: np.ndarray | None = None
        self.used_schedule: np.ndarray | None = None
        self.failures_in_a_row = 0

    # ------------------------------------------------------------------ the numbers of a sample
    def numbers(self, z: Any, u_prev: Any, z_ref: Any, plan_states: Any, plan_inputs: Any, used: Any, w: Any,
                use_reference: Any, has_plan: Any, t: Any, scene: Any, discrete: bool = True) -> Numbers:
        """Every number of Problem 2 at one sample (the module notes, written once).

        Parameters
        ----------
        z, u_prev : (6,), (2,)
            Measured state and the input applied at ``k - 1``.
        z_ref : (N + 1, 6)
            Reference window.
        plan_states, plan_inputs : (N + 1, 6), (N, 2)
            The plan the schedule comes from: the shifted previous plan (the measurement and
            ``u_prev``, held, at ``k = 0``), or a QP's solution when re-scheduling.
        used : (N, 4)
            The schedule of the previous QP (the relaxation's ``p^used``; unused when ``w = 0``).
        w : scalar
            Schedule relaxation weight (0 without a previous schedule or when re-scheduling).
        use_reference : scalar 0/1
            Take the reference schedule instead (the policy's retry, or ``initial_schedule``).
        has_plan : scalar 0/1
            Whether ``plan_states`` is a plan (activation rule 2) or the held measurement.
        t : scalar
            Time of sample ``k``, s (where a moving obstacle is).
        scene : sequence
            The scenario's data (:meth:`scene`): road widths, position box, and per obstacle its centre,
            velocity, radius, free side, whether it blocks the road and the road direction there.
        discrete : bool
            Return the Euler model of eq. (13) (else the continuous entries, for a zero-order hold).

        Notes
        -----
        The arguments are NumPy arrays or CasADi symbols; :mod:`mpcbook.arrays` picks the
        operations, so this one function is the reference (NumPy) and the compiled kernel.
        """
        problem, mpc, N = self.problem, self.problem.mpc, self.horizon
        xp = namespace(z, plan_states, z_ref)
        ts, vx_min = mpc.ts, mpc.vx_min
        # Algorithm 1's schedule: the plan's, relaxed towards the previous one, or the reference's
        planned = _schedule(plan_states, plan_inputs, vx_min)
        relaxed = tuple(w * xp.concat([used[1:, j], used[-1:, j]]) + (1.0 - w) * planned[j] for j in range(4))
        reference = _reference(z, u_prev, z_ref, vx_min)
        p = tuple(xp.where(use_reference, reference[j], relaxed[j]) for j in range(4))
        vx, vy, delta, psi = p
        # the scheduled trajectory (z_bar, u_bar), steps 0..N-1
        zbar = [plan_states[:N, 0], plan_states[:N, 1], vx, vy, psi, plan_states[:N, 5]]
        ubar = [delta, plan_inputs[:, 1]]
        # prediction model (14b) of the chosen embedding at the schedule; Euler discretisation, eq. (13)
        A, B, c = model_entries(mpc.embedding, zbar, ubar, z_ref[:N, 4], problem.vehicle)
        if discrete:
            A = {index: ts * a for index, a in A.items()}
            for r in range(6):
                A[(r, r)] = A.get((r, r), 0.0) + 1.0
            B = {index: ts * b for index, b in B.items()}
            c = {r: ts * v for r, v in c.items()}
        # road band of eq. (6), steps 1..N: c_2 <= n . (X, Y) <= c_1
        width_right, width_left = scene[0], scene[1]
        sin_r, cos_r = xp.sin(z_ref[1:, 4]), xp.cos(z_ref[1:, 4])
        nr = cos_r * z_ref[1:, 1] - sin_r * z_ref[1:, 0]
        road = (-sin_r, cos_r, nr + width_left, nr - width_right)
        # obstacle rows of eq. (8), steps 1..N (module notes)
        # one sample of travel at the scheduled speed and heading, steps 1..N; against a moving obstacle
        # the travel relative to it (the chords of the relative path p - c; the centre moves linearly)
        vx_s, psi_s = xp.concat([vx[1:], vx[-1:]]), xp.concat([psi[1:], psi[-1:]])
        steps = np.arange(1, N + 1) * ts
        X_ref, Y_ref, psi_ref = z_ref[1:, 0], z_ref[1:, 1], z_ref[1:, 4]
        # how far the continuous path leaves the predicted chord within a sample, steps 1..N (path margin)
        f = rhs(zbar, ubar, problem.vehicle)  # eq. (3), steps 0..N-1
        lateral = f[3] + zbar[5] * zbar[2]
        factor = 0.5 if mpc.discretization == "euler" else 0.125
        dev = factor * ts**2 * xp.sqrt(ubar[1] ** 2 + lateral**2)  # interval i -> i+1
        per_step = xp.maximum(dev, xp.concat([dev[1:], 0.0 * dev[-1:]]))  # step i: intervals i-1 and i
        deviation = per_step if mpc.sampling_margin else 0.0 * per_step
        obstacles = []
        for j in range(len(problem.obstacles)):
            x_o, y_o, vx_o, vy_o, radius, side, blocked, t_x, t_y = (scene[6 + _OBSTACLE * j + i]
                                                                       for i in range(_OBSTACLE))
            cx, cy = x_o + vx_o * (t + steps), y_o + vy_o * (t + steps)  # the centre at each step
            # |v_car - v_obs| ts with v_car = vx (cos psi, sin psi); exactly vx ts for a static obstacle
            step_length = xp.sqrt(vx_s**2 - 2.0 * vx_s * (vx_o * xp.cos(psi_s) + vy_o * xp.sin(psi_s))
                                  + (vx_o**2 + vy_o**2)) * ts
            disc = radius + self.margin  # the disc as the scenario gives it
            margin = self.margin + (chord_margin(disc, step_length) if mpc.sampling_margin else 0.0 * step_length)
            on = xp.sqrt((X_ref - cx) ** 2 + (Y_ref - cy) ** 2) < disc  # rule 1 (the paper)
            near = xp.sqrt((plan_states[1:, 0] - cx) ** 2 + (plan_states[1:, 1] - cy) ** 2)
            on = xp.logical_or(on, xp.logical_and(has_plan, near <= radius + margin + mpc.activation_band
                                                  + step_length))  # rule 2
            if self.obstacle_rows == "tangent":
                a_j, b_j, c_j = tangent_rows(cx, cy, radius + margin, X_ref, Y_ref, psi_ref, side)
            else:  # eq. (7) linearised at the scheduled position: |p - c| >= R is cut by its tangent plane
                a_j, b_j, c_j = _linearized_circle(plan_states[1:, 0] - cx, plan_states[1:, 1] - cy, cx, cy,
                                                   disc + deviation, step_length, mpc.sampling_margin, xp)
            # a blocked road: the rear tangent t . (p - centre) <= -(r + margin) on every step once any fires
            zero = xp.zeros_like(margin)  # over the steps
            active = xp.where(blocked, xp.logical_or(xp.any(on), zero), on)
            a_j = xp.where(blocked, zero - t_x, a_j)
            b_j = xp.where(blocked, zero - t_y, b_j)
            c_j = xp.where(blocked, -(t_x * cx + t_y * cy) + radius + margin, c_j)
            obstacles.append((xp.where(active, a_j, 0.0), xp.where(active, b_j, 0.0), xp.where(active, c_j, -1.0),
                              active))
        # the path margin: rows moved out by the in-sample deviation of the path (Algorithm1.data);
        # linearised circles carry that deviation in their radius already
        if mpc.path_margin and obstacles and self.obstacle_rows == "tangent":
            z1 = self._first_position(A, B, c, z, ubar, discrete)
            moved = []
            for a_j, b_j, c_j, active in obstacles:
                shift = xp.sqrt(a_j**2 + b_j**2) * per_step
                slack_1 = a_j[0] * z1[0] + b_j[0] * z1[1] - c_j[0]
                shift = xp.concat([xp.clip(slack_1, 0.0, shift[0]), shift[1:]])
                moved.append((a_j, b_j, xp.where(active, c_j + shift, c_j), active))
            obstacles = moved
        # centred on the measured position (module notes of .qp); inactive rows stay 0 >= -1
        oX, oY = z[0], z[1]
        centred = []
        for a_j, b_j, c_j, active in obstacles:
            centred.append((a_j, b_j, xp.where(active, c_j - (a_j * oX + b_j * oY), c_j), active))
        road_shift = road[0] * oX + road[1] * oY
        bounds = scene[2:6]
        return Numbers(
            p=p, A=A, B=B, c=c, discrete=discrete, z0=[0.0 * z[0], 0.0 * z[1], z[2], z[3], z[4], z[5]], u_prev=u_prev,
            z_ref=(z_ref[:, 0] - oX, z_ref[:, 1] - oY, z_ref[:, 2], z_ref[:, 3], z_ref[:, 4], z_ref[:, 5]),
            origin=(oX, oY), box=[bounds[0] - oX, bounds[1] - oX, bounds[2] - oY, bounds[3] - oY],
            road=(road[0], road[1], road[2] - road_shift, road[3] - road_shift), obstacles=centred,
            trust_states=tuple(xp.concat([p_j, plan_states[N:, col]]) for p_j, col in ((vx, 2), (vy, 3), (psi, 4))),
            trust_inputs=delta)

    def _first_position(self, A: dict, B: dict, c: dict, z: Any, ubar: list, discrete: bool) -> tuple[Any, Any]:
        """``(X_1, Y_1)`` of the prediction from the measurement under the schedule's first input."""
        if not discrete:  # zero-order hold: the matrix exponential, in NumPy
            Ad, Bd, cd = discretize(_step_matrix(A, (6, 6)), _step_matrix(B, (6, 2)), self.problem.mpc.ts, "zoh",
                                    _step_matrix({(r,): v for r, v in c.items()}, (6,)))
            z1 = Ad @ np.asarray(z, float) + Bd @ np.array([_at(ubar[0], 0), _at(ubar[1], 0)]) + cd
            return z1[0], z1[1]
        out = []
        for r in (0, 1):
            value = _at(c.get(r, 0.0), 0)
            for (i, j), a in A.items():
                if i == r:
                    value = value + _at(a, 0) * z[j]
            for (i, j), b in B.items():
                if i == r:
                    value = value + _at(b, 0) * _at(ubar[j], 0)
            out.append(value)
        return out[0], out[1]

    # ------------------------------------------------------------------ a sample's QP
    def data(self, k: int, z: np.ndarray, u_prev: np.ndarray, states: np.ndarray | None = None,
             inputs: np.ndarray | None = None, reference: bool = False) -> StageQP:
        """The QP of sample ``k``: Algorithm 1's schedule, or the reference's, or one taken from a plan.

        Parameters
        ----------
        k : int
            Sample index.
        z, u_prev : numpy.ndarray
            Measured state and the input applied at ``k - 1``.
        states, inputs : numpy.ndarray, optional
            Re-schedule from this plan (iterated scheduling): no shift, no relaxation.
        reference : bool
            Schedule on the reference (the policy's retry); also at ``k = 0`` with
            ``initial_schedule = "reference"``.

        Notes
        -----
        Algorithm 1's own schedule (no ``states``, ``reference`` false) also records the schedule
        as ``used_schedule``, the relaxation's memory.
        """
        problem, mpc, N = self.problem, self.problem.mpc, self.horizon
        z = np.asarray(z, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        has_plan = self.plan_states is not None or states is not None
        use_reference = reference
        if states is not None:
            plan_states, plan_inputs, w = np.asarray(states, float), np.asarray(inputs, float), 0.0
        elif self.plan_states is None:
            plan_states, plan_inputs, w = np.tile(z, (N + 1, 1)), np.tile(u_prev, (N, 1)), 0.0
            use_reference = reference or mpc.initial_schedule == "reference"
        else:
            plan_states, plan_inputs = self.plan_states, self.plan_inputs
            w = mpc.schedule_relaxation if self.used_schedule is not None else 0.0
        used = self.used_schedule if self.used_schedule is not None else np.zeros((N, 4))
        z_ref = problem.window(k)
        t = k * mpc.ts
        if self.kernel is not None:
            qp = self.kernel(z, u_prev, z_ref, plan_states, plan_inputs, used, w, use_reference, has_plan, t)
        else:
            qp = self.stage_qp(self.numbers(z, u_prev, z_ref, plan_states, plan_inputs, used, w, bool(use_reference),
                                            bool(has_plan), t, self.scene, discrete=mpc.discretization == "euler"))
        if states is None and not reference:
            self.used_schedule = qp.schedule
        return qp

    def stage_qp(self, n: Numbers) -> StageQP:
        """The :class:`~.qp.StageQP` of NumPy-evaluated :class:`Numbers` (the zero-order hold applied here)."""
        mpc, N = self.problem.mpc, self.horizon
        A, B = assemble(n.A, (6, 6), (N,)), assemble(n.B, (6, 2), (N,))
        c = assemble({(r,): v for r, v in n.c.items()}, (6,), (N,))
        if not n.discrete:
            A, B, c = discretize(A, B, mpc.ts, mpc.discretization, c)
        n_obs = len(n.obstacles)
        obs = [np.array([row[i] for row in n.obstacles], dtype=float).reshape(n_obs, N) for i in range(3)]
        active = np.array([row[3] for row in n.obstacles], dtype=bool).reshape(n_obs, N)
        return StageQP(origin=np.array(n.origin, float), z0=np.array(n.z0, float), A=A, B=B, c=c,
                       z_ref=np.column_stack(n.z_ref), u_prev=np.array(n.u_prev, float), box=np.array(n.box, float),
                       road_normal=np.column_stack(n.road[:2]), road_upper=np.asarray(n.road[2], float),
                       road_lower=np.asarray(n.road[3], float), obs_a=obs[0], obs_b=obs[1], obs_c=obs[2],
                       obs_active=active, schedule=np.column_stack(n.p),
                       trust_states=np.column_stack(n.trust_states), trust_inputs=np.array(n.trust_inputs, float))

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


def _linearized_circle(dx: Any, dy: Any, cx: Any, cy: Any, radius: Any, step_length: Any, chords: bool,
                       xp: Any) -> tuple[Any, Any, Any]:
    """Eq. (7), ``|p - c| >= R``, linearised at the scheduled position ``c + (dx, dy)``: a row ``a X + b Y >= c``.

    ``|p - c|^2 >= R^2`` is convex in ``p``, so its linearisation at ``p_bar`` is a cut that keeps
    every point it admits outside the disc: ``n . (p - c) >= (|d|^2 + R^2) / (2 |d|)`` with
    ``d = p_bar - c`` and ``n = d / |d|``, which at ``|d| = R`` is the tangent at ``p_bar``. With the
    sampling margin the radius is enlarged as the NMPC's chords ask, ``R' = sqrt(R^2 + L^2 / 4)``
    with ``L`` one sample of travel (:func:`chord_margin`), ``R`` already carrying the in-sample
    deviation of the path; both taken at the schedule, the real-time iteration's linearisation point.
    """
    norm = xp.sqrt(dx**2 + dy**2)
    norm = xp.maximum(norm, 1e-6)  # a schedule on the centre: any normal (the policy pushes it out first)
    R2 = radius**2 + (0.25 * step_length**2 if chords else 0.0 * step_length)
    a, b = dx / norm, dy / norm
    return a, b, a * cx + b * cy + 0.5 * (norm + R2 / norm)


def _at(value: Any, i: int) -> Any:
    """Entry ``i`` of a vector over the steps; a constant entry (a number) stays itself."""
    shape = getattr(value, "shape", ())
    return value[i] if shape not in ((), (1, 1)) else value


def _step_matrix(entries: dict, shape: tuple[int, ...]) -> np.ndarray:
    """The NumPy matrix of the first step's entries."""
    out = np.zeros(shape)
    for index, value in entries.items():
        out[index] = _at(value, 0)
    return out


def _road_direction(obstacle, reference: np.ndarray, ts: float) -> np.ndarray:
    """Unit road direction where the car meets the obstacle (:func:`mpcbook.constraints.meeting_point`:
    the reference point nearest to a static obstacle's centre)."""
    i, _ = meeting_point(obstacle, reference, ts)
    return np.array([math.cos(reference[i, 4]), math.sin(reference[i, 4])])
