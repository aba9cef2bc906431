"""Controllers: the LPVMPC of Problem 2 (Algorithm 1, several backends) and the NMPC of Problem 1 (Opti)."""

from .base import LPVMPC_SOLVERS, NMPC_SOLVERS, STATUSES, Controller, ControlProblem, ControlStep

__all__ = ["ControlProblem", "Controller", "ControlStep", "STATUSES", "CONTROLLERS", "LPVMPC_SOLVERS", "NMPC_SOLVERS",
           "make_controller"]

#: Controller names of :func:`make_controller` (and ``mpcbook simulate --controller``).
CONTROLLERS = ("lpvmpc", "nmpc")


def make_controller(name: str, problem: ControlProblem, solver: str | None = None) -> Controller:
    """Build a controller by name: ``"lpvmpc"`` or ``"nmpc"``, with the settings of ``problem.mpc``.

    For the LPVMPC, ``solver`` picks the backend (:data:`~mpcbook.controllers.base.LPVMPC_SOLVERS`;
    default ``"osqp"``, the readable CVXPY problem). For the NMPC, ``"ipopt"`` (default: Problem 1
    solved to convergence by IPOPT, :mod:`.nmpc`) or ``"rti"`` (one Gauss-Newton QP per sample,
    the real-time iteration, :mod:`.rti`).
    """
    if name == "lpvmpc":
        from .lpvmpc import LPVMPC

        return LPVMPC(problem, solver=solver or "osqp")
    if name == "nmpc":
        if solver == "rti":
            from .rti import RTI

            return RTI(problem)
        if solver not in (None, "ipopt"):
            choices = ", ".join(map(repr, NMPC_SOLVERS))
            raise ValueError(f"solver: must be one of {choices} for the nmpc, got {solver!r}")
        from .nmpc import NMPC

        return NMPC(problem)
    raise ValueError(f"controller: must be one of {', '.join(map(repr, CONTROLLERS))}, got {name!r}")
