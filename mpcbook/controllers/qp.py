r"""Problem 2 (eq. 14a-e) at one sample, stage by stage: the one description every backend solves.

At sample ``k`` the LPVMPC solves, with ``i = 0..N-1`` the stages and the predicted states
``z_0..z_N`` relative to the measured position (see *Frame* below):

.. math::

    \min_{z, u, s, t}\ & \sum_{i=0}^{N} \|z_i - z^{ref}_i\|_{W_i}^2 + \sum_{i=0}^{N-1} \|u_i\|_R^2
        + \rho_1 \textstyle\sum s + \rho_2 \sum s^2 + \rho_{tr} \sum t
        && (14a),\ W_i = Q,\ W_N = P\\
    \text{s.t.}\ & z_{i+1} = A_i z_i + B_i u_i + c_i && (14b)\\
    & z_0 = z_k && (14c)\\
    & \underline{m} \le (v_x, v_y, \psi - \psi^{ref}_{h}, \omega)_i \le \overline m,\ (X, Y)_i \in \text{box},
      \ c_{2,i} \le n_i^\top (X, Y)_i \le c_{1,i},\ i = 1..N && (14d), \text{ eq. (6)}\\
    & a_{j,i} X_i + b_{j,i} Y_i \ge c_{j,i} - s_{j,i},\ s \ge 0 && (14d), \text{ eq. (8)}\\
    & u_i \in \mathcal U,\ |u_i - u_{i-1}| \le \Delta u_{max},\ u_{-1} = u_{k-1} && (14e), \text{ Sec. IV}\\
    & |(v_x, v_y, \psi)_i - \bar z_i| \le r + t,\ i = 1..N-1,\quad |\delta_i - \bar\delta_i| \le r_\delta + t
      && \text{(trust region, optional)}

With ``slip_limit = L > 0`` (not in the paper) Problem 2 also bounds the slip angles of Sec. II-A
along the plan, written with the scheduled speed ``\bar v_i`` in place of ``vx`` (so they are linear
and Problem 2 stays a QP):

.. math::

    |\delta_i - (v_{y,i} + l_f \omega_i) / \bar v_i| \le L,\ i = 0..N-1,\qquad
    |(l_r \omega_i - v_{y,i}) / \bar v_i| \le L,\ i = 1..N \qquad \text{(slip bound, optional)}

with ``\bar v_i`` the scheduled speed of predicted state ``i`` (:func:`slip_speeds`): front slip at
every stage (the applied input's included), rear slip at every predicted state (at ``z_0`` it is
the measurement's). The NMPC imposes the same rows with the plan's own ``vx``.

``psi_ref_h`` is ``psi_ref`` with ``heading_bound = "relative"`` and 0 with ``"absolute"``; the
slack ``s`` exists in ``soft`` mode only (``hard`` is the paper as written), ``t`` with a soft
trust region only. Inactive obstacle rows read ``0 X + 0 Y >= -1`` so the structure never
changes. The affine term ``c_i`` is zero for the paper's embedding.

Two objects describe the problem:

* :class:`QPLayout`: what the controller fixes once (sizes, weights, bounds, which optional
  groups exist), derived from the :class:`~mpcbook.controllers.base.ControlProblem` in one place;
* :class:`StageQP`: the numbers of one sample (``A_i, B_i, c_i``, reference, road and obstacle
  rows, the trust region's centre), built by :mod:`.algorithm1`.

A backend (:mod:`.backends`) turns the pair into a solver's form and returns a
:class:`QPSolution`; every backend is tested to give the readable CVXPY problem's solution.

Frame
-----
Problem 2 is invariant to a translation of ``(X, Y)``: no prediction model has an ``X`` or ``Y``
column, and every other position term (reference, road and obstacle rows, the box) is affine.
:class:`StageQP` is therefore posed relative to the measured position ``(X_k, Y_k)``
(:attr:`StageQP.origin`). On the paper's map (``X`` up to 150 m) the objective's linear term
``-2 Q z_ref`` is about 1e3 and its value about -1e6 in absolute coordinates, and the relative
tolerances of OSQP and Clarabel leave the inputs determined only to about 1e-3; centred, both
agree to 1e-9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .base import ControlProblem

__all__ = ["QPLayout", "StageQP", "QPSolution", "TRUST_STATES", "slip_speeds"]

#: State columns of the trust region: vx, vy, psi.
TRUST_STATES = (2, 3, 4)


@dataclass(frozen=True)
class QPLayout:
    """What Problem 2 keeps fixed in one closed loop (sizes, weights, bounds, optional groups).

    Attributes
    ----------
    horizon : int
        ``N``.
    n_obs : int
        Number of obstacles (rows per stage of eq. 8).
    soft : bool
        Obstacle rows relaxed by a slack (``obstacle_constraint = "soft"``, with obstacles).
    W : numpy.ndarray, shape (N + 1, 6)
        State weights per stage: ``Q`` for ``i < N``, ``P`` for ``i = N`` (14a).
    Rw : numpy.ndarray, shape (N, 2)
        Input weights ``R`` per stage.
    slack_l1, slack_l2 : float
        ``rho_1`` (1/m) and ``rho_2`` (1/m^2).
    motion_lower, motion_upper : numpy.ndarray, shape (4,)
        Bounds of ``(vx, vy, psi or psi - psi_ref, omega)`` (Table II), m/s, m/s, rad, rad/s.
    heading_relative : bool
        ``heading_bound = "relative"``.
    box_finite : tuple of bool
        Which of ``[X_min, X_max, Y_min, Y_max]`` are finite (infinite ones are left out).
    input_lower, input_upper, input_rate : numpy.ndarray, shape (2,)
        Table II's input box and Sec. IV's rate limits.
    trust_region : float
        Radius on ``psi`` and ``delta`` (rad); 0 means no trust-region group.
    trust_speed : float
        Radius on ``vx`` and ``vy`` (m/s).
    trust_soft : bool
        Trust region with a penalised slack ``t >= 0``.
    trust_weight : float
        ``rho_tr``.
    slip_limit : float
        ``L`` of the slip bound, rad; 0 means no slip rows.
    l_f, l_r : float
        The axle distances of the slip angles, m (Table I).
    v_low : float
        The low-speed model's band, m/s (:attr:`mpcbook.params.VehicleParams.v_low`).
    """

    horizon: int
    n_obs: int
    soft: bool
    W: np.ndarray = field(repr=False)
    Rw: np.ndarray = field(repr=False)
    slack_l1: float
    slack_l2: float
    motion_lower: np.ndarray = field(repr=False)
    motion_upper: np.ndarray = field(repr=False)
    heading_relative: bool
    box_finite: tuple[bool, bool, bool, bool]
    input_lower: np.ndarray = field(repr=False)
    input_upper: np.ndarray = field(repr=False)
    input_rate: np.ndarray = field(repr=False)
    trust_region: float
    trust_speed: float
    trust_soft: bool
    trust_weight: float
    slip_limit: float = 0.0
    l_f: float = 1.04
    l_r: float = 1.4
    v_low: float = 1.0

    @classmethod
    def from_problem(cls, problem: ControlProblem) -> QPLayout:
        """The layout of Problem 2 for a scenario's :class:`ControlProblem` (``problem.mpc``)."""
        mpc, N = problem.mpc, problem.mpc.horizon
        n_obs = len(problem.obstacles)
        W = np.vstack([np.tile(np.asarray(mpc.Q, float), (N, 1)), np.asarray(mpc.P, float)])
        return cls(
            horizon=N, n_obs=n_obs, soft=mpc.obstacle_constraint == "soft" and n_obs > 0,
            W=W, Rw=np.tile(np.asarray(mpc.R, float), (N, 1)),
            slack_l1=mpc.slack_weight_l1, slack_l2=mpc.slack_weight_l2,
            motion_lower=np.array([mpc.vx_min, -mpc.vy_max, -mpc.psi_max, -mpc.omega_max]),
            motion_upper=np.array([mpc.vx_max, mpc.vy_max, mpc.psi_max, mpc.omega_max]),
            heading_relative=mpc.heading_bound == "relative",
            box_finite=tuple(bool(math.isfinite(b)) for b in problem.position_bounds),
            input_lower=mpc.input_lower, input_upper=mpc.input_upper, input_rate=mpc.input_rate,
            trust_region=mpc.trust_region, trust_speed=mpc.trust_region_speed,
            trust_soft=mpc.trust_region_mode == "soft", trust_weight=mpc.trust_region_weight,
            slip_limit=mpc.slip_limit, l_f=problem.vehicle.l_f, l_r=problem.vehicle.l_r,
            v_low=problem.vehicle.v_low)

    @property
    def has_trust_region(self) -> bool:
        """Whether Problem 2 carries the scheduling trust region."""
        return self.trust_region > 0.0

    @property
    def slip_floor(self) -> float:
        """The least speed the slip rows divide by, m/s: ``vx_min``, and at least ``v_low`` (the low-speed
        model, :func:`mpcbook.model.slip_angles`; below ``v_low`` the rows keep the full ``delta``, an
        approximation of that model's ``delta vx / v_low`` that only a plan coming to a stop meets)."""
        return max(float(self.motion_lower[0]), self.v_low)

    @property
    def has_slip_limit(self) -> bool:
        """Whether Problem 2 carries the slip-angle rows."""
        return self.slip_limit > 0.0

    @property
    def trust_radius(self) -> np.ndarray:
        """Radius of the state trust region on ``(vx, vy, psi)``, m/s, m/s, rad."""
        return np.array([self.trust_speed, self.trust_speed, self.trust_region])


