r"""Nonlinear MPC: Problem 1 (eq. 11a-e) as a CasADi ``Opti`` problem solved by IPOPT.

Problem 1, at sample ``k``, with the window ``z_ref_{0..N|k}`` of the reference:

.. math::

    \min_{U}\ & \|z_{N|k} - z^{ref}_{N|k}\|_P^2
        + \sum_{i=0}^{N-1} \|z_{i|k} - z^{ref}_{i|k}\|_Q^2 + \|u_{i|k}\|_R^2   && (11a)\\
    \text{s.t. } & z_{i+1|k} = z_{i|k} + t_s f(z_{i|k}, u_{i|k}),\ i = 0..N-1   && (11b)\\
    & z_{0|k} = z_k                                                            && (11c)\\
    & z_{i|k} \in \mathcal{Z}_{i|k},\ i = 1..N                                 && (11d)\\
    & u_{i|k} \in \mathcal{U},\ i = 0..N-1                                     && (11e)

* (11b) is the paper's forward Euler step (``discretization = "euler"``). With
  ``"zoh"`` it is replaced by RK4 over the sample with the input held, in
  :func:`prediction_substeps` sub-steps chosen from ``vx_min``, the lowest speed the
  prediction may reach, so the integrator is stable at every admissible speed (one
  RK4 step per sample is unstable below about 7.7 m/s at ``ts = 0.05 s``;
  docs/paper-notes.md, euler-low-speed).
* (11d) holds for ``i = 1..N`` only: ``z_{0|k}`` is the measured state, fixed by (11c),
  and no decision can change it. ``Z_{i|k}`` is the state box of Table II (``vx``,
  ``|vy|``, ``|omega|``, the heading as ``|psi|`` or ``|psi - psi_ref|`` per
  ``heading_bound``, the position box ``problem.position_bounds``), the road
  half-spaces of eq. (6) and one circle of eq. (7) per obstacle.
* (11e) is the input box of Table II and the rate limits of Sec. IV, the first of
  them against the input applied at the previous sample (docs/paper-notes.md, rate-limits).

Design (decided once, documented here, tested in ``tests/test_nmpc.py``)
----------------------------------------------------------------------
**Built once.** The ``Opti`` problem is constructed in ``__init__`` (counted by
:attr:`NMPC.builds`) and turned into two CasADi functions with ``opti.to_function``:
one cold-start IPOPT (first step) and one with IPOPT's warm-start options. A step
only sets numbers: initial state, reference window, road half-spaces, obstacle data
and the previous input are ``opti.parameter``\ s.

**Obstacles.** One parameter slot per obstacle and predicted step, so the structure never
changes: the centre ``c_{i|k}`` of obstacle ``j`` at step ``i`` is where it is at
``t = (k + i) ts`` (:meth:`mpcbook.constraints.Obstacle.centers_over_horizon`; the same
centre at every step for a static obstacle). An obstacle farther from the car than the
horizon can reach (``(N + 1) ts`` times the larger of the car's and the reference's speed,
plus the radius and the road width) at every one of its predicted positions gets radius 0
at its true centres: its rows then only ask the plan to stay half a chord (plus the
deviation below) away from centres it cannot reach, so they are inactive and cost a few
cheap rows per step.

**Sampling margin** (``mpc.sampling_margin``, default on). Eq. (7) holds only at the
samples, and the car moves between them. Two effects, both in the NLP:

1. *The chord.* If both ends of a segment of length ``L`` are at distance
   ``>= sqrt(rho^2 + (L/2)^2)`` from the centre, no point of the segment is closer than
   ``rho``. Rather than bounding ``L`` from a guessed top speed, the constraint uses the
   actual predicted step length.
2. *The path off the chord.* Under the held input the continuous path leaves the
   predicted chord by about ``ts^2/2 |acc|`` for the Euler model (11b), whose chord is
   the tangent at the interval's start, or ``ts^2/8 |acc|`` for ``"zoh"`` (the sagitta
   of the parabola through both ends), with the planar acceleration ``acc`` of eq. (3)
   at the interval's start (:func:`chord_deviation`, ``delta_i`` below). This is a
   second-order estimate, not a bound: on the paper's scenario the plant's one-step
   mismatch exceeds it by at most about 4 mm (chapter 4 measures it). It is the
   effect that matters in practice: the Euler position update ignores the steering of
   the same step, so without it the NMPC steers hard while passing and the plant cuts
   the disc by about 6 cm on the paper's scenario.

So, for each sample ``i = 1..N`` and each adjacent chord::

    |p_i - c_i|^2 - |p_i - p_{i-1} - ts v|^2 / 4 >= (r + delta_{i-1})^2    (chord i-1 -> i)
    |p_i - c_i|^2 - |p_{i+1} - p_i - ts v|^2 / 4 >= (r + delta_i)^2        (chord i -> i+1; i = N: eq. 7)

(the first chord's start ``p_0`` is the measured state, which the previous step's plan
kept outside). ``c_i`` is the obstacle's centre at step ``i`` and ``v`` its velocity: a
moving obstacle's chords are those of the **relative** path ``p - c``, whose step is the
car's step minus the obstacle's ``ts v`` (``v = 0``: a static obstacle, the rows above
without it). The centre moves linearly, so the relative path leaves its chord by as much
as the car's path leaves its own, and ``delta_i`` is unchanged. With
``sampling_margin = False`` only eq. (7) itself is imposed at each ``c_i`` (the paper as
written). ``r`` is the obstacle radius plus ``mpc.safety_margin``.

**Which side.** The circle makes Problem 1 non-convex: IPOPT converges to the side
its initial guess lies on. The side is therefore chosen, once per obstacle, by
:func:`mpcbook.constraints.free_side` (the wider free gap between disc and road
edge, where the car meets the obstacle when it moves). Whenever an active obstacle
has a point of the initial guess beside it on the wrong side or inside its enlarged
disc (always the case at the first step the obstacle appears ahead, since the reference
runs through it), that point is moved along the road normal to the middle of the free gap. Otherwise the guess is the
shifted previous solution. The side is thus a property of the road, never luck.

**Warm start.** From the second step on, primal *and* dual (``lam_g``) start from the
previous solution shifted by one sample (the last column propagated with the
prediction model, each constraint group's multipliers shifted by one step), solved
with IPOPT's warm-start options. A guess that had to be pushed to the free side is far
from a KKT point and is solved with the cold-start options instead. IPOPT is quiet;
its tolerance is ``mpc.solver_tolerance`` (default 1e-6, tighter than the paper's
1e-4), also used as the constraint-violation tolerance; the acceptable level is the
paper's 1e-4.

**Failures** never raise out of :meth:`NMPC.step`. IPOPT's return status maps to:

* ``optimal``: ``Solve_Succeeded``;
* ``optimal_inaccurate``: ``Solved_To_Acceptable_Level``, or an iteration/time limit
  reached at a point that satisfies every constraint to ``1e-4``: the plan is used;
* ``infeasible``: ``Infeasible_Problem_Detected`` (local infeasibility);
* ``solver_error``: every other status, an exception or a non-finite result.

After ``infeasible`` or ``solver_error`` the input is the next input of the last
accepted plan (the plan shifted by the number of failed steps since), clipped to
the input bounds and rate limits around ``u_prev``. When no plan is left (failure at
the first step, or ``N`` failures in a row) the status is ``fallback``: the steering
returns towards 0 and the car brakes, both as fast as the rate limits allow. When an
obstacle that leaves no gap on either side of the road (a blocked road) is in the horizon,
a failed step brakes at once: the car keeps the last plan's steering and brakes as hard as
the rate limit allows (a panic swerve off the road is no avoidance); the status stays
IPOPT's verdict and ``info["blocked"]`` says why the input is a brake. Every applied input
is clipped to the bounds and the rate limits around ``u_prev``.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..constraints import free_side, road_halfspaces, side_gaps
from ..lpv import continuous_matrices
from ..model import dynamics, rk4_step, slip_angles
from .base import ControlProblem, ControlStep, admissible_input

__all__ = ["NMPC", "prediction_substeps", "ipopt_status", "chord_deviation", "road_parameters",
           "obstacle_parameters", "push_to_free_side", "admissible_input"]

#: IPOPT return statuses whose final point is a (possibly inaccurate) solution.
_INACCURATE = ("Solved_To_Acceptable_Level",)
_LIMITS = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded")
_INFEASIBLE = ("Infeasible_Problem_Detected",)
#: Constraint violation (m, m/s, rad) up to which a limit-stopped iterate is accepted.
_ACCEPT_VIOLATION = 1e-4


def ipopt_status(return_status: str, max_violation: float) -> str:
    """Map an IPOPT return status to one of :data:`~mpcbook.controllers.base.STATUSES`.

    Parameters
    ----------
    return_status : str
        IPOPT's ``return_status`` (CasADi ``stats()``).
    max_violation : float
        Largest constraint violation of the returned point (units of each constraint).

    Returns
    -------
    str
        ``optimal``, ``optimal_inaccurate``, ``infeasible`` or ``solver_error`` (see the
        module notes).
    """
    if return_status == "Solve_Succeeded":
        return "optimal"
    if return_status in _INACCURATE:
        return "optimal_inaccurate"
    if return_status in _LIMITS and max_violation <= _ACCEPT_VIOLATION:
        return "optimal_inaccurate"
    if return_status in _INFEASIBLE:
        return "infeasible"
    return "solver_error"


def prediction_substeps(vx_min: float, ts: float, params=None, h_lambda: float = 2.0) -> int:
    """RK4 sub-steps per sample for the ``"zoh"`` prediction, stable down to ``vx_min``.

    The lateral eigenvalues of eq. (3) are real, negative and grow like ``1 / vx``
    (about -459 and -277 1/s at 1 m/s with Table I), so the lowest admissible speed
    is the worst case (below ``v_low`` the low-speed model's stay those at ``v_low``).
    The eigenvalues are those of ``A_c(p)`` of eq. (12) at ``p = (vx_min, 0, 0, 0)``;
    requiring ``h |lambda| <= h_lambda`` with ``h = ts / n`` keeps RK4 inside its stability
    interval (``|h lambda| < 2.785`` on the real axis; at ``h lambda = -2`` the amplification is 1/3).

    Parameters
    ----------
    vx_min : float
        Lowest speed the prediction may see, m/s (Table II's lower bound).
    ts : float
        Sample time, s.
    params : VehicleParams, optional
        Table I when ``None``.
    h_lambda : float
        Largest ``h |lambda|`` allowed.

    Returns
    -------
    int
        Number of RK4 steps of length ``ts / n`` per sample, ``>= 1`` (12 for Table I,
        ``vx_min = 1 m/s``, ``ts = 0.05 s``).
    """
    A_c, _ = continuous_matrices(np.array([vx_min, 0.0, 0.0, 0.0]), params)
    lam_max = float(np.max(np.abs(np.linalg.eigvals(A_c))))
    return max(1, math.ceil(ts * lam_max / h_lambda))


def chord_deviation(z, u, mpc, vehicle=None):
    """Second-order estimate of how far the continuous path of one interval leaves its chord, m.

    Under the held input the CoG moves as ``p(t) = p_i + t v_i + t^2/2 acc_i + O(t^3)``
    with the planar acceleration ``|acc_i|^2 = a_i^2 + (vy_dot + omega vx)^2`` of eq. (3).
    The forward Euler chord (eq. 11b) is ``p_i + t v_i``: the path leaves it by up to
    ``ts^2/2 |acc_i|`` (to second order in ``ts``). An RK4 (``"zoh"``) chord joins two
    points of the path: the path leaves it by up to the parabola's sagitta ``ts^2/8 |acc_i|``.

    Parameters
    ----------
    z, u : casadi.SX or casadi.MX
        State (6) and input (2) of the interval's start.
    mpc : MPCParams
        ``ts`` and ``discretization``.
    vehicle : VehicleParams, optional
        Table I when ``None``.

    Returns
    -------
    casadi.SX or casadi.MX
        The deviation estimate, m (smooth: the norm is taken with a 5 m/s^2 floor inside the
        square root, which adds at most ``ts^2 5 / 2`` = 6 mm at ``ts = 0.05 s``).
    """
    f = dynamics(z, u, vehicle)
    lateral = f[3] + z[5] * z[2]  # vy_dot + omega vx: body-frame lateral acceleration
    longitudinal = f[2] - z[5] * z[3]  # vx_dot - omega vy = a, eq. (3c)
    factor = 0.5 if mpc.discretization == "euler" else 0.125
    eps = 5.0  # m/s^2: keeps the norm smooth near zero (IPOPT cycles with a sharp kink)
    return factor * mpc.ts**2 * ca.sqrt(longitudinal**2 + lateral**2 + eps**2)


def road_parameters(problem: ControlProblem, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Road half-spaces of eq. (6) for the predicted steps ``i = 1..N`` of a window.

    Returns
    -------
    G : numpy.ndarray, shape (2, 2 N)
        ``G_i = G[:, 2(i-1):2i]``.
    h : numpy.ndarray, shape (2, N)
        ``h_i = h[:, i-1]``; the constraint is ``G_i [X_i, Y_i] <= h_i``.
    """
    N = len(window) - 1
    G, h = np.zeros((2, 2 * N)), np.zeros((2, N))
    for i in range(1, N + 1):
        G[:, 2 * i - 2:2 * i], h[:, i - 1] = road_halfspaces(window[i, 0], window[i, 1], window[i, 4],
                                                             problem.width_right, problem.width_left)
    return G, h


def obstacle_parameters(problem: ControlProblem, radii: np.ndarray, z: np.ndarray,
                        window: np.ndarray, k: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted centres, effective radii and activity of the obstacles for the step at sample ``k``.

    An obstacle is active when its disc is within ``(N + 1) ts v + R_1 + R_2`` of the car at
    one of its predicted positions at least, ``v`` the larger of the car's and the window's
    reference speed; an inactive one keeps its true centres and gets radius 0, so its rows
    are inactive (module notes).

    Returns
    -------
    centres : numpy.ndarray, shape (M, N + 1, 2)
        Centre of obstacle ``j`` at predicted step ``i`` (``t = (k + i) ts``), m.
    radii : numpy.ndarray, shape (M,)
        Radius plus safety margin, or 0 when inactive, m.
    active : numpy.ndarray of bool, shape (M,)
    """
    M, N = len(problem.obstacles), len(window) - 1
    ts = problem.mpc.ts
    centres = np.array([ob.centers_over_horizon(k, N, ts) for ob in problem.obstacles]).reshape(M, N + 1, 2)
    speed = max(abs(z[2]), float(np.max(np.hypot(window[:, 2], window[:, 3]))))
    reach = (N + 1) * ts * speed + problem.width_left + problem.width_right
    nearest = np.min(np.hypot(centres[:, :, 0] - z[0], centres[:, :, 1] - z[1]), axis=1)  # (M,), empty for M = 0
    active = nearest - radii <= reach
    return centres, np.where(active, radii, 0.0), active


def push_to_free_side(Zg: np.ndarray, window: np.ndarray, problem: ControlProblem, radii: np.ndarray,
                      sides: tuple[int, ...], active: np.ndarray, centres: np.ndarray | None = None) -> bool:
    """Move guessed positions beside an active obstacle to the middle of its free gap (in place).

    A sample ``i >= 1`` of ``Zg`` (6 x N+1) is *beside* obstacle ``j`` when its along-road
    distance from the centre (in the frame of its reference point) is below the enlarged
    radius ``R = sqrt(r^2 + (L/2)^2)``, ``L`` the step of the path relative to the obstacle;
    it is *wrong* when it lies inside that disc or on the other side. Such a point moves
    along the road normal to the middle between the disc and the free side's road edge.
    ``centres`` (M, N + 1, 2), m, are the obstacles' centres at the steps (a moving
    obstacle's predicted positions, :func:`obstacle_parameters`); default: the centres at
    ``t = 0``. Returns whether any point moved.
    """
    moved = False
    ts = problem.mpc.ts
    for j in np.flatnonzero(active):
        ob, side = problem.obstacles[j], sides[j]
        for i in range(1, Zg.shape[1]):
            X_r, Y_r, psi_r = window[i, 0], window[i, 1], window[i, 4]
            c = ob.center if centres is None else centres[j, i]
            t = np.array([math.cos(psi_r), math.sin(psi_r)])
            n = side * np.array([-math.sin(psi_r), math.cos(psi_r)])
            step = Zg[0:2, i] - Zg[0:2, i - 1]
            if ob.moving:  # the step of the path relative to the obstacle
                step = step - ts * ob.velocity
            step_len = np.hypot(*step)
            R = math.sqrt(radii[j] ** 2 + (step_len / 2) ** 2)
            d = Zg[0:2, i] - c
            along, lateral = float(t @ d), float(n @ d)
            if abs(along) >= R:
                continue
            needed = math.sqrt(R**2 - along**2)
            if lateral >= needed:
                continue
            # the free side's road edge, measured from the centre along n
            edge = (problem.width_left if side > 0 else problem.width_right) - float(
                n @ (c - np.array([X_r, Y_r])))
            target = 0.5 * (needed + edge) if edge > needed else needed
            Zg[0:2, i] += (target - lateral) * n
            moved = True
    return moved


class NMPC:
    """Problem 1 (eq. 11a-e) with CasADi ``Opti`` and IPOPT, built once, warm-started.

    Parameters
    ----------
    problem : ControlProblem
        Reference, road widths, obstacles, Table I/II parameters and options.
    max_iter : int
        IPOPT iteration limit per step.
    ipopt_options : dict, optional
        Extra CasADi/IPOPT options (``"ipopt.<name>"``), applied to both solvers.

    Attributes
    ----------
    builds : int
        Class-wide count of ``Opti`` problems constructed (one per controller).
    sides : tuple of int
        Pass side of each obstacle, ``+1`` left, ``-1`` right (:func:`free_side`).
    last_guess : dict
        The initial guess handed to IPOPT at the last step: ``x0``, ``lam_g0``, ``kind``
        (``"cold"``, ``"shifted"`` or ``"pushed"``).
    """

    name = "nmpc"
    solver = "ipopt"
    builds = 0

    def __init__(self, problem: ControlProblem, *, max_iter: int = 200,
                 ipopt_options: dict | None = None) -> None:
        self.problem = problem
        mpc = problem.mpc
        _validate(problem)
        self.N = int(mpc.horizon)
        self.n_obs = len(problem.obstacles)
        self.radii = np.array([ob.radius + mpc.safety_margin for ob in problem.obstacles])
        self.sides = tuple(free_side(ob, problem.reference, problem.width_right, problem.width_left,
                                     mpc.safety_margin, ts=mpc.ts) for ob in problem.obstacles)
        # obstacles that leave no gap on either side of the road: a failed step brakes for them
        self.blocking = np.array([max(side_gaps(ob, problem.reference, problem.width_right, problem.width_left,
                                                mpc.safety_margin, ts=mpc.ts)) < 0.0
                                  for ob in problem.obstacles], dtype=bool)
        self.substeps = 1 if mpc.discretization == "euler" else prediction_substeps(
            mpc.vx_min, mpc.ts, problem.vehicle)
        self.model_step = self._prediction_model()
        self._build(max_iter, ipopt_options or {})
        self._plan: tuple[np.ndarray, np.ndarray] | None = None  # last accepted (X, U)
        self._duals: np.ndarray | None = None
        self._plan_age = 0  # samples since the last accepted plan
        self.last_guess: dict = {}

    # ------------------------------------------------------------------ model
    def _prediction_model(self) -> ca.Function:
        """``z_{i+1} = F(z_i, u_i)``: eq. (11b) (Euler) or RK4 sub-steps (zoh)."""
        mpc, veh = self.problem.mpc, self.problem.vehicle
        z, u = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
        if mpc.discretization == "euler":
            z_next = z + mpc.ts * dynamics(z, u, veh)  # eq. (11b)
        else:
            z_next = z
            for _ in range(self.substeps):
                z_next = rk4_step(z_next, u, mpc.ts / self.substeps, veh)
        return ca.Function("F", [z, u], [z_next], ["z", "u"], ["z_next"])

    # ------------------------------------------------------------------ build
    def _build(self, max_iter: int, extra: dict) -> None:
        NMPC.builds += 1
        mpc, N, M = self.problem.mpc, self.N, self.n_obs
        opti = ca.Opti()
        self._groups: list[tuple[str, int, int, int]] = []  # name, start, size, rows per step

        # ---- decision variables: Z = [z_0 .. z_N] (6 x N+1), U = [u_0 .. u_{N-1}] (2 x N)
        Z = opti.variable(6, N + 1)
        U = opti.variable(2, N)
        pos = Z[0:2, :]  # (X, Y) of every predicted sample

        # ---- parameters: everything a step changes
        z_k = opti.parameter(6)  # measured state, eq. (11c)
        z_ref = opti.parameter(6, N + 1)  # reference window z_ref_{0..N|k}
        u_prev = opti.parameter(2)  # input applied at k - 1 (rate limit, Sec. IV)
        road_G = opti.parameter(2, 2 * N)  # eq. (6): G_i = road_G[:, 2i:2i+2] for i = 1..N
        road_h = opti.parameter(2, N)
        Mp = max(M, 1)
        obs_c = opti.parameter(2, (N + 1) * Mp)  # eq. (7): centre of obstacle j at step i in column i Mp + j
        obs_r = opti.parameter(1, Mp)  # radius + safety margin (0 = inactive)

        # ---- objective, eq. (11a)
        Q, R, P = (ca.DM(np.diag(w)) for w in (mpc.Q, mpc.R, mpc.P))
        cost = 0
        for i in range(N):
            e = Z[:, i] - z_ref[:, i]
            cost += ca.bilin(Q, e, e) + ca.bilin(R, U[:, i], U[:, i])
        e_N = Z[:, N] - z_ref[:, N]
        cost += ca.bilin(P, e_N, e_N)
        opti.minimize(cost)

        # ---- dynamics, eq. (11b), and initial condition, eq. (11c)
        self._subject_to(opti, "initial", Z[:, 0] == z_k, rows=0)  # eq. (11c)
        F_N = self.model_step.map(N)
        self._subject_to(opti, "dynamics", ca.vec(Z[:, 1:]) == ca.vec(F_N(Z[:, :-1], U)), rows=6)  # eq. (11b)

        # ---- path constraints on the states, eq. (11d), i = 1..N
        X_lo, X_hi, Y_lo, Y_hi = self.problem.position_bounds
        z_lo = np.array([X_lo, Y_lo, mpc.vx_min, -mpc.vy_max, -mpc.psi_max, -mpc.omega_max])
        z_hi = np.array([X_hi, Y_hi, mpc.vx_max, mpc.vy_max, mpc.psi_max, mpc.omega_max])
        heading = Z[4, 1:] - z_ref[4, 1:] if mpc.heading_bound == "relative" else Z[4, 1:]
        bounded_states = ca.vertcat(Z[0:4, 1:], heading, Z[5, 1:])
        self._subject_to(opti, "state_box", opti.bounded(_vec(z_lo, N), ca.vec(bounded_states), _vec(z_hi, N)), rows=6)
        road = ca.horzcat(*[ca.mtimes(road_G[:, 2 * i:2 * i + 2], pos[:, i + 1]) for i in range(N)])
        self._subject_to(opti, "road", ca.vec(road) <= ca.vec(road_h), rows=2)  # eq. (6)
        if M:
            # deviation of the continuous path from the chord of interval i (sampling margin)
            zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
            dev_fn = ca.Function("dev", [zs, us], [chord_deviation(zs, us, mpc, self.problem.vehicle)])
            dev = dev_fn.map(N)(Z[:, :-1], U) if mpc.sampling_margin else None
            rows = []
            for i in range(1, N + 1):
                for j, ob in enumerate(self.problem.obstacles):
                    d2 = ca.sumsqr(pos[:, i] - obs_c[:, i * Mp + j])  # centre at step i
                    r = obs_r[0, j]
                    if mpc.sampling_margin:  # chords i-1 -> i and i -> i+1 (none after N)
                        back = ca.sumsqr(self._relative_step(pos[:, i] - pos[:, i - 1], ob)) / 4
                        rows.append(d2 - back - (r + dev[i - 1]) ** 2)
                        if i < N:
                            ahead = ca.sumsqr(self._relative_step(pos[:, i + 1] - pos[:, i], ob)) / 4
                            rows.append(d2 - ahead - (r + dev[i]) ** 2)
                        else:
                            rows.append(d2 - r**2)  # eq. (7) at the last sample
                    else:
                        rows.append(d2 - r**2)  # eq. (7)
            per_step = M * (2 if mpc.sampling_margin else 1)
            self._subject_to(opti, "obstacles", ca.vertcat(*rows) >= 0, rows=per_step)

        # optional path constraint: the slip-angle bound (not in the paper), |alpha| <= slip_limit, smooth in
        # the plan (at every speed: the low-speed model below v_low): the front axle at (z_i, u_i),
        # i = 0..N-1 (the applied input included), the rear at z_i, i = 1..N (its slip at z_0 is the
        # measured state's, beyond the plan's reach)
        if mpc.slip_limit > 0.0:
            before, after, u_rows = ([V[r, cols] for r in range(V.shape[0])]
                                     for V, cols in ((Z, slice(0, N)), (Z, slice(1, N + 1)), (U, slice(0, N))))
            alpha_f, _ = slip_angles(before, u_rows, self.problem.vehicle)
            _, alpha_r = slip_angles(after, u_rows, self.problem.vehicle)
            limit = np.full(N, mpc.slip_limit)
            self._subject_to(opti, "slip_front", opti.bounded(-limit, ca.vec(alpha_f), limit), rows=1)
            self._subject_to(opti, "slip_rear", opti.bounded(-limit, ca.vec(alpha_r), limit), rows=1)

        # ---- inputs, eq. (11e): bounds (Table II) and rate limits (Sec. IV)
        u_lo, u_hi = _vec(mpc.input_lower, N), _vec(mpc.input_upper, N)
        self._subject_to(opti, "input_box", opti.bounded(u_lo, ca.vec(U), u_hi), rows=2)
        dU = ca.horzcat(U[:, 0] - u_prev, U[:, 1:] - U[:, :-1])
        du_max = _vec(mpc.input_rate, N)
        self._subject_to(opti, "input_rate", opti.bounded(-du_max, ca.vec(dU), du_max), rows=2)
        assert self._groups[-1][1] + self._groups[-1][2] == opti.ng

        # ---- solver: IPOPT, quiet; cold and warm-start variants of the same problem
        base = {"print_time": False, "expand": True, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": mpc.solver_tolerance, "ipopt.constr_viol_tol": mpc.solver_tolerance,
                "ipopt.acceptable_tol": 1e-4, "ipopt.max_iter": int(max_iter), **extra}
        warm = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                "ipopt.warm_start_slack_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
                "ipopt.mu_init": 1e-4}
        inputs = [z_k, z_ref, u_prev, road_G, road_h, obs_c, obs_r, opti.x, opti.lam_g]
        outputs = [opti.x, opti.lam_g, opti.f, opti.g, opti.lbg, opti.ubg]
        opti.solver("ipopt", base)
        self._solve_cold = opti.to_function("nmpc_cold", inputs, outputs)
        opti.solver("ipopt", {**base, **warm})
        self._solve_warm = opti.to_function("nmpc_warm", inputs, outputs)
        self.opti, self.nx, self.ng = opti, opti.nx, opti.ng

    def _relative_step(self, step, ob):
        """A chord of the path relative to the obstacle: the car's step minus the obstacle's ``ts v``."""
        if not ob.moving:
            return step
        return step - ca.DM(self.problem.mpc.ts * ob.velocity)

    def _subject_to(self, opti: ca.Opti, name: str, constraint, rows: int) -> None:
        """Add one constraint group and remember its slice of ``lam_g`` for the dual shift."""
        start = opti.ng
        opti.subject_to(constraint)
        self._groups.append((name, start, opti.ng - start, rows))

    # ------------------------------------------------------------------ step
    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """Solve Problem 1 at sample ``k`` from the measured state ``z``; never raises.

        Parameters
        ----------
        k : int
            Sample index (selects the reference window).
        z : numpy.ndarray, shape (6,)
            Measured state ``[X, Y, vx, vy, psi, omega]``.
        u_prev : numpy.ndarray, shape (2,)
            Input applied at ``k - 1`` (zero at ``k = 0``), rad and m/s^2.

        Returns
        -------
        ControlStep
            Input, status, the plan and solver details.
        """
        z = np.asarray(z, dtype=float).reshape(6)
        u_prev = np.asarray(u_prev, dtype=float).reshape(2)
        window = self.problem.window(k)
        params, active, centres = self._parameters(k, z, window, u_prev)
        x0, lam0, kind = self._initial_guess(z, window, active, centres)
        self.last_guess = {"x0": x0, "lam_g0": lam0, "kind": kind}
        solve = self._solve_warm if kind == "shifted" else self._solve_cold
        info: dict = {"warm_start": kind, "active_obstacles": np.flatnonzero(active).tolist(),
                      "sides": list(self.sides)}
        status, x, lam = self._solve(solve, params, x0, lam0, info)
        if status in ("optimal", "optimal_inaccurate"):
            Zp, Up = self._unpack(x)
            self._plan, self._duals, self._plan_age = (Zp, Up), lam, 0
            u = Up[:, 0]
        else:
            self._plan_age += 1
            if np.any(active & self.blocking):  # (empty without obstacles)
                # a blocked road in the horizon: no plan can pass, so brake as hard as the limits
                # allow and keep the steering of the last plan (it held the road); the status stays
                # IPOPT's verdict (infeasible / solver_error)
                steer = self._plan[1][0, min(self._plan_age, self.N - 1)] if self._plan is not None else 0.0
                u = np.array([steer, self.problem.mpc.a_min])
                Zp, Up = np.repeat(z[:, None], self.N + 1, axis=1), np.repeat(u[:, None], self.N, axis=1)
                info["blocked"] = True
            elif self._plan is not None and self._plan_age < self.N:
                Zp, Up = self._plan[0][:, self._plan_age:], self._plan[1][:, self._plan_age:]
                Zp = np.hstack([Zp, np.repeat(Zp[:, -1:], self._plan_age, axis=1)])
                Up = np.hstack([Up, np.repeat(Up[:, -1:], self._plan_age, axis=1)])
                u = Up[:, 0]
            else:
                status = "fallback"
                u = np.array([0.0, self.problem.mpc.a_min])
                Zp, Up = np.repeat(z[:, None], self.N + 1, axis=1), np.repeat(u[:, None], self.N, axis=1)
        info["plan_age"] = self._plan_age
        return ControlStep(u=admissible_input(u, u_prev, self.problem.mpc), status=status, predicted_states=Zp.T.copy(),
                           predicted_inputs=Up.T.copy(), info=info)

    def solve_once(self, k: int, z: np.ndarray, u_prev: np.ndarray, states_guess: np.ndarray | None = None,
                   inputs_guess: np.ndarray | None = None) -> ControlStep:
        """One cold IPOPT solve of Problem 1 from a given initial guess, for inspection.

        Unlike :meth:`step` it neither reads nor changes the warm-start memory, applies no
        free-side push and no fallback: the returned plan is IPOPT's last iterate.

        Parameters
        ----------
        k : int
            Sample index (selects the reference window).
        z : numpy.ndarray, shape (6,)
            Measured state.
        u_prev : numpy.ndarray, shape (2,)
            Input applied at ``k - 1``.
        states_guess : numpy.ndarray, shape (N + 1, 6), optional
            Initial guess of the states (default: the reference window).
        inputs_guess : numpy.ndarray, shape (N, 2), optional
            Initial guess of the inputs (default: zero).

        Returns
        -------
        ControlStep
            ``u`` is the plan's first input (clipped as in :meth:`step`).
        """
        z = np.asarray(z, dtype=float).reshape(6)
        u_prev = np.asarray(u_prev, dtype=float).reshape(2)
        window = self.problem.window(k)
        params, active, _ = self._parameters(k, z, window, u_prev)
        Zg = (window if states_guess is None else np.asarray(states_guess, dtype=float)).T.copy()
        Ug = np.zeros((2, self.N)) if inputs_guess is None else np.asarray(inputs_guess, dtype=float).T
        Zg[:, 0] = z
        x0 = np.concatenate([Zg.ravel(order="F"), Ug.ravel(order="F")])
        info: dict = {"warm_start": "given", "active_obstacles": np.flatnonzero(active).tolist(),
                      "sides": list(self.sides)}
        status, x, _ = self._solve(self._solve_cold, params, x0, np.zeros(self.ng), info)
        Zp, Up = self._unpack(x if x is not None else x0)
        return ControlStep(u=admissible_input(Up[:, 0], u_prev, self.problem.mpc), status=status,
                           predicted_states=Zp.T.copy(), predicted_inputs=Up.T.copy(), info=info)

    def _solve(self, solve: ca.Function, params: list, x0: np.ndarray, lam0: np.ndarray, info: dict):
        """Call IPOPT; fill ``info``; return ``(status, x, lam_g)`` (``x`` None after an exception)."""
        x = lam = None
        try:
            t0 = time.perf_counter()
            out = solve(*params, x0, lam0)
            info["solver_time_s"] = time.perf_counter() - t0  # the CasADi call: IPOPT and its callbacks
            x, lam, f, g, lbg, ubg = (np.asarray(v, dtype=float).ravel() for v in out)
            stats = solve.stats()
            violation = float(np.max(np.concatenate([lbg - g, g - ubg, [0.0]])))
            return_status = str(stats.get("return_status", "unknown"))
            finite = np.all(np.isfinite(x)) and np.all(np.isfinite(lam))
            status = ipopt_status(return_status, violation) if finite else "solver_error"
            tight = (np.abs(g - lbg) <= 1e-6) | (np.abs(g - ubg) <= 1e-6)
            info.update(return_status=return_status, iterations=int(stats.get("iter_count", -1)),
                        objective=float(f[0]), max_violation=violation,
                        active_constraints={name: int(np.count_nonzero(tight[start:start + size]))
                                            for name, start, size, rows in self._groups
                                            if rows and name != "dynamics"})
        except Exception as err:  # noqa: BLE001  (CasADi raises RuntimeError on some failures)
            status, info["return_status"], info["error"] = "solver_error", "exception", str(err)
        return status, x, lam

    # ------------------------------------------------------------------ pieces of a step
    def _parameters(self, k: int, z: np.ndarray, window: np.ndarray, u_prev: np.ndarray):
        """Numerical values of every ``opti.parameter``, which obstacles are active, and their
        predicted centres (M, N + 1, 2)."""
        G, h = road_parameters(self.problem, window)
        predicted, r, active = obstacle_parameters(self.problem, self.radii, z, window, k)  # (M = 0: empty)
        Mp = max(self.n_obs, 1)  # one slot of radius 0 without obstacles
        centres, radii = np.zeros((2, self.N + 1, Mp)), np.zeros((1, Mp))
        centres[:, :, :self.n_obs], radii[0, :self.n_obs] = predicted.transpose(2, 1, 0), r
        return [z, window.T, u_prev, G, h, centres.reshape(2, -1), radii], active, predicted

    def _initial_guess(self, z: np.ndarray, window: np.ndarray, active: np.ndarray, centres: np.ndarray):
        """``(x0, lam_g0, kind)``: shifted previous solution, else the reference; then pushed."""
        if self._plan is None or self._plan_age + 1 >= self.N:
            Zg, Ug = window.T.copy(), np.zeros((2, self.N))
            lam = np.zeros(self.ng)
            kind = "cold"
        else:
            shift = self._plan_age + 1
            Zp, Up = self._plan
            Ug = np.hstack([Up[:, shift:], np.repeat(Up[:, -1:], min(shift, self.N), axis=1)])[:, :self.N]
            Zg = Zp[:, shift:]
            while Zg.shape[1] < self.N + 1:  # the plan's end propagated, its last input held
                Zg = np.hstack([Zg, np.asarray(self.model_step(Zg[:, -1], Up[:, -1])).reshape(6, 1)])
            lam = self._shift_duals(self._duals, shift)
            kind = "shifted"
        Zg[:, 0] = z
        if push_to_free_side(Zg, window, self.problem, self.radii, self.sides, active, centres):
            kind = "pushed" if kind == "shifted" else kind
        return np.concatenate([Zg.ravel(order="F"), Ug.ravel(order="F")]), lam, kind

    def _shift_duals(self, lam: np.ndarray, shift: int) -> np.ndarray:
        """Shift each constraint group's multipliers by ``shift`` steps (last step repeated)."""
        out = lam.copy()
        for _, start, size, rows in self._groups:
            if rows == 0:
                continue
            block = lam[start:start + size].reshape(-1, rows)
            s = min(shift, block.shape[0] - 1)
            out[start:start + size] = np.vstack([block[s:], np.repeat(block[-1:], s, axis=0)]).ravel()
        return out

    def _unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n_z = 6 * (self.N + 1)
        return x[:n_z].reshape(6, self.N + 1, order="F"), x[n_z:].reshape(2, self.N, order="F")


def _vec(v: np.ndarray, n: int) -> np.ndarray:
    """Per-step bounds ``v`` repeated for ``n`` steps, stacked step after step."""
    return np.tile(np.asarray(v, dtype=float), n)


def _validate(problem: ControlProblem) -> None:
    """One-line errors naming the field for inputs the NLP cannot use (``MPCParams`` checks its own fields)."""
    ref = np.asarray(problem.reference)
    if ref.ndim != 2 or ref.shape[1] != 6 or not np.all(np.isfinite(ref)):
        raise ValueError("reference: must be a finite (n, 6) array of [X, Y, vx, vy, psi, omega]")
    if not (problem.width_right > 0 and problem.width_left > 0):
        raise ValueError("width_right/width_left: road widths must be > 0")
    if any(not ob.radius > 0 for ob in problem.obstacles):
        raise ValueError("obstacle.radius: must be > 0")
