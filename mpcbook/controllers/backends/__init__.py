"""Backends: solvers of the one stage-wise description of Problem 2 (:mod:`mpcbook.controllers.qp`).

==================  ======================================================  ==========================
``solver`` name     backend                                                 form
==================  ======================================================  ==========================
``"osqp"``          :class:`.cvxpy_qp.CvxpyBackend` with OSQP (default)     readable CVXPY problem
``"clarabel"``      :class:`.cvxpy_qp.CvxpyBackend` with Clarabel           readable CVXPY problem
``"osqp-sparse"``   :class:`.osqp_sparse.SparseOSQPBackend`                 sparse, hand-assembled
``"daqp"``          :class:`.condensed.CondensedDAQPBackend`                condensed (states eliminated)
==================  ======================================================  ==========================

Every backend gives the readable problem's solution (tested to 1e-6 on every step of the paper's
scenarios and the robustness suite); they differ only in how fast they get there.
"""

from __future__ import annotations

from ..base import LPVMPC_SOLVERS
from ..qp import QPLayout
from .condensed import CondensedDAQPBackend
from .cvxpy_qp import CvxpyBackend
from .osqp_sparse import SparseOSQPBackend

__all__ = ["BACKENDS", "make_backend", "CvxpyBackend", "SparseOSQPBackend", "CondensedDAQPBackend"]

#: ``solver`` names accepted by :class:`mpcbook.controllers.lpvmpc.LPVMPC` (and ``--solver``).
BACKENDS: tuple[str, ...] = LPVMPC_SOLVERS


def make_backend(solver: str, layout: QPLayout, tolerance: float = 1e-6):
    """The backend named ``solver`` for Problem 2 of ``layout`` (``tolerance``: ``mpc.solver_tolerance``)."""
    if solver in ("osqp", "clarabel"):
        return CvxpyBackend(layout, solver, tolerance=tolerance)
    if solver == "osqp-sparse":
        return SparseOSQPBackend(layout, tolerance=tolerance)
    if solver == "daqp":
        return CondensedDAQPBackend(layout)
    raise ValueError(f"solver: must be one of {', '.join(map(repr, BACKENDS))} for the lpvmpc, got {solver!r}")
