"""Every backend solves the one stage-wise Problem 2: the same plan as the readable CVXPY problem."""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from pathlib import Path
from types import SimpleNamespace

import clarabel
import cvxpy as cp
import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from mpcbook.constraints import Obstacle
from mpcbook.controllers import make_controller
from mpcbook.controllers.algorithm1 import Algorithm1
from mpcbook.controllers.backends import BACKENDS, CondensedDAQPBackend, CvxpyBackend, SparseOSQPBackend, make_backend
from mpcbook.controllers.backends.condensed import MAX_CONDITION, CondensedQP, input_block_condition
from mpcbook.controllers.backends.cvxpy_qp import OSQP_MAX_ITER, _polished, _solver_text, _solver_time
from mpcbook.controllers.backends.osqp_sparse import SparseQP
from mpcbook.controllers.base import ControlProblem
from mpcbook.controllers.lpvmpc import LPVMPC
from mpcbook.controllers.qp import QPLayout, QPSolution, StageQP, slip_speeds
from mpcbook.params import MPCParams, VehicleParams
from mpcbook.reference import kinematic_reference
from mpcbook.scenario import load_scenario
from mpcbook.simulate import run_closed_loop

SUITE = sorted(str(p) for p in (Path(__file__).parent / "scenarios").glob("*.toml"))


