"""Algorithm 1's bookkeeping for the LPVMPC: schedule, per-step QP data, fallback.

Problem 2 (eq. 14a-e) has the same structure at every sample; only numbers change.
This module computes those numbers (:class:`QPData`) from the measured state, the
reference window and the previous plan, and holds the previous plan between samples
(:class:`Algorithm1`). The three LPVMPC implementations (the readable CVXPY problem
:mod:`.lpvmpc`, its fast path :mod:`.lpvmpc_fast` and the hand-assembled QP
:mod:`.qp_by_hand`) share it, so they solve exactly the same QP.

Scheduling (Algorithm 1, NOTES.md items 3 and 12)
-------------------------------------------------
* ``k = 0``: ``p_{i|0} = (vx_0, vy_0, delta_0, psi_0)`` for every ``i = 0..N-1``, with
  ``delta_0`` the input applied before the start (``u_prev[0]``).
* ``k > 0``: ``p_{i|k} = p_{i+1|k-1}``, taken from the previous solution's states
  ``z_{i+1|k-1}`` *and* inputs ``u_{i+1|k-1}`` (``delta`` is an input); the last entry
  uses ``z_{N|k-1}`` with the last input ``u_{N-1|k-1}`` repeated.
* The scheduled speed is clipped to ``vx >= mpc.vx_min`` so ``1 / vx`` of eq. (12) is
  never taken at zero. When a step failed, the schedule continues from the shifted
  fallback plan.
* **Schedule relaxation** (project option, ``w = schedule_relaxation``, default 0.5;
  ``w = 0`` is Algorithm 1 exactly as written):
  ``p_{i|k} = w p_{i+1|k-1}^{used} + (1 - w) p_{i+1|k-1}^{plan}``, the shifted new
  schedule averaged with the shifted schedule the previous QP used. Why: the embedding
  schedules the heading, so a plan's change of heading reaches the predicted *position*
  only one sample later, through the next schedule. On the paper's obstacle scenario
  this one-sample feedback oscillates with period two (measured: steering
  0.25, -0.08, 0.59, -0.11, 0.40, -0.30 rad on consecutive samples, the 34 degree limit
  reached, slack up to 0.5 m in the prediction); ``w = 0.5`` damps the mode (steering
  0.25, 0.10, 0.12, 0.11, ... and no slack) and changes nothing on a steady
  trajectory, where the old and new schedules agree. Re-weighting ``Q``, ``R`` or the
  slack penalty does not remove the oscillation (chapter 5 shows the measurements).

Obstacle rows (eq. 8)
---------------------
For every obstacle ``j`` and predicted step ``i = 1..N`` Problem 2 carries one row
``a_{j,i} X_i + b_{j,i} Y_i >= c_{j,i}`` (minus a slack in soft mode). A row is
*active* when

1. the reference point of step ``i`` lies inside the enlarged disc (radius plus
   ``safety_margin``), the paper's rule; or
2. the *scheduled* position of step ``i`` (the previous plan, shifted) lies within
   ``radius + safety_margin + band_i`` of the centre, with
   ``band_i = activation_band + vx_i ts``: a fixed band (default 1 m, the slack
   the previous plan's prediction has) plus one sample of travel at the scheduled
   speed, the longest chord to a neighbouring sample, so that no two consecutive
   samples can straddle the disc without a row on them. This covers a car that lags
   or leads its reference (the paper's rule alone then misses the obstacle).

An active row takes the tangent half-space of :func:`mpcbook.constraints.tangent_halfspace`
at the reference point of step ``i`` on the obstacle's free side
(:func:`mpcbook.constraints.free_side`, decided once per obstacle). **A blocked road**
(both gaps of :func:`mpcbook.constraints.side_gaps` negative: the disc leaves no room on
either side) has no side tangent that the road band allows, and an exact penalty on one
would make the soft QP swerve at the steering limit for nothing. Its rows are the *rear*
tangent instead, ``t . (X_i - X_obs, Y_i - Y_obs) <= -r`` with ``t`` the road direction at
the obstacle: stay behind the disc. They are switched on for every step as soon as
either rule above fires for any step, so the QP brakes in a straight line. An inactive row gets
``a = b = 0``, ``c = -1`` (``0 >= -1``, always true), so the sparsity of the QP never
changes. Obstacles farther than the horizon produce no active rows.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..constraints import free_side, side_gaps, tangent_halfspaces
from ..lpv import discrete_matrices
from .base import ControlProblem, ControlStep

__all__ = [
    "QPData",
    "Algorithm1",
    "initial_schedule",
    "shifted_plan",
    "schedule_from_plan",
    "prediction_matrices",
    "euler_matrices",
    "fallback_input",
    "clip_input",
    "chord_margin",
    "centred",
    "DEFAULT_ACTIVATION_BAND",
    "DEFAULT_SCHEDULE_RELAXATION",
    "SolveResult",
    "RecedingHorizonQP",
]

_EYE6 = np.eye(6)

#: Fixed part of the activation band of rule 2 above, m.
DEFAULT_ACTIVATION_BAND = 1.0
#: Default weight of the previous schedule (the schedule relaxation above; 0 = the paper).
DEFAULT_SCHEDULE_RELAXATION = 0.5


@dataclass
class QPData:
    """The numbers of Problem 2 at one sample (every ``cp.Parameter`` of :mod:`.lpvmpc`).

    Attributes
    ----------
    z0 : numpy.ndarray, shape (6,)
        Measured state ``z_k`` (eq. 14c).
    A : numpy.ndarray, shape (N, 6, 6)
        ``A(p_{i|k})`` of eq. (13) (or its zero-order hold), ``i = 0..N-1``.
    B : numpy.ndarray, shape (N, 6, 2)
        ``B(p_{i|k})``.
    z_ref : numpy.ndarray, shape (N + 1, 6)
        Reference window ``z_ref_{i|k}``, ``i = 0..N``.
    u_prev : numpy.ndarray, shape (2,)
        Input applied at ``k - 1`` (rate limits of Sec. IV).
    road_normal : numpy.ndarray, shape (N, 2)
        Left normal ``(a, b)`` of eq. (6) for ``i = 1..N``.
    road_upper, road_lower : numpy.ndarray, shape (N,)
        ``c_1`` and ``c_2`` of eq. (6): ``c_2 <= a X_i + b Y_i <= c_1``, m.
    obs_a, obs_b, obs_c : numpy.ndarray, shape (n_obs, N)
        Tangent half-spaces of eq. (8), ``a X_i + b Y_i >= c`` (inactive: 0, 0, -1).
    obs_active : numpy.ndarray of bool, shape (n_obs, N)
        Which rows are active.
    schedule : numpy.ndarray, shape (N, 4)
        ``p_{i|k} = (vx, vy, delta, psi)`` used for ``A`` and ``B``.
    """

    z0: np.ndarray
    A: np.ndarray
    B: np.ndarray
    z_ref: np.ndarray
    u_prev: np.ndarray
    road_normal: np.ndarray
    road_upper: np.ndarray
    road_lower: np.ndarray
    obs_a: np.ndarray
    obs_b: np.ndarray
    obs_c: np.ndarray
    obs_active: np.ndarray
    schedule: np.ndarray


def centred(data: QPData, position_bounds) -> tuple[np.ndarray, QPData, np.ndarray]:
    """The same QP in a frame whose origin is the measured position ``(X_k, Y_k)``.

    Problem 2 is invariant to a translation of ``(X, Y)``: ``A(p)`` carries the positions
    through identity columns (eq. 12 has no ``X``, ``Y`` column), and every other position
    term (reference, road and obstacle half-spaces, position box) is affine. The solvers
    pose it relative to the car because on the paper's map (``X`` up to 150 m) the
    objective's linear term ``-2 Q z_ref`` is ~1e3 and its value ~-1e6 in absolute
    coordinates: relative tolerances of OSQP and Clarabel then leave the inputs
    determined only to ~1e-3. Centred, both agree to 1e-9.

    Parameters
    ----------
    data : QPData
        In world coordinates.
    position_bounds : sequence of 4 float
        ``[X_min, X_max, Y_min, Y_max]`` in world coordinates, m.

    Returns
    -------
    origin : numpy.ndarray, shape (2,)
        ``(X_k, Y_k)``; add it to the solution's positions.
    local : QPData
        The data in the centred frame.
    box : numpy.ndarray, shape (4,)
        The position box in the centred frame (infinite entries stay infinite).
    """
    o = np.asarray(data.z0[:2], dtype=float)
    shift6 = np.concatenate([o, np.zeros(4)])
    z_ref = data.z_ref - shift6
    road_shift = data.road_normal @ o
    obs_shift = data.obs_a * o[0] + data.obs_b * o[1]
    obs_c = np.where(data.obs_active, data.obs_c - obs_shift, data.obs_c)  # inactive rows stay 0 >= -1
    local = QPData(z0=data.z0 - shift6, A=data.A, B=data.B, z_ref=z_ref, u_prev=data.u_prev,
                   road_normal=data.road_normal, road_upper=data.road_upper - road_shift,
                   road_lower=data.road_lower - road_shift, obs_a=data.obs_a, obs_b=data.obs_b, obs_c=obs_c,
                   obs_active=data.obs_active, schedule=data.schedule)
    box = np.asarray(position_bounds, dtype=float) - np.array([o[0], o[0], o[1], o[1]])
    return o, local, box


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
        Its inputs; ``delta`` is part of the schedule (NOTES.md item 3).
    vx_min : float
        Lower clip of the scheduled speed, m/s (NOTES.md item 12).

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


def prediction_matrices(schedule: np.ndarray, ts: float, problem: ControlProblem) -> tuple[np.ndarray,
                                                                                          np.ndarray]:
    """``A(p_{i|k})``, ``B(p_{i|k})`` of eq. (13) (``"euler"``) or their zero-order hold (``"zoh"``).

    Returns
    -------
    A : numpy.ndarray, shape (N, 6, 6)
    B : numpy.ndarray, shape (N, 6, 2)
    """
    method = problem.mpc.discretization
    if method == "euler":
        return euler_matrices(schedule, ts, problem.vehicle)
    pairs = [discrete_matrices(p, ts, problem.vehicle, method=method) for p in schedule]
    return np.stack([a for a, _ in pairs]), np.stack([b for _, b in pairs])


def euler_matrices(schedule: np.ndarray, ts: float, vehicle) -> tuple[np.ndarray, np.ndarray]:
    """``A = I + ts A_c(p_i)``, ``B = ts B_c(p_i)`` (eq. 13) for a whole schedule at once.

    The same entries as :func:`mpcbook.lpv.continuous_matrices` (eq. 12), written for an
    array of schedules so a sample costs a few vector operations instead of ``N`` calls
    (the tests check equality with :func:`mpcbook.lpv.discrete_matrices`).

    Parameters
    ----------
    schedule : numpy.ndarray, shape (N, 4)
        Rows ``(vx, vy, delta, psi)``; ``vx`` already clipped away from 0.
    ts : float
        Sample time, s.
    vehicle : VehicleParams
        Table I.

    Returns
    -------
    A : numpy.ndarray, shape (N, 6, 6)
    B : numpy.ndarray, shape (N, 6, 2)
    """
    schedule = np.asarray(schedule, dtype=float)
    vx, vy, delta, psi = schedule.T
    if not all(math.isfinite(v) and v != 0.0 for v in vx.tolist()):  # (a loop: cheaper than a reduction at N = 8)
        raise ValueError("scheduled speed vx must be finite and non-zero")
    P = vehicle
    c, s, cd = np.cos(psi), np.sin(psi), np.cos(delta)
    bf, br, gf, gr = P.beta_f, P.beta_r, P.gamma_f, P.gamma_r
    N = len(vx)
    A_c = np.zeros((N, 6, 6))
    A_c[:, 0, 2], A_c[:, 0, 3] = c, -s  # eq. (3a)
    A_c[:, 1, 2], A_c[:, 1, 3] = s, c  # eq. (3b)
    A_c[:, 2, 5] = vy  # eq. (3c)
    A_c[:, 3, 3] = -(bf * cd + br) / vx  # a44, eq. (3d)
    A_c[:, 3, 5] = -vx - (bf * cd * P.l_f - br * P.l_r) / vx  # a46
    A_c[:, 4, 5] = 1.0  # eq. (3e)
    A_c[:, 5, 3] = (gr - gf) / vx  # a64, eq. (3f)
    A_c[:, 5, 5] = -(gf * P.l_f + gr * P.l_r) / vx  # a66
    B_c = np.zeros((N, 6, 2))
    B_c[:, 2, 1] = 1.0
    B_c[:, 3, 0] = bf * cd
    B_c[:, 5, 0] = gf
    A_c *= ts  # A = I + ts A_c, B = ts B_c (eq. 13), in place
    A_c += _EYE6
    B_c *= ts
    return A_c, B_c


def fallback_input(planned: np.ndarray | None, u_prev: np.ndarray, problem: ControlProblem) -> np.ndarray:
    """A safe input when the QP gives none.

    With a previous plan: its next input (``planned``, i.e. ``u_{1|k-1}``), clipped to the
    input bounds (eq. 14e) and the rate limits around ``u_prev`` (Sec. IV). Without one:
    keep the steering and brake as hard as the rate limit allows.

    Returns
    -------
    numpy.ndarray, shape (2,)
        ``[delta, a]``, rad and m/s^2.
    """
    mpc = problem.mpc
    u_prev = np.asarray(u_prev, dtype=float)
    if planned is None or not np.all(np.isfinite(planned)):
        target = np.array([u_prev[0], mpc.a_min])
    else:
        target = np.asarray(planned, dtype=float)
    return clip_input(target, u_prev, problem)


def clip_input(u: np.ndarray, u_prev: np.ndarray, problem: ControlProblem) -> np.ndarray:
    """Clip ``u`` to the input bounds (eq. 14e) and the rate limits around ``u_prev`` (Sec. IV)."""
    mpc = problem.mpc
    lo = np.maximum(mpc.input_lower, u_prev - mpc.input_rate)
    hi = np.minimum(mpc.input_upper, u_prev + mpc.input_rate)
    lo = np.minimum(lo, hi)  # u_prev outside the bounds: the bound wins
    return np.clip(u, lo, np.maximum(lo, hi))


def _road_direction(obstacle, reference: np.ndarray) -> np.ndarray:
    """Unit road direction at the reference point nearest to the obstacle's centre."""
    i = int(np.argmin(np.hypot(reference[:, 0] - obstacle.x, reference[:, 1] - obstacle.y)))
    return np.array([math.cos(reference[i, 4]), math.sin(reference[i, 4])])


