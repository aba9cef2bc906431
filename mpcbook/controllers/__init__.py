"""Controllers: the LPVMPC of Problem 2 (Algorithm 1, several backends) and the NMPC of Problem 1 (Opti)."""

from .base import STATUSES, Controller, ControlProblem, ControlStep

__all__ = ["ControlProblem", "Controller", "ControlStep", "STATUSES", "CONTROLLERS", "make_controller"]

#: Controller names of :func:`make_controller` (and ``mpcbook simulate --controller``).
CONTROLLERS = ("lpvmpc", "nmpc")


def make_controller(name: str, problem: ControlProblem, solver: str | None = None) -> Controller:
    """Build a controller by name: ``"lpvmpc"`` or ``"nmpc"``, with the settings of ``problem.mpc``.

    For the LPVMPC, ``solver`` picks the backend (:data:`mpcbook.controllers.backends.BACKENDS`;
    default ``"osqp"``, the readable CVXPY problem); the NMPC always uses IPOPT (``solver`` must
    be ``None`` or ``"ipopt"``).
    """
    if name == "lpvmpc":
        from .lpvmpc import LPVMPC

        return LPVMPC(problem, solver=solver or "osqp")
    if name == "nmpc":
        if solver not in (None, "ipopt"):
            raise ValueError(f"solver: the nmpc always uses IPOPT, got {solver!r}")
        from .nmpc import NMPC

        return NMPC(problem)
    raise ValueError(f"controller: must be one of {', '.join(map(repr, CONTROLLERS))}, got {name!r}")