@dataclass
class StageQP:
    """The numbers of Problem 2 at one sample, in the frame centred on the measured position.

    Attributes
    ----------
    origin : numpy.ndarray, shape (2,)
        The measured ``(X_k, Y_k)`` subtracted from every position, m.
    z0 : numpy.ndarray, shape (6,)
        Measured state ``z_k`` (eq. 14c), centred (``X = Y = 0``).
    A, B, c : numpy.ndarray, shapes (N, 6, 6), (N, 6, 2), (N, 6)
        Prediction model ``z_{i+1} = A_i z_i + B_i u_i + c_i`` (eq. 13, or another embedding).
    z_ref : numpy.ndarray, shape (N + 1, 6)
        Reference window ``z_ref_{i|k}``, ``i = 0..N``, centred.
    u_prev : numpy.ndarray, shape (2,)
        Input applied at ``k - 1`` (rate limits of Sec. IV).
    box : numpy.ndarray, shape (4,)
        ``[X_min, X_max, Y_min, Y_max]`` centred (infinite entries stay infinite), m.
    road_normal : numpy.ndarray, shape (N, 2)
        Left normal ``n_i`` of eq. (6) for ``i = 1..N``.
    road_upper, road_lower : numpy.ndarray, shape (N,)
        ``c_1`` and ``c_2`` of eq. (6): ``c_2 <= n_i . (X_i, Y_i) <= c_1``, m.
    obs_a, obs_b, obs_c : numpy.ndarray, shape (n_obs, N)
        Rows of eq. (8), ``a X_i + b Y_i >= c`` (inactive: 0, 0, -1).
    obs_active : numpy.ndarray of bool, shape (n_obs, N)
        Which rows are active.
    schedule : numpy.ndarray, shape (N, 4)
        ``p_{i|k} = (vx, vy, delta, psi)`` the model was built on.
    trust_states : numpy.ndarray, shape (N + 1, 3)
        Centre of the trust region on ``(vx, vy, psi)`` (the scheduled trajectory).
    trust_inputs : numpy.ndarray, shape (N,)
        Its centre on ``delta``.
    flat : numpy.ndarray or None
        When the QP was computed by the compiled kernel (:mod:`.kernel`): the one vector every
        field above is a view of (:func:`.kernel.stage_fields` gives its layout); a backend that
        compiles its own form of the QP reads it without copying.

    Notes
    -----
    :meth:`from_flat` makes a QP whose fields are views of ``flat``, each created on first use:
    a step of the condensed backend reads four of the nineteen, and every view costs a
    microsecond or more.
    """

    origin: np.ndarray
    z0: np.ndarray
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    z_ref: np.ndarray
    u_prev: np.ndarray
    box: np.ndarray
    road_normal: np.ndarray
    road_upper: np.ndarray
    road_lower: np.ndarray
    obs_a: np.ndarray
    obs_b: np.ndarray
    obs_c: np.ndarray
    obs_active: np.ndarray
    schedule: np.ndarray
    trust_states: np.ndarray
    trust_inputs: np.ndarray
    flat: np.ndarray | None = None

    @classmethod
    def from_flat(cls, flat: np.ndarray, fields: dict) -> StageQP:
        """A QP whose fields are views of ``flat`` in the layout ``fields`` (name -> ``view(flat)``), made lazily."""
        qp = object.__new__(cls)
        qp.__dict__["flat"] = flat
        qp.__dict__["_fields"] = fields
        return qp

    def __getattr__(self, name: str):
        """A field of a :meth:`from_flat` QP, viewed (and kept) on first access."""
        fields = self.__dict__.get("_fields")
        if fields is None or name not in fields:
            raise AttributeError(name)
        value = fields[name].view(self.__dict__["flat"])
        if name == "obs_active":
            value = value > 0.5
        self.__dict__[name] = value
        return value

    def block(self, name: str) -> np.ndarray | None:
        """A block of :attr:`flat` beyond the fields (a fused kernel's extra outputs), or ``None``."""
        fields = self.__dict__.get("_fields")
        if fields is None or name not in fields:
            return None
        return getattr(self, name)

    def to_world(self, states: np.ndarray) -> np.ndarray:
        """Predicted states of this centred QP in world coordinates (a copy)."""
        out = np.array(states, dtype=float)
        out[:, 0] += float(self.origin[0])
        out[:, 1] += float(self.origin[1])
        return out

    def objective_constant(self, layout: QPLayout) -> float:
        """``sum_i z_ref_i' W_i z_ref_i``, the constant of (14a) a backend's linear term leaves out."""
        return float(np.vdot(layout.W, self.z_ref * self.z_ref))

    def heading_offset(self, layout: QPLayout) -> np.ndarray:
        """``psi_ref_{i|k}`` for ``i = 1..N`` under a relative heading bound, zeros otherwise, rad."""
        return self.z_ref[1:, 4] if layout.heading_relative else np.zeros(layout.horizon)


@dataclass
class QPSolution:
    """What a backend returns for one :class:`StageQP`.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"optimal_inaccurate"``, ``"infeasible"`` or ``"solver_error"``.
    states : numpy.ndarray or None, shape (N + 1, 6)
        The plan's states in the QP's (centred) frame; ``None`` unless solved.
    inputs : numpy.ndarray or None, shape (N, 2)
    info : dict
        ``solver_status`` (the solver's own text), ``iterations``, ``solver_time_s`` (the solver's
        own time, s), and when solved ``objective`` (the value of (14a) with its constant) and
        ``max_slack`` (m).
    """

    status: str
    states: np.ndarray | None
    inputs: np.ndarray | None
    info: dict = field(default_factory=dict)


def slip_speeds(trust_states, vx_min: float, fmax=np.maximum):
    """``\bar v_i``, ``i = 0..N``: the scheduled speed of each predicted state (the first column of
    :attr:`StageQP.trust_states`, the schedule's ``vx`` then the plan's last), at least ``vx_min``, m/s.

    ``fmax`` is ``numpy.maximum`` or ``casadi.fmax`` (the condensed backend's symbols).
    """
    return fmax(trust_states[:, 0], vx_min)
