"""The draws of a campaign and the scenario each one gives.

**Drawing.** Run ``r`` draws from its own stream, ``numpy.random.default_rng([seed, r])``: every
varied quantity in the order of its key's name, uniformly in ``[low, high]`` (integers:
``low..high`` inclusive), then, with ``obstacle_count``, which of the scenario's obstacles are
present (a uniformly random subset of that size, in file order). A draw depends on the
seed and its own index only, so every controller gets the same draws, a resumed campaign
redraws exactly what it skipped, and a campaign grown from 200 to 300 runs keeps its first
200 draws.

**Applying.** A draw is a modified copy of the base scenario's TOML document, validated by
:func:`mpcbook.scenario.parse_scenario` like any scenario file (so a draw that blocks the
road is re-timed to brake, as the file would be):

* ``initial_speed`` sets ``vx`` of ``[initial] state``; ``initial_offset`` moves the start along
  the road normal there;
* ``road_width_left`` / ``road_width_right`` set ``R_2`` / ``R_1``; ``road_<parameter>`` sets a
  parameter of the road's generator;
* ``safety_margin`` and ``horizon`` set those ``[controller]`` keys;
* the obstacle keys act on every obstacle alike (:mod:`.roadframe` gives the road coordinates):
  its centre at ``t = 0`` is written as arc length ``s`` and lateral offset ``e`` along the
  *base* road, its velocity as components along and across the road there; then ``s`` grows
  by ``obstacle_shift``, ``e`` by ``obstacle_offset``, ``obstacle_speed`` and
  ``obstacle_lateral_speed`` replace the components, ``obstacle_radius`` the radius, and the
  centre and velocity are put back at ``(s, e)`` on the drawn road. With neither the road
  nor a position or speed key drawn, the centres and velocities keep the file's numbers.
"""

from __future__ import annotations

import copy
from typing import Any, Protocol

import numpy as np

from ..scenario import Scenario, parse_scenario
from .roadframe import RoadFrame, road_coordinates, road_point

__all__ = ["draw", "apply_draw"]


class DrawSpec(Protocol):
    """What a draw reads of :class:`mpcbook.campaign.spec.CampaignSpec` (which validates with
    :func:`apply_draw`, so this module cannot import it back)."""

    seed: int
    vary: dict
    scenario_data: dict
    source: str
    scenario_source: str
    steps: int | None

    def key(self, name: str) -> Any: ...


_POSITION_KEYS = ("obstacle_offset", "obstacle_shift")
_SPEED_KEYS = ("obstacle_speed", "obstacle_lateral_speed")


def draw(spec: DrawSpec, run: int) -> tuple[dict, list[int] | None]:
    """The values of draw ``run`` and, with ``obstacle_count``, the indices of the obstacles present.

    Returns
    -------
    values : dict
        ``key -> value`` of every varied quantity (float, or int for integer keys).
    subset : list of int or None
        Indices into the scenario's ``[[obstacle]]`` list, ascending; None when the count is not varied.
    """
    rng = np.random.default_rng([spec.seed, run])
    values: dict = {}
    for name, (low, high) in spec.vary.items():
        if spec.key(name).integer:
            values[name] = int(rng.integers(low, high + 1))
        else:
            values[name] = float(rng.uniform(low, high))
    subset = None
    if "obstacle_count" in values:
        n = len(spec.scenario_data.get("obstacle", []))
        subset = sorted(int(i) for i in rng.choice(n, size=values["obstacle_count"], replace=False))
    return values, subset


def _road_frame(data: dict, source: str) -> RoadFrame:
    bare = {k: v for k, v in data.items() if k != "obstacle"}
    sc = parse_scenario(bare, source)
    return RoadFrame(np.column_stack([sc.road_x, sc.road_y]))


def apply_draw(spec: DrawSpec, values: dict, subset: list[int] | None) -> Scenario:
    """The scenario of one draw (module notes); raises :class:`~mpcbook.scenario.ScenarioError` if invalid."""
    data = copy.deepcopy(spec.scenario_data)
    source = f"{spec.source} (draw of {spec.scenario_source})"
    road = data["road"]
    ctrl = data.setdefault("controller", {})
    road_changed = False
    for name, value in values.items():
        if name in ("road_width_left", "road_width_right"):
            road[name[len("road_"):]] = value
        elif name.startswith("road_"):
            road[name[len("road_"):]] = value
            road_changed = True
        elif name in ("safety_margin", "horizon"):
            ctrl[name] = value
    obstacles = list(data.get("obstacle", []))
    if subset is not None:
        obstacles = [obstacles[i] for i in subset]
    moves = road_changed or any(k in values for k in _POSITION_KEYS)
    speeds = road_changed or any(k in values for k in _SPEED_KEYS)
    base_frame = new_frame = None
    if obstacles and (moves or speeds):
        base_frame = _road_frame(spec.scenario_data, source)
        new_frame = _road_frame(data, source) if road_changed else base_frame
    placed = []
    for ob in obstacles:
        ob = dict(ob)
        if "obstacle_radius" in values:
            ob["radius"] = values["obstacle_radius"]
        if base_frame is not None:
            s, e, d, n = road_coordinates(base_frame, np.array([ob["x"], ob["y"]], dtype=float))
            v = np.array([ob.get("vx", 0.0), ob.get("vy", 0.0)], dtype=float)
            v_along = values.get("obstacle_speed", float(d @ v))
            v_across = values.get("obstacle_lateral_speed", float(n @ v))
            p, d2, n2 = road_point(new_frame, s + values.get("obstacle_shift", 0.0),
                                   e + values.get("obstacle_offset", 0.0))
            if moves:
                ob["x"], ob["y"] = float(p[0]), float(p[1])
            if speeds:
                ob["vx"], ob["vy"] = (float(c) for c in v_along * d2 + v_across * n2)
        placed.append(ob)
    if "obstacle" in data or placed:
        data["obstacle"] = placed
    initial = data.get("initial", {})
    if isinstance(initial, dict) and isinstance(initial.get("state"), list) and len(initial["state"]) == 6:
        state = list(initial["state"])
        if "initial_speed" in values:
            state[2] = values["initial_speed"]
        if "initial_offset" in values:
            frame = new_frame or _road_frame(data, source)
            _, _, _, n = road_coordinates(frame, np.array(state[:2], dtype=float))
            state[0], state[1] = (float(c) for c in np.array(state[:2], dtype=float) + values["initial_offset"] * n)
        data["initial"] = {**initial, "state": state}
    scenario = parse_scenario(data, source)
    if spec.steps is not None:
        scenario = scenario.with_steps(min(spec.steps, scenario.max_steps))
    return scenario
