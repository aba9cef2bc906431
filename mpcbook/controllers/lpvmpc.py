r"""The LPVMPC: Problem 2 (eq. 14a-e) with Algorithm 1, one class for every option and backend.

.. math::

    \min_{z, u, s}\ & \|z_{N|k} - z^{ref}_{N|k}\|_P^2
        + \sum_{i=0}^{N-1} \|z_{i|k} - z^{ref}_{i|k}\|_Q^2 + \|u_{i|k}\|_R^2
        \;(+\ \rho_1 \textstyle\sum s + \rho_2 \sum s^2) && (14a)\\
    \text{s.t.}\ & z_{i+1|k} = A(p_{i|k}) z_{i|k} + B(p_{i|k}) u_{i|k}\ (+\ c_{i|k}),\ i = 0..N-1 && (14b)\\
    & z_{0|k} = z_k && (14c)\\
    & z_{i|k} \in \bar{\mathcal Z}_{i|k},\ i = 1..N
        \text{: state bounds, road eq. (6), obstacle eq. (8)} && (14d)\\
    & u_{i|k} \in \mathcal U,\ |u_{i|k} - u_{i-1|k}| \le \Delta u_{max},
        \ u_{-1|k} = u_{k-1} && (14e)\text{, Sec. IV}

The pieces, one module each:

* :mod:`.algorithm1`: the schedule ``p_{i|k}`` and the constraint rows of each sample;
* :mod:`mpcbook.prediction`: ``A_i, B_i, c_i`` of the chosen embedding (``c = 0`` for the paper's);
* :mod:`.qp`: the stage-wise description of Problem 2 that every backend solves;
* :mod:`.backends`: the solvers (``solver``: the readable CVXPY problem with OSQP or Clarabel, the
  persistent sparse OSQP, the condensed QP on DAQP);
* :mod:`.receding`: iterated scheduling, the Clarabel backup, the retry and the fallback.

Every option is a field of :class:`~mpcbook.params.MPCParams` (``problem.mpc``), validated there:
``embedding``, ``discretization``, ``path_margin``, ``sampling_margin``, ``obstacle_constraint``,
``scheduling_iterations``, ``scheduling_tolerance``, ``schedule_source``, ``schedule_relaxation``,
``reference_retry``, ``activation_band``, ``initial_schedule`` and the ``trust_region`` fields.
The defaults of ``MPCParams()`` are the paper's rows; scenario files turn the path margin on.
"""

from __future__ import annotations

import numpy as np

from .algorithm1 import Algorithm1
from .backends import BACKENDS, CvxpyBackend, make_backend
from .base import ControlProblem, ControlStep
from .qp import QPLayout
from .receding import PolicyController, RecedingHorizon

__all__ = ["LPVMPC"]


class LPVMPC(PolicyController):
    """LPVMPC (Problem 2 + Algorithm 1) on a chosen backend; every option comes from ``problem.mpc``.

    Parameters
    ----------
    problem : ControlProblem
        Scenario data (reference, road widths, obstacles) and the settings ``problem.mpc``.
    solver : {"osqp", "clarabel", "osqp-sparse"}
        The backend (:data:`mpcbook.controllers.backends.BACKENDS`); all give the same plan.

    Attributes
    ----------
    algorithm : Algorithm1
        Schedule, constraint rows and the plan between samples.
    backend
        The QP solver; for ``"osqp"``/``"clarabel"`` a :class:`~.backends.CvxpyBackend`, whose
        ``problem`` is Problem 2 as a ``cvxpy.Problem``.
    policy : RecedingHorizon
        Iterated scheduling, backup, retry and fallback around the backend.
    """

    name = "lpvmpc"

    def __init__(self, problem: ControlProblem, solver: str = "osqp") -> None:
        if solver not in BACKENDS:
            raise ValueError(f"solver: must be one of {', '.join(map(repr, BACKENDS))} for the lpvmpc, got {solver!r}")
        self.problem = problem
        self.solver = solver
        layout = QPLayout.from_problem(problem)
        tol = problem.mpc.solver_tolerance
        self.backend = make_backend(solver, layout, tol)
        # a backend with its own compiled form of the QP (the condensed one) is fused into Algorithm 1's kernel
        self.algorithm = Algorithm1(problem, fused=getattr(self.backend, "fused", None))
        backup = None if solver == "clarabel" else (lambda: CvxpyBackend(layout, "clarabel", tolerance=tol))
        self.policy = RecedingHorizon(self.algorithm, self.backend, backup)

    def step(self, k: int, z: np.ndarray, u_prev: np.ndarray) -> ControlStep:
        """Input for sample ``k`` from the measured state ``z`` and the input applied at ``k - 1``."""
        return self.policy.step(k, z, u_prev)
