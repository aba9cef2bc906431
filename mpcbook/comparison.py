"""Comparing controllers and LPVMPC variants on one scenario (chapter 8).

* :func:`closed_loop_cost`: Problem 1's objective (eq. 11a) summed along a closed-loop
  trajectory, the one figure both controllers can be judged by;
* :data:`VARIANTS`: named LPVMPC configurations (embedding, iterations, trust region);
* :func:`run_variant` / :func:`compare`: closed loops on the accurate plant, one row of
  figures per controller, all from one process so time ratios are meaningful;
* :func:`markdown_table`: the rows as the table of chapter 8;
* :func:`solve_problem1_with_rows`: the NLP that iterated scheduling with the LTV model is SQP
  on, solved by IPOPT (to verify that claim).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from .params import MPCParams

__all__ = ["closed_loop_cost", "Variant", "VARIANTS", "RECOMMENDED", "run_variant", "compare",
           "markdown_table", "COLUMNS", "solve_problem1_with_rows", "FAST_SOLVER"]

#: The LPVMPC backend the comparison times (the same plan as the readable one, tested).
FAST_SOLVER = "daqp"


def closed_loop_cost(result, mpc: MPCParams) -> float:
    r"""Problem 1's objective (eq. 11a) evaluated on the closed-loop trajectory.

    .. math::

        J_{cl} = \sum_{k=0}^{K-1} \|z_k - z^{ref}_k\|_Q^2 + \|u_k\|_R^2 + \|z_K - z^{ref}_K\|_P^2

    with the plant states ``z_k`` at the samples, the applied inputs ``u_k`` and the
    reference rows of the same samples (dimensionless: the weights carry the units).

    Parameters
    ----------
    result : SimulationResult
        With ``states`` (K + 1, 6), ``inputs`` (K, 2) and ``reference`` (K + 1, 6).
    mpc : MPCParams
        Supplies ``Q``, ``R``, ``P`` (Sec. IV).

    Returns
    -------
    float
    """
    states = np.asarray(result.states, dtype=float)
    inputs = np.asarray(result.inputs, dtype=float).reshape(-1, 2)
    ref = np.asarray(result.reference, dtype=float)
    if len(states) != len(inputs) + 1 or len(ref) != len(states):
        raise ValueError(f"result: expected K + 1 states and references for K inputs, got {len(states)}, "
                         f"{len(ref)} and {len(inputs)}")
    e = states - ref
    Q, R, P = (np.asarray(w, dtype=float) for w in (mpc.Q, mpc.R, mpc.P))
    return float(np.sum(e[:-1] ** 2 @ Q) + np.sum(inputs ** 2 @ R) + e[-1] ** 2 @ P)


@dataclass(frozen=True)
class Variant:
    """A controller configuration of the comparison.

    Attributes
    ----------
    label : str
        Row name in the table.
    controller : {"lpvmpc", "nmpc"}
    changes : dict
        ``MPCParams`` fields changed from the scenario's (e.g. ``embedding``).
    fast : bool
        Run the LPVMPC on the fast backend (:data:`FAST_SOLVER`; same QP, same plan to 1e-6,
        tested) instead of the readable CVXPY problem.
    """

    label: str
    controller: str
    changes: dict = field(default_factory=dict)
    fast: bool = False

    def on(self, fast: bool) -> Variant:
        """The same configuration on the fast (``True``) or readable (``False``) path."""
        return Variant(self.label, self.controller, dict(self.changes), fast)


#: The configurations of chapter 8 (obstacle constraint hard unless the label says soft).
_HARD = {"obstacle_constraint": "hard"}
_SECANT = {**_HARD, "embedding": "secant", "path_margin": True}
_LTV = {**_HARD, "embedding": "ltv", "path_margin": True}
VARIANTS: tuple[Variant, ...] = (
    Variant("NMPC (IPOPT)", "nmpc"),
    Variant("paper LPVMPC, soft", "lpvmpc", {"obstacle_constraint": "soft"}),
    Variant("paper LPVMPC, hard", "lpvmpc", _HARD),
    Variant("paper, 3 iterations", "lpvmpc", {**_HARD, "scheduling_iterations": 3}),
    Variant("sinc", "lpvmpc", {**_HARD, "embedding": "sinc"}),
    Variant("secant, no path margin", "lpvmpc", {**_HARD, "embedding": "secant"}),
    Variant("secant", "lpvmpc", _SECANT),
    Variant("secant, 3 iterations", "lpvmpc", {**_SECANT, "scheduling_iterations": 3}),
    Variant("ltv", "lpvmpc", _LTV),
    Variant("ltv, 3 iterations (SQP)", "lpvmpc", {**_LTV, "scheduling_iterations": 3}),
    Variant("secant + trust region", "lpvmpc", {**_SECANT, "trust_region": 0.05}),
)
#: The label of the variant chapter 8 recommends (the issue's "must show").
RECOMMENDED = "secant"

#: Columns of :func:`run_variant`'s rows, with their units.
COLUMNS: dict[str, str] = {
    "label": "", "failures": "steps", "min_clearance_m": "m", "max_road_violation_m": "m",
    "rms_position_error_m": "m", "cost": "eq. 11a", "cost_ratio": "/ NMPC", "peak_delta_rad": "rad",
    "steering_sign_changes": "", "iterations_mean": "QPs/step", "median_readable_ms": "ms",
    "median_step_ms": "ms", "time_ratio": "/ NMPC",
}


def _controller(variant: Variant, problem):
    from .controllers import make_controller

    solver = (FAST_SOLVER if variant.fast else None) if variant.controller == "lpvmpc" else None
    return make_controller(variant.controller, problem, solver=solver)


def run_variant(scenario, variant: Variant, steps: int | None = None) -> tuple[dict, object]:
    """One closed loop of ``variant`` on ``scenario`` (a :class:`mpcbook.scenario.Scenario`).

    Returns
    -------
    row : dict
        The figures of :data:`COLUMNS` (ratios left to :func:`compare`).
    result : SimulationResult
    """
    from .simulate import run_closed_loop

    # each variant is the paper's LPVMPC plus its own changes: the scenario files' default path
    # margin is not inherited (a variant that wants it says so, as "secant" does)
    mpc = scenario.mpc.with_(**{"path_margin": False, **variant.changes})
    problem = scenario.control_problem(mpc)
    controller = _controller(variant, problem)
    n = min(steps or scenario.steps, scenario.steps)
    res = run_closed_loop(problem, controller, scenario.initial_state, n, scenario=scenario.name)
    s = res.summary
    iters = [info.get("scheduling_iterations", 1) for info in res.infos] or [1]
    row = {
        "label": variant.label,
        "failures": s["failures"],
        "min_clearance_m": s["min_clearance_m"],
        "max_road_violation_m": s["max_road_violation_m"],
        "rms_position_error_m": s["rms_position_error_m"],
        "cost": closed_loop_cost(res, mpc),
        "peak_delta_rad": s["steering"]["peak_abs_delta_rad"],
        "steering_sign_changes": s["steering"]["steering_rate_sign_changes"],
        "iterations_mean": float(np.mean(iters)),
        "median_step_ms": 1e3 * s["solve_time_s"]["median"],
        "collision": s["collision"],
        "steps": s["steps"],
    }
    return row, res


def compare(scenario, variants: Iterable[Variant] = VARIANTS, steps: int | None = None,
            reference_label: str | None = None, readable: bool = True) -> list[dict]:
    """Run every variant on ``scenario``; add cost and time ratios against the NMPC row.

    Every LPVMPC variant runs on the condensed backend, :data:`FAST_SOLVER` (its figures and
    ``median_step_ms``) and, with ``readable``, once more on the readable CVXPY path for
    ``median_readable_ms`` (the same trajectory; only the time is kept).

    Parameters
    ----------
    scenario : Scenario
    variants : iterable of Variant
        The first NMPC variant is the reference of the ratios (or ``reference_label``).
    steps : int, optional
        Shorten every run (the chapter's quick mode).
    readable : bool
        Also time the readable path.

    Returns
    -------
    list of dict
        One row per variant (:data:`COLUMNS`).
    """
    variants = list(variants)
    rows = []
    for v in variants:
        if v.controller != "lpvmpc":
            rows.append(run_variant(scenario, v, steps)[0])
            continue
        row = run_variant(scenario, v.on(True), steps)[0]
        if readable:
            row["median_readable_ms"] = run_variant(scenario, v.on(False), steps)[0]["median_step_ms"]
        rows.append(row)
    ref_label = reference_label or next((v.label for v in variants if v.controller == "nmpc"), None)
    ref = next((r for r in rows if r["label"] == ref_label), None)
    for r in rows:
        r["cost_ratio"] = r["cost"] / ref["cost"] if ref else float("nan")
        r["time_ratio"] = r["median_step_ms"] / ref["median_step_ms"] if ref else float("nan")
    return rows


def markdown_table(rows: list[dict], columns: dict[str, str] = COLUMNS) -> str:
    """The rows as a Markdown table (numbers to 3 significant digits)."""
    def cell(v):
        if isinstance(v, float):
            return f"{v:.3g}"
        return str(v)

    head = "| " + " | ".join(f"{c} ({u})" if u else c for c, u in columns.items()) + " |"
    sep = "| " + " | ".join("---" for _ in columns) + " |"
    body = ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def solve_problem1_with_rows(problem, qp, guess: tuple[np.ndarray, np.ndarray],
                             tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, float]:
    """The NLP that iterated scheduling with ``embedding = "ltv"`` is SQP on, solved by IPOPT.

    Problem 1 (eq. 11a-e) with the Euler model (11b) and Problem 2's linear constraints of one
    sample taken from ``qp`` (a :class:`mpcbook.controllers.qp.StageQP`, in its centred frame):
    state box, road rows of eq. (6), the *active tangent rows* of eq. (8) (hard) instead of the
    circle, input box and rates. Iterated scheduling with the LTV model is the Gauss-Newton SQP
    method on this NLP, so a converged iteration must reach its solution.

    Parameters
    ----------
    problem : ControlProblem
    qp : StageQP
        One sample's numbers (``z0``, ``z_ref``, ``u_prev``, road and obstacle rows, the box).
    guess : (states (N+1, 6), inputs (N, 2))
        IPOPT's initial point, in the QP's frame.
    tol : float
        IPOPT's tolerance.

    Returns
    -------
    states : numpy.ndarray, shape (N + 1, 6)
        In the QP's frame.
    inputs : numpy.ndarray, shape (N, 2)
    objective : float
        Eq. (11a) at the solution.
    """
    import casadi as ca

    from .model import dynamics

    mpc, N = problem.mpc, problem.mpc.horizon
    opti = ca.Opti()
    Z, U = opti.variable(6, N + 1), opti.variable(2, N)
    W = np.column_stack([np.tile(np.asarray(mpc.Q)[:, None], (1, N)), np.asarray(mpc.P)])
    cost = sum(ca.sumsqr(np.sqrt(W[:, i]) * (Z[:, i] - qp.z_ref[i])) for i in range(N + 1))
    cost += sum(ca.sumsqr(np.sqrt(mpc.R) * U[:, i]) for i in range(N))  # eq. (11a)
    opti.minimize(cost)
    opti.subject_to(Z[:, 0] == qp.z0)  # (11c)
    for i in range(N):
        opti.subject_to(Z[:, i + 1] == Z[:, i] + mpc.ts * dynamics(Z[:, i], U[:, i], problem.vehicle))  # (11b)
        X, Y = Z[0, i + 1], Z[1, i + 1]
        lateral = qp.road_normal[i, 0] * X + qp.road_normal[i, 1] * Y  # eq. (6)
        opti.subject_to(opti.bounded(qp.road_lower[i], lateral, qp.road_upper[i]))
        for j in np.flatnonzero(qp.obs_active[:, i]):  # eq. (8), active rows only (others read 0 >= -1)
            opti.subject_to(qp.obs_a[j, i] * X + qp.obs_b[j, i] * Y >= qp.obs_c[j, i])
        heading = Z[4, i + 1] - (qp.z_ref[i + 1, 4] if mpc.heading_bound == "relative" else 0.0)
        opti.subject_to(opti.bounded(mpc.vx_min, Z[2, i + 1], mpc.vx_max))  # (11d)
        opti.subject_to(opti.bounded(-mpc.vy_max, Z[3, i + 1], mpc.vy_max))
        opti.subject_to(opti.bounded(-mpc.psi_max, heading, mpc.psi_max))
        opti.subject_to(opti.bounded(-mpc.omega_max, Z[5, i + 1], mpc.omega_max))
        for expr, lo, hi in ((X, qp.box[0], qp.box[1]), (Y, qp.box[2], qp.box[3])):
            if np.isfinite(lo):
                opti.subject_to(expr >= lo)
            if np.isfinite(hi):
                opti.subject_to(expr <= hi)
        opti.subject_to(opti.bounded(mpc.input_lower, U[:, i], mpc.input_upper))  # (11e)
        previous = qp.u_prev if i == 0 else U[:, i - 1]
        opti.subject_to(opti.bounded(-mpc.input_rate, U[:, i] - previous, mpc.input_rate))  # Sec. IV
    opti.set_initial(Z, np.asarray(guess[0]).T)
    opti.set_initial(U, np.asarray(guess[1]).T)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": tol, "sb": "yes"})
    sol = opti.solve()
    return np.array(sol.value(Z)).T, np.array(sol.value(U)).T, float(sol.value(cost))
