"""Campaign spec files (TOML): the keys, their validation, and the fingerprint of a campaign.

A spec names a base scenario, the controllers, the number of draws and the seed, and the
quantities to vary (``[vary]``, each ``[low, high]`` drawn uniformly per run). Every key is
checked: a mistake raises :class:`SpecError`, one line ``"<file>: <key>: <problem>"`` (the
command line prints it and exits with code 2). ``docs/campaigns.md`` is the reference.

Besides each key's own type and range, every varied quantity is checked at both ends of
its range: the base scenario with that one quantity at ``low`` and at ``high`` must be a
valid scenario (a horizon the road is too short for, a radius of 0, ... name the key).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..reference import GENERATORS
from ..scenario import ScenarioError, parse_scenario
from .draws import apply_draw

__all__ = ["SpecError", "VaryKey", "VARY_KEYS", "CampaignSpec", "load_spec", "vary_key", "spec_hash"]

CONTROLLERS = ("lpvmpc", "nmpc")
_TOP_KEYS = {"name", "description", "scenario", "controllers", "runs", "seed", "steps", "road_tolerance",
             "vary", "solvers"}


class SpecError(ScenarioError):
    """An invalid campaign spec: ``str(err)`` is ``"<file>: <key>: <problem>"`` on one line."""


@dataclass(frozen=True)
class VaryKey:
    """A quantity a campaign may vary.

    Attributes
    ----------
    name : str
        Key in ``[vary]``.
    unit : str
        Unit of its values (for labels).
    meaning : str
        One line for the reference and the report.
    integer : bool
        Drawn as an integer, uniformly from ``low..high`` inclusive.
    minimum : float or None
        Smallest allowed value (with ``strict``: values must exceed it).
    strict : bool
        Whether ``minimum`` itself is excluded.
    needs : str
        ``"obstacles"`` (the scenario must have one), ``"generator"`` (its road must come from
        a generator) or ``""``.
    """

    name: str
    unit: str
    meaning: str
    integer: bool = False
    minimum: float | None = None
    strict: bool = False
    needs: str = ""


#: The fixed ``[vary]`` keys; ``road_<parameter>`` of the base road's generator comes on top (:func:`vary_key`).
VARY_KEYS: dict[str, VaryKey] = {k.name: k for k in (
    VaryKey("obstacle_offset", "m", "lateral offset of every obstacle from its position, along the road normal "
            "(left positive)", needs="obstacles"),
    VaryKey("obstacle_shift", "m", "shift of every obstacle along the road (forward positive)", needs="obstacles"),
    VaryKey("obstacle_radius", "m", "radius of every obstacle", minimum=0.0, strict=True, needs="obstacles"),
    VaryKey("obstacle_speed", "m/s", "speed of every obstacle along the road direction at its start "
            "(positive: the car's direction, negative: oncoming)", needs="obstacles"),
    VaryKey("obstacle_lateral_speed", "m/s", "speed of every obstacle across the road at its start (left positive)",
            needs="obstacles"),
    VaryKey("obstacle_count", "", "how many of the scenario's obstacles are present (a random subset)",
            integer=True, minimum=0, needs="obstacles"),
    VaryKey("initial_speed", "m/s", "initial speed vx of the car", minimum=0.0, strict=True),
    VaryKey("initial_offset", "m", "lateral offset of the car's start from the first road point (left positive)"),
    VaryKey("road_width_left", "m", "road width R_2 left of the reference (eq. 5)", minimum=0.0, strict=True),
    VaryKey("road_width_right", "m", "road width R_1 right of the reference (eq. 5)", minimum=0.0, strict=True),
    VaryKey("safety_margin", "m", "safety margin added to every obstacle radius by the controllers", minimum=0.0),
    VaryKey("horizon", "samples", "prediction horizon N", integer=True, minimum=1),
)}


def vary_key(name: str, generator: str | None) -> VaryKey | None:
    """The :class:`VaryKey` of ``name``: a fixed key, or ``road_<parameter>`` of ``generator``; else None."""
    if name in VARY_KEYS:
        return VARY_KEYS[name]
    if generator is None or not name.startswith("road_"):
        return None
    param = name[len("road_"):]
    sig = inspect.signature(GENERATORS[generator])
    if param not in sig.parameters or param == "ts":
        return None
    if param == "n_points":
        return VaryKey(name, "", f"number of points of the {generator!r} road", integer=True, minimum=2,
                       needs="generator")
    return VaryKey(name, "", f"parameter {param!r} of the {generator!r} road generator", minimum=0.0, strict=True,
                   needs="generator")


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec.

    Attributes
    ----------
    name, description : str
    source : str
        The spec file.
    scenario : str
        The base scenario as written (built-in name or path relative to the spec file).
    scenario_data : dict
        The base scenario's TOML document, made self-contained (a road read from a CSV file
        is written out as points), so a worker on another machine needs no file.
    scenario_source : str
        Where the base scenario came from (``builtin:<name>`` or its path).
    scenario_sha256 : str
        Hash of the base scenario file's text (part of the fingerprint).
    controllers : tuple of str
    runs : int
        Number of draws; every controller runs every draw.
    seed : int
    steps : int or None
        Closed-loop steps per run (default: the scenario's).
    road_tolerance : float
        Road violation (m) up to which a run still counts as a success (default 0).
    vary : dict
        ``key -> (low, high)``, sorted by key.
    solvers : dict
        ``controller -> solver`` handed to ``make_controller`` (default: its default).
    """

    name: str
    description: str
    source: str
    scenario: str
    scenario_data: dict
    scenario_source: str
    scenario_sha256: str
    controllers: tuple[str, ...]
    runs: int
    seed: int
    steps: int | None
    road_tolerance: float
    vary: dict[str, tuple[float, float]] = field(default_factory=dict)
    solvers: dict[str, str] = field(default_factory=dict)

    @property
    def generator(self) -> str | None:
        """The base road's generator, or None."""
        return self.scenario_data.get("road", {}).get("generator")

    def key(self, name: str) -> VaryKey:
        """The :class:`VaryKey` of a varied quantity of this spec."""
        key = vary_key(name, self.generator)
        assert key is not None  # validated
        return key

    def fingerprint(self) -> dict:
        """What fixes the draws and the runs: everything but ``runs`` (which may grow) and the description."""
        return {"name": self.name, "scenario": self.scenario, "scenario_sha256": self.scenario_sha256,
                "controllers": list(self.controllers), "seed": self.seed, "steps": self.steps,
                "road_tolerance": self.road_tolerance, "vary": {k: list(v) for k, v in self.vary.items()},
                "solvers": dict(self.solvers)}

    def to_dict(self) -> dict:
        """Plain-JSON form (the fingerprint, ``runs`` and the description)."""
        return {**self.fingerprint(), "runs": self.runs, "description": self.description}


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------

