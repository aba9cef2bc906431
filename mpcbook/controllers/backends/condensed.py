r"""Problem 2 condensed (the states eliminated) and solved by DAQP: the condensed backend.

The stage-wise QP of :mod:`mpcbook.controllers.qp` has ``6 (N + 1) + 2 N`` variables (plus
slacks) tied by ``6 N + 6`` equalities. The prediction model fixes every state once the
inputs are chosen,

.. math::

    z_i = \Gamma_i u + g_i,\qquad \Gamma_{i+1} = A_i \Gamma_i + [0 \cdots B_i \cdots 0],\qquad
    g_{i+1} = A_i g_i + c_i,\quad \Gamma_0 = 0,\ g_0 = z_k,

so Problem 2 becomes a dense QP in ``x = [u, s, t]`` alone (``u`` the ``2 N`` inputs, ``s`` the
obstacle slacks in soft mode, ``t`` a soft trust region's slacks):

.. math::

    \min_x\ \tfrac12 x^\top H x + f^\top x \quad\text{s.t.}\quad
    \underline x \le x \le \overline x,\quad \underline b \le G x \le \overline b,

with ``H = 2 (\Gamma^\top W \Gamma + R) \oplus 2\rho_2 I \oplus 0``, ``f = 2 \Gamma^\top W (g - z^{ref})
\oplus \rho_1 \oplus \rho_{tr}``, the input box and ``s, t >= 0`` as simple bounds, and the rows of
``G``: the state box of (14d) (``\Gamma`` rows of ``vx, vy, psi, omega``, and of ``X, Y`` where the
position box is finite), the road rows of eq. (6), the obstacle rows of eq. (8) with their
slack, the rate limits of Sec. IV, the trust region and the slip bound. Every block is built with a few
vectorised NumPy operations per sample; the row layout is fixed, so DAQP's workspace
(``daqp.Model``) is set up once and updated in place.

**Why condensing wins here.** Condensed, the QP has ``2 N`` = 16 inputs plus the slacks; its
Hessian is dense, so an iteration of a dense solver costs ``O(N^2)`` to ``O(N^3)`` (a
factorisation of an ``n x n`` matrix), while the sparse form (:mod:`.osqp_sparse`) costs
``O(N)`` per iteration. At ``N = 8`` the dense problem is tiny and an active-set method
(DAQP: dual active set, recursive ``LDL'`` updates) solves it in a handful of iterations, each
a rank-one update; as ``N`` grows the cubic term takes over and the sparse form wins (chapter 5
measures where).

DAQP solves the QP exactly (to its feasibility tolerance, 1e-9 here); the tests check its plan
against the readable CVXPY problem's to 1e-6 on every step of the paper's scenarios and the
robustness suite. Its exit flags map to ``optimal`` (1, 2), ``infeasible`` (-1) and
``solver_error`` (every other: cycling, an iteration limit, a non-convex or degenerate start).
Some rows are constants: no input reaches the first predicted position and heading (``z_1``
depends on ``u_0`` through ``vx, vy, omega`` only), so the rows on them (``psi_1``'s bound, the
position box, the road band and the obstacle rows at step 1) are zero in ``G``. When one of them
lies outside its bounds (the car's next position off the road), DAQP's presolve refuses the data
at its setup or update, and the QP is ``infeasible`` with no solve, as for the other backends.

**Where condensing cannot be trusted.** Condensing multiplies the prediction's matrices: where
``A(p)`` is unstable (forward Euler below about 10 m/s, :ref:`paper notes <euler-low-speed>`)
the entries of ``\Gamma`` grow like ``\rho(A)^N`` and the Hessian's condition number with them:
at most 4e4 on every step of the paper's scenarios and the robustness suite at their horizons,
but 1e14 at ``N = 32`` on ``paper-rt`` (the schedule slows to 7 m/s late in the horizon) and 1e15
where the blocked road brakes to 2 m/s. There DAQP was measured to stall, to call a feasible QP
infeasible, and to report "solved" for a point 7 m from the optimum. So before solving, the
condition number of the inputs' block of ``H`` is estimated (LAPACK's Cholesky and ``pocon``, in
the 1-norm, about 20 microseconds); beyond :data:`MAX_CONDITION` the QP is refused as a
``solver_error`` ("ill-conditioned") and the receding-horizon policy gives it to its backup
(Clarabel on the sparse form, which does not multiply the matrices). (A re-check of DAQP's
point, its bounds, rows and objective, would not do: the wrong point at ``N = 32`` was feasible
and consistent with its objective; only its optimality was lost.)
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np
from scipy.linalg import lapack as _lapack

from ..kernel import Kernel, _sx_view, field_layout, stage_fields
from ..qp import TRUST_STATES, QPLayout, QPSolution, StageQP, slip_speeds

__all__ = ["input_block_condition", "CondensedQP", "CondensedDAQPBackend", "daqp_status"]

#: DAQP's exit flags (``daqp`` documentation) -> :data:`mpcbook.controllers.STATUSES`.
_DAQP_STATUS = {1: "optimal", 2: "optimal", -1: "infeasible"}
_DAQP_TEXT = {1: "daqp: solved", 2: "daqp: solved (soft constraints violated)", -1: "daqp: infeasible",
              -2: "daqp: cycling", -3: "daqp: unbounded", -4: "daqp: iteration limit", -5: "daqp: non-convex",
              -6: "daqp: initial working set overdetermined"}
#: Bounds at or beyond this magnitude are "none" for DAQP (it uses 1e30 for infinity).
_INF = 1e30
#: DAQP's primal feasibility tolerance.
DAQP_TOLERANCE = 1e-9
#: Largest condition number (1-norm estimate) of the inputs' block of the condensed Hessian that DAQP is given
#: (module notes): measured at most 4e4 at the scenarios' own horizons, above 1e13 where DAQP went wrong.
MAX_CONDITION = 1e10
#: Longest horizon condensed in scalar expressions and fused into the stage kernel (module notes).
FUSED_HORIZON = 16


def daqp_status(exitflag: int) -> str:
    """Map DAQP's exit flag to :data:`mpcbook.controllers.STATUSES` (others: solver_error)."""
    return _DAQP_STATUS.get(int(exitflag), "solver_error")


