"""The LPVMPC's receding-horizon policy: iterated scheduling, backup solver, retry, fallback.

One sample of :class:`RecedingHorizon` (Algorithm 1, lines 2-8, around any backend):

1. schedule (:meth:`Algorithm1.schedule`) and constraint rows (:meth:`Algorithm1.rows`);
2. up to ``scheduling_iterations`` QPs: build the :class:`~.qp.StageQP` of the current schedule,
   solve it, re-schedule from the solution (its states, or a nonlinear rollout of its inputs
   with ``schedule_source = "rollout"``) until the schedule changes by less than
   ``scheduling_tolerance``; a later QP that fails keeps the last solved plan. One iteration
   is Algorithm 1 as written;
3. each QP goes to the primary backend; when it reports ``solver_error`` (an iteration cap, a
   numerical failure), the same QP goes to the **backup** backend passed in (Clarabel through
   CVXPY by default) before anything else happens;
4. **retry on the reference schedule** (``reference_retry``, default on; off is the paper): when
   the QP is infeasible, steps 2-3 run once more with the schedule taken from the reference
   (:meth:`Algorithm1.reference_schedule`). The schedule carries the plan's heading into the
   predicted positions one sample late; on long horizons a plan's far headings wander and the
   next road rows become unreachable, while the road's own heading keeps them reachable;
5. a solved plan is applied (its first input, made admissible: the solvers' tolerance can leave
   it a hair outside a bound) and stored for the next schedule; otherwise the step falls back
   (:meth:`Algorithm1.fallback`).

:meth:`RecedingHorizon.step` never raises. Its statuses: ``optimal`` / ``optimal_inaccurate``
(a solution is applied); ``infeasible`` (the solver proved Problem 2 infeasible); ``solver_error``
(the solver failed or returned no finite solution, and so did the backup); ``fallback`` (the
QP could not be built, e.g. a non-finite measured state). In the last three cases the input is
the fallback's and ``info["fallback"]`` is ``True``; ``info["solver_status"]`` keeps the solver's
own text and ``info["error"]`` an exception's message.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from .algorithm1 import Algorithm1, rollout, schedule_change
from .base import SOLVED, ControlStep, admissible_input
from .qp import QPSolution, StageQP

__all__ = ["Backend", "RecedingHorizon", "PolicyController"]


class Backend(Protocol):
    """A solver of Problem 2's :class:`~.qp.StageQP` (:mod:`.backends`)."""

    name: str

    def solve(self, qp: StageQP) -> QPSolution:
        """Solve one sample's QP; never raises for a solver failure (status ``solver_error``)."""
        ...


