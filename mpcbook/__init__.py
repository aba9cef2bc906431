"""mpcbook: NMPC and LPVMPC for obstacle avoidance, after Nezami et al.

The package implements the paper "On the Design of Nonlinear MPC and LPVMPC for
Obstacle Avoidance in Autonomous Driving", one concept per module (docs/design.md), with
a book of chapters built on it (``chapters/``). The public API, in five lines::

    import mpcbook as mb

    sc = mb.load_scenario("paper-obstacle")        # a built-in name or a TOML file
    res = mb.simulate(sc, "lpvmpc", steps=120)     # -> SimulationResult; options: MPCParams fields, solver=
    fig = res.plot()                               # path over the road band, inputs with bounds, step times
    res.save("results/mine")                       # results/mine/result.json
    again = mb.load_result("results/mine")         # the folder or the file
    mb.plots.paths([res, mb.simulate(sc, "nmpc", steps=120)])

Everything is imported on first use, so ``import mpcbook`` is quick and selects no
matplotlib backend.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public name -> (module, attribute or None for the module itself).
_LAZY = {
    "load_scenario": ("mpcbook.scenario", "load_scenario"),
    "builtin_scenarios": ("mpcbook.scenario", "builtin_scenarios"),
    "Scenario": ("mpcbook.scenario", "Scenario"),
    "ScenarioError": ("mpcbook.scenario", "ScenarioError"),
    "simulate": ("mpcbook.simulate", None),  # the module; calling it runs mpcbook.simulate.simulate
    "load_result": ("mpcbook.simulate", "load_result"),
    "SimulationResult": ("mpcbook.simulate", "SimulationResult"),
    "ResultError": ("mpcbook.simulate", "ResultError"),
    "MPCParams": ("mpcbook.params", "MPCParams"),
    "VehicleParams": ("mpcbook.params", "VehicleParams"),
    "make_controller": ("mpcbook.controllers", "make_controller"),
    "plots": ("mpcbook.plots", None),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    try:
        module_name, attribute = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'mpcbook' has no attribute {name!r}") from None
    module = importlib.import_module(module_name)
    value = module if attribute is None else getattr(module, attribute)
    if attribute is not None:
        globals()[name] = value  # cached; modules are attributes of the package once imported anyway
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
