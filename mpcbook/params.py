"""Parameters of the paper as frozen, documented dataclasses.

Every number here carries its unit and the table or section of the paper it comes
from. Nothing else in the package hard-codes a paper value: controllers, the plant
and the chapters all read these objects, and scenarios override them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

__all__ = ["VehicleParams", "MPCParams", "ParameterError", "PAPER_POSITION_BOUNDS", "STATE_NAMES", "INPUT_NAMES",
           "CHOICES", "EMBEDDINGS"]

#: Order of the state vector ``z = [X, Y, vx, vy, psi, omega]`` (Sec. II-A).
STATE_NAMES: tuple[str, ...] = ("X", "Y", "vx", "vy", "psi", "omega")
#: Order of the input vector ``u = [delta, a]`` (Sec. II-A; docs/paper-notes.md, bc-shape).
INPUT_NAMES: tuple[str, ...] = ("delta", "a")

#: Table II's box on (X, Y), m: [X_min, X_max, Y_min, Y_max]. It belongs to the paper's map.
PAPER_POSITION_BOUNDS: tuple[float, float, float, float] = (-1.0, 150.0, -1.0, 120.0)


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle parameters of the dynamic bicycle model (Table I).

    Attributes
    ----------
    C_af : float
        Cornering stiffness of the front tyre, N/rad (Table I: 156 kN/rad).
    C_ar : float
        Cornering stiffness of the rear tyre, N/rad (Table I: 193 kN/rad).
    l_f : float
        Distance from the centre of gravity to the front axle, m (Table I: 1.04 m).
    l_r : float
        Distance from the centre of gravity to the rear axle, m (Table I: 1.4 m).
    I_z : float
        Yaw moment of inertia, kg m^2 (Table I: 2937 kg m^2).
    m : float
        Vehicle mass, kg (Table I: 1919 kg).
    mu : float
        Tyre-road friction coefficient (not in the paper; dry asphalt about 1): the lateral
        acceleration a tyre can give is at most ``mu g``. Only the model-validity report uses it
        (:func:`mpcbook.metrics.model_validity`); the linear tyre of eq. (3) has no such limit.
    slip_linear : float
        Largest slip angle at which the linear tyre of eq. (3) is a fair model, rad (not in the
        paper; 0.1 rad, about 6 degrees: real tyres leave their linear range at a few degrees and
        peak soon after). Used by the model-validity report only.
    v_low : float
        Speed below which the slip angles are taken against ``v_low`` instead of ``vx``, m/s (not in
        the paper; 1 m/s, Table II's lowest speed): ``alpha_f = (vx delta - (vy + l_f omega)) /
        max(vx, v_low)``, ``alpha_r = (l_r omega - vy) / max(vx, v_low)``. Above ``v_low`` this is
        eq. (3) exactly, to the last bit; below it the tyres drive each axle's lateral velocity to
        zero, which is the kinematic bicycle's rolling condition, so the model stays finite and
        valid down to ``vx = 0`` and a standing car neither drifts nor yaws
        (:func:`mpcbook.model.slip_angles`).
    """

    C_af: float = 156_000.0  # N/rad, Table I
    C_ar: float = 193_000.0  # N/rad, Table I
    l_f: float = 1.04  # m, Table I
    l_r: float = 1.4  # m, Table I
    I_z: float = 2937.0  # kg m^2, Table I
    m: float = 1919.0  # kg, Table I
    mu: float = 1.0  # friction coefficient (not in the paper)
    slip_linear: float = 0.1  # rad, the linear tyre's range (not in the paper)
    v_low: float = 1.0  # m/s, the low-speed model's band (not in the paper)

    def __post_init__(self) -> None:
        # (a number is checked; the chapters pass CasADi symbols for every field, this one included)
        if isinstance(self.v_low, (int, float)) and not (math.isfinite(self.v_low) and self.v_low > 0):
            raise ValueError(f"v_low: must be a finite speed > 0 m/s, got {self.v_low!r}")

    # Shorthands of eq. (12) (the LPV matrices): beta_f = 2 C_af / m, ...
    @property
    def beta_f(self) -> float:
        """``2 C_af / m``, N/(rad kg) = m/(s^2 rad) (eq. 12)."""
        return 2.0 * self.C_af / self.m

    @property
    def beta_r(self) -> float:
        """``2 C_ar / m``, m/(s^2 rad) (eq. 12)."""
        return 2.0 * self.C_ar / self.m

    @property
    def gamma_f(self) -> float:
        """``2 l_f C_af / I_z``, 1/(s^2 rad) (eq. 12)."""
        return 2.0 * self.l_f * self.C_af / self.I_z

    @property
    def gamma_r(self) -> float:
        """``2 l_r C_ar / I_z``, 1/(s^2 rad) (eq. 12)."""
        return 2.0 * self.l_r * self.C_ar / self.I_z