def chord_margin(radius: float, step_length: float | np.ndarray) -> float | np.ndarray:
    """Radius increase that keeps a chord of length ``step_length`` between two samples out of the disc.

    Two samples at distance ``>= r'`` from the centre, ``L`` apart, span a chord whose
    points are at distance ``>= sqrt(r'^2 - L^2 / 4)``; with ``r' = sqrt(r^2 + L^2 / 4)``
    the chord cannot enter the disc of radius ``r``. Returns ``r' - r`` (m), element-wise
    for an array of step lengths.
    """
    return np.sqrt(radius**2 + 0.25 * np.asarray(step_length, dtype=float) ** 2) - radius


class Algorithm1:
    """The receding-horizon bookkeeping of Algorithm 1 for one closed loop.

    Parameters
    ----------
    problem : ControlProblem
        Scenario data.
    activation_band : float, optional
        Fixed part of the obstacle activation band (module notes), m.
        Default: ``problem.mpc.extra["activation_band"]`` or 1 m.
    schedule_relaxation : float, optional
        Weight ``w`` in ``[0, 1)`` of the previous schedule (module notes); 0 is the paper.
        Default: ``problem.mpc.extra["schedule_relaxation"]`` or 0.5.
    initial : {"frozen", "reference"}, optional
        Schedule at ``k = 0``: ``"frozen"`` at the initial state (Algorithm 1, line 1, the
        default) or ``"reference"`` (:meth:`reference_data`'s schedule). Default:
        ``problem.mpc.extra["initial_schedule"]`` or ``"frozen"``. The frozen schedule holds
        the initial heading over the whole horizon; for ``N = 8`` that is harmless, for long
        horizons on a curved road (``N = 64`` on the paper's) the first plans are wild.
    """

    def __init__(self, problem: ControlProblem, activation_band: float | None = None,
                 schedule_relaxation: float | None = None, initial: str | None = None) -> None:
        self.problem = problem
        mpc = problem.mpc
        if initial is None:
            initial = str(mpc.extra.get("initial_schedule", "frozen"))
        if initial not in ("frozen", "reference"):
            raise ValueError(f"initial_schedule must be 'frozen' or 'reference', got {initial!r}")
        self.initial = initial
        if activation_band is None:
            activation_band = float(mpc.extra.get("activation_band", DEFAULT_ACTIVATION_BAND))
        if not (math.isfinite(activation_band) and activation_band >= 0.0):
            raise ValueError(f"activation_band must be a finite number >= 0 m, got {activation_band}")
        if schedule_relaxation is None:
            schedule_relaxation = float(mpc.extra.get("schedule_relaxation", DEFAULT_SCHEDULE_RELAXATION))
        if not (0.0 <= schedule_relaxation < 1.0):
            raise ValueError(f"schedule_relaxation must be in [0, 1), got {schedule_relaxation}")
        self.activation_band = activation_band
        self.schedule_relaxation = schedule_relaxation
        self.used_schedule: np.ndarray | None = None  # the schedule of the last QP, (N, 4)
        self.failures_in_a_row = 0
        self.margin = float(mpc.safety_margin)
        self.sides = tuple(
            free_side(ob, problem.reference, problem.width_right, problem.width_left, self.margin)
            for ob in problem.obstacles
        )
        #: per obstacle: None, or the road direction (unit vector) at a blocking obstacle
        self.blocked: tuple[np.ndarray | None, ...] = tuple(
            _road_direction(ob, problem.reference)
            if max(side_gaps(ob, problem.reference, problem.width_right, problem.width_left, self.margin)) < 0.0
            else None
            for ob in problem.obstacles
        )
        self.plan_states: np.ndarray | None = None  # shifted previous plan, (N + 1, 6)
        self.plan_inputs: np.ndarray | None = None  # (N, 2)

    def prediction_matrices(self, schedule: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A(p_{i|k})``, ``B(p_{i|k})`` for :meth:`data` (:func:`prediction_matrices`).

        A hook: a controller that builds its own prediction model from the schedule
        (:mod:`.lpvmpc_variants`) replaces it rather than computing these twice.
        """
        return prediction_matrices(schedule, self.problem.mpc.ts, self.problem)

    @property
    def horizon(self) -> int:
        return self.problem.mpc.horizon

    def reset(self) -> None:
        """Forget the previous plan (the next step is treated as ``k = 0``)."""
        self.plan_states = None
        self.plan_inputs = None
        self.used_schedule = None
        self.failures_in_a_row = 0

    def data(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> QPData:
        """Every number of Problem 2 at sample ``k``."""
        problem, mpc, N = self.problem, self.problem.mpc, self.horizon
        z = np.asarray(z, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        if self.plan_states is None and self.initial == "reference":
            schedule = self._reference_schedule(z, u_prev, problem.window(k))
            scheduled_xy = None
        elif self.plan_states is None:
            schedule = initial_schedule(z, u_prev, N, mpc.vx_min)
            scheduled_xy = None
        else:
            schedule = schedule_from_plan(self.plan_states, self.plan_inputs, mpc.vx_min)
            w = self.schedule_relaxation
            if w > 0.0 and self.used_schedule is not None:
                previous = np.concatenate((self.used_schedule[1:], self.used_schedule[-1:]))
                schedule = w * previous + (1.0 - w) * schedule
            scheduled_xy = self.plan_states[:, :2]
        self.used_schedule = schedule
        A, B = self.prediction_matrices(schedule)
        z_ref = problem.window(k)

        # road band of eq. (6) for i = 1..N: c_2 <= n_i . (X_i, Y_i) <= c_1
        # (the rows of constraints.road_halfspaces, for all steps at once)
        sin_r, cos_r = np.sin(z_ref[1:, 4]), np.cos(z_ref[1:, 4])
        normal = np.stack((-sin_r, cos_r), axis=1)  # left normal (a, b)
        nr = cos_r * z_ref[1:, 1] - sin_r * z_ref[1:, 0]
        upper = nr + problem.width_left
        lower = nr - problem.width_right

        # tangent half-spaces of eq. (8), i = 1..N
        a, b, c, active = self.obstacle_rows(z_ref, schedule, scheduled_xy)
        return QPData(z0=z, A=A, B=B, z_ref=z_ref, u_prev=u_prev, road_normal=normal, road_upper=upper,
                      road_lower=lower, obs_a=a, obs_b=b, obs_c=c, obs_active=active, schedule=schedule)

    def obstacle_rows(self, z_ref: np.ndarray, schedule: np.ndarray,
                      scheduled_xy: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows ``a X_i + b Y_i >= c`` of eq. (8) for every obstacle and step ``i = 1..N``.

        Activation rules 1 and 2 and the blocked-road rear tangent of the module notes,
        written for all steps of one obstacle at once.

        Parameters
        ----------
        z_ref : numpy.ndarray, shape (N + 1, 6)
            Reference window.
        schedule : numpy.ndarray, shape (N, 4)
            The schedule ``p_{i|k}`` (its speeds size the chord part of the band).
        scheduled_xy : numpy.ndarray or None, shape (N + 1, 2)
            Positions of the shifted previous plan (``None`` at ``k = 0``: rule 1 only).

        Returns
        -------
        a, b, c : numpy.ndarray, shape (n_obs, N)
            Inactive rows are ``0 X + 0 Y >= -1``.
        active : numpy.ndarray of bool, shape (n_obs, N)
        """
        problem, mpc, N = self.problem, self.problem.mpc, self.horizon
        n_obs = len(problem.obstacles)
        a = np.zeros((n_obs, N))
        b = np.zeros((n_obs, N))
        c = np.full((n_obs, N), -1.0)
        active = np.zeros((n_obs, N), dtype=bool)
        if not n_obs:
            return a, b, c, active
        # scheduled speed of step i (schedule row i-1 -> step i) and one sample of travel
        step_length = np.append(schedule[1:, 0], schedule[-1, 0]) * mpc.ts
        X_ref, Y_ref, psi_ref = z_ref[1:, 0], z_ref[1:, 1], z_ref[1:, 4]
        for j, (ob, side) in enumerate(zip(problem.obstacles, self.sides, strict=True)):
            disc = ob.radius + self.margin  # the disc as the scenario gives it
            margin = self.margin + (chord_margin(disc, step_length) if mpc.sampling_margin else 0.0)
            # rule 1 (the paper): the reference point lies inside the disc
            on = np.hypot(X_ref - ob.x, Y_ref - ob.y) < disc
            if scheduled_xy is not None:  # rule 2: the scheduled position is within the band
                band = self.activation_band + step_length
                on |= np.hypot(scheduled_xy[1:, 0] - ob.x, scheduled_xy[1:, 1] - ob.y) <= ob.radius + margin + band
            if not on.any():
                continue
            direction = self.blocked[j]
            if direction is not None:  # blocked road: the rear tangent on every step
                a[j], b[j] = -direction
                c[j] = -float(direction @ ob.center) + ob.radius + margin
                active[j] = True
                continue
            a_j, b_j, c_j = tangent_halfspaces(ob, X_ref, Y_ref, psi_ref, side, margin)
            a[j] = np.where(on, a_j, 0.0)
            b[j] = np.where(on, b_j, 0.0)
            c[j] = np.where(on, c_j, -1.0)
            active[j] = on
        return a, b, c, active

    def reference_data(self, data: QPData) -> QPData:
        """``data`` with the schedule taken from the reference instead of the previous plan.

        ``p_{0|k}`` from the measurement and ``u_{k-1}``; ``p_{i|k} = (vx_ref, vy_ref, delta_{k-1},
        psi_ref)`` of step ``i`` for ``i >= 1`` (speed clipped to ``vx_min``). Used by the
        retry of :class:`RecedingHorizonQP` when the QP is infeasible.
        """
        schedule = self._reference_schedule(data.z0, data.u_prev, data.z_ref)
        A, B = self.prediction_matrices(schedule)
        return dataclasses.replace(data, A=A, B=B, schedule=schedule)

    def _reference_schedule(self, z: np.ndarray, u_prev: np.ndarray, z_ref: np.ndarray) -> np.ndarray:
        ref = z_ref[: self.horizon]
        schedule = np.column_stack([ref[:, 2], ref[:, 3], np.full(len(ref), u_prev[0]), ref[:, 4]])
        schedule[0] = [z[2], z[3], u_prev[0], z[4]]
        schedule[:, 0] = np.maximum(schedule[:, 0], self.problem.mpc.vx_min)
        return schedule

    def accept(self, states: np.ndarray, inputs: np.ndarray) -> None:
        """Store a plan ``z_{i|k}``, ``u_{i|k}`` and shift it for the next sample (Algorithm 1, line 8)."""
        self.failures_in_a_row = 0
        self.plan_states, self.plan_inputs = shifted_plan(np.asarray(states, float), np.asarray(inputs, float))

    def fallback(self, z: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The input and plan used when the QP gives no usable solution.

        The input is :func:`fallback_input`: the shifted previous plan's first input, or,
        when there is no plan or ``N`` samples in a row have failed (the previous plan is
        used up), keep the steering and brake within the rate limit. The plan stored for
        the next schedule is the prediction model rolled out *from the measured state*
        under the remaining planned inputs (self-scheduled, which for ``"euler"`` is the
        forward Euler step of eq. 11b), so the schedule and the obstacle activation follow
        the real car rather than a stale plan.

        Returns
        -------
        u : numpy.ndarray, shape (2,)
        states : numpy.ndarray, shape (N + 1, 6)
        inputs : numpy.ndarray, shape (N, 2)
        """
        N, mpc = self.horizon, self.problem.mpc
        z = np.asarray(z, dtype=float)
        self.failures_in_a_row += 1
        if self.plan_inputs is None or self.failures_in_a_row > N:
            u = fallback_input(None, u_prev, self.problem)
            inputs = np.tile(u, (N, 1))
        else:
            u = fallback_input(self.plan_inputs[0], u_prev, self.problem)
            inputs = self.plan_inputs.copy()
            inputs[0] = u
        states = np.empty((N + 1, 6))
        states[0] = z
        for i in range(N):
            p = schedule_from_plan(states[i:i + 2], inputs[i:i + 1], mpc.vx_min)
            A, B = prediction_matrices(p, mpc.ts, self.problem)
            states[i + 1] = A[0] @ states[i] + B[0] @ inputs[i]
        failures = self.failures_in_a_row
        self.accept(states, inputs)
        self.failures_in_a_row = failures
        return u, states, inputs


#: Statuses of a solve whose solution the loop applies.
SOLVED = ("optimal", "optimal_inaccurate")


@dataclass
class SolveResult:
    """What one LPVMPC solver returns for :class:`RecedingHorizonQP`.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"optimal_inaccurate"``, ``"infeasible"`` or ``"solver_error"``.
    states : numpy.ndarray or None, shape (N + 1, 6)
    inputs : numpy.ndarray or None, shape (N, 2)
    info : dict
        ``solver_status`` (the solver's own text), ``iterations``, ``objective``,
        ``max_slack`` (m) and what else the solver reports.
    """

    status: str
    states: np.ndarray | None
    inputs: np.ndarray | None
    info: dict


class RecedingHorizonQP:
    """Algorithm 1's loop around a solver of Problem 2; subclasses implement :meth:`solve_qp`.

    :meth:`step` never raises. Its statuses (CONTRACT.md):

    * ``optimal`` / ``optimal_inaccurate``: the solver's solution is applied
      (``u_{0|k}``, clipped to the bounds and rate limits by at most the solver tolerance);
    * ``infeasible``: the solver proved Problem 2 infeasible;
    * ``solver_error``: the solver failed (an exception, an iteration limit, a numerical
      error) or returned no finite solution, and so did the Clarabel backup
      (:meth:`backup_solver`) tried on the same data;
    * ``fallback``: the QP data could not be built (for example a non-finite measured state).

    **Retry on the reference schedule** (``reference_retry``, default on; off is the paper):
    when the QP is infeasible, it is solved once more with the schedule taken from the
    reference (:meth:`Algorithm1.reference_data`) before falling back. The schedule carries
    the plan's heading into the predicted positions one sample late (module notes); on
    long horizons (``N >= 32`` on the paper's road) a plan's far headings wander and the
    next road rows become unreachable, while the road's own heading keeps them reachable.
    ``info["recovered"]`` says whether the retry was used.

    In the last three cases the input is :func:`fallback_input` (the shifted previous
    plan's first input, clipped; or keep steering and brake) and ``info["fallback"]`` is
    ``True``; ``info["solver_status"]`` keeps the solver's own text and ``info["error"]``
    an exception's message.
    """

    name = "lpvmpc"
    solver = "none"

    def __init__(self, problem: ControlProblem, activation_band: float | None = None,
                 schedule_relaxation: float | None = None, reference_retry: bool | None = None) -> None:
        self.problem = problem
        self.algorithm = Algorithm1(problem, activation_band, schedule_relaxation)
        if reference_retry is None:
            reference_retry = bool(problem.mpc.extra.get("reference_retry", True))
        self.reference_retry = reference_retry
        self.last_data: QPData | None = None

    def reset(self) -> None:
        """Forget the previous plan; the next :meth:`step` starts like ``k = 0``."""
        self.algorithm.reset()

    def backup_solver(self):
        """Problem 2 through CVXPY and Clarabel, built on first use (a failed OSQP solve).

        OSQP, first order, can stall at its iteration cap on a QP that an interior-point
        method solves in a dozen iterations; the step then re-solves the *same data* with
        Clarabel before falling back, and says so in ``info["backup_solver"]``. A separate
        problem object keeps the OSQP problem's canonicalisation cached.
        """
        if getattr(self, "_backup", None) is None:
            from .lpvmpc import LPVMPC

            self._backup = LPVMPC(self.problem, solver="clarabel", reference_retry=False)
        return self._backup

    def solve_qp(self, data: QPData) -> SolveResult:  # pragma: no cover - abstract
        """Solve Problem 2 for ``data``."""
        raise NotImplementedError

    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """One sample of Algorithm 1: schedule, solve Problem 2, return ``u_{0|k}`` (or a fallback)."""
        z = np.asarray(z, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        try:
            if not (np.all(np.isfinite(z)) and np.all(np.isfinite(u_prev))):
                raise ValueError("measured state or previous input is not finite")
            data = self.algorithm.data(k, z, u_prev)
        except Exception as exc:  # noqa: BLE001 - a failed step must not end the loop
            return self._fallback("fallback", {"error": str(exc)}, z, u_prev)
        self.last_data = data
        backup = None
        solver_time = 0.0  # the solver's own time over every solve of this step

        def timed(result: SolveResult) -> SolveResult:
            nonlocal solver_time
            solver_time += float(result.info.get("solver_time_s") or 0.0)
            return result

        try:
            result = timed(self.solve_qp(data))
            recovered = False
            if result.status == "solver_error" and self.solver != "clarabel":
                retry = timed(self.backup_solver().solve_qp(data))
                if retry.status in SOLVED:
                    result, backup = retry, "clarabel"
            if result.status == "infeasible" and self.reference_retry:
                data = self.algorithm.reference_data(data)
                retry = timed(self.solve_qp(data))
                if retry.status in SOLVED:
                    result, recovered = retry, True
                    self.last_data = data
                    self.algorithm.used_schedule = data.schedule
        except Exception as exc:  # noqa: BLE001
            return self._fallback("solver_error", {"error": str(exc), "solver_time_s": solver_time}, z, u_prev)
        info = dict(result.info)
        info["solver_time_s"] = solver_time
        info["recovered"] = recovered
        info["backup_solver"] = backup
        info["active_obstacle_rows"] = int(data.obs_active.sum())
        if (result.status in SOLVED and result.states is not None and result.inputs is not None
                and np.all(np.isfinite(result.states)) and np.all(np.isfinite(result.inputs))):
            u = clip_input(result.inputs[0], u_prev, self.problem)
            self.algorithm.accept(result.states, result.inputs)
            info["fallback"] = False
            return ControlStep(u=u, status=result.status, predicted_states=result.states,
                               predicted_inputs=result.inputs, info=info)
        status = "infeasible" if result.status == "infeasible" else "solver_error"
        return self._fallback(status, info, z, u_prev)

    def _fallback(self, status: str, info: dict, z: np.ndarray, u_prev: np.ndarray):
        if not np.all(np.isfinite(u_prev)):
            u_prev = np.zeros(2)
        z_safe = np.where(np.isfinite(z), z, 0.0)
        u, states, inputs = self.algorithm.fallback(z_safe, u_prev)
        info = dict(info)
        info["fallback"] = True
        return ControlStep(u=u, status=status, predicted_states=states, predicted_inputs=inputs, info=info)
