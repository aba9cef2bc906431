"""do-mpc's NMPC on Problem 1 (eq. 11a-e): the peer a user would otherwise pick.

:class:`DoMPC` states the same problem as :class:`mpcbook.controllers.nmpc.NMPC` with
do-mpc's own building blocks (a ``discrete`` :class:`do_mpc.model.Model`, time-varying
parameters for everything a step changes, ``bounds`` and ``set_nl_cons``) and solves it
with do-mpc's ``make_step`` and IPOPT, with the same IPOPT tolerances. It implements
the :class:`~mpcbook.controllers.base.Controller` interface (``name = "do-mpc"``), so
``mpcbook bench`` and :func:`mpcbook.simulate.run_closed_loop` drive it unchanged.

Same as the NMPC
----------------
* model (11b): ``z+ = z + ts f(z, u)`` from :func:`mpcbook.model.dynamics` (``"euler"``),
  or the same RK4 sub-steps (``"zoh"``); horizon, ``Q``, ``R``, ``P`` and the cost (11a)
  as ``lterm`` (stages 0..N-1, inputs included) and ``mterm`` (stage N);
* state box of Table II on ``z_1..z_N`` (do-mpc leaves the initial state unbounded;
  ``use_terminal_bounds`` bounds ``z_N``); the relative heading bound and the road
  half-spaces of eq. (6) as non-linear constraints on ``z_{k+1}``, written at stage ``k``
  through the model's next state (do-mpc evaluates ``nl_cons`` at ``(z_k, u_k)``, k = 0..N-1);
* obstacles: the circle of eq. (7) with the same sampling margin (both ends of each
  predicted chord, :func:`mpcbook.controllers.nmpc.chord_deviation`), inactive
  obstacles at radius 0; the chord's start at stage 0 (the measured state) gets radius 0;
* input box and the rate limits of Sec. IV, the first against ``u_prev``: do-mpc has no
  input-rate *constraint* (only the ``rterm`` penalty), so the model carries the last
  input as two extra states (``u_last+ = u``) and the limits are ``nl_cons`` on
  ``u_k - u_last_k``;
* the pass side: the same free-side initial guess (:func:`push_to_free_side`) is written
  into ``opt_x_num`` when an active obstacle needs it;
* the same fallbacks and status mapping (:func:`mpcbook.controllers.nmpc.ipopt_status`).

Differences (what do-mpc does its own way)
------------------------------------------
* **Warm start**: do-mpc restarts IPOPT from the *unshifted* previous solution (primal
  and multipliers) and does not switch on IPOPT's ``warm_start_init_point``; our NMPC
  shifts both by one sample and uses IPOPT's warm-start options;
* **Per-step overhead**: do-mpc fills its parameter structures through a ``tvp_fun``
  callback, stores each step's data, and evaluates auxiliary expressions after each
  solve; the NLP is built from do-mpc's MX structures (both are expanded to SX here);
* the state vector has two more entries (the last input), with matching equalities;
* the terminal-sample duplicate of eq. (7) in the NMPC (dominated by the chord row) is
  not repeated.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..constraints import free_side
from ..controllers.base import ControlProblem, ControlStep
from ..controllers.nmpc import (
    admissible_input,
    chord_deviation,
    ipopt_status,
    obstacle_parameters,
    prediction_substeps,
    push_to_free_side,
    road_parameters,
)
from ..model import dynamics, rk4_step

__all__ = ["DoMPC"]


def _import_do_mpc():
    try:
        with warnings.catch_warnings():  # do-mpc announces its optional features on import
            warnings.filterwarnings("ignore", message=".*(ONNX|opcua|approximateMPC|PyTorch).*")
            import do_mpc  # noqa: F401
    except ImportError as err:  # pragma: no cover - exercised only without the extra
        raise ImportError("do-mpc is not installed: it is a benchmark-only extra, install it with "
                          "`pip install mpcbook[bench]` (or `pip install do-mpc`)") from err
    import do_mpc

    return do_mpc


class DoMPC:
    """Problem 1 with do-mpc (``name = "do-mpc"``, ``solver = "ipopt"``).

    Parameters
    ----------
    problem : ControlProblem
        Reference, road widths, obstacles, Table I/II parameters and options.
    max_iter : int
        IPOPT iteration limit per step.

    Attributes
    ----------
    dompc : do_mpc.controller.MPC
        The do-mpc controller (its ``opt_x_num``, ``solver_stats``, ``data``).
    sides : tuple of int
        Pass side of each obstacle, ``+1`` left, ``-1`` right.
    """

    name = "do-mpc"
    solver = "ipopt"

    def __init__(self, problem: ControlProblem, *, max_iter: int = 200) -> None:
        do_mpc = _import_do_mpc()
        import casadi as ca

        self.problem = problem
        mpc = problem.mpc
        self.N = N = int(mpc.horizon)
        self.M = M = len(problem.obstacles)
        self.radii = np.array([ob.radius + mpc.safety_margin for ob in problem.obstacles])
        self.sides = tuple(free_side(ob, problem.reference, problem.width_right, problem.width_left,
                                     mpc.safety_margin) for ob in problem.obstacles)
        veh = problem.vehicle

        # ---- model: discrete, z+ = F(z, u), plus the last input for the rate limits
        model = do_mpc.model.Model("discrete", "SX")
        model.set_variable("_x", "z", (6, 1))
        model.set_variable("_x", "u_last", (2, 1))
        model.set_variable("_u", "u", (2, 1))
        model.set_variable("_tvp", "z_ref", (6, 1))  # z_ref_k (cost)
        model.set_variable("_tvp", "ref_next", (6, 1))  # z_ref_{k+1} (heading bound)
        model.set_variable("_tvp", "road_G", (4, 1))  # eq. (6) of sample k+1, row-major
        model.set_variable("_tvp", "road_h", (2, 1))
        model.set_variable("_tvp", "obs", (max(3 * M, 1), 1))  # [x, y, r] per obstacle
        model.set_variable("_tvp", "r_start", (max(M, 1), 1))  # chord start radius

        def next_state(z, u):
            if mpc.discretization == "euler":
                return z + mpc.ts * dynamics(z, u, veh)  # eq. (11b)
            z_next, n = z, prediction_substeps(mpc.vx_min, mpc.ts, veh)
            for _ in range(n):
                z_next = rk4_step(z_next, u, mpc.ts / n, veh)
            return z_next

        model.set_rhs("z", next_state(model.x["z"], model.u["u"]))
        model.set_rhs("u_last", model.u["u"])
        model.setup()
        z, u_last, u = model.x["z"], model.x["u_last"], model.u["u"]
        z_ref, ref_next = model.tvp["z_ref"], model.tvp["ref_next"]
        road_G, road_h, obs, r_start = (model.tvp[n] for n in ("road_G", "road_h", "obs", "r_start"))
        z_next = next_state(z, u)

        # ---- controller: horizon, cost (11a), IPOPT
        ctrl = do_mpc.controller.MPC(model)
        ctrl.settings.n_horizon = N
        ctrl.settings.t_step = mpc.ts
        ctrl.settings.use_terminal_bounds = True
        ctrl.settings.store_full_solution = False
        ctrl.settings.store_lagr_multiplier = False
        ctrl.settings.nlpsol_opts = {"print_time": False, "expand": True, "ipopt.print_level": 0,
                                     "ipopt.sb": "yes", "ipopt.tol": mpc.solver_tolerance,
                                     "ipopt.constr_viol_tol": mpc.solver_tolerance,
                                     "ipopt.acceptable_tol": 1e-4, "ipopt.max_iter": int(max_iter)}
        Q, R, P = (ca.DM(np.diag(w)) for w in (mpc.Q, mpc.R, mpc.P))
        e = z - z_ref
        ctrl.set_objective(lterm=ca.bilin(Q, e, e) + ca.bilin(R, u, u), mterm=ca.bilin(P, e, e))
        ctrl.set_rterm(u=np.zeros(2))  # the paper penalises u, not its rate

        # ---- state box (Table II) on z_1..z_N, input box (11e)
        X_lo, X_hi, Y_lo, Y_hi = problem.position_bounds
        absolute = mpc.heading_bound == "absolute"
        psi_lim = mpc.psi_max if absolute else np.inf
        ctrl.bounds["lower", "_x", "z"] = np.array([X_lo, Y_lo, mpc.vx_min, -mpc.vy_max, -psi_lim,
                                                    -mpc.omega_max])
        ctrl.bounds["upper", "_x", "z"] = np.array([X_hi, Y_hi, mpc.vx_max, mpc.vy_max, psi_lim,
                                                    mpc.omega_max])
        ctrl.bounds["lower", "_u", "u"] = mpc.input_lower
        ctrl.bounds["upper", "_u", "u"] = mpc.input_upper

        # ---- non-linear constraints at stage k on z_{k+1} (m(x, u, tvp) <= ub)
        p_k, p_next = z[0:2], z_next[0:2]
        if not absolute:
            ctrl.set_nl_cons("heading_up", z_next[4] - ref_next[4], ub=mpc.psi_max)
            ctrl.set_nl_cons("heading_lo", ref_next[4] - z_next[4], ub=mpc.psi_max)
        G = ca.reshape(road_G, 2, 2).T
        ctrl.set_nl_cons("road", ca.mtimes(G, p_next) - road_h, ub=np.zeros((2, 1)))  # eq. (6)
        dev = chord_deviation(z, u, mpc, veh) if mpc.sampling_margin else 0
        quarter_L2 = ca.sumsqr(p_next - p_k) / 4 if mpc.sampling_margin else 0
        for j in range(M):
            c, r = obs[3 * j:3 * j + 2], obs[3 * j + 2]
            # end of chord k -> k+1 (eq. 7 with the sampling margin) ...
            ctrl.set_nl_cons(f"obstacle_{j}_end", (r + dev) ** 2 + quarter_L2 - ca.sumsqr(p_next - c), ub=0.0)
            if mpc.sampling_margin:  # ... and its start (radius 0 at stage 0: the measured state)
                ctrl.set_nl_cons(f"obstacle_{j}_start",
                                 (r_start[j] + dev) ** 2 + quarter_L2 - ca.sumsqr(p_k - c), ub=0.0)
        du = u - u_last  # Sec. IV, the first against u_prev (the initial u_last)
        ctrl.set_nl_cons("rate_up", du, ub=mpc.input_rate.reshape(2, 1))
        ctrl.set_nl_cons("rate_lo", -du, ub=mpc.input_rate.reshape(2, 1))

        # ---- time-varying parameters: filled from the step's numbers
        self._tvp = ctrl.get_tvp_template()
        ctrl.set_tvp_fun(lambda t_now: self._tvp)
        with warnings.catch_warnings():  # do-mpc's validity checks call numpy on casadi values
            warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
            ctrl.setup()
        self.dompc = ctrl
        self._plan: tuple[np.ndarray, np.ndarray] | None = None
        self._plan_age = 0
        self._started = False

    def _fill_tvp(self, k: int, z: np.ndarray) -> np.ndarray:
        pb, N, M = self.problem, self.N, self.M
        window = pb.window(k)
        G, h = road_parameters(pb, window)
        active = np.zeros(M, dtype=bool)
        obs = np.zeros(max(3 * M, 1))
        if M:
            centres, radii, active = obstacle_parameters(pb, self.radii, z, window, k)
            obs[:3 * M] = np.column_stack([centres[:, 0, :], radii]).ravel()  # static: the centre at step 0
        for i in range(N + 1):
            self._tvp["_tvp", i, "z_ref"] = window[i]
            j = min(i, N - 1)  # stage N only carries the terminal cost
            self._tvp["_tvp", i, "ref_next"] = window[j + 1]
            self._tvp["_tvp", i, "road_G"] = G[:, 2 * j:2 * j + 2].ravel()
            self._tvp["_tvp", i, "road_h"] = h[:, j]
            self._tvp["_tvp", i, "obs"] = obs
            self._tvp["_tvp", i, "r_start"] = (obs[2::3] if i > 0 else np.zeros(M)) if M else np.zeros(1)
        return window, active

    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """Solve Problem 1 with do-mpc at sample ``k``; never raises (see the NMPC's notes)."""
        z = np.asarray(z, dtype=float).reshape(6)
        u_prev = np.asarray(u_prev, dtype=float).reshape(2)
        ctrl, N = self.dompc, self.N
        window, active = self._fill_tvp(k, z)
        x0 = np.concatenate([z, u_prev])
        if not self._started:  # do-mpc's initial guess: the reference window, inputs zero
            ctrl.x0 = x0
            ctrl.set_initial_guess()
            for i in range(N + 1):
                ctrl.opt_x_num["_x", i, 0, -1] = np.concatenate([window[i], u_prev])
            self._started = True
        # do-mpc's own guess is its previous solution, unshifted; when the free-side rule must
        # move it, start from the shifted previous plan instead (as the NMPC does), then push
        Zg = np.column_stack([np.asarray(ctrl.opt_x_num["_x", i, 0, -1]).ravel()[:6] for i in range(N + 1)])
        Ug = np.column_stack([np.asarray(ctrl.opt_x_num["_u", i, 0]).ravel() for i in range(N)])
        Zg[:, 0] = z
        probe = Zg.copy()
        pushed = push_to_free_side(probe, window, self.problem, self.radii, self.sides, active)
        if pushed:
            if self._plan is not None:
                Zg = np.hstack([self._plan[0][:, 1:], self._plan[0][:, -1:]])
                Ug = np.hstack([self._plan[1][:, 1:], self._plan[1][:, -1:]])
                Zg[:, 0] = z
            push_to_free_side(Zg, window, self.problem, self.radii, self.sides, active)
            for i in range(N + 1):
                ctrl.opt_x_num["_x", i, 0, -1] = np.concatenate([Zg[:, i], Ug[:, max(i - 1, 0)]])
            for i in range(N):
                ctrl.opt_x_num["_u", i, 0] = Ug[:, i]
        info: dict = {"pushed": bool(pushed), "active_obstacles": np.flatnonzero(active).tolist(),
                      "sides": list(self.sides)}
        try:
            ctrl.make_step(x0)
            stats = ctrl.solver_stats
            g = np.asarray(ctrl.opt_g_num).ravel()
            lbg, ubg = np.asarray(ctrl.nlp_cons_lb).ravel(), np.asarray(ctrl.nlp_cons_ub).ravel()
            violation = float(np.max(np.concatenate([lbg - g, g - ubg, [0.0]])))
            return_status = str(stats.get("return_status", "unknown"))
            Zp = np.column_stack([np.asarray(ctrl.opt_x_num["_x", i, 0, -1]).ravel()[:6] for i in range(N + 1)])
            Up = np.column_stack([np.asarray(ctrl.opt_x_num["_u", i, 0]).ravel() for i in range(N)])
            finite = np.all(np.isfinite(Zp)) and np.all(np.isfinite(Up))
            status = ipopt_status(return_status, violation) if finite else "solver_error"
            info.update(return_status=return_status, iterations=int(stats.get("iter_count", -1)),
                        max_violation=violation)
        except Exception as err:  # noqa: BLE001
            status, info["return_status"], info["error"] = "solver_error", "exception", str(err)
        if status in ("optimal", "optimal_inaccurate"):
            self._plan, self._plan_age = (Zp, Up), 0
            u = Up[:, 0]
        else:
            self._plan_age += 1
            if self._plan is not None and self._plan_age < N:
                a = self._plan_age
                Zp = np.hstack([self._plan[0][:, a:], np.repeat(self._plan[0][:, -1:], a, axis=1)])
                Up = np.hstack([self._plan[1][:, a:], np.repeat(self._plan[1][:, -1:], a, axis=1)])
                u = Up[:, 0]
            else:
                status = "fallback"
                u = np.array([0.0, self.problem.mpc.a_min])
                Zp, Up = np.repeat(z[:, None], N + 1, axis=1), np.repeat(u[:, None], N, axis=1)
        info["plan_age"] = self._plan_age
        return ControlStep(u=admissible_input(u, u_prev, self.problem.mpc), status=status,
                           predicted_states=Zp.T.copy(), predicted_inputs=Up.T.copy(), info=info)