def _integer(src: str, key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(src, key, f"must be an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise SpecError(src, key, f"must be >= {minimum}, got {value!r}")
    return value


def _range(src: str, key: VaryKey, value: Any) -> tuple[float, float]:
    name = f"vary.{key.name}"
    if not isinstance(value, list) or len(value) != 2:
        raise SpecError(src, name, f"must be [low, high], got {value!r}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v in (float("inf"), float("-inf")):
            raise SpecError(src, name, f"must be two finite numbers [low, high], got {value!r}")
        if key.integer and not isinstance(v, int):
            raise SpecError(src, name, f"must be two integers [low, high], got {value!r}")
    low, high = value
    if low > high:
        raise SpecError(src, name, f"low must be <= high, got {value!r}")
    if key.minimum is not None and (low <= key.minimum if key.strict else low < key.minimum):
        bound = f"> {key.minimum:g}" if key.strict else f">= {key.minimum:g}"
        raise SpecError(src, name, f"values must be {bound}{' ' + key.unit if key.unit else ''}, got {value!r}")
    return (int(low), int(high)) if key.integer else (float(low), float(high))


def _base_scenario(src: str, spec_dir: Path, text: Any) -> tuple[dict, str, str, Path | None]:
    """The base scenario's TOML document, its source, the hash of its text and its folder."""
    if not isinstance(text, str) or not text:
        raise SpecError(src, "scenario", f"must be a built-in scenario name or a file, got {text!r}")
    builtin = resources.files("mpcbook.scenarios").joinpath(f"{text}.toml")
    if "/" not in text and not text.endswith(".toml") and builtin.is_file():
        body, source, base = builtin.read_text(), f"builtin:{text}", None
    else:
        path = Path(text) if Path(text).is_absolute() else spec_dir / text
        if not path.is_file():
            raise SpecError(src, "scenario", f"no such built-in scenario or file: {path}")
        try:
            body = path.read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise SpecError(src, "scenario", f"cannot read {path}: {err}") from None
        source, base = str(path), path.parent
    try:
        data = tomllib.loads(body)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(source, "toml", f"not valid TOML: {err}") from None
    return data, source, hashlib.sha256(body.encode()).hexdigest(), base


def _self_contained(data: dict, source: str, base: Path | None) -> dict:
    """``data`` with a CSV road replaced by its points (validates the scenario on the way)."""
    parse_scenario(data, source, base)
    if "file" not in data.get("road", {}):
        return data
    bare = {k: v for k, v in data.items() if k != "obstacle"}  # no blockage re-timing: the file's own points
    road = parse_scenario(bare, source, base)
    out = dict(data)
    out["road"] = {k: v for k, v in data["road"].items() if k != "file"}
    out["road"].update(x=road.road_x.tolist(), y=road.road_y.tolist())
    return out


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file.

    Raises
    ------
    SpecError
        One line naming the file, the key and the problem (a problem of the base scenario
        file is a :class:`~mpcbook.scenario.ScenarioError` naming that file).
    """
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SpecError(src, "file", "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError(src, "file", f"cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise SpecError(src, "toml", f"not valid TOML: {err}") from None
    for key in data:
        if key not in _TOP_KEYS:
            raise SpecError(src, key, f"unknown key (allowed: {', '.join(sorted(_TOP_KEYS))})")
    for key in ("name", "scenario", "controllers", "runs", "seed"):
        if key not in data:
            raise SpecError(src, key, "missing (required)")
    name = data["name"]
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\0"):
        raise SpecError(src, "name", f"must be a non-empty string without '/', got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SpecError(src, "description", "must be a string")
    controllers = data["controllers"]
    if not isinstance(controllers, list) or not controllers:
        raise SpecError(src, "controllers", f"must be a non-empty list of {', '.join(map(repr, CONTROLLERS))}")
    for c in controllers:
        if c not in CONTROLLERS:
            raise SpecError(src, "controllers", f"unknown controller {c!r} (known: {', '.join(CONTROLLERS)})")
    if len(set(controllers)) != len(controllers):
        raise SpecError(src, "controllers", f"lists a controller twice: {controllers!r}")
    runs = _integer(src, "runs", data["runs"], 1)
    seed = _integer(src, "seed", data["seed"], 0)
    steps = _integer(src, "steps", data["steps"], 1) if "steps" in data else None
    tol = data.get("road_tolerance", 0.0)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0.0 <= tol < float("inf"):
        raise SpecError(src, "road_tolerance", f"must be a finite number >= 0 (m), got {tol!r}")

    scen_data, scen_source, sha, base = _base_scenario(src, path.parent, data["scenario"])
    scen_data = _self_contained(scen_data, scen_source, base)
    base_scenario = parse_scenario(scen_data, scen_source)
    if steps is not None and steps > base_scenario.max_steps:
        raise SpecError(src, "steps", f"must be <= {base_scenario.max_steps} (the scenario's road), got {steps}")

    solvers = data.get("solvers", {})
    if not isinstance(solvers, dict):
        raise SpecError(src, "solvers", "must be a table: controller = \"solver\"")
    for c, solver in solvers.items():
        if c not in controllers:
            raise SpecError(src, f"solvers.{c}", f"not one of the spec's controllers ({', '.join(controllers)})")
        if not isinstance(solver, str):
            raise SpecError(src, f"solvers.{c}", f"must be a string, got {solver!r}")
        _check_solver(src, c, solver, base_scenario)

    vary_raw = data.get("vary", {})
    if not isinstance(vary_raw, dict):
        raise SpecError(src, "vary", "must be a table of key = [low, high]")
    generator = scen_data.get("road", {}).get("generator")
    vary: dict[str, tuple[float, float]] = {}
    n_obstacles = len(base_scenario.obstacles)
    for name_, value in sorted(vary_raw.items()):
        key = vary_key(name_, generator)
        if key is None:
            extra = (f", road_<parameter of {generator!r}>" if generator else "")
            raise SpecError(src, f"vary.{name_}", f"unknown key (allowed: {', '.join(VARY_KEYS)}{extra})")
        if key.needs == "obstacles" and not n_obstacles:
            raise SpecError(src, f"vary.{name_}", f"the scenario {scen_source} has no obstacle")
        vary[name_] = _range(src, key, value)
        if name_ == "obstacle_count" and vary[name_][1] > n_obstacles:
            raise SpecError(src, "vary.obstacle_count", f"high must be <= {n_obstacles}, the scenario's obstacles")

    spec = CampaignSpec(name=name, description=description, source=src, scenario=data["scenario"],
                        scenario_data=scen_data, scenario_source=scen_source, scenario_sha256=sha,
                        controllers=tuple(controllers), runs=runs, seed=seed, steps=steps,
                        road_tolerance=float(tol), vary=vary, solvers=dict(solvers))
    _check_ends(spec)
    return spec


def _check_solver(src: str, controller: str, solver: str, scenario) -> None:
    """``make_controller`` must accept the solver (built once on the base scenario)."""
    from ..controllers import make_controller

    try:
        make_controller(controller, scenario.control_problem(), solver=solver)
    except Exception as err:  # noqa: BLE001  (whatever make_controller rejects it with)
        raise SpecError(src, f"solvers.{controller}", f"rejected: {err}") from None


def _check_ends(spec: CampaignSpec) -> None:
    """Each varied quantity alone at ``low`` and at ``high`` must give a valid scenario."""
    for name, (low, high) in spec.vary.items():
        for value in (low, high):
            try:
                apply_draw(spec, {name: value}, subset=None)
            except ScenarioError as err:
                raise SpecError(spec.source, f"vary.{name}", f"at {value!r} the scenario is invalid: "
                                f"{err.field}: {err.problem}") from None


def spec_hash(spec: CampaignSpec) -> str:
    """Short hash of the fingerprint (names Dask task keys)."""
    return hashlib.sha256(json.dumps(spec.fingerprint(), sort_keys=True).encode()).hexdigest()[:12]