def solve_with_clarabel(P, q, A, l, u):
    """``min 1/2 x'Px + q'x, l <= Ax <= u`` with Clarabel's own API (equalities as a zero cone)."""
    P = sp.triu(P, format="csc")
    eq = np.isclose(l, u, rtol=0.0, atol=0.0)
    up = ~eq & np.isfinite(u)
    lo = ~eq & np.isfinite(l)
    A = sp.csr_matrix(A)
    A_cone = sp.vstack([A[eq], A[up], -A[lo]], format="csc")
    b_cone = np.concatenate([u[eq], u[up], -l[lo]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(up.sum() + lo.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs, settings.tol_gap_rel, settings.tol_feas = 1e-10, 1e-12, 1e-10
    sol = clarabel.DefaultSolver(P, q, A_cone, b_cone, cones, settings).solve()
    assert str(sol.status) == "Solved", sol.status
    return np.array(sol.x), sol.obj_val


def replay(name, steps=120, solver="osqp", **changes):
    """The readable LPVMPC's QPs along its own closed loop on predicted-state feedback (fast)."""
    sc = load_scenario(name)
    problem = sc.control_problem(sc.mpc.with_(**changes))
    ctrl = LPVMPC(problem, solver=solver)
    z, u = sc.initial_state, np.zeros(2)
    for k in range(steps):
        out = ctrl.step(k, z, u)
        yield problem, ctrl, out
        z, u = out.predicted_states[1], out.u


@functools.cache
def _replayed(name, steps, changes):
    ctrl, pairs = None, []
    for _, ctrl, out in replay(name, steps, "clarabel", **dict(changes)):
        pairs.append((ctrl.last_qp, out))
    return ctrl, tuple(pairs)


def replayed(steps=75, **changes):
    """``replay`` on paper-obstacle with the readable problem solved by Clarabel (interior point, gap 1e-9), run
    once per option set for this file's tests: the controller and each step's (QP, output), the output being
    the readable solution of that QP. Every step builds a new QP and the tests only read them."""
    return _replayed("paper-obstacle", steps, tuple(sorted(changes.items())))


OPTION_SETS = [
    {"obstacle_constraint": "soft"},
    {"obstacle_constraint": "hard"},
    {"discretization": "zoh", "heading_bound": "relative"},
    {"embedding": "secant", "obstacle_constraint": "hard"},  # an affine term c_i
    {"embedding": "ltv", "scheduling_iterations": 2},
    {"trust_region": 0.05},  # soft trust region with its slack
    {"trust_region": 0.2, "trust_region_mode": "hard"},
]
#: The slip-angle rows (binding in the swerve). OSQP's ADMM does not reach 1e-6 on them (measured on
#: paper-obstacle: "solved inaccurate", or the iteration cap at eps = 1e-8), so the sparse backend's rows
#: are proved by Clarabel solving its matrices, and the lockstep below takes the exact solvers.
SLIP = {"slip_limit": 0.025, "horizon": 16}


@pytest.mark.parametrize("changes", [*OPTION_SETS, SLIP], ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_sparse_qp_solved_by_clarabel_equals_the_readable_qp(changes):
    """The hand-assembled sparse QP, solved by Clarabel's own API, is the readable QP: same plan to 1e-6."""
    sparse, checked, seen_active = None, 0, False
    ctrl, steps = replayed(**changes)
    for qp, out in steps:
        if out.status != "optimal":
            continue
        sparse = sparse or SparseQP(ctrl.algorithm.layout)
        x, obj = solve_with_clarabel(*sparse.matrices(qp))
        z, u, _ = sparse.split(x)
        assert np.abs(qp.to_world(z) - out.predicted_states).max() < 1e-6
        assert np.abs(u - out.predicted_inputs).max() < 1e-6
        total = obj + qp.objective_constant(ctrl.algorithm.layout)
        assert abs(total - out.info["objective"]) < 1e-6 * max(1.0, abs(out.info["objective"]))
        checked += 1
        seen_active |= bool(qp.obs_active.any())
    assert checked >= 70 and seen_active


@pytest.mark.parametrize("changes", OPTION_SETS, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_sparse_osqp_backend_gives_the_readable_plan(changes):
    """Against the readable problem solved by Clarabel (interior point, 1e-9): OSQP through CVXPY once stops
    at its iteration cap with "solved inaccurate" on the soft trust region (4e-5 off), so it is no reference."""
    ctrl, steps = replayed(**changes)
    sparse = SparseOSQPBackend(ctrl.algorithm.layout, ctrl.problem.mpc.solver_tolerance)
    for qp, want in steps:
        res = sparse.solve(qp)
        assert res.status == want.status == "optimal"
        assert np.abs(qp.to_world(res.states) - want.predicted_states).max() < 1e-6
        assert np.abs(res.inputs - want.predicted_inputs).max() < 1e-6
        assert abs(res.info["max_slack"] - want.info["max_slack"]) < 1e-6


def stepped_beside_the_readable(ctrl, readable, z, steps):
    """``ctrl`` and ``readable`` stepped together from ``z``, each on the readable plan's next state: each
    sample's (output, readable output), with the same status, the same plan to 1e-6 and, when solved, the same
    objective (relative 1e-6)."""
    u = np.zeros(2)
    for k in range(steps):
        out, want = ctrl.step(k, z, u), readable.step(k, z, u)
        assert out.status == want.status, k
        assert np.abs(out.predicted_states - want.predicted_states).max() < 1e-6, k
        if want.status == "optimal":
            objective = want.info["objective"]
            assert abs(out.info["objective"] - objective) < 1e-6 * max(1.0, abs(objective)), k
        yield out, want
        z, u = want.predicted_states[1], want.u


@pytest.mark.parametrize("changes", [*OPTION_SETS, SLIP], ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_condensed_daqp_backend_gives_the_readable_plan(changes):
    """DAQP on the condensed QP, every step of each option set, against the readable problem solved by Clarabel:
    the same plan, slack and objective to 1e-6. These QPs come from the readable controller's Algorithm 1, which
    has no fused kernel, so the backend condenses each one itself."""
    ctrl, steps = replayed(**changes)
    daqp = make_backend("daqp", ctrl.algorithm.layout, ctrl.problem.mpc.solver_tolerance)
    for qp, want in steps:
        assert qp.block("H") is None
        res = daqp.solve(qp)
        assert res.status == want.status == "optimal", res.info
        assert np.abs(qp.to_world(res.states) - want.predicted_states).max() < 1e-6
        assert np.abs(res.inputs - want.predicted_inputs).max() < 1e-6
        assert abs(res.info["max_slack"] - want.info["max_slack"]) < 1e-6
        objective = want.info["objective"]
        assert abs(res.info["objective"] - objective) < 1e-6 * max(1.0, abs(objective))
        assert res.info["solver_status"] == "daqp: solved" and res.info["iterations"] >= 1


def test_daqp_is_given_its_tolerance_and_iteration_limit():
    """DAQP ignores a setting it does not know without a word, so the settings are read back from its workspace."""
    from mpcbook.controllers.backends.condensed import DAQP_TOLERANCE

    ctrl, steps = replayed()
    for tolerance in (DAQP_TOLERANCE, 1e-7):
        daqp = CondensedDAQPBackend(ctrl.algorithm.layout, tolerance)
        assert daqp.solve(steps[0][0]).status == "optimal"
        settings = daqp._model.settings
        assert settings["primal_tol"] == tolerance and settings["iter_limit"] == 2000


def test_the_daqp_controller_fuses_the_condensing_into_algorithm_1_up_to_its_horizon():
    """Up to ``FUSED_HORIZON`` the condensing is part of Algorithm 1's kernel (each QP arrives condensed); beyond
    it the backend condenses on matrix symbols itself. Both give the readable controller's plan."""
    from mpcbook.controllers.backends.condensed import FUSED_HORIZON

    sc = load_scenario("paper-obstacle")
    for horizon, fused in ((8, True), (FUSED_HORIZON, True), (FUSED_HORIZON + 1, False)):
        problem = sc.control_problem(sc.mpc.with_(horizon=horizon))
        ctrl, readable = LPVMPC(problem, solver="daqp"), LPVMPC(problem, solver="clarabel")
        assert (ctrl.backend.fused is ctrl.backend.qp) == fused and (ctrl.backend.fused is None) == (not fused)
        assert ctrl.backend.layout.horizon == horizon and ctrl.backend.qp.layout is ctrl.backend.layout
        for _, want in stepped_beside_the_readable(ctrl, readable, sc.initial_state, 3):
            assert want.status == "optimal" and (ctrl.last_qp.block("H") is not None) == fused


class ScriptedDAQP:
    """``daqp.Model`` that records its calls; each entry of ``script`` replaces one solve's outcome: an exception
    to raise, an ``(exitflag, edit)`` pair (``edit`` changes the point DAQP returns), or ``None`` (DAQP's own)."""

    made: list = []
    script: list = []
    #: flags DAQP's presolve answers at the next setups and updates (``None``: DAQP's own answer)
    refusals: list = []

    def __init__(self):
        import daqp

        self.real, self.calls = daqp.Model(), []
        ScriptedDAQP.made.append(self)

    def setup(self, *args):
        self.calls.append("setup")
        flag = ScriptedDAQP.refusals.pop(0) if ScriptedDAQP.refusals else None
        return self.real.setup(*args) if flag is None else (flag, 0.0)

    def update(self, **data):
        self.calls.append("update")
        flag = ScriptedDAQP.refusals.pop(0) if ScriptedDAQP.refusals else None
        return self.real.update(**data) if flag is None else flag

    @property
    def settings(self):
        return self.real.settings

    @settings.setter
    def settings(self, value):
        self.real.settings = value

    def solve(self):
        self.calls.append("solve")
        x, fval, exitflag, info = self.real.solve()
        outcome = ScriptedDAQP.script.pop(0) if ScriptedDAQP.script else None
        if isinstance(outcome, Exception):
            raise outcome
        if outcome is not None:
            exitflag, edit = outcome
            x = edit(np.array(x))
        return x, fval, exitflag, info


def test_daqp_failures_are_statuses_and_only_a_failed_workspace_is_set_up_again(monkeypatch):
    """An exception or a failure flag is a ``solver_error`` (the workspace set up afresh next time), an infeasible
    QP keeps its workspace, a non-finite point is an error, each with DAQP's own words; a solve is never raised."""
    from types import SimpleNamespace

    ctrl, steps = replayed()
    qps = [qp for qp, _ in steps[:10]]
    backend = CondensedDAQPBackend(ctrl.algorithm.layout)
    backend._daqp = SimpleNamespace(Model=ScriptedDAQP)
    monkeypatch.setattr(ScriptedDAQP, "made", [])
    keep = lambda x: x  # noqa: E731

    def nan(x):
        x[0] = np.nan
        return x

    monkeypatch.setattr(ScriptedDAQP, "script", [None, RuntimeError("daqp broke"), None, (-4, keep), None,
                                                 (-1, keep), None, (1, nan), (2, keep), (-9, keep)])
    expected = [  # status, DAQP's words, the workspace's calls after the solve
        ("optimal", "daqp: solved", ["setup", "solve"]),
        ("solver_error", "exception", ["setup", "solve", "update", "solve"]),
        ("optimal", "daqp: solved", ["setup", "solve"]),
        ("solver_error", "daqp: iteration limit", ["setup", "solve", "update", "solve"]),
        ("optimal", "daqp: solved", ["setup", "solve"]),
        ("infeasible", "daqp: infeasible", ["setup", "solve", "update", "solve"]),
        ("optimal", "daqp: solved", ["setup", "solve", "update", "solve", "update", "solve"]),
        ("solver_error", "daqp: solved", ["setup", "solve", "update", "solve", "update", "solve", "update", "solve"]),
        ("optimal", "daqp: solved (soft constraints violated)", ["setup", "solve"]),
        ("solver_error", "daqp exitflag -9", ["setup", "solve", "update", "solve"]),
    ]
    models = [0, 0, 1, 1, 2, 2, 2, 2, 3, 3]  # which workspace each solve ran in
    for qp, (status, words, calls), model in zip(qps, expected, models, strict=True):
        t0 = time.perf_counter()
        res = backend.solve(qp)
        wall = time.perf_counter() - t0
        assert (res.status, res.info["solver_status"]) == (status, words)
        assert len(ScriptedDAQP.made) == model + 1 and ScriptedDAQP.made[model].calls == calls
        assert 0.0 <= res.info["solver_time_s"] <= wall
        assert backend._model is (None if status == "solver_error" else ScriptedDAQP.made[model])
        if status == "optimal":
            N = ctrl.algorithm.layout.horizon
            assert res.states.shape == (N + 1, 6) and res.inputs.shape == (N, 2)
            assert set(res.info) == {"solver_status", "iterations", "solver_time_s", "objective", "max_slack"}
        else:
            assert res.states is None and res.inputs is None
            assert "objective" not in res.info and "max_slack" not in res.info
    # the exception's own message is kept
    monkeypatch.setattr(ScriptedDAQP, "script", [ValueError("singular working set")])
    res = backend.solve(qps[0])
    assert res.info == {"solver_status": "exception", "error": "singular working set",
                        "solver_time_s": res.info["solver_time_s"]}
    assert res.status == "solver_error" and res.states is None and res.inputs is None and backend._model is None
    # the presolve's refusals, at a setup or an update: no solve runs; only an infeasible QP keeps the workspace
    monkeypatch.setattr(ScriptedDAQP, "refusals", [-1, None, -1, -5])
    for status, words, made in (("infeasible", "daqp: infeasible (presolve)", 6), ("optimal", "daqp: solved", 7),
                                ("infeasible", "daqp: infeasible (presolve)", 7),
                                ("solver_error", "daqp: non-convex (presolve)", 7), ("optimal", "daqp: solved", 8)):
        res = backend.solve(qps[0])
        assert (res.status, res.info["solver_status"], len(ScriptedDAQP.made)) == (status, words, made)
        assert backend._model is (None if status == "solver_error" or made == 6 else ScriptedDAQP.made[-1])
    assert [m.calls for m in ScriptedDAQP.made[5:]] == [["setup"], ["setup", "solve", "update", "update"],
                                                         ["setup", "solve"]]


@pytest.mark.parametrize("changes", [{}, *OPTION_SETS, SLIP], ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_the_condensed_qp_has_the_documented_sizes_and_no_empty_column(changes):
    """The module notes' ``x = [u, s, t]`` and rows of ``G``, counted; every column of ``G`` holds an entry (a
    variable without a row would be a slack that nothing uses), and the simple bounds come first. (Rows may be
    empty: no input reaches ``psi_1``, ``X_1``, ``Y_1``, and an inactive obstacle row is all zeros.)"""
    ctrl, steps = replayed(**changes)
    layout, mpc = ctrl.algorithm.layout, ctrl.problem.mpc
    N, n_obs = mpc.horizon, layout.n_obs
    soft = mpc.obstacle_constraint == "soft"
    n_tr = 3 * (N - 1) + N if mpc.trust_region else 0
    trust_soft = bool(n_tr) and mpc.trust_region_mode == "soft"
    n_s, n_t = (n_obs * N if soft else 0), (n_tr if trust_soft else 0)
    axes = sum(any(layout.box_finite[j] for j in pair) for pair in ((0, 1), (2, 3)))
    rows = 4 * N + axes * N + N + n_obs * N + 2 * N + n_tr * (2 if trust_soft else 1) + (2 * N if mpc.slip_limit else 0)
    cqp = CondensedQP(layout)
    assert (cqp.nu, cqp.n_s, cqp.n_t, cqp.n, cqp.m) == (2 * N, n_s, n_t, 2 * N + n_s + n_t, rows)
    H, f, G, lower, upper, _ = cqp.fill(steps[0][0])
    assert H.shape == (cqp.n, cqp.n) and f.shape == (cqp.n,) and G.shape == (rows, cqp.n)
    assert lower.shape == upper.shape == (cqp.n + rows,)
    assert np.all(np.abs(G).sum(axis=0) > 0)
    np.testing.assert_array_equal(lower[:cqp.n], np.concatenate([np.tile(layout.input_lower, N), np.zeros(n_s + n_t)]))
    np.testing.assert_array_equal(upper[:2 * N], np.tile(layout.input_upper, N))
    assert np.all(upper[2 * N:cqp.n] == 1e30)
    # the slacks' costs: rho_2 s^2 + rho_1 s on the obstacle slacks, a linear weight on the trust region's
    slacks = np.arange(2 * N, 2 * N + n_s)
    np.testing.assert_array_equal(np.diag(H)[slacks], 2.0 * layout.slack_l2)
    np.testing.assert_array_equal(f[slacks], layout.slack_l1)
    np.testing.assert_array_equal(f[2 * N + n_s:], layout.trust_weight)
    np.testing.assert_array_equal(H[2 * N + n_s:, :], 0.0)
    if trust_soft:  # the soft trust region's two blocks: z - t <= centre + r, then z + t >= centre - r
        first = 4 * N + axes * N + N + n_obs * N + 2 * N
        t_cols = slice(2 * N + n_s, cqp.n)
        np.testing.assert_array_equal(G[first:first + n_tr, t_cols], -np.eye(n_tr))
        np.testing.assert_array_equal(G[first + n_tr:first + 2 * n_tr, t_cols], np.eye(n_tr))


def test_the_slip_rows_are_condensed_with_casadis_own_max():
    """NumPy's ``maximum`` on CasADi symbols works today with a ``FutureWarning`` and is announced to stop: the
    slip rows' speeds take CasADi's ``fmax``, so building the condensing warns of nothing."""
    sc = load_scenario("paper-obstacle")
    layout = QPLayout.from_problem(sc.control_problem(sc.mpc.with_(**SLIP)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert CondensedQP(layout).kernel is not None


@pytest.mark.parametrize("box", [(-5.0, np.inf, -np.inf, np.inf), (-np.inf, 60.0, -np.inf, np.inf),
                                 (-np.inf, np.inf, -2.0, np.inf), (-np.inf, np.inf, -np.inf, 3.0),
                                 (-np.inf, np.inf, -np.inf, np.inf)])
def test_a_position_box_with_some_entries_infinite_gets_rows_only_for_its_finite_axes(box):
    """One row per sample for an axis with a finite bound, none for an axis without: the condensed plan is the
    readable one's."""
    x = np.linspace(0.0, 40.0, 61)
    problem = ControlProblem(reference=kinematic_reference(x, 0.1 * x, 0.05), width_right=1.0, width_left=2.0,
                             mpc=MPCParams(), position_bounds=box)
    daqp, readable = LPVMPC(problem, solver="daqp"), LPVMPC(problem, solver="clarabel")
    N = problem.mpc.horizon
    axes = sum(any(np.isfinite(box[j]) for j in pair) for pair in ((0, 1), (2, 3)))
    assert daqp.backend.qp.m == 4 * N + axes * N + N + 2 * N
    for _, want in stepped_beside_the_readable(daqp, readable, np.array([0.0, 0.0, 12.0, 0.0, 0.1, 0.0]), 2):
        assert want.status == "optimal"


def test_a_violated_row_that_no_input_reaches_makes_the_condensed_qp_infeasible_as_the_readable_one():
    """Horizon 1 on paper-obstacle, P = 3 Q: from some sample on (16 when measured) the first predicted position,
    which no input reaches, lies outside the road band, so Problem 2 is infeasible. DAQP's presolve refuses such
    data at its setup or update; its solve, run anyway, reported "solved" on a plan that crossed the road's edge.
    Every sample: the readable controller's status and plan, and its objective when solved (P != Q reaches
    (14a)'s constant)."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(horizon=1, P=tuple(3.0 * np.asarray(sc.mpc.Q))))
    daqp, readable = LPVMPC(problem, solver="daqp"), LPVMPC(problem, solver="clarabel")
    statuses, qps = [], []
    for out, want in stepped_beside_the_readable(daqp, readable, sc.initial_state, 24):
        if want.status != "optimal":
            assert out.info["solver_status"] == "daqp: infeasible (presolve)"
        statuses.append(want.status)
        qps.append(readable.last_qp)
    first = statuses.index("infeasible")
    assert statuses == ["optimal"] * first + ["infeasible"] * (24 - first) and first > 0  # 16 when measured
    # a first QP refused at the setup leaves no workspace; one refused at an update keeps it for the next QP
    backend = CondensedDAQPBackend(daqp.algorithm.layout)
    t0 = time.perf_counter()
    res = backend.solve(qps[first])
    wall = time.perf_counter() - t0
    assert (res.status, res.info["solver_status"]) == ("infeasible", "daqp: infeasible (presolve)")
    assert backend._model is None and res.states is None and res.inputs is None
    assert set(res.info) == {"solver_status", "solver_time_s"} and 0.0 <= res.info["solver_time_s"] <= wall
    assert backend.solve(qps[first - 1]).status == "optimal"
    model = backend._model
    assert backend.solve(qps[first]).status == "infeasible" and backend._model is model
    again = backend.solve(qps[first - 1])
    assert again.status == "optimal" and backend._model is model
    np.testing.assert_allclose(again.inputs, CondensedDAQPBackend(daqp.algorithm.layout).solve(qps[first - 1]).inputs,
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("changes", [OPTION_SETS[1], OPTION_SETS[2]], ids=["hard", "zoh-relative"])
def test_the_condensed_rows_are_the_predicted_states_against_their_bounds(changes):
    """For any inputs ``u``, each row of ``G x`` minus its lower bound is the constraint's own margin on the states
    rolled out by the prediction ``z_{i+1} = A_i z_i + B_i u_i + c_i``: Table II's box on ``(vx, vy, psi,
    omega)`` with ``psi`` about ``psi_ref_i`` or 0, the position box, the road band (6) and the obstacle rows (8),
    on the QPs of the swerve (the car heading across the map's axes, the obstacle's rows active)."""
    ctrl, steps = replayed(**changes)
    layout = ctrl.algorithm.layout
    cqp = CondensedQP(layout)
    N, n = cqp.N, cqp.n
    relative = changes.get("heading_bound") == "relative"
    swerve = [qp for qp, _ in steps if qp.obs_active.sum() >= 3 and abs(qp.z0[4]) > 0.1]  # on the bend, past the disc
    assert len(swerve) >= 5
    rng = np.random.default_rng(5)
    for qp in swerve[:5]:
        _, _, G, lower, upper, _ = cqp.fill(qp)
        assert np.all(np.isfinite(qp.box)) and np.ptp(qp.z_ref[1:, 4]) > 0.0
        u = rng.uniform(-1.0, 1.0, (N, 2))
        Z = [qp.z0]
        for i in range(N):
            Z.append(qp.A[i] @ Z[i] + qp.B[i] @ u[i] + qp.c[i])
        Z = np.array(Z)
        y = G[:, :2 * N] @ u.ravel()  # the slacks at 0
        lo, hi = lower[n:], upper[n:]
        heading = qp.z_ref[1:, 4] if relative else np.zeros(N)
        centre = np.column_stack([np.zeros(N), np.zeros(N), heading, np.zeros(N)])
        state = slice(0, 4 * N)
        np.testing.assert_allclose((y - lo)[state], (Z[1:, 2:6] - layout.motion_lower - centre).ravel(), atol=1e-9)
        np.testing.assert_allclose((hi - y)[state], (layout.motion_upper + centre - Z[1:, 2:6]).ravel(), atol=1e-9)
        for axis in (0, 1):  # X then Y, steps 1..N
            rows = slice(4 * N + axis * N, 4 * N + (axis + 1) * N)
            np.testing.assert_allclose((y - lo)[rows], Z[1:, axis] - qp.box[2 * axis], atol=1e-9)
            np.testing.assert_allclose((hi - y)[rows], qp.box[2 * axis + 1] - Z[1:, axis], atol=1e-9)
        road = slice(6 * N, 7 * N)
        along_normal = np.sum(qp.road_normal * Z[1:, :2], axis=1)
        np.testing.assert_allclose((y - lo)[road], along_normal - qp.road_lower, atol=1e-9)
        np.testing.assert_allclose((hi - y)[road], qp.road_upper - along_normal, atol=1e-9)
        obstacle = slice(7 * N, 8 * N)
        margin = qp.obs_a[0] * Z[1:, 0] + qp.obs_b[0] * Z[1:, 1] - qp.obs_c[0]
        np.testing.assert_allclose((y - lo)[obstacle], margin, atol=1e-9)
        assert np.all(hi[obstacle] == 1e30)


@pytest.mark.parametrize("horizon, trust", [(1, "soft"), (2, "soft"), (2, "hard")])
def test_a_trust_region_at_the_shortest_horizons_gives_the_readable_plan(horizon, trust):
    """At N = 1 the trust region holds the steering alone (no state of steps 1..N-1); at N = 2 one state row
    block and two steering rows: the condensed plan, slack and objective are the readable problem's."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(horizon=horizon, trust_region=0.05, trust_region_mode=trust))
    daqp, readable = LPVMPC(problem, solver="daqp"), LPVMPC(problem, solver="clarabel")
    n_tr = 3 * (horizon - 1) + horizon
    assert daqp.backend.qp.n_t == (n_tr if trust == "soft" else 0)
    for _, want in stepped_beside_the_readable(daqp, readable, sc.initial_state, 3):
        assert want.status == "optimal"


#: Below this scheduled speed (m/s, the low-speed model's v_low) Lockstep does not compare the backends.
LOW_SPEED = VehicleParams().v_low


class Lockstep:
    """The readable backend, with every QP it solves also solved by the other backends and compared."""


    def __init__(self, readable, others):
        self.readable, self.others, self.name = readable, others, readable.name
        self.worst = {o.name: 0.0 for o in others}
        self.solved = 0
        self.stalled = []  # (backend, condition number of its Hessian) for each accepted stall
        self.standing = []  # the readable status of each QP scheduled below LOW_SPEED

    def solve(self, qp):
        ref = self.readable.solve(qp)
        if qp.schedule[:, 0].min() < LOW_SPEED:
            # a car stopping or standing (the low-speed model): forward Euler multiplies the lateral modes by
            # about 17 per sample there and the QPs are too ill-conditioned for the solvers to agree to 1e-6;
            # the policy's backup solves them in the closed loop (tested below), counted here, not compared
            self.standing.append(ref.status)
            return ref
        for other in self.others:
            res = other.solve(qp)
            if res.status == "solver_error" and str(res.info.get("solver_status")).startswith("ill-conditioned"):
                # the condensed backend refuses a QP whose Hessian is too ill-conditioned (the policy's backup
                # solves it); the 2-norm condition number, computed here, is within a factor n of its 1-norm one
                block = other.qp.fill(qp)[0][:other.qp.nu, :other.qp.nu]
                condition = np.linalg.cond(block)
                assert condition > MAX_CONDITION / other.qp.nu, (other.name, res.info, condition)
                self.stalled.append((other.name, condition))
                continue
            assert res.status == ref.status, (other.name, res.status, ref.status)
            if ref.status == "optimal":
                gap = max(np.abs(res.states - ref.states).max(), np.abs(res.inputs - ref.inputs).max())
                self.worst[other.name] = max(self.worst[other.name], gap)
        self.solved += ref.status == "optimal"
        return ref


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-rt", "paper-obstacle", *SUITE])
def test_every_backend_equals_the_readable_problem_on_every_step(name):
    """Each backend, fed each QP of the readable closed loop, returns its plan to 1e-6 (states and inputs)."""
    sc = load_scenario(name)
    problem = sc.control_problem()
    ctrl = LPVMPC(problem)
    tol = problem.mpc.solver_tolerance
    others = [make_backend(s, ctrl.algorithm.layout, tol) for s in BACKENDS if s != "osqp"]
    ctrl.policy.backend = lockstep = Lockstep(ctrl.backend, others)
    res = run_closed_loop(problem, ctrl, sc.initial_state, sc.steps, scenario=sc.name)
    # only the blocked road's stop schedules speeds below v_low; every other QP is compared
    assert not lockstep.standing or name.endswith("blocked-road.toml")
    driving = [k for k in range(sc.steps) if res.states[k, 2] >= 1.2 * LOW_SPEED]
    assert all(res.status[k] == "optimal" for k in driving)
    if not lockstep.standing:
        assert res.summary["failures"] == 0
    assert lockstep.solved >= sc.steps - len(lockstep.standing)
    for other, gap in lockstep.worst.items():
        assert gap < 1e-6, (other, gap)
    # stalls only where the speed falls far below forward Euler's stability limit: the blocked road's stop
    assert not lockstep.stalled or (name.endswith("blocked-road.toml") and len(lockstep.stalled) <= 0.2 * sc.steps)


def test_matrix_condensing_equals_the_scalar_one(monkeypatch):
    """Beyond FUSED_HORIZON the condensing is written on CasADi's matrix symbols (MX) instead of scalar ones
    (SX): the same H, f, G, bounds and prediction, to rounding, on the QPs of a closed loop."""
    import mpcbook.controllers.backends.condensed as condensed

    checked = 0
    ctrl, steps = replayed()
    scalar = condensed.CondensedQP(ctrl.algorithm.layout)
    monkeypatch.setattr(condensed, "FUSED_HORIZON", 0)
    matrix = condensed.CondensedQP(ctrl.algorithm.layout)
    assert scalar.symbol is not matrix.symbol
    for qp, out in steps[:60]:
        a, b = scalar.fill(qp), matrix.fill(qp)
        for x, y in zip(a[:5], b[:5], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * (1 + np.abs(x).max()))
        assert a[5] == pytest.approx(b[5], rel=1e-12)
        u = out.predicted_inputs.ravel()
        np.testing.assert_allclose(scalar.states(u), matrix.states(u), atol=1e-10)
        checked += 1
    assert checked == 60


@pytest.mark.slow
def test_a_long_horizon_condensed_on_matrix_symbols_gives_the_readable_plan():
    """N = 24 (beyond FUSED_HORIZON: the condensing is not fused into the stage kernel): DAQP's plan is the
    readable problem's on every step of 80 samples of paper-obstacle."""
    from mpcbook.controllers.backends.condensed import FUSED_HORIZON

    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(horizon=24))
    assert problem.mpc.horizon > FUSED_HORIZON
    ctrl = LPVMPC(problem)
    daqp = make_controller("lpvmpc", problem, solver="daqp").backend
    assert daqp.fused is None
    ctrl.policy.backend = lockstep = Lockstep(ctrl.backend, [daqp])
    res = run_closed_loop(problem, ctrl, sc.initial_state, 80)
    assert res.summary["failures"] == 0 and lockstep.solved == 80
    assert lockstep.worst[daqp.name] < 1e-6


class SparseByClarabel:
    """The sparse backend's matrices (:class:`SparseQP`) solved by Clarabel, as a backend."""

    name = "osqp-sparse matrices, Clarabel"

    def __init__(self, layout):
        self.sparse = SparseQP(layout)

    def solve(self, qp):
        x, _ = solve_with_clarabel(*self.sparse.matrices(qp))
        z, u, _ = self.sparse.split(x)
        return QPSolution("optimal", z, u, {})


@pytest.mark.slow
def test_every_backend_equals_the_readable_problem_with_the_slip_bound():
    """The slip rows (qp.py) in every backend, on every QP of the closed loop on paper-obstacle, rows binding:
    the readable problem by Clarabel, the condensed DAQP and the sparse backend's matrices (by Clarabel, SLIP)."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(**SLIP))
    ctrl = make_controller("lpvmpc", problem, solver="clarabel")
    layout = ctrl.algorithm.layout
    assert layout.has_slip_limit
    others = [make_backend("daqp", layout, problem.mpc.solver_tolerance), SparseByClarabel(layout)]
    ctrl.policy.backend = lockstep = Lockstep(ctrl.backend, others)
    res = run_closed_loop(problem, ctrl, sc.initial_state, sc.steps, scenario=sc.name)
    assert res.summary["failures"] == 0 and lockstep.solved >= sc.steps
    for other, gap in lockstep.worst.items():
        assert gap < 1e-6, (other, gap)
    # the bound binds: the plant's front slip peaks at L (the rows hold with the scheduled vx, the plant's differs)
    L, validity = SLIP["slip_limit"], res.summary["model_validity"]
    assert 0.9 * L < validity["max_abs_slip_front_rad"] < 1.2 * L and validity["valid"]


@pytest.mark.slow
@pytest.mark.parametrize("solver", [s for s in BACKENDS if s != "osqp"])
def test_closed_loop_of_every_backend_equals_the_readable_one(solver):
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem()
    ref = run_closed_loop(problem, LPVMPC(problem), sc.initial_state, sc.steps)
    other = run_closed_loop(problem, make_controller("lpvmpc", problem, solver=solver), sc.initial_state, sc.steps)
    assert other.summary["failures"] == 0 and other.solver == solver
    assert np.abs(other.states - ref.states).max() < 1e-6


def test_the_condition_estimate_is_lapacks_one_norm_bound():
    # The reference is ||H||_1 ||H^-1||_1 with H^-1 = Q diag(1/d) Q' known, not inverted: inverting H (as
    # np.linalg.cond does) errs by about cond * eps, 5e-6 at cond 3e12. The estimate is a lower bound in
    # exact arithmetic; computed from H's Cholesky factor it may exceed it by rounding, at most about
    # n * cond * eps (the factor's backward error, amplified by the condition): 4e-15 at cond 1 with n = 16.
    rng = np.random.default_rng(3)
    for n in (4, 16, 40):
        for scale in (1.0, 1e6, 1e12):
            Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
            d = np.geomspace(1.0, scale, n)
            H = Q @ np.diag(d) @ Q.T
            H = (H + H.T) / 2
            exact = np.abs(H).sum(axis=0).max() * np.abs(Q @ np.diag(1.0 / d) @ Q.T).sum(axis=0).max()
            rounding = n * exact * np.finfo(float).eps
            estimate = input_block_condition(np.pad(H, (0, 3)), n)  # the slacks' (zero) block is left out
            assert exact / 10 <= estimate <= exact * (1 + rounding), (n, scale, estimate, exact)
    assert input_block_condition(np.zeros((4, 4)), 4) == np.inf  # not positive definite
    assert input_block_condition(np.diag([1.0, -1.0]), 2) == np.inf  # indefinite
    # positive definite, but LAPACK's reciprocal condition number underflows to 0: infinite, not a division by 0
    assert input_block_condition(np.diag([1e300, 1e-300]), 2) == np.inf


def test_an_ill_conditioned_condensed_qp_is_refused_not_answered_wrongly():
    """paper-rt at N = 32: the schedule slows to 7 m/s late in the horizon, forward Euler's A(p) is unstable
    there and the condensed Hessian reaches 1e14; DAQP then reported "solved" 7 m from the optimum. Every
    QP of the first 8 samples is now either solved as Clarabel solves it or refused as ill-conditioned."""
    sc = load_scenario("paper-rt")
    problem = sc.control_problem(sc.mpc.with_(horizon=32))
    ctrl = make_controller("lpvmpc", problem, solver="osqp-sparse")
    daqp = make_backend("daqp", ctrl.algorithm.layout, problem.mpc.solver_tolerance)
    referee = CvxpyBackend(ctrl.algorithm.layout, "clarabel")
    z, u, outcomes = sc.initial_state.copy(), np.zeros(2), []
    for k in range(8):
        out = ctrl.step(k, z, u)
        qp = ctrl.last_qp
        t0 = time.perf_counter()
        mine = daqp.solve(qp)
        wall = time.perf_counter() - t0
        ref = referee.solve(qp)
        assert ref.status == "optimal"
        if mine.status == "optimal":
            assert np.abs(qp.to_world(mine.states) - qp.to_world(ref.states)).max() < 1e-6, k
            outcomes.append("solved")
        else:
            condition = mine.info["condition"]
            assert mine.status == "solver_error" and condition > MAX_CONDITION, k
            assert mine.info == {"solver_status": f"ill-conditioned: condition number {condition:.1e} of the condensed"
                                 " Hessian", "condition": condition, "solver_time_s": mine.info["solver_time_s"]}
            assert 0.0 <= mine.info["solver_time_s"] <= wall and mine.states is None and mine.inputs is None
            outcomes.append("refused")
        z, u = out.predicted_states[1], out.u
    assert "refused" in outcomes and "solved" in outcomes


@pytest.mark.slow
def test_a_stalled_condensed_qp_is_handed_to_the_backup_and_the_closed_loop_is_unchanged():
    """The blocked road brakes to about 2 m/s, where the condensed Hessian's condition number passes 1e11 and
    DAQP is refused the QP: the policy gives it to Clarabel, recorded per step, and the loop is the readable one."""
    sc = load_scenario(str(Path(__file__).parent / "scenarios" / "blocked-road.toml"))
    problem = sc.control_problem()
    ref = run_closed_loop(problem, LPVMPC(problem), sc.initial_state, sc.steps)
    fast = run_closed_loop(problem, make_controller("lpvmpc", problem, solver="daqp"), sc.initial_state, sc.steps)
    assert fast.summary["failures"] == 0 and set(fast.status) == {"optimal"}
    backed_up = [k for k, info in enumerate(fast.infos) if info.get("backup_solver")]
    assert backed_up and all(fast.infos[k]["backup_solver"] == "cvxpy-clarabel" for k in backed_up)
    assert np.all(fast.states[backed_up, 2] < 5.0)  # only at low speed (the run starts at 10 m/s)
    assert np.abs(fast.states - ref.states).max() < 1e-6


def test_sparse_backend_without_obstacles_and_infinite_box():
    """Sizes and bounds for a road with no obstacle and no position box (all entries infinite)."""
    x = np.linspace(0.0, 40.0, 61)
    problem = ControlProblem(reference=kinematic_reference(x, 0.1 * x, 0.05), width_right=1.0, width_left=2.0,
                             mpc=MPCParams(heading_bound="relative"))
    readable, sparse = LPVMPC(problem), LPVMPC(problem, solver="osqp-sparse")
    z0 = np.array([0.0, 0.0, 12.0, 0.0, 0.1, 0.0])
    a, b = readable.step(0, z0, np.zeros(2)), sparse.step(0, z0, np.zeros(2))
    assert sparse.backend.qp.n == 6 * 9 + 2 * 8
    assert a.status == b.status == "optimal"
    assert a.info["max_slack"] == b.info["max_slack"] == 0.0  # no obstacle, no slack
    assert np.abs(a.predicted_states - b.predicted_states).max() < 1e-6


def test_sparse_backend_reports_an_infeasible_qp_and_falls_back_like_the_readable_one():
    x = np.linspace(0.0, 40.0, 61)
    problem = ControlProblem(reference=kinematic_reference(x, 0.3 * x, 0.05), width_right=2.0, width_left=3.0,
                             mpc=MPCParams(obstacle_constraint="hard"))
    z = np.array([0.0, 0.0, 12.0, 0.0, float(np.arctan(0.3)), 0.0])
    z[:2] += 10.0 * np.array([-np.sin(z[4]), np.cos(z[4])])  # 10 m off a 3 m wide left side
    u_prev = np.array([0.1, 1.0])
    outs = [LPVMPC(problem, solver=s).step(0, z, u_prev) for s in ("osqp", "osqp-sparse")]
    for out in outs:
        assert out.status == "infeasible" and out.info["fallback"]
    assert np.array_equal(outs[0].u, outs[1].u)
    np.testing.assert_allclose(outs[0].predicted_states, outs[1].predicted_states, rtol=0, atol=1e-12)


def test_a_stalled_warm_start_is_restarted_cold(monkeypatch):
    """Both OSQP backends: a warm solve that stops at the iteration cap is re-solved once from a fresh setup."""
    qps = [qp for qp, _ in replayed()[1][:62]]
    layout = Algorithm1(load_scenario("paper-obstacle").control_problem()).layout
    readable, sparse = CvxpyBackend(layout), SparseOSQPBackend(layout)
    for qp in qps[:-1]:
        readable.solve(qp)
        sparse.solve(qp)
    want = CvxpyBackend(layout, "clarabel").solve(qps[-1])
    # sparse: the persistent solver's cap set to 1 iteration, so the warm solve stalls
    sparse._osqp.update_settings(max_iter=1)
    got = sparse.solve(qps[-1])
    assert got.status == "optimal" and got.info["cold_restart"]
    assert np.abs(got.states - want.states).max() < 1e-6
    # readable: the warm solve capped at 1 iteration, the cold one as configured
    original_solve = readable.problem.solve

    def solve(**kwargs):
        if kwargs.get("warm_start", True):
            kwargs["max_iter"] = 1
        return original_solve(**kwargs)

    monkeypatch.setattr(readable.problem, "solve", solve)
    again = readable.solve(qps[-1])
    assert again.status == "optimal" and again.info["cold_restart"]
    assert np.abs(again.states - want.states).max() < 1e-6


class RefusingOSQP(osqp.OSQP):
    """OSQP refusing every update of one bound vector without the other, as OSQP does when its stored,
    rescaled lower bounds exceed the new upper bounds by rounding: the vectors (cost included) stay those of
    the last solve, the matrices are updated, and no error reaches the caller."""

    refused = 0

    def update(self, **kwargs):
        if ("l" in kwargs) != ("u" in kwargs):
            RefusingOSQP.refused += 1
            kwargs = {k: v for k, v in kwargs.items() if k not in ("q", "l", "u")}
        return super().update(**kwargs)


def test_a_re_solve_at_the_same_state_is_solved_on_its_own_bounds(monkeypatch):
    """A second QP at the last QP's z_k and c (another schedule within one sample) has the last QP's lower
    bounds, which hold only the equality rows' data: the readable OSQP problem must not hand OSQP its new
    upper bounds alone, which OSQP may refuse, but solve it on its own data: Clarabel's plan to 1e-6."""
    monkeypatch.setattr(osqp, "OSQP", RefusingOSQP)
    monkeypatch.setattr(RefusingOSQP, "refused", 0)
    qps = [qp for qp, _ in replayed()[1][30:42]]
    layout = Algorithm1(load_scenario("paper-obstacle").control_problem()).layout
    readable, exact = CvxpyBackend(layout), CvxpyBackend(layout, "clarabel")
    for qp in qps[:-1]:
        readable.solve(qp)
    # the next sample's QP moved back to the last one's state: new schedule, reference and bounds
    again = dataclasses.replace(qps[-1], z0=qps[-2].z0.copy(), c=qps[-2].c.copy())
    got, want = readable.solve(again), exact.solve(again)
    assert got.status == want.status == "optimal"
    assert np.abs(got.states - want.states).max() < 1e-6 and np.abs(got.inputs - want.inputs).max() < 1e-6
    # OSQP was never handed one bound vector alone, and the last QP's plan is far from this one's (a plan
    # on the last QP's bounds would fail above)
    assert RefusingOSQP.refused == 0
    assert np.abs(exact.solve(qps[-2]).states - want.states).max() > 1e-2


def test_each_solvers_statuses_map_onto_the_policys():
    """OSQP's, CVXPY's and DAQP's own codes, by their names: solved, inaccurate, infeasible, anything else."""
    import cvxpy as cp
    import osqp

    from mpcbook.controllers.backends.condensed import daqp_status
    from mpcbook.controllers.backends.cvxpy_qp import cvxpy_status
    from mpcbook.controllers.backends.osqp_sparse import osqp_status

    S = osqp.SolverStatus
    osqp_expected = {S.OSQP_SOLVED: "optimal", S.OSQP_SOLVED_INACCURATE: "optimal_inaccurate",
                     S.OSQP_PRIMAL_INFEASIBLE: "infeasible", S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: "infeasible"}
    for status in S:
        assert osqp_status(status.value) == osqp_expected.get(status, "solver_error"), status
    cvxpy_expected = {cp.OPTIMAL: "optimal", cp.OPTIMAL_INACCURATE: "optimal_inaccurate", cp.INFEASIBLE: "infeasible",
                      cp.INFEASIBLE_INACCURATE: "infeasible"}
    for status in (*cvxpy_expected, cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE, cp.SOLVER_ERROR, cp.USER_LIMIT, None):
        assert cvxpy_status(status) == cvxpy_expected.get(status, "solver_error"), status
    # DAQP: 1 solved, 2 solved with soft constraints violated, -1 infeasible, -2..-6 failures
    assert [daqp_status(flag) for flag in (1, 2, -1, -2, -3, -4, -5, -6)] == [
        "optimal", "optimal", "infeasible"] + ["solver_error"] * 5


class RecordingOSQP(osqp.OSQP):
    """OSQP that keeps each setup's settings and each solve's result; ``edit``, when set, changes the
    next solve's result once (as OSQP would report another outcome)."""

    setups: list = []
    results: list = []
    edit = None

    def setup(self, *args, **settings):
        RecordingOSQP.setups.append(settings)
        return super().setup(*args, **settings)

    def solve(self, **kwargs):
        res = super().solve(**kwargs)
        if RecordingOSQP.edit is not None:
            RecordingOSQP.edit(res)
            RecordingOSQP.edit = None
        RecordingOSQP.results.append(res)
        return res


def unpolished(res):
    """An ``edit`` of RecordingOSQP: the result reports a polish that failed (OSQP's code -1)."""
    res.info.status_polish = -1


def solved_inaccurate(res):
    """An ``edit`` of RecordingOSQP: the result reports OSQP's "solved inaccurate"."""
    res.info.status_val, res.info.status = osqp.SolverStatus.OSQP_SOLVED_INACCURATE, "solved inaccurate"


@pytest.fixture
def recorded(monkeypatch):
    """Two QPs of paper-obstacle's first samples, and the sparse backend on a recording OSQP; warnings fail.
    The second sample's car is 0.6 m on and 0.04 m/s faster (a new ``z_k``: not a re-solve of the first)."""
    monkeypatch.setattr(osqp, "OSQP", RecordingOSQP)
    monkeypatch.setattr(RecordingOSQP, "setups", [])
    monkeypatch.setattr(RecordingOSQP, "results", [])
    monkeypatch.setattr(RecordingOSQP, "edit", None)
    sc = load_scenario("paper-obstacle")
    alg = Algorithm1(sc.control_problem())
    z = sc.initial_state
    qps = [alg.data(0, z, np.zeros(2)), alg.data(1, z + np.array([0.6, 0.05, 0.04, 0.0, 0.0, 0.0]), np.zeros(2))]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # among them OSQP's for a solve that leaves raise_error to its default
        yield SparseOSQPBackend(alg.layout, 1e-7), qps


def test_the_sparse_backend_reports_osqps_own_figures_and_warm_starts(recorded, capfd):
    backend, (qp0, qp1) = recorded
    first, again, second = backend.solve(qp0), backend.solve(qp0), backend.solve(qp1)
    assert RecordingOSQP.setups == [{"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": OSQP_MAX_ITER, "polishing": True,
                                     "warm_starting": True, "verbose": False}]
    assert capfd.readouterr().out == ""  # not verbose
    for sol, res in zip((first, again, second), RecordingOSQP.results, strict=True):
        assert sol.status == "optimal" and res.info.status == "solved"
        assert sol.info["solver_status"] == "solved" and sol.info["cold_restart"] is False
        assert sol.info["iterations"] == res.info.iter and sol.info["solver_time_s"] == res.info.run_time
    # warm-started from its own solution, the same QP takes fewer ADMM iterations than from cold
    assert again.info["iterations"] < first.info["iterations"]
    np.testing.assert_allclose(again.states, first.states, rtol=0, atol=1e-6)


def test_an_unpolished_warm_solve_is_restarted_cold_and_both_solver_times_count(recorded):
    backend, (qp0, qp1) = recorded
    backend.solve(qp0)

    RecordingOSQP.edit = unpolished
    sol = backend.solve(qp1)
    warm, cold = RecordingOSQP.results[1:]
    assert warm.info.status_polish == -1 and len(RecordingOSQP.setups) == 2
    assert sol.status == "optimal" and sol.info["cold_restart"] is True
    assert sol.info["solver_time_s"] == pytest.approx(warm.info.run_time + cold.info.run_time, rel=1e-12)
    assert sol.info["iterations"] == cold.info.iter


def test_a_cold_restart_that_stalls_too_is_reported_not_raised(recorded):
    backend, (qp0, qp1) = recorded
    assert backend.solve(qp0).status == "optimal"
    backend.settings["max_iter"] = 1  # the restart's setup
    backend._osqp.update_settings(max_iter=1)  # and the persistent solver's
    sol = backend.solve(qp1)
    assert len(RecordingOSQP.setups) == 2 and RecordingOSQP.setups[1]["max_iter"] == 1
    assert sol.status == "solver_error" and sol.states is None and sol.inputs is None
    assert sol.info["cold_restart"] is True and sol.info["solver_status"] == RecordingOSQP.results[-1].info.status


def test_an_inaccurate_solve_keeps_its_plan_and_a_solved_one_with_a_non_finite_plan_is_an_error(recorded):
    backend, (qp0, _) = recorded

    def non_finite(res):
        res.x[3] = np.nan

    RecordingOSQP.edit = solved_inaccurate
    sol = backend.solve(qp0)  # a cold solve: no restart
    assert sol.status == "optimal_inaccurate" and sol.info["solver_status"] == "solved inaccurate"
    assert np.isfinite(sol.states).all() and sol.inputs.shape == (qp0.B.shape[0], 2)
    backend._osqp = None  # the next solve sets up again, cold
    RecordingOSQP.edit = non_finite
    sol = backend.solve(qp0)
    assert RecordingOSQP.results[-1].info.status == "solved"
    assert sol.status == "solver_error" and sol.states is None and sol.inputs is None


def test_two_obstacles_across_a_soft_road_give_every_backend_the_same_slack_and_objective():
    """Two discs wider than the road (soft mode): the slack is metres, not zero, and every backend and
    both readable forms report the same plan, largest slack and objective (constant included), each
    with its solver's own status text."""
    x = np.linspace(0.0, 60.0, 121)
    problem = ControlProblem(reference=kinematic_reference(x, 0 * x, 0.05), width_right=2.0, width_left=2.0,
                             obstacles=(Obstacle(5.0, 0.3, 2.5), Obstacle(6.0, -0.4, 2.5)),
                             mpc=MPCParams(obstacle_constraint="soft"))
    alg = Algorithm1(problem)
    qp = alg.data(0, np.array([0.0, 0.0, 12.0, 0.0, 0.0, 0.0]), np.zeros(2))
    assert qp.obs_active.all()
    want = CvxpyBackend(alg.layout, "clarabel").solve(qp)
    assert want.status == "optimal" and want.info["max_slack"] > 1.0
    assert want.info["solver_status"] == want.info["cvxpy_status"] == "optimal"  # CVXPY keeps Clarabel's own
    others = {name: make_backend(name, alg.layout, problem.mpc.solver_tolerance) for name in BACKENDS}
    others["clarabel, literal form"] = CvxpyBackend(alg.layout, "clarabel", "literal")
    results = {name: backend.solve(qp) for name, backend in others.items()}
    for name, got in results.items():
        assert got.status == "optimal", name
        assert got.info["max_slack"] == pytest.approx(want.info["max_slack"], rel=1e-6), name
        assert got.info["objective"] == pytest.approx(want.info["objective"], rel=1e-6), name
        assert np.abs(got.states - want.states).max() < 1e-6, name
        assert got.info["iterations"] > 0, name
    # a first solve has no warm start to restart from (OSQP's polish fails on this QP: measured)
    assert results["osqp"].info["cold_restart"] is results["osqp-sparse"].info["cold_restart"] is False
    assert results["osqp"].info["solver_status"] == results["osqp-sparse"].info["solver_status"] == "solved"
    assert results["osqp"].info["cvxpy_status"] == "optimal"


def test_the_readable_backend_restarts_only_a_warm_solve_and_counts_both_solver_times(recorded):
    """Through CVXPY's OSQP interface: a first solve is never re-run (nothing to restart from), a warm one
    that ends unpolished is re-run cold once, and the solver time is the sum of both runs."""
    sparse, (qp0, qp1) = recorded
    readable = CvxpyBackend(sparse.layout, "osqp", tolerance=1e-7)

    RecordingOSQP.edit = unpolished  # even the first solve's polish "fails": no restart
    first = readable.solve(qp0)
    assert len(RecordingOSQP.results) == 1 and first.info["cold_restart"] is False
    assert first.info["solver_time_s"] == RecordingOSQP.results[0].info.run_time
    readable.solve(qp0)  # the same QP again: a re-solve at the same z_k, set up afresh, polished, not re-run
    assert len(RecordingOSQP.results) == 2 and len(RecordingOSQP.setups) == 2
    RecordingOSQP.edit = unpolished
    sol = readable.solve(qp1)
    warm, cold = RecordingOSQP.results[2:]
    assert sol.status == "optimal" and sol.info["cold_restart"] is True
    assert sol.info["solver_time_s"] == pytest.approx(warm.info.run_time + cold.info.run_time, rel=1e-12)
    assert sol.info["iterations"] == cold.info.iter and sol.info["solver_status"] == cold.info.status
    want = CvxpyBackend(sparse.layout, "clarabel").solve(qp1)
    assert np.abs(sol.states - want.states).max() < 1e-6


@pytest.mark.parametrize("changes", [{}, *OPTION_SETS, SLIP], ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_the_sparse_qp_has_the_rows_and_columns_of_its_table_and_no_empty_row(changes):
    """The module's table, counted: every block's rows, in order, each with an entry; P is OSQP's form."""
    sc = load_scenario("paper-obstacle")
    mpc = sc.mpc.with_(**changes)
    layout = QPLayout.from_problem(sc.control_problem(mpc))
    qp = SparseQP(layout)
    N, n_obs = mpc.horizon, layout.n_obs
    soft = mpc.obstacle_constraint == "soft"
    trust = 3 * (N - 1) + N if mpc.trust_region else 0
    trust_soft = trust and mpc.trust_region_mode == "soft"
    rows = (6 + 6 * N + 6 * N + N + n_obs * N + (n_obs * N if soft else 0) + 2 * N + 2 * N
            + (3 * trust if trust_soft else trust) + (2 * N if mpc.slip_limit else 0))
    columns = 6 * (N + 1) + 2 * N + (n_obs * N if soft else 0) + (trust if trust_soft else 0)
    assert (qp.m, qp.n) == (rows, columns) and qp.A_pattern.shape == (rows, columns)
    assert (qp.r_init, qp.r_dyn, qp.r_box, qp.r_road, qp.r_obs) == (0, 6, 6 + 6 * N, 6 + 12 * N, 6 + 13 * N)
    assert np.all(np.diff(qp.A_pattern.tocsr().indptr) > 0)  # no row without an entry
    assert np.all(np.diff(qp.A_pattern.indptr) > 0)  # nor a column
    assert qp.P.format == "csc" and qp.P.shape == (columns, columns) and sp.triu(qp.P).nnz == qp.P.nnz


@pytest.mark.parametrize("heading_bound", ["absolute", "relative"])
def test_the_sparse_qps_state_rows_carry_table_iis_box_and_the_heading_about_the_reference(heading_bound):
    """(14d) row by row: ``X`` and ``Y`` in the position box, ``(vx, vy, omega)`` in Table II's
    bounds and ``psi`` in its bounds about ``psi_ref_i`` (relative) or about 0 (absolute), i = 1..N."""
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem(sc.mpc.with_(heading_bound=heading_bound))
    alg = Algorithm1(problem)
    qp = alg.data(0, sc.initial_state, np.zeros(2))
    sparse = SparseQP(alg.layout)
    _, l, u = sparse.fill(qp)[1:]
    mpc, N = problem.mpc, problem.mpc.horizon
    assert np.all(np.isfinite(qp.box)) and np.ptp(qp.z_ref[1:, 4]) > 0  # four finite sides, a turning reference
    rows = sparse.r_box + 6 * np.arange(N)[:, None] + np.arange(6)
    psi_ref = qp.z_ref[1:, 4] if heading_bound == "relative" else np.zeros(N)
    lower = np.column_stack([np.full(N, qp.box[0]), np.full(N, qp.box[2]), np.full(N, mpc.vx_min),
                             np.full(N, -mpc.vy_max), psi_ref - mpc.psi_max, np.full(N, -mpc.omega_max)])
    upper = np.column_stack([np.full(N, qp.box[1]), np.full(N, qp.box[3]), np.full(N, mpc.vx_max),
                             np.full(N, mpc.vy_max), psi_ref + mpc.psi_max, np.full(N, mpc.omega_max)])
    np.testing.assert_array_equal(l[rows], lower)
    np.testing.assert_array_equal(u[rows], upper)


#: CVXPY's words when a solver reports an inaccurate solution (cvxpy/problems/problem.py), a UserWarning.
CVXPY_INACCURATE = ("Solution may be inaccurate. Try another solver, adjusting the solver settings, or solve with "
                    "verbose=True for more information.")


def test_the_readable_backend_silences_cvxpys_inaccurate_solution_warning_and_no_other(recorded, monkeypatch):
    """An inaccurate solve is recorded as ``optimal_inaccurate``; CVXPY's warning about it would repeat that
    at every such sample, so it alone is silenced: any other warning of the solve reaches the caller."""
    sparse, (qp0, _) = recorded
    readable = CvxpyBackend(sparse.layout, "osqp", tolerance=1e-7)
    original = readable.problem.solve

    def solve(**kwargs):
        out = original(**kwargs)
        warnings.warn(CVXPY_INACCURATE, UserWarning, stacklevel=1)
        warnings.warn("another warning of the solve", UserWarning, stacklevel=1)
        warnings.warn("Solution may be inaccurate, says another library", RuntimeWarning, stacklevel=1)
        return out

    monkeypatch.setattr(readable.problem, "solve", solve)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        sol = readable.solve(qp0)
    assert sol.status == "optimal"
    assert [(type(w.message), str(w.message)) for w in seen] == [
        (UserWarning, "another warning of the solve"),
        (RuntimeWarning, "Solution may be inaccurate, says another library")]


def test_a_solver_exception_in_the_readable_backend_is_a_solver_error_with_the_solver_time_spent(recorded,
                                                                                                 monkeypatch):
    """CVXPY raising ``SolverError`` gives a ``solver_error`` with its words; when it is the cold restart
    that raises, the time of the warm solve before it is still counted."""
    sparse, (qp0, qp1) = recorded
    readable = CvxpyBackend(sparse.layout, "osqp", tolerance=1e-7)
    original = readable.problem.solve

    def failing(**kwargs):
        raise cp.SolverError("injected failure")

    monkeypatch.setattr(readable.problem, "solve", failing)
    sol = readable.solve(qp0)
    assert (sol.status, sol.states, sol.inputs) == ("solver_error", None, None)
    assert sol.info == {"solver_status": "SolverError", "error": "injected failure", "solver_time_s": 0.0}

    def cold_fails(**kwargs):
        if not kwargs["warm_start"]:
            raise cp.SolverError("the cold restart failed")
        return original(**kwargs)

    monkeypatch.setattr(readable.problem, "solve", cold_fails)
    readable.solve(qp0)  # a first solve: afterwards OSQP has a start
    RecordingOSQP.edit = unpolished  # the warm solve's polish fails: restarted cold, which raises
    sol = readable.solve(qp1)
    warm = RecordingOSQP.results[-1]
    assert (sol.status, sol.states, sol.inputs) == ("solver_error", None, None)
    assert sol.info == {"solver_status": "SolverError", "error": "the cold restart failed",
                        "solver_time_s": warm.info.run_time}
    assert warm.info.run_time > 0


@pytest.mark.parametrize("extra_stats,polished", [
    (SimpleNamespace(info=SimpleNamespace(status_polish=-1)), False),  # OSQP: polishing failed
    (SimpleNamespace(info=SimpleNamespace(status_polish=1)), True),  # polished
    (SimpleNamespace(info=SimpleNamespace(status_polish=0)), True),  # not run: nothing failed
    (SimpleNamespace(info=SimpleNamespace()), True),  # an OSQP without the field
    (SimpleNamespace(), True),  # no OSQP info at all
    (None, True),  # Clarabel: CVXPY passes on no extra statistics
])
def test_only_a_failed_polish_counts_as_unpolished(extra_stats, polished):
    prob = SimpleNamespace(solver_stats=SimpleNamespace(extra_stats=extra_stats))
    assert _polished(prob) is polished


def test_the_readable_backend_keeps_an_inaccurate_plan_and_gives_none_at_the_iteration_cap(recorded, monkeypatch):
    """OSQP's "solved inaccurate" is ``optimal_inaccurate`` with its plan, and CVXPY's warning about it does
    not escape (warnings fail here). At the iteration cap, warm and then cold, CVXPY still holds OSQP's
    last iterate (status ``user_limit``), but that is no solution: ``solver_error`` without a plan."""
    sparse, (qp0, qp1) = recorded
    readable = CvxpyBackend(sparse.layout, "osqp", tolerance=1e-7)
    want = readable.solve(qp0)
    readable = CvxpyBackend(sparse.layout, "osqp", tolerance=1e-7)

    RecordingOSQP.edit = solved_inaccurate
    sol = readable.solve(qp0)  # a first solve: no restart
    assert sol.status == "optimal_inaccurate" and sol.info["cvxpy_status"] == cp.OPTIMAL_INACCURATE
    assert sol.info["solver_status"] == "solved inaccurate" and sol.info["cold_restart"] is False
    np.testing.assert_array_equal(sol.states, want.states)
    np.testing.assert_array_equal(sol.inputs, want.inputs)
    assert sol.info["objective"] == want.info["objective"]

    original = readable.problem.solve
    monkeypatch.setattr(readable.problem, "solve", lambda **kwargs: original(**{**kwargs, "max_iter": 1}))
    sol = readable.solve(qp1)
    assert sol.info["cvxpy_status"] == cp.USER_LIMIT and readable.z.value is not None
    assert (sol.status, sol.states, sol.inputs) == ("solver_error", None, None)
    assert sol.info["cold_restart"] is True and sol.info["iterations"] == 1
    assert "objective" not in sol.info


@pytest.mark.parametrize("changes", [{"obstacle_constraint": "soft"},
                                     {"trust_region": 0.05, "obstacle_constraint": "hard"}, SLIP],
                         ids=["soft", "soft trust region", "slip bound"])
def test_the_readable_problem_names_its_variables_and_parameters_as_documented(changes):
    """Printed or looked up, Problem 2 reads in the paper's names: each variable and parameter carries the
    name and the shape its class documents, and ``params`` is every parameter of the problem, by its name.
    The problem is canonicalised when it is built, so that the first step costs what every other does."""
    sc = load_scenario("paper-obstacle")
    mpc = sc.mpc.with_(**changes)
    layout = QPLayout.from_problem(sc.control_problem(mpc))
    backend = CvxpyBackend(layout)
    assert backend.problem.compilation_time is not None  # canonicalised in the constructor, before any solve
    N, n = mpc.horizon, layout.n_obs
    soft, trust, slip = mpc.obstacle_constraint == "soft", bool(mpc.trust_region), bool(mpc.slip_limit)
    variables = {"z": (6, N + 1), "u": (2, N), **({"s": (n, N)} if soft else {}),
                 **({"t": (4 * N - 3,)} if trust else {})}
    got = [v for v in (backend.z, backend.u, backend.s, backend.t) if v is not None]
    assert {v.name(): v.shape for v in got} == variables
    assert {v.name() for v in backend.problem.variables()} == set(variables)
    parameters = {"z_k": (6,), "A": (6, 6 * N), "B": (6, 2 * N), "c": (6, N), "z_ref": (6, N + 1), "u_prev": (2,),
                  "position_box": (4,), "road": (4, N), "obstacle": (3 * n, N),
                  **({"z_bar": (3, N), "delta_bar": (N,)} if trust else {}),
                  **({"inv_v_bar": (N + 1,)} if slip else {})}
    assert {name: p.shape for name, p in backend.params.items()} == parameters
    assert all(p.name() == name for name, p in backend.params.items())
    assert {id(p) for p in backend.problem.parameters()} == {id(p) for p in backend.params.values()}


@pytest.mark.parametrize("solver_stats,seconds", [
    (SimpleNamespace(solve_time=0.25), 0.25),
    (SimpleNamespace(solve_time=0), 0.0),
    (SimpleNamespace(solve_time=None), 0.0),  # a solver that reports no time
    (SimpleNamespace(solve_time=float("nan")), 0.0),
    (SimpleNamespace(solve_time=float("inf")), 0.0),
    (None, 0.0),  # no statistics at all (a solve that raised)
])
def test_the_readable_backends_solver_time_is_the_solvers_own_or_zero_when_unknown(solver_stats, seconds):
    got = _solver_time(SimpleNamespace(solver_stats=solver_stats))
    assert type(got) is float and got == seconds


@pytest.mark.parametrize("extra_stats,text", [
    (SimpleNamespace(info=SimpleNamespace(status="solved inaccurate")), "solved inaccurate"),  # OSQP's words
    (SimpleNamespace(info=SimpleNamespace()), "optimal_inaccurate"),  # an info without a status: CVXPY's
    (SimpleNamespace(), "optimal_inaccurate"),
    (None, "optimal_inaccurate"),  # Clarabel: CVXPY passes on no extra statistics
])
def test_the_readable_backends_status_text_is_osqps_own_else_cvxpys(extra_stats, text):
    prob = SimpleNamespace(status=cp.OPTIMAL_INACCURATE, solver_stats=SimpleNamespace(extra_stats=extra_stats))
    assert _solver_text(prob) == text


def random_stage_qp(layout, rng, z_ref):
    """A StageQP of ``layout``'s sizes around the reference window ``z_ref`` with every other number drawn at
    random (an affine term, road and obstacle rows, a box): what a row or a weight does is then visible in
    every entry."""
    N, n = layout.horizon, layout.n_obs
    box = np.where(layout.box_finite, rng.normal(size=4), [-np.inf, np.inf, -np.inf, np.inf])
    return StageQP(origin=np.zeros(2), z0=rng.normal(size=6), A=rng.normal(size=(N, 6, 6)),
                   B=rng.normal(size=(N, 6, 2)), c=rng.normal(size=(N, 6)), z_ref=z_ref,
                   u_prev=rng.normal(scale=0.1, size=2), box=box, road_normal=rng.normal(size=(N, 2)),
                   road_upper=rng.normal(size=N), road_lower=rng.normal(size=N), obs_a=rng.normal(size=(n, N)),
                   obs_b=rng.normal(size=(n, N)), obs_c=rng.normal(size=(n, N)), obs_active=np.ones((n, N), bool),
                   schedule=rng.normal(size=(N, 4)), trust_states=rng.uniform(0.2, 3.0, size=(N + 1, 3)),
                   trust_inputs=rng.normal(scale=0.05, size=N))


def problem_2_by_hand(layout, qp, z, u, s, t):
    """Problem 2's rows at the point ``(z, u, s, t)``, written from its equations: for each group, every
    scalar row's excess over its bound (``lhs - bound``; an equality's residual counts both ways), and
    the value of (14a)."""
    L, N = layout, layout.horizon
    X, Y = z[1:, 0], z[1:, 1]
    both = lambda value, bound: np.concatenate([np.ravel(value - bound), np.ravel(-value - bound)])  # noqa: E731
    prediction = np.einsum("ijk,ik->ij", qp.A, z[:-1]) + np.einsum("ijk,ik->ij", qp.B, u) + qp.c
    motion = z[1:, 2:].copy()
    if L.heading_relative:
        motion[:, 2] -= qp.z_ref[1:, 4]  # |psi - psi_ref| <= psi_max
    box = [(qp.box[0] - X), (X - qp.box[1]), (qp.box[2] - Y), (Y - qp.box[3])]
    lateral = qp.road_normal[:, 0] * X + qp.road_normal[:, 1] * Y
    side = qp.obs_a * X + qp.obs_b * Y
    du = np.diff(np.vstack([qp.u_prev, u]), axis=0)
    rows = {
        "dynamics (14b)": both(z[1:] - prediction, 0.0),
        "initial (14c)": both(z[0] - qp.z0, 0.0),
        "state bounds (14d)": np.concatenate([np.ravel(L.motion_lower - motion), np.ravel(motion - L.motion_upper)]
                                             + [r for r, finite in zip(box, L.box_finite, strict=True) if finite]),
        "road (14d, eq. 6)": np.concatenate([lateral - qp.road_upper, qp.road_lower - lateral]),
        "obstacle (14d, eq. 8)": (np.concatenate([np.ravel(qp.obs_c - s - side), np.ravel(-s)]) if L.soft
                                  else np.ravel(qp.obs_c - side)),
        "inputs (14e)": np.concatenate([np.ravel(L.input_lower - u), np.ravel(u - L.input_upper)]),
        "input rates (Sec. IV)": both(du, L.input_rate),
    }
    objective = np.sum(L.W * (z - qp.z_ref) ** 2) + np.sum(L.Rw * u ** 2)
    if L.soft:
        objective += L.slack_l1 * np.sum(s) + L.slack_l2 * np.sum(s ** 2)
    if L.has_trust_region:
        t_z = t[:3 * (N - 1)].reshape(N - 1, 3) if L.trust_soft else 0.0  # step i = 1..N-1, then (vx, vy, psi)
        t_u = t[3 * (N - 1):] if L.trust_soft else 0.0
        moved = z[1:N, 2:5] - qp.trust_states[1:N]
        rows["scheduling trust region"] = np.concatenate([both(u[:, 0] - qp.trust_inputs, L.trust_region + t_u),
                                                          both(moved, L.trust_radius + t_z)])
        if L.trust_soft:
            objective += L.trust_weight * np.sum(t)
    if L.has_slip_limit:
        inv_v = 1.0 / slip_speeds(qp.trust_states, L.slip_floor)
        front = u[:, 0] - inv_v[:N] * (z[:N, 3] + L.l_f * z[:N, 5])
        rear = inv_v[1:] * (L.l_r * z[1:, 5] - z[1:, 3])
        rows["slip bound"] = np.concatenate([both(front, L.slip_limit), both(rear, L.slip_limit)])
    return rows, objective


READABLE_ROWS = [({}, "lean"), ({}, "literal"), ({"obstacle_constraint": "hard", "heading_bound": "relative"}, "lean"),
                 ({"trust_region": 0.05}, "lean"), ({"trust_region": 0.05}, "literal"),
                 ({"trust_region": 0.2, "trust_region_mode": "hard", "heading_bound": "relative"}, "lean"),
                 ({"trust_region": 0.05, "horizon": 1}, "lean"), ({"trust_region": 0.05, "horizon": 2}, "literal"),
                 ({"horizon": 1}, "literal"), ({"horizon": 2}, "lean"), (SLIP, "lean"),
                 ({**SLIP, "horizon": 2}, "literal"),
                 ({"trust_region": 0.2, "trust_region_mode": "hard", "horizon": 2}, "lean")]


@pytest.mark.parametrize("changes,formulation", READABLE_ROWS,
                         ids=[",".join([*(f"{k}={v}" for k, v in c.items()), f]) for c, f in READABLE_ROWS])
def test_the_readable_problems_rows_and_objective_are_problem_2s_at_any_point(changes, formulation):
    """Every constraint group of the readable problem, evaluated by CVXPY at a random point with random
    data, violates its bounds by exactly what Problem 2's equations give, row for row (the multiset of
    positive excesses, so it does not matter how the rows are vectorised); and (14a) there is the
    objective, with the lean form's left-out constant added back. A position box with infinite entries
    has rows only on its finite sides."""
    rng = np.random.default_rng(7)
    sc = load_scenario("paper-obstacle")
    layout = QPLayout.from_problem(sc.control_problem(sc.mpc.with_(**changes)))
    # the cases take the two boxes in turn: all sides finite, and X_max, Y_min infinite (no rows)
    box_finite = ((True, True, True, True), (True, False, False, True))[READABLE_ROWS.index((changes, formulation)) % 2]
    layout = dataclasses.replace(layout, box_finite=box_finite)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. CVXPY's FutureWarning on a reshape that leaves `order` to its default
        backend = CvxpyBackend(layout, formulation=formulation)
    N = layout.horizon
    for _ in range(3):
        # states, inputs and the reference (a heading far from 0, lateral speeds) on the scale of their
        # bounds, so that rows both hold and fail
        scale = np.r_[1.0, 1.0, 0.8 * np.maximum(-layout.motion_lower, layout.motion_upper)]
        z = rng.normal(size=(N + 1, 6)) * scale
        u = rng.normal(size=(N, 2)) * 0.8 * np.maximum(-layout.input_lower, layout.input_upper)
        qp = random_stage_qp(layout, rng, z_ref=z + rng.normal(size=z.shape) * scale)
        backend.set_parameters(qp)
        # set without CVXPY's validation: finite floats of the parameters' shapes, infinite box sides too
        for name, param in backend.params.items():
            value = np.asarray(param.value)
            assert value.dtype == np.float64 and value.shape == param.shape and np.isfinite(value).all(), name
        s = rng.normal(scale=0.3, size=(layout.n_obs, N)) if layout.soft else None
        t = rng.uniform(0.0, 0.05, size=4 * N - 3) if layout.has_trust_region and layout.trust_soft else None
        backend.z.value, backend.u.value = z.T, u.T
        if s is not None:
            backend.s.value = s
        if t is not None:
            backend.t.value = t
        want, objective = problem_2_by_hand(layout, qp, z, u, s, t)
        assert list(backend.constraint_groups) == list(want)
        for name, constraints in backend.constraint_groups.items():
            got = np.concatenate([np.ravel(c.violation()) for c in constraints])
            excess = want[name][want[name] > 0]
            assert np.all(got >= 0) and np.count_nonzero(got) == excess.size, name
            np.testing.assert_allclose(np.sort(got[got > 0]), np.sort(excess), rtol=1e-12, atol=1e-12,
                                       err_msg=name)
        constant = qp.objective_constant(layout) if formulation == "lean" else 0.0
        assert backend.problem.objective.value + constant == pytest.approx(objective, rel=1e-12)


#: The option sets of READABLE_ROWS (the condensed QP has one formulation).
CONDENSED_ROWS = list({tuple(sorted(c.items())): c for c, _ in READABLE_ROWS}.values())


@pytest.mark.parametrize("changes", CONDENSED_ROWS, ids=[",".join(f"{k}={v}" for k, v in c.items()) or "paper"
                                                         for c in CONDENSED_ROWS])
def test_the_condensed_rows_and_objective_are_problem_2s_at_any_point(changes):
    """The condensed QP ``min 1/2 x'Hx + f'x + constant`` over ``x = (u, s, t)``, ``lower <= (x, G x) <= upper``
    (simple bounds first), taken at random inputs, slacks and data: each of its rows violates its bound by
    exactly what Problem 2's equations give at the states those inputs roll out (``problem_2_by_hand``; the
    prediction and initial rows then hold), row for row, the trust region's ``t >= 0`` added; and the value is
    (14a)'s. Every group is covered, the input rates and the slip bound's front and rear rows among them."""
    rng = np.random.default_rng(11)
    sc = load_scenario("paper-obstacle")
    layout = QPLayout.from_problem(sc.control_problem(sc.mpc.with_(**changes)))
    layout = dataclasses.replace(layout, box_finite=((True, True, True, True), (True, False, False, True))[
        CONDENSED_ROWS.index(changes) % 2])
    cqp = CondensedQP(layout)
    N, n_s, n_t = layout.horizon, cqp.n_s, cqp.n_t
    assert cqp.nu == 2 * N and n_s == (layout.n_obs * N if layout.soft else 0)
    scale = np.r_[1.0, 1.0, 0.8 * np.maximum(-layout.motion_lower, layout.motion_upper)]
    for _ in range(3):
        u = rng.normal(size=(N, 2)) * 0.8 * np.maximum(-layout.input_lower, layout.input_upper)
        qp = random_stage_qp(layout, rng, z_ref=rng.normal(size=(N + 1, 6)) * scale)
        # a prediction on the states' scale: A_i near the identity, so that no row is lost to rounding
        qp = dataclasses.replace(qp, A=np.eye(6) + 0.1 * rng.normal(size=(N, 6, 6)), B=0.3 * qp.B, c=0.3 * qp.c,
                                 z0=qp.z0 * scale)
        z = [qp.z0]
        for i in range(N):
            z.append(qp.A[i] @ z[i] + qp.B[i] @ u[i] + qp.c[i])
        z = np.array(z)
        s = rng.normal(scale=0.3, size=(layout.n_obs, N)) if layout.soft else None
        t = rng.uniform(-0.02, 0.05, size=n_t) if n_t else None
        x = np.concatenate([u.ravel(), s.ravel() if n_s else [], t if n_t else []])
        H, f, G, lower, upper, constant = cqp.fill(qp)
        n = x.size
        assert H.shape == (n, n) and G.shape == (lower.size - n, n) and upper.size == lower.size
        gx = np.concatenate([x, G @ x])
        got = np.concatenate([lower - gx, gx - upper])
        want, objective = problem_2_by_hand(layout, qp, z, u, s, t)
        for name in ("dynamics (14b)", "initial (14c)"):
            assert np.abs(want.pop(name)).max() < 1e-12, name  # the states are the prediction's
        want = np.concatenate([*want.values(), -t if n_t else []])
        excess = want[want > 0]
        assert np.count_nonzero(got > 0) == excess.size
        np.testing.assert_allclose(np.sort(got[got > 0]), np.sort(excess), rtol=1e-12, atol=1e-12)
        assert 0.5 * x @ H @ x + f @ x + constant == pytest.approx(objective, rel=1e-12)
        np.testing.assert_allclose(cqp.states(u.ravel()), z, rtol=1e-13, atol=1e-12)


def test_the_readable_osqp_problem_is_set_up_only_at_the_first_solve_and_at_a_re_solve(recorded):
    """A warm solve that converges and polishes is taken as it is: one OSQP solve, no cold restart, no new
    setup, also when only the affine term ``c`` differs from the last QP's; a QP at the last QP's ``z_k`` and
    ``c`` (a re-solve within a sample) is set up afresh."""
    sparse, (qp0, qp1) = recorded
    readable = CvxpyBackend(sparse.layout, "osqp", tolerance=1e-7)
    readable.solve(qp0)
    setups, solves = len(RecordingOSQP.setups), len(RecordingOSQP.results)
    for qp in (qp1, dataclasses.replace(qp1, c=qp1.c + 1e-3)):  # a new z_k; then the same z_k, another c
        sol = readable.solve(qp)
        assert sol.status == "optimal" and sol.info["cold_restart"] is False
        assert (len(RecordingOSQP.setups), len(RecordingOSQP.results)) == (setups, solves + 1)
        solves += 1
    sol = readable.solve(dataclasses.replace(qp1, c=qp1.c + 1e-3))  # the last QP's z_k and c again
    assert sol.status == "optimal" and sol.info["cold_restart"] is False
    assert (len(RecordingOSQP.setups), len(RecordingOSQP.results)) == (setups + 1, solves + 1)