class ParameterError(ValueError):
    """An invalid controller setting: ``str(err)`` is ``"<field>: <problem>"`` on one line.

    Attributes
    ----------
    field : str
        The :class:`MPCParams` field (the scenario file's ``[controller]`` key).
    problem : str
        What is wrong with its value.
    """

    def __init__(self, field_name: str, problem: str) -> None:
        self.field, self.problem = field_name, problem
        super().__init__(f"{field_name}: {problem}")


#: LPVMPC prediction models (:mod:`mpcbook.prediction`): the paper's eq. (12), two other exact
#: embeddings and the Jacobian linearisation.
EMBEDDINGS: tuple[str, ...] = ("paper", "sinc", "secant", "ltv")

#: The allowed values of every string-valued setting.
CHOICES: dict[str, tuple[str, ...]] = {
    "heading_bound": ("absolute", "relative"),
    "discretization": ("euler", "zoh"),
    "obstacle_constraint": ("soft", "hard"),
    "embedding": EMBEDDINGS,
    "schedule_source": ("plan", "rollout"),
    "trust_region_mode": ("soft", "hard"),
    "initial_schedule": ("frozen", "reference"),
}


@dataclass(frozen=True)
class MPCParams:
    """Controller settings shared by the NMPC and the LPVMPC (Table II, Sec. IV and mpcbook's options).

    Every field is validated when an instance is made (:class:`ParameterError` names the field),
    also by :func:`dataclasses.replace` and :meth:`with_`; the scenario loader and the command line
    report the same message with the file and the ``[controller]`` key. The defaults are the paper's
    values where the paper gives one.

    Attributes
    ----------
    horizon : int
        Prediction horizon N, samples (Sec. IV: N = 8).
    ts : float
        Sampling time, s (Table II: 0.05 s, 20 Hz).
    Q : tuple of float
        Diagonal of the state weight Q (Sec. IV: diag(10, 10, 1, 1, 1, 1)), entries >= 0.
    R : tuple of float
        Diagonal of the input weight R (Sec. IV: diag(0.1, 0.1)), entries > 0.
    P : tuple of float
        Diagonal of the terminal weight P (Sec. IV: P = Q), entries >= 0.
    vx_min, vx_max : float
        Bounds on the longitudinal speed, m/s (Table II: 1 and 100 m/s); ``vx_min >= 0``. With
        ``vx_min = 0`` a plan may come to a stop (the low-speed model of
        :attr:`VehicleParams.v_low` keeps eq. (3) finite there); a planned stop on a blocked road
        sets it (:mod:`mpcbook.blockage`).
    vy_max : float
        Bound on ``|vy|``, m/s (Table II: 10 m/s).
    psi_max : float
        Bound on ``|psi|`` (or on ``|psi - psi_ref|``, see ``heading_bound``), rad
        (Table II: pi/2).
    omega_max : float or None
        Bound on ``|omega|``, rad/s (Table II: pi / (4 ts)); ``None`` means pi / (4 ts).
    delta_max : float
        Bound on ``|delta|``, rad (Table II: 34 pi / 180).
    a_min, a_max : float
        Bounds on the acceleration, m/s^2 (Table II: -6 and 2 m/s^2); ``a_min < 0 < a_max``.
    ddelta_max : float
        Bound on ``|delta_k - delta_{k-1}|``, rad per sample (Sec. IV: 40 pi / 180).
    da_max : float
        Bound on ``|a_k - a_{k-1}|``, m/s^2 per sample (Sec. IV: 1.5 m/s^2).
    position_bounds : tuple of float or None
        ``[X_min, X_max, Y_min, Y_max]``, m (Table II for the paper's map). ``None``
        means: the bounding box of the scenario's road band.
    heading_bound : {"absolute", "relative"}
        ``"absolute"`` bounds ``|psi|`` as Table II writes it (the paper's map turns less
        than 90 degrees); ``"relative"`` bounds ``|psi - psi_ref|`` instead, so roads
        that turn further stay feasible. Built-in paper scenarios use ``"absolute"``.
    discretization : {"euler", "zoh"}
        Prediction model of both controllers: the paper's forward Euler (eq. 11b, eq. 13) or
        an exact zero-order hold (the LPVMPC's matrix exponential, the NMPC's RK4 sub-steps).
    obstacle_constraint : {"soft", "hard"}
        LPVMPC tangent half-space (eq. 8) as a hard constraint (the paper as written)
        or with a non-negative slack and an exact penalty.
    safety_margin : float
        Added to every obstacle radius, m, >= 0 (docs/paper-notes.md, point-vehicle; 0 is the paper).
    sampling_margin : bool
        NMPC and LPVMPC obstacle rows: enlarge the circle (or move the tangent) by half the chord
        between two samples, so that the chord between two admissible samples cannot cut the disc.
    slack_weight_l1, slack_weight_l2 : float
        Soft obstacle constraint penalty ``rho_1 sum(s) + rho_2 sum(s^2)`` (1/m and 1/m^2), > 0.
        ``rho_1`` larger than the constraint's Lagrange multiplier makes the penalty exact.
    brake_for_blockage : bool
        When an obstacle blocks the whole road, re-time the reference to brake before it
        (:mod:`mpcbook.blockage`). ``False`` keeps the paper's behaviour.
    solver_tolerance : float
        Absolute and relative optimality tolerance handed to the solvers (the paper:
        1e-4; tighter by default so constraints hold to 1e-4), > 0.
    embedding : {"paper", "sinc", "secant", "ltv"}
        LPVMPC prediction model (:mod:`mpcbook.prediction`): the paper's eq. (12)-(13), two other
        exact embeddings that keep the heading-to-position coupling, or the Jacobian
        linearisation at the schedule. Scenario files also accept ``"auto"``, resolved by the
        loader (:func:`mpcbook.scenario.parse_scenario`).
    scheduling_iterations : int
        LPVMPC: QPs per sample, each re-scheduled from the previous one's solution; 1 is
        Algorithm 1 as written.
    scheduling_tolerance : float
        Stop iterating when the schedule ``(vx, vy, delta, psi)`` changes by less than this (m/s for
        speeds, rad for angles), > 0.
    schedule_source : {"plan", "rollout"}
        Re-schedule from the QP's states or from a nonlinear rollout of its inputs.
    trust_region : float
        Scheduling trust region on ``psi`` and ``delta``, rad, >= 0 (Nezami et al. 2024); 0 = off.
    trust_region_speed : float
        Its radius on ``vx`` and ``vy``, m/s, > 0 (used when ``trust_region > 0``).
    trust_region_mode : {"soft", "hard"}
        Trust-region box with a penalised slack, or as hard constraints.
    trust_region_weight : float
        Penalty per unit of trust-region violation (1/rad, s/m), > 0.
    path_margin : bool
        LPVMPC: move each active tangent row of eq. (8) out by how far the continuous path can
        leave the predicted chord within a sample, ``ts^2/2 |acc|`` (Euler) or ``ts^2/8 |acc|``
        (zoh), ``acc`` the schedule's planar acceleration (as the NMPC's sampling margin does).
        ``False`` keeps the paper's rows; scenario files default to ``True``.
    schedule_relaxation : float
        LPVMPC: weight ``w`` in ``[0, 1)`` of the previous schedule when the new one is formed
        (:mod:`mpcbook.controllers.algorithm1`); 0 is Algorithm 1 as written.
    reference_retry : bool
        LPVMPC: when a QP is infeasible, solve it once more on the reference schedule before
        falling back (:mod:`mpcbook.controllers.receding`); ``False`` is the paper.
    activation_band : float
        LPVMPC: extra distance (m, >= 0) from an obstacle at which the scheduled position turns
        its tangent rows on (:mod:`mpcbook.controllers.algorithm1`).
    initial_schedule : {"frozen", "reference"}
        LPVMPC: the schedule at ``k = 0``: frozen at the initial state (Algorithm 1, line 1) or
        taken from the reference.
    slip_limit : float
        Bound on the front and rear slip angles ``|alpha_f|, |alpha_r|`` of eq. (2) along the
        plan, rad, >= 0; 0 = off (the paper). The LPVMPC's rows are linear once ``vx`` is
        scheduled; the NMPC's are smooth constraints.
    """

    horizon: int = 8  # samples, Sec. IV
    ts: float = 0.05  # s, Table II
    Q: tuple[float, ...] = (10.0, 10.0, 1.0, 1.0, 1.0, 1.0)  # Sec. IV
    R: tuple[float, ...] = (0.1, 0.1)  # Sec. IV
    P: tuple[float, ...] = (10.0, 10.0, 1.0, 1.0, 1.0, 1.0)  # Sec. IV: P = Q
    vx_min: float = 1.0  # m/s, Table II
    vx_max: float = 100.0  # m/s, Table II
    vy_max: float = 10.0  # m/s, Table II
    psi_max: float = math.pi / 2  # rad, Table II
    omega_max: float | None = None  # rad/s, Table II: pi / (4 ts)
    delta_max: float = 34.0 * math.pi / 180.0  # rad, Table II
    a_min: float = -6.0  # m/s^2, Table II
    a_max: float = 2.0  # m/s^2, Table II
    ddelta_max: float = 40.0 * math.pi / 180.0  # rad per sample, Sec. IV
    da_max: float = 1.5  # m/s^2 per sample, Sec. IV
    position_bounds: tuple[float, float, float, float] | None = None  # m, Table II / road
    heading_bound: str = "relative"
    discretization: str = "euler"  # eq. (13)
    obstacle_constraint: str = "soft"
    safety_margin: float = 0.0  # m
    sampling_margin: bool = True
    slack_weight_l1: float = 1.0e4  # 1/m
    slack_weight_l2: float = 1.0e3  # 1/m^2
    brake_for_blockage: bool = True
    solver_tolerance: float = 1.0e-6
    embedding: str = "paper"  # eq. (12)-(13)
    scheduling_iterations: int = 1  # QPs per sample; 1 = Algorithm 1
    scheduling_tolerance: float = 1.0e-3  # m/s, rad, rad/s
    schedule_source: str = "plan"
    trust_region: float = 0.0  # rad; 0 = off
    trust_region_speed: float = 0.5  # m/s
    trust_region_mode: str = "soft"
    trust_region_weight: float = 1.0e3  # per rad (per m/s)
    path_margin: bool = False
    schedule_relaxation: float = 0.5  # 0 = Algorithm 1 as written
    reference_retry: bool = True
    activation_band: float = 1.0  # m
    initial_schedule: str = "frozen"
    slip_limit: float = 0.0  # rad; 0 = off

    def __post_init__(self) -> None:
        if self.omega_max is None and isinstance(self.ts, (int, float)) and not isinstance(self.ts, bool) \
                and self.ts > 0:
            object.__setattr__(self, "omega_max", math.pi / (4.0 * float(self.ts)))
        for f in fields(self):
            value = _RULES[f.name](f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        if not self.a_min < 0.0:
            raise ParameterError("a_min", f"must be < 0 (a car must be able to brake), got {self.a_min:g}")
        if not self.vx_min < self.vx_max:
            raise ParameterError("vx_min", f"must be < vx_max = {self.vx_max:g}, got {self.vx_min:g}")

    @property
    def Q_matrix(self) -> np.ndarray:
        """Q as a 6 x 6 diagonal matrix (Sec. IV)."""
        return np.diag(self.Q)

    @property
    def R_matrix(self) -> np.ndarray:
        """R as a 2 x 2 diagonal matrix (Sec. IV)."""
        return np.diag(self.R)

    @property
    def P_matrix(self) -> np.ndarray:
        """P as a 6 x 6 diagonal matrix (Sec. IV)."""
        return np.diag(self.P)

    @property
    def input_lower(self) -> np.ndarray:
        """Lower input bound ``[-delta_max, a_min]`` (Table II), rad and m/s^2."""
        return np.array([-self.delta_max, self.a_min])

    @property
    def input_upper(self) -> np.ndarray:
        """Upper input bound ``[delta_max, a_max]`` (Table II), rad and m/s^2."""
        return np.array([self.delta_max, self.a_max])

    @property
    def input_rate(self) -> np.ndarray:
        """Input-rate bound ``[ddelta_max, da_max]`` per sample (Sec. IV)."""
        return np.array([self.ddelta_max, self.da_max])

    def with_(self, **changes: Any) -> MPCParams:
        """Return a validated copy with some fields replaced (``omega_max`` follows ``ts``)."""
        if "ts" in changes and "omega_max" not in changes:
            changes["omega_max"] = None
        unknown = sorted(set(changes) - set(_RULES))
        if unknown:
            raise ParameterError(unknown[0], f"unknown setting (known: {', '.join(sorted(_RULES))})")
        return replace(self, **changes)


# ---------------------------------------------------------------------------
# Validation of every MPCParams field, in one place (used by the constructor, so by the
# scenario loader, the command line and every controller).
# ---------------------------------------------------------------------------

def _show(value: Any) -> str:
    """A value as a user wrote it (plain numbers, no NumPy reprs)."""
    if isinstance(value, (bool, str)) or value is None:
        return repr(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        return f"{float(value):g}"
    return repr(value)


def _number(*, positive: bool = False, nonnegative: bool = False, below_one: bool = False,
            optional: bool = False) -> Callable[[str, Any], Any]:
    def check(name: str, value: Any) -> float | None:
        if value is None and optional:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ParameterError(name, f"must be a number, got {type(value).__name__} {_show(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise ParameterError(name, f"must be finite, got {_show(value)}")
        if positive and v <= 0.0:
            raise ParameterError(name, f"must be > 0, got {_show(v)}")
        if nonnegative and v < 0.0:
            raise ParameterError(name, f"must be >= 0, got {_show(v)}")
        if below_one and not 0.0 <= v < 1.0:
            raise ParameterError(name, f"must be in [0, 1), got {_show(v)}")
        return v
    return check


def _integer(minimum: int = 1) -> Callable[[str, Any], int]:
    def check(name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ParameterError(name, f"must be an integer >= {minimum}, got {type(value).__name__} {_show(value)}")
        if value < minimum:
            raise ParameterError(name, f"must be an integer >= {minimum}, got {int(value)}")
        return int(value)
    return check


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(name, f"must be true or false, got {_show(value)}")
    return bool(value)


def _choice(name: str, value: Any) -> str:
    if value not in CHOICES[name]:
        raise ParameterError(name, f"must be one of {', '.join(map(repr, CHOICES[name]))}, got {_show(value)}")
    return value


def _vector(length: int, *, positive: bool = False, optional: bool = False,
            box: bool = False) -> Callable[[str, Any], Any]:
    def check(name: str, value: Any) -> tuple[float, ...] | None:
        if value is None and optional:
            return None
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
            raise ParameterError(name, f"must be a list of {length} numbers, got {type(value).__name__}")
        if len(value) != length:
            raise ParameterError(name, f"must have {length} entries, got {len(value)}")
        out = tuple(_number(positive=positive, nonnegative=not (positive or box))(f"{name}[{i}]", v)
                    for i, v in enumerate(value))
        if box and (out[0] >= out[1] or out[2] >= out[3]):
            raise ParameterError(name, "must be [X_min, X_max, Y_min, Y_max] with min < max")
        return out
    return check


_RULES: dict[str, Callable[[str, Any], Any]] = {
    "horizon": _integer(1),
    "ts": _number(positive=True),
    "Q": _vector(6),
    "R": _vector(2, positive=True),
    "P": _vector(6),
    "vx_min": _number(nonnegative=True),
    "vx_max": _number(positive=True),
    "vy_max": _number(positive=True),
    "psi_max": _number(positive=True),
    "omega_max": _number(positive=True),
    "delta_max": _number(positive=True),
    "a_min": _number(),
    "a_max": _number(positive=True),
    "ddelta_max": _number(positive=True),
    "da_max": _number(positive=True),
    "position_bounds": _vector(4, optional=True, box=True),
    "heading_bound": _choice,
    "discretization": _choice,
    "obstacle_constraint": _choice,
    "safety_margin": _number(nonnegative=True),
    "sampling_margin": _flag,
    "slack_weight_l1": _number(positive=True),
    "slack_weight_l2": _number(positive=True),
    "brake_for_blockage": _flag,
    "solver_tolerance": _number(positive=True),
    "embedding": _choice,
    "scheduling_iterations": _integer(1),
    "scheduling_tolerance": _number(positive=True),
    "schedule_source": _choice,
    "trust_region": _number(nonnegative=True),
    "trust_region_speed": _number(positive=True),
    "trust_region_mode": _choice,
    "trust_region_weight": _number(positive=True),
    "path_margin": _flag,
    "schedule_relaxation": _number(below_one=True),
    "reference_retry": _flag,
    "activation_band": _number(nonnegative=True),
    "initial_schedule": _choice,
    "slip_limit": _number(nonnegative=True),
}