def _daqp_text(exitflag: int) -> str:
    """DAQP's words for an exit flag (``daqp exitflag N`` for one it does not document)."""
    return _DAQP_TEXT.get(exitflag) or f"daqp exitflag {exitflag}"


class CondensedQP:
    """The condensed matrices of Problem 2 for one :class:`~..qp.QPLayout`, as one compiled function.

    The condensing below is written on CasADi symbols once, at construction, and evaluated per
    sample through :class:`~..kernel.Kernel` (compiled when a C compiler is found): the input is the
    :class:`~..qp.StageQP`'s flat vector (:func:`~..kernel.stage_fields`), the outputs are views.

    Parameters
    ----------
    layout : QPLayout

    Attributes
    ----------
    n : int
        Decision variables ``[u, s, t]``.
    m : int
        General constraint rows (the simple bounds on ``x`` come first in DAQP's convention).
    """

    def __init__(self, layout: QPLayout) -> None:
        self.layout = L = layout
        N, n_obs = L.horizon, L.n_obs
        self.N, self.nu = N, 2 * N
        self.n_s = n_obs * N if L.soft else 0
        self.n_t = (4 * N - 3) if (L.has_trust_region and L.trust_soft) else 0
        self.n = n = self.nu + self.n_s + self.n_t
        self.stage = stage_fields(N, n_obs)
        self.m = self._rows_count()
        #: the outputs of the condensing, in the order they follow the stage fields of a fused kernel
        self.specs = [("H", (n, n)), ("f", (n,)), ("G", (self.m, n)), ("lower", (n + self.m,)),
                      ("upper", (n + self.m,)), ("constant", (1,)), ("M", (N + 1, 6, self.nu + 1))]
        self.fields = field_layout(self.specs)
        #: scalar expressions (SX, fused into the stage kernel) up to FUSED_HORIZON, matrix ones (MX) beyond
        self.symbol = ca.SX if N <= FUSED_HORIZON else ca.MX
        self._kernel: Kernel | None = None  # built on first need: a fused stage kernel makes it unnecessary
        self._last: dict | None = None

    def _rows_count(self) -> int:
        """Rows of ``G``: state box, finite position box, road, obstacles, rates, trust region, slip bound."""
        L, N = self.layout, self.N
        axes = sum(1 for lo, hi in ((0, 1), (2, 3)) if L.box_finite[lo] or L.box_finite[hi])
        n_tr = (3 * (N - 1) + N) * (2 if L.trust_soft else 1) if L.has_trust_region else 0
        n_slip = 2 * N if L.has_slip_limit else 0
        return 4 * N + axes * N + N + L.n_obs * N + self.nu + n_tr + n_slip

    @property
    def kernel(self) -> Kernel:
        """The condensing alone, on a stage QP's flat vector (for QPs not made by a fused kernel)."""
        if self._kernel is None:
            x = self.symbol.sym("stage", sum(f.size for f in self.stage.values()))
            out = self.outputs({name: _sx_view(x, f) for name, f in self.stage.items()})
            self._kernel = Kernel("mpcbook_condensed", x, ca.vertcat(*[out[name] for name, _ in self.specs]))
        return self._kernel

    def outputs(self, q: dict) -> dict:
        """The condensed QP (module notes) as CasADi expressions of the stage QP's fields ``q`` (by name).

        ``q`` holds symbols shaped like the :class:`~..qp.StageQP` fields (1-D fields as columns).
        The compiled stage kernel calls this on its own expressions (one fused function per
        controller); :attr:`kernel` on a symbol of the flat vector.
        """
        L, N, n = self.layout, self.N, self.n
        n_obs = L.n_obs
        A = [ca.reshape(q["A"][36 * i:36 * (i + 1)], 6, 6).T for i in range(N)]
        B = [ca.reshape(q["B"][12 * i:12 * (i + 1)], 2, 6).T for i in range(N)]
        c = [q["c"][i, :].T for i in range(N)]
        # prediction: z_i = Gamma_i u + g_i, M_i = [Gamma_i | g_i]
        T = self.symbol  # casadi.SX (fused, short horizons) or casadi.MX (long ones)
        M = [ca.horzcat(T(6, self.nu), q["z0"])]
        for i in range(N):
            nxt = ca.mtimes(A[i], M[i])
            nxt[:, 2 * i:2 * i + 2] += B[i]
            nxt[:, -1] += c[i]
            M.append(nxt)
        Gam = [Mi[:, :self.nu] for Mi in M]
        g = [Mi[:, -1] for Mi in M]
        z_ref = [q["z_ref"][i, :].T for i in range(N + 1)]
        # (14a): H = 2 (Gamma' W Gamma + R) (+) 2 rho_2 I (+) 0, f = 2 Gamma' W (g - z_ref) (+) rho_1 (+) rho_tr
        H = T(n, n)
        f = T(n, 1)
        constant = ca.sumsqr(ca.DM(np.sqrt(L.W[0])) * (q["z0"] - z_ref[0]))
        for i in range(1, N + 1):
            e = g[i] - z_ref[i]
            WG = ca.mtimes(ca.diag(ca.DM(L.W[i])), Gam[i])
            H[:self.nu, :self.nu] += 2.0 * ca.mtimes(Gam[i].T, WG)
            f[:self.nu] += 2.0 * ca.mtimes(WG.T, e)
            constant += ca.sumsqr(ca.DM(np.sqrt(L.W[i])) * e)
        H[:self.nu, :self.nu] += ca.diag(ca.DM(2.0 * L.Rw.ravel()))
        for k in range(self.n_s):
            H[self.nu + k, self.nu + k] = 2.0 * L.slack_l2
            f[self.nu + k] = L.slack_l1
        for k in range(self.n_t):
            f[self.nu + self.n_s + k] = L.trust_weight
        rows, lower, upper = [], [], []

        def add(row, lo, hi) -> None:
            """One block of rows ``lo <= row x <= hi`` (a number as a bound holds for every row)."""
            k = row.shape[0]
            rows.append(ca.horzcat(row, T(k, n - row.shape[1])) if row.shape[1] < n else row)
            lower.append(_column(lo, k))
            upper.append(_column(hi, k))

        # (14d) state box on (vx, vy, psi or psi - psi_ref, omega), steps 1..N
        for i in range(1, N + 1):
            heading = q["z_ref"][i, 4] if L.heading_relative else 0.0
            offset = ca.vertcat(0.0, 0.0, heading, 0.0) - g[i][2:6]
            add(Gam[i][2:6, :], offset + ca.DM(L.motion_lower), offset + ca.DM(L.motion_upper))
        # (14d) position box, finite entries only (an infinite one becomes DAQP's "none")
        for axis, (lo_j, hi_j) in enumerate(((0, 1), (2, 3))):
            if not (L.box_finite[lo_j] or L.box_finite[hi_j]):
                continue
            for i in range(1, N + 1):
                lo = ca.fmax(q["box"][lo_j], -_INF) - g[i][axis]
                hi = ca.fmin(q["box"][hi_j], _INF) - g[i][axis]
                add(Gam[i][axis, :], lo, hi)
        # (14d) road band, eq. (6)
        for i in range(1, N + 1):
            nx, ny = q["road_normal"][i - 1, 0], q["road_normal"][i - 1, 1]
            free = nx * g[i][0] + ny * g[i][1]
            add(nx * Gam[i][0, :] + ny * Gam[i][1, :], q["road_lower"][i - 1] - free, q["road_upper"][i - 1] - free)
        # (14d) obstacle rows, eq. (8): a X_i + b Y_i (+ s_{j,i}) >= c, the slack of row (j, i) at nu + j N + i
        for j in range(n_obs):
            for i in range(1, N + 1):
                a, b = q["obs_a"][j, i - 1], q["obs_b"][j, i - 1]
                row = a * Gam[i][0, :] + b * Gam[i][1, :]
                if L.soft:
                    slack = np.zeros((1, n - self.nu))
                    slack[0, j * N + i - 1] = 1.0
                    row = ca.horzcat(row, ca.DM(slack))
                add(row, q["obs_c"][j, i - 1] - a * g[i][0] - b * g[i][1], _INF)
        # rate limits (Sec. IV): u_0 against u_{k-1}, then u_i - u_{i-1}
        D = np.eye(self.nu)
        D[np.arange(2, self.nu), np.arange(0, self.nu - 2)] = -1.0
        rate = np.tile(L.input_rate, N)
        shift = ca.vertcat(q["u_prev"], T(self.nu - 2, 1))
        add(T(ca.DM(D)), shift - ca.DM(rate), shift + ca.DM(rate))
        # scheduling trust region: (vx, vy, psi) of steps 1..N-1 and delta of steps 0..N-1
        if L.has_trust_region:
            n_tr = 3 * (N - 1) + N
            state_rows = [Gam[i][list(TRUST_STATES), :] for i in range(1, N)]
            free = [g[i][list(TRUST_STATES)] for i in range(1, N)]
            steer = T(ca.DM(np.eye(self.nu)[0::2]))
            G_tr = ca.vertcat(*state_rows, steer) if N > 1 else steer
            centre = ca.vertcat(*[q["trust_states"][i, :].T - free[i - 1] for i in range(1, N)],
                                q["trust_inputs"]) if N > 1 else q["trust_inputs"]
            radius = ca.DM(np.concatenate([np.tile(L.trust_radius, N - 1), np.full(N, L.trust_region)]))
            if L.trust_soft:
                t_cols = ca.horzcat(T(n_tr, self.n_s), T(ca.DM(np.eye(n_tr))))
                add(ca.horzcat(G_tr, -t_cols), -_INF, centre + radius)  # z - t <= centre + r
                add(ca.horzcat(G_tr, t_cols), centre - radius, _INF)  # z + t >= centre - r
            else:
                add(G_tr, centre - radius, centre + radius)
        # slip bound (qp.py): front at stages 0..N-1 on (vy_i, omega_i, delta_i), rear at states 1..N
        if L.has_slip_limit:
            inv_v = 1.0 / slip_speeds(q["trust_states"], L.slip_floor, ca.fmax)
            for i in range(N):
                steer = ca.SX(1, self.nu)
                steer[0, 2 * i] = 1.0
                row = steer - inv_v[i] * (Gam[i][3, :] + L.l_f * Gam[i][5, :])
                free = -inv_v[i] * (g[i][3] + L.l_f * g[i][5])
                add(row, -L.slip_limit - free, L.slip_limit - free)
            for i in range(1, N + 1):
                free = inv_v[i] * (L.l_r * g[i][5] - g[i][3])
                add(inv_v[i] * (L.l_r * Gam[i][5, :] - Gam[i][3, :]), -L.slip_limit - free, L.slip_limit - free)
        G = ca.vertcat(*rows)
        assert G.shape[0] == self.m
        x_lower = np.concatenate([np.tile(L.input_lower, N), np.zeros(self.n_s + self.n_t)])
        x_upper = np.concatenate([np.tile(L.input_upper, N), np.full(self.n_s + self.n_t, _INF)])
        low, up = ca.vertcat(ca.DM(x_lower), *lower), ca.vertcat(ca.DM(x_upper), *upper)
        return {"H": _row_major(H), "f": f, "G": _row_major(G), "lower": low, "upper": up, "constant": constant,
                "M": ca.vertcat(*[_row_major(Mi) for Mi in M])}

    def fill(self, qp: StageQP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """``H``, ``f``, ``G``, the stacked lower and upper bounds (simple bounds first) and the constant of (14a).

        Read from the QP's own flat vector when a fused stage kernel computed them, else condensed here.
        """
        if qp.block("H") is not None:
            v = {name: qp.block(name) for name, _ in self.specs}
        else:
            y = self.kernel(qp.flat if qp.flat is not None else _flatten(qp, self.stage))
            v = {name: field.view(y) for name, field in self.fields.items()}
        self._last = v
        return v["H"], v["f"], v["G"], v["lower"], v["upper"], float(v["constant"][0])

    def states(self, u: np.ndarray) -> np.ndarray:
        """The plan's states ``z_i = Gamma_i u + g_i`` (QP frame), shape (N + 1, 6), for the last :meth:`fill`."""
        M = self._last["M"]
        return M[:, :, :self.nu] @ u + M[:, :, -1]


def _row_major(matrix):
    """A matrix's entries row after row (NumPy's order), as a column."""
    return ca.vec(matrix.T)


def _column(value, rows: int):
    """A bound as a column of ``rows`` entries: a CasADi bound has one entry per row already, a number is
    repeated."""
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        return ca.vec(value)
    return ca.DM(np.full(rows, float(value)))


def _flatten(qp: StageQP, fields: dict) -> np.ndarray:
    """A StageQP's fields in the flat layout of :func:`~..kernel.stage_fields` (the kernel-built ones have it)."""
    out = np.empty(sum(f.size for f in fields.values()))
    for name, field in fields.items():
        field.view(out)[...] = getattr(qp, name)
    return out


class CondensedDAQPBackend:
    """Problem 2 condensed (:class:`CondensedQP`), solved by DAQP's dual active-set method (``"daqp"``).

    Parameters
    ----------
    layout : QPLayout
    tolerance : float
        DAQP's primal feasibility tolerance (``mpc.solver_tolerance`` is OSQP's; DAQP is exact up to
        this tolerance, :data:`DAQP_TOLERANCE` by default).

    Notes
    -----
    A persistent ``daqp.Model`` keeps its workspace between samples (``update`` then ``solve``);
    DAQP warm-starts from the previous sample's active set.
    """

    name = "condensed-daqp"

    def __init__(self, layout: QPLayout, tolerance: float = DAQP_TOLERANCE) -> None:
        import daqp

        self._daqp = daqp
        self.layout = layout
        self.qp = CondensedQP(layout)
        #: the condensing, for :class:`~..algorithm1.Algorithm1` to fuse into its compiled kernel (short horizons)
        self.fused = self.qp if self.qp.symbol is ca.SX else None
        # (DAQP regularises a singular Hessian, a soft trust region's slacks, by itself: eps_prox < 0)
        self.settings = {"primal_tol": tolerance, "iter_limit": 2000}
        self._model = None

    def solve(self, qp: StageQP) -> QPSolution:
        """Condense, update DAQP's workspace (set it up on the first call), solve; never raises for a failure.

        ``info["solver_time_s"]`` is the wall time of the calls into DAQP (its update of the problem
        data, which refactorises the Hessian, and the solve).
        """
        H, f, G, lower, upper, constant = self.qp.fill(qp)
        t0 = time.perf_counter()
        condition = input_block_condition(H, self.qp.nu)
        if not condition <= MAX_CONDITION:
            return QPSolution("solver_error", None, None, {
                "solver_status": f"ill-conditioned: condition number {condition:.1e} of the condensed Hessian",
                "condition": condition, "solver_time_s": time.perf_counter() - t0})
        try:
            if self._model is None:
                model = self._daqp.Model()
                model.settings = self.settings  # before the setup, whose presolve reads the tolerance
                flag, _ = model.setup(H, f, G, upper, lower)
                self._model = model if flag >= 0 else None  # a refused setup leaves no workspace
            else:
                flag = self._model.update(H=H, f=f, A=G, bupper=upper, blower=lower)
            if flag < 0:
                # DAQP's presolve refused the data (module notes: a constant row outside its bounds); a solve
                # would run on data DAQP did not take and report "solved"
                status = daqp_status(flag)
                if status != "infeasible":
                    self._model = None
                return QPSolution(status, None, None, {
                    "solver_status": f"{_daqp_text(flag)} (presolve)",
                    "solver_time_s": time.perf_counter() - t0})
            x, fval, exitflag, info = self._model.solve()
        except Exception as exc:  # noqa: BLE001 - a solver failure is a status, not a crash
            self._model = None
            return QPSolution("solver_error", None, None, {"solver_status": "exception", "error": str(exc),
                                                           "solver_time_s": time.perf_counter() - t0})
        elapsed = time.perf_counter() - t0
        status = daqp_status(exitflag)
        info_out = {"solver_status": _daqp_text(exitflag),
                    "iterations": info["iterations"], "solver_time_s": elapsed}
        if status != "optimal" or not math.isfinite(float(x.sum())):
            if status != "infeasible":
                self._model = None  # a failed workspace is set up afresh on the next sample
            return QPSolution(status if status != "optimal" else "solver_error", None, None, info_out)
        n_u, n_s = self.qp.nu, self.qp.n_s
        u = x[:n_u]
        info_out["objective"] = float(fval) + constant
        info_out["max_slack"] = float(x[n_u:n_u + n_s].max()) if n_s else 0.0
        return QPSolution(status, self.qp.states(u), u.reshape(-1, 2), info_out)


def input_block_condition(H: np.ndarray, n_u: int) -> float:
    """1-norm condition number estimate of ``H[:n_u, :n_u]`` (LAPACK ``potrf`` and ``pocon``); ``inf`` if singular.

    The inputs' block is ``2 (Gamma' W Gamma + R)``, positive definite for ``R > 0``; the slacks' block
    (zero for a soft trust region) is left out, so only the prediction's growth is measured.
    """
    block = np.ascontiguousarray(H[:n_u, :n_u])
    factor, info = _lapack.dpotrf(block, lower=0)
    if info != 0:
        return math.inf
    rcond, info = _lapack.dpocon(factor, float(np.abs(block).sum(axis=0).max()))
    return math.inf if info != 0 or rcond <= 0.0 else 1.0 / float(rcond)
