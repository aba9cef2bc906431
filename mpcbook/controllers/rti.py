r"""Problem 1 by real-time iteration: one Gauss-Newton SQP step per sample, on the condensed backend.

acados' real-time iteration (SQP-RTI) solves the NMPC's nonlinear program (Problem 1, eq. 11a-e)
with a single QP per sample: the problem is linearised at the previous solution, shifted by one
sample, and the QP's solution is applied at once; the next sample starts from it. Here that QP is
the stage-wise Problem 2 of :mod:`.qp` with

* the **LTV model** (``embedding = "ltv"``, :mod:`mpcbook.prediction`): the Jacobians of eq. (3)
  in the Euler step (11b) at the linearisation point, with the affine term ``c_i`` that makes the
  model exact there: Gauss-Newton's linearisation of the dynamics;
* the **obstacle circle of eq. (7) linearised** at the linearisation point
  (``Algorithm1(obstacle_rows="linearized")``): ``|p - c| >= R`` becomes the half-space
  ``n . (p - c) >= (|d|^2 + R^2) / (2 |d|)``, ``d = p_bar - c``; with the NMPC's sampling margin
  the radius carries the chord and the in-sample deviation of the path evaluated at the
  linearisation point (the NMPC's two chord constraints per sample become one radius);
* the objective (11a), already quadratic, so its Hessian is exact (Gauss-Newton drops only the
  curvature of the constraints);
* the state box, the road rows of eq. (6), the input box and rates as in Problem 1.

The linearisation point is the shifted previous plan with its first state replaced by the
measurement; at the first sample, the reference window. As in the NMPC, a point beside an
obstacle on the wrong side or inside its disc is pushed to the middle of the free gap first
(:func:`mpcbook.controllers.nmpc.push_to_free_side`), so the linearised circle faces the free side.
Iterating the same QP to convergence at one sample would be Gauss-Newton SQP on Problem 1 with the
linearised sampling margin; one iteration per sample is the real-time iteration, which converges
along the closed loop. Failures are handled by the LPVMPC's receding-horizon policy
(:mod:`.receding`: Clarabel on the same QP, then the shifted plan, then braking).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .algorithm1 import Algorithm1
from .backends.condensed import CondensedDAQPBackend
from .backends.cvxpy_qp import CvxpyBackend
from .base import ControlProblem, ControlStep
from .nmpc import obstacle_parameters, push_to_free_side
from .qp import QPLayout
from .receding import PolicyController, RecedingHorizon

__all__ = ["RTI"]


class RTI(PolicyController):
    """The NMPC's Problem 1 by real-time iteration (``make_controller("nmpc", problem, solver="rti")``).

    Parameters
    ----------
    problem : ControlProblem
        Scenario data and settings; the LPVMPC-only options (embedding, schedule relaxation, iterated
        scheduling, path margin) are set by the method (module notes).

    Attributes
    ----------
    algorithm : Algorithm1
        The linearisation point between samples and the QP's numbers.
    policy : RecedingHorizon
        Backup, fallback (no reference retry: the linearisation point is the plan).
    """

    name = "nmpc"
    solver = "rti"

    def __init__(self, problem: ControlProblem) -> None:
        self.problem = problem
        mpc = problem.mpc.with_(embedding="ltv", schedule_relaxation=0.0, scheduling_iterations=1, path_margin=False,
                                reference_retry=False, initial_schedule="frozen")
        inner = dataclasses.replace(problem, mpc=mpc)
        layout = QPLayout.from_problem(inner)
        self.backend = CondensedDAQPBackend(layout)
        self.algorithm = Algorithm1(inner, fused=self.backend.fused, obstacle_rows="linearized")
        self.policy = RecedingHorizon(self.algorithm, self.backend,
                                      lambda: CvxpyBackend(layout, "clarabel", tolerance=mpc.solver_tolerance))
        self.radii = np.array([ob.radius + mpc.safety_margin for ob in problem.obstacles])

    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """One real-time iteration at sample ``k`` from the measured state ``z``; never raises."""
        alg, N = self.algorithm, self.problem.mpc.horizon
        z = np.asarray(z, dtype=float)
        if np.all(np.isfinite(z)):
            window = self.problem.window(k)
            if alg.plan_states is None:  # the first sample: linearise along the reference window
                alg.plan_states, alg.plan_inputs = window.copy(), np.zeros((N, 2))
            states = np.array(alg.plan_states)
            states[0] = z  # the linearisation starts at the measurement
            if len(self.radii):
                _, _, active = obstacle_parameters(self.problem, self.radii, z, window)
                guess = states.T.copy()
                if push_to_free_side(guess, window, self.problem, self.radii, alg.sides, active):
                    states = guess.T
            alg.plan_states = states
        return self.policy.step(k, z, u_prev)