class RecedingHorizon:
    """Algorithm 1 around a backend, with a backup backend, a retry and a fallback.

    Parameters
    ----------
    algorithm : Algorithm1
        Schedule, rows and the plan between samples.
    backend : Backend
        The primary QP solver.
    backup : callable, optional
        Returns the backend that re-solves a QP the primary reports as ``solver_error``
        (called on first need, so an unused backup costs nothing); ``None``: no backup.

    Attributes
    ----------
    last_qp : StageQP or None
        The QP whose solution was applied at the last step (or the last one tried).
    """

    def __init__(self, algorithm: Algorithm1, backend: Backend, backup: Callable[[], Backend] | None = None) -> None:
        self.algorithm = algorithm
        self.problem = algorithm.problem
        self.backend = backend
        self._make_backup = backup
        self._backup: Backend | None = None
        self.last_qp: StageQP | None = None

    def reset(self) -> None:
        """Forget the previous plan; the next :meth:`step` starts like ``k = 0``."""
        self.algorithm.reset()

    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """One sample: schedule, solve Problem 2 (iterated, backed up, retried), return ``u_{0|k}``."""
        alg, mpc = self.algorithm, self.problem.mpc
        z = np.asarray(z, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        totals = {"solver_time_s": 0.0, "qp_iterations_total": 0}
        try:
            if not (np.all(np.isfinite(z)) and np.all(np.isfinite(u_prev))):
                raise ValueError("measured state or previous input is not finite")
            first = alg.data(k, z, u_prev)
        except Exception as exc:  # noqa: BLE001 - a failed step must not end the loop
            return self._fallback("fallback", {"error": str(exc)}, z, u_prev)
        self.last_qp = first
        try:
            solution, qp, info = self._iterate(k, z, u_prev, first, totals)
            recovered = False
            if solution.status == "infeasible" and mpc.reference_retry:
                retry, retry_qp, retry_info = self._iterate(k, z, u_prev, alg.data(k, z, u_prev, reference=True),
                                                            totals)
                if retry.status in SOLVED:
                    solution, qp, info, recovered = retry, retry_qp, retry_info, True
        except Exception as exc:  # noqa: BLE001
            return self._fallback("solver_error", {"error": str(exc), **totals}, z, u_prev)
        info.update(totals, recovered=recovered, active_obstacle_rows=int(qp.obs_active.sum()),
                    embedding=mpc.embedding)
        if solution.status in SOLVED:
            states = qp.to_world(solution.states)
            u = admissible_input(solution.inputs[0], u_prev, mpc)
            alg.accept(states, solution.inputs)
            info["fallback"] = False
            if self.algorithm.layout.has_trust_region:
                info["trust_region_violation"] = alg.trust_region_violation(qp, solution.states, solution.inputs)
            return ControlStep(u=u, status=solution.status, predicted_states=states,
                               predicted_inputs=np.array(solution.inputs), info=info)
        status = "infeasible" if solution.status == "infeasible" else "solver_error"
        return self._fallback(status, info, z, u_prev)

    # ------------------------------------------------------------------ pieces of a step
    def _iterate(self, k: int, z: np.ndarray, u_prev: np.ndarray, qp: StageQP,
                 totals: dict) -> tuple[QPSolution, StageQP, dict]:
        """Iterated scheduling (module notes, step 2) from a first QP; returns the best solved QP."""
        alg, mpc = self.algorithm, self.problem.mpc
        best: tuple[QPSolution, StageQP] | None = None
        change, converged, iterations, history = None, False, 0, []
        new_states = new_inputs = None  # the plan the next QP is re-scheduled from
        for it in range(1, mpc.scheduling_iterations + 1):
            try:
                if qp is None:
                    qp = alg.data(k, z, u_prev, states=new_states, inputs=new_inputs)
                solution = self._solve(qp, totals)
            except Exception:  # noqa: BLE001 - a later iteration failing keeps the last good plan
                if best is None:
                    raise  # the first QP: the caller falls back
                solution = None
            iterations = it
            if solution is None or solution.status not in SOLVED or solution.states is None or not (
                    np.all(np.isfinite(solution.states)) and np.all(np.isfinite(solution.inputs))):
                if solution is not None and solution.status in SOLVED:
                    solution = QPSolution("solver_error", None, None,
                                          {**solution.info, "error": "solution is not finite"})
                if best is None:
                    best = (solution, qp)
                else:
                    best[0].info["scheduling_failed_iteration"] = it
                break
            best = (solution, qp)
            self.last_qp = qp
            alg.used_schedule = qp.schedule
            if mpc.scheduling_iterations == 1:  # Algorithm 1 as written: nothing to compare with
                break
            new_states = (rollout(z, solution.inputs, self.problem) if mpc.schedule_source == "rollout"
                          else qp.to_world(solution.states))
            new_inputs = np.array(solution.inputs)
            change = schedule_change(new_states, new_inputs, qp, mpc.vx_min)
            history.append(change)
            if change <= mpc.scheduling_tolerance:
                converged = True
                break
            qp = None
        solution, qp = best
        info = dict(solution.info)
        info.update(scheduling_iterations=iterations, scheduling_converged=converged,
                    scheduling_change=change, scheduling_history=history)
        return solution, qp, info

    def _solve(self, qp: StageQP, totals: dict) -> QPSolution:
        """The primary backend; on ``solver_error`` the backup on the same QP (module notes, step 3)."""
        solution = self.backend.solve(qp)
        self._count(solution, totals)
        if solution.status == "solver_error" and self._make_backup is not None:
            if self._backup is None:
                self._backup = self._make_backup()
            retry = self._backup.solve(qp)
            self._count(retry, totals)
            if retry.status in SOLVED:
                retry.info["backup_solver"] = self._backup.name
                return retry
        solution.info.setdefault("backup_solver", None)
        return solution

    @staticmethod
    def _count(solution: QPSolution, totals: dict) -> None:
        totals["solver_time_s"] += float(solution.info.get("solver_time_s") or 0.0)
        totals["qp_iterations_total"] += int(solution.info.get("iterations") or 0)

    def _fallback(self, status: str, info: dict, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        if not np.all(np.isfinite(u_prev)):
            u_prev = np.zeros(2)
        z_safe = np.where(np.isfinite(z), z, 0.0)
        u, states, inputs = self.algorithm.fallback(z_safe, u_prev)
        info = {**info, "fallback": True}
        return ControlStep(u=u, status=status, predicted_states=states, predicted_inputs=inputs, info=info)


class PolicyController:
    """What a controller driven by a :class:`RecedingHorizon` (its ``policy``) shares: reset, last QP."""

    policy: RecedingHorizon

    def reset(self) -> None:
        """Forget the previous plan; the next ``step`` starts like ``k = 0``."""
        self.policy.reset()

    @property
    def last_qp(self) -> StageQP | None:
        """The :class:`~.qp.StageQP` of the last step (``None`` before the first)."""
        return self.policy.last_qp
