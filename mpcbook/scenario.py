"""Scenario files (TOML): loading and validation.

A scenario fixes the road, the obstacles, the initial state and optionally the
controller settings and the number of steps. Every field is checked; a mistake
raises :class:`ScenarioError`, whose message is one line naming the file, the field
and what is wrong (the command line prints it and exits with code 2).

Besides the road, obstacle, initial-state and simulation tables, a scenario accepts
(every key is listed in the file-format reference under ``docs/``):

* ``[road] file = "points.csv"``: reference points from a CSV file (two columns
  ``x, y`` in m, an optional header line), relative to the scenario file;
* ``[road] generator = "paper-sine"`` with any of the generator's parameters as
  keys of ``[road]`` (``amplitude``, ``wavelength``, ``v_bend``, ``v_straight``,
  ``n_points``);
* ``[[obstacle]] vx, vy``: a moving obstacle's constant world-frame velocity from ``t = 0``,
  m/s (default 0);
* ``[controller]``: every field of :class:`mpcbook.params.MPCParams` (weights ``Q``,
  ``R``, ``P``, bounds, rate limits, ``heading_bound``, slack weights, solver tolerance and
  the LPVMPC's options), validated by ``MPCParams`` itself; ``embedding`` also accepts
  ``"auto"``, the default of scenario files, and ``path_margin`` defaults to ``true`` here.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .constraints import Obstacle
from .controllers.base import ControlProblem
from .params import MPCParams, ParameterError, VehicleParams
from .reference import GENERATORS, kinematic_reference

__all__ = ["Scenario", "ScenarioError", "load_scenario", "builtin_scenarios", "road_band_box"]

_TOP_KEYS = {"name", "description", "road", "obstacle", "initial", "controller", "simulation"}
_ROAD_KEYS = {"x", "y", "generator", "file", "width_right", "width_left"}
_OBSTACLE_KEYS = {"x", "y", "radius"}  # required
_OBSTACLE_OPTIONAL = {"vx", "vy"}  # m/s, world frame, constant from t = 0 (default 0: static)
#: ``[controller]`` keys: every field of :class:`mpcbook.params.MPCParams` (validated there).
_CONTROLLER_KEYS = {f.name for f in dataclasses.fields(MPCParams)}
#: ``embedding = "auto"`` (the scenario files' default) is resolved here (:func:`_resolve_auto_embedding`).
_AUTO = "auto"


class ScenarioError(ValueError):
    """An invalid scenario: ``str(err)`` is ``"<file>: <field>: <problem>"`` on one line."""

    def __init__(self, source: str, field_name: str, problem: str) -> None:
        self.source, self.field, self.problem = source, field_name, problem
        super().__init__(f"{source}: {field_name}: {problem}")


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    name, description : str
        Used in output paths and reports.
    source : str
        The file it came from (or ``builtin:<name>``).
    road_x, road_y : numpy.ndarray
        Reference points, m.
    width_right, width_left : float
        ``R_1``, ``R_2`` of eq. (5), m.
    obstacles : tuple of Obstacle
        Circles of eq. (7).
    initial_state : numpy.ndarray, shape (6,)
        ``z0`` (m, m, m/s, m/s, rad, rad/s).
    mpc : MPCParams
        Controller settings (Table II / Sec. IV unless overridden).
    steps : int
        Closed-loop steps to simulate.
    vehicle : VehicleParams
        Table I.
    note : str or None
        What mpcbook changed and why (a blocked road re-timed to brake before it; the LPVMPC's
        embedding chosen for the speeds), all of it.
    lpvmpc_note : str or None
        The part of ``note`` that concerns the LPVMPC alone (its embedding); ``mpcbook simulate``
        prints it for LPVMPC runs only.
    standing_steps : int
        Samples the reference stands at its last point after it ends (a planned stop before a
        blocked road, :mod:`mpcbook.blockage`); its last row then has zero speed and yaw rate.
    """

    name: str
    description: str
    source: str
    road_x: np.ndarray
    road_y: np.ndarray
    width_right: float
    width_left: float
    obstacles: tuple[Obstacle, ...]
    initial_state: np.ndarray
    mpc: MPCParams
    steps: int
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    note: str | None = None
    lpvmpc_note: str | None = None
    standing_steps: int = 0

    @property
    def reference(self) -> np.ndarray:
        """Kinematic reference of eq. (9)-(10), shape (n, 6) (standing at its end after a planned stop)."""
        return self._reference(self.mpc.ts)

    def _reference(self, ts: float) -> np.ndarray:
        ref = kinematic_reference(self.road_x, self.road_y, ts)
        if self.standing_steps:
            ref[-1, [2, 3, 5]] = 0.0  # the stopping point: the car stands there (the rows past the end repeat it)
        return ref

    @property
    def max_steps(self) -> int:
        """Largest number of steps the road allows (the last sample needs a reference row; after a planned
        stop, the standing samples count too)."""
        return len(self.road_x) - 1 + self.standing_steps

    @property
    def position_bounds(self) -> tuple[float, float, float, float]:
        """The (X, Y) box used by the controllers (``[controller] position_bounds``, or the road band's box), m."""
        if self.mpc.position_bounds is not None:
            return tuple(self.mpc.position_bounds)
        return road_band_box(self.road_x, self.road_y, self.width_right, self.width_left)

    def control_problem(self, mpc: MPCParams | None = None) -> ControlProblem:
        """The :class:`ControlProblem` for the controllers (optionally other settings)."""
        mpc = mpc or self.mpc
        ref = self._reference(mpc.ts)
        bounds = mpc.position_bounds
        if bounds is None:
            bounds = road_band_box(self.road_x, self.road_y, self.width_right, self.width_left)
        return ControlProblem(reference=ref, width_right=self.width_right,
                              width_left=self.width_left, obstacles=self.obstacles, mpc=mpc,
                              vehicle=self.vehicle, position_bounds=tuple(float(b) for b in bounds))

    def with_steps(self, steps: int) -> Scenario:
        """A copy that runs ``steps`` closed-loop steps (validated against the road)."""
        if not isinstance(steps, int) or steps < 1 or steps > self.max_steps:
            raise ScenarioError(self.source, "--steps",
                                f"must be an integer in [1, {self.max_steps}], got {steps!r}")
        return dataclasses.replace(self, steps=steps)


def road_band_box(x: np.ndarray, y: np.ndarray, width_right: float,
                  width_left: float) -> tuple[float, float, float, float]:
    """Bounding box of the road band: reference points widened by the road widths, m."""
    w = max(width_right, width_left)
    return (float(np.min(x) - w), float(np.max(x) + w), float(np.min(y) - w), float(np.max(y) + w))


# ---------------------------------------------------------------------------
# Field checks: each raises ScenarioError naming the field
# ---------------------------------------------------------------------------

def _number(src: str, name: str, value: Any, *, positive: bool = False,
            nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(src, name, f"must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(src, name, f"must be finite, got {value!r}")
    if positive and v <= 0:
        raise ScenarioError(src, name, f"must be > 0, got {value!r}")
    if nonnegative and v < 0:
        raise ScenarioError(src, name, f"must be >= 0, got {value!r}")
    return v


def _integer(src: str, name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(src, name, f"must be an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise ScenarioError(src, name, f"must be >= {minimum}, got {value!r}")
    return value


def _vector(src: str, name: str, value: Any, length: int | None = None) -> np.ndarray:
    if not isinstance(value, list):
        raise ScenarioError(src, name, f"must be a list of numbers, got {type(value).__name__}")
    if length is not None and len(value) != length:
        raise ScenarioError(src, name, f"must have {length} entries, got {len(value)}")
    return np.array([_number(src, f"{name}[{i}]", v) for i, v in enumerate(value)])


def _table(src: str, name: str, value: Any, allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(src, name, f"must be a table, got {type(value).__name__}")
    for key in value:
        if key not in allowed:
            raise ScenarioError(src, f"{name}.{key}" if name else key,
                                f"unknown key (allowed: {', '.join(sorted(allowed))})")
    return value


def _road(src: str, road: dict, base_dir: Path | None, ts: float) -> tuple[np.ndarray, np.ndarray]:
    generator = road.get("generator")
    sources = [k for k in ("x", "generator", "file") if k in road]
    if "y" in road and "x" not in road:
        raise ScenarioError(src, "road.x", "missing (road.y is given)")
    if len(sources) != 1:
        raise ScenarioError(src, "road", "give exactly one of x/y, generator or file")
    if generator is not None:
        if not isinstance(generator, str) or generator not in GENERATORS:
            raise ScenarioError(src, "road.generator",
                                f"unknown generator {generator!r} (known: {', '.join(GENERATORS)})")
        fn = GENERATORS[generator]
        sig = inspect.signature(fn)
        kwargs = {}
        for key, val in road.items():
            if key in ("generator", "width_right", "width_left"):
                continue
            if key not in sig.parameters or key == "ts":
                raise ScenarioError(src, f"road.{key}", f"not a parameter of generator {generator!r}")
            if key == "n_points":
                kwargs[key] = _integer(src, f"road.{key}", val, minimum=2)
            else:
                kwargs[key] = _number(src, f"road.{key}", val, positive=True)
        return fn(ts=ts, **kwargs)
    for key in road:
        if key not in _ROAD_KEYS or key == "generator":
            raise ScenarioError(src, f"road.{key}", f"unknown key (allowed: {', '.join(sorted(_ROAD_KEYS))})")
    if "file" in road:
        if not isinstance(road["file"], str):
            raise ScenarioError(src, "road.file", "must be a path string")
        path = Path(road["file"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        try:
            text = path.read_text()
        except OSError as err:
            raise ScenarioError(src, "road.file", f"cannot read {path}: {err.strerror}") from None
        rows = []
        for lineno, line in enumerate(text.splitlines(), 1):
            cells = [c.strip() for c in line.replace(";", ",").split(",") if c.strip()]
            if not cells or line.lstrip().startswith("#"):
                continue
            try:
                rows.append([float(c) for c in cells])
            except ValueError:
                if not rows and lineno == 1:
                    continue  # header line
                raise ScenarioError(src, "road.file", f"{path}:{lineno}: not two numbers") from None
            if len(rows[-1]) != 2:
                raise ScenarioError(src, "road.file", f"{path}:{lineno}: expected 2 columns x, y")
        if not rows:
            raise ScenarioError(src, "road.file", f"{path} holds no points")
        pts = np.array(rows)
        if not np.all(np.isfinite(pts)):
            raise ScenarioError(src, "road.file", f"{path} holds a non-finite value")
        return pts[:, 0], pts[:, 1]
    if "y" not in road:
        raise ScenarioError(src, "road.y", "missing (road.x is given)")
    x = _vector(src, "road.x", road["x"])
    y = _vector(src, "road.y", road["y"])
    if len(x) != len(y):
        raise ScenarioError(src, "road.y", f"has {len(y)} points but road.x has {len(x)}")
    return x, y


def parse_scenario(data: dict, source: str, base_dir: Path | None = None) -> Scenario:
    """Validate a parsed TOML document and build a :class:`Scenario`."""
    src = source
    _table(src, "", data, _TOP_KEYS)
    if "name" not in data:
        raise ScenarioError(src, "name", "missing (required)")
    name = data["name"]
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\0"):
        raise ScenarioError(src, "name", f"must be a non-empty string without '/', got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(src, "description", "must be a string")

    # [controller] first: ts and horizon shape the road checks. Every value is validated by
    # MPCParams itself (one place for the command line, the loader and the constructors).
    ctrl = _table(src, "controller", data.get("controller", {}), _CONTROLLER_KEYS)
    changes = {key: (tuple(val) if isinstance(val, list) else val) for key, val in ctrl.items()}
    auto_embedding = changes.get("embedding", _AUTO) == _AUTO
    if auto_embedding:
        changes.pop("embedding", None)
    try:
        mpc = MPCParams().with_(**changes)
    except ParameterError as err:
        raise ScenarioError(src, f"controller.{err.field}", err.problem) from None

    if "road" not in data:
        raise ScenarioError(src, "road", "missing (required table)")
    road = data["road"]
    if not isinstance(road, dict):
        raise ScenarioError(src, "road", f"must be a table, got {type(road).__name__}")
    for key in ("width_right", "width_left"):
        if key not in road:
            raise ScenarioError(src, f"road.{key}", "missing (required)")
    width_right = _number(src, "road.width_right", road["width_right"], positive=True)
    width_left = _number(src, "road.width_left", road["width_left"], positive=True)
    x, y = _road(src, road, base_dir, mpc.ts)
    need = mpc.horizon + 2
    if len(x) < need:
        raise ScenarioError(src, "road.x", f"needs at least horizon + 2 = {need} points, got {len(x)}")
    if np.any(np.hypot(np.diff(x), np.diff(y)) == 0.0):
        i = int(np.flatnonzero(np.hypot(np.diff(x), np.diff(y)) == 0.0)[0])
        raise ScenarioError(src, "road.x", f"points {i} and {i + 1} coincide (the heading is undefined)")

    obstacles_raw = data.get("obstacle", [])
    if not isinstance(obstacles_raw, list):
        raise ScenarioError(src, "obstacle", "must be an array of tables ([[obstacle]])")
    obstacles = []
    for j, ob in enumerate(obstacles_raw):
        fname = f"obstacle[{j}]"
        _table(src, fname, ob, _OBSTACLE_KEYS | _OBSTACLE_OPTIONAL)
        for key in sorted(_OBSTACLE_KEYS):
            if key not in ob:
                raise ScenarioError(src, f"{fname}.{key}", "missing (required)")
        obstacles.append(Obstacle(x=_number(src, f"{fname}.x", ob["x"]),
                                  y=_number(src, f"{fname}.y", ob["y"]),
                                  radius=_number(src, f"{fname}.radius", ob["radius"], positive=True),
                                  vx=_number(src, f"{fname}.vx", ob.get("vx", 0.0)),
                                  vy=_number(src, f"{fname}.vy", ob.get("vy", 0.0))))

    if "initial" not in data:
        raise ScenarioError(src, "initial", "missing (required table)")
    initial = _table(src, "initial", data["initial"], {"state"})
    if "state" not in initial:
        raise ScenarioError(src, "initial.state", "missing (required)")
    z0 = _vector(src, "initial.state", initial["state"], 6)
    if z0[2] <= 0:
        raise ScenarioError(src, "initial.state[2]", f"vx must be > 0, got {float(z0[2]):g}")

    sim = _table(src, "simulation", data.get("simulation", {}), {"steps"})
    max_steps = len(x) - 1
    default_steps = max(1, len(x) - mpc.horizon - 1)
    steps = default_steps
    if "steps" in sim:
        steps = _integer(src, "simulation.steps", sim["steps"], minimum=1)
        if steps > max_steps:
            raise ScenarioError(src, "simulation.steps",
                                f"must be <= {max_steps} (the road has {len(x)} points), got {steps}")
    note = None
    standing = 0
    if mpc.brake_for_blockage and obstacles:
        from .blockage import plan_stop

        stop = "vx_min" not in ctrl  # a stop, unless the file sets the lowest speed itself
        planned = mpc.with_(vx_min=0.0) if stop else mpc
        nx, ny, block = plan_stop(x, y, kinematic_reference(x, y, mpc.ts), obstacles, width_right, width_left,
                                  planned)
        if block is not None and len(nx) != len(x):
            j = obstacles.index(block.obstacle)
            where = (f"where the car meets it, {block.arc_length:.1f} m along the road; it moves, and its centre "
                     f"comes closest at {block.closest_arc_length:.1f} m" if block.obstacle.moving
                     else f"at {block.arc_length:.1f} m along it")
            gap = block.obstacle.radius + mpc.safety_margin + 1.5
            if stop:
                mpc, standing = planned, len(x) - len(nx)
                plan = (f"the reference brakes to a stop {gap:.1f} m before its centre and stands there to the end "
                        f"of the run (vx_min = 0 for this run; the low-speed model describes a standing car)")
            else:
                steps = min(steps, max(1, len(nx) - mpc.horizon - 1))
                plan = (f"the reference brakes to vx_min = {mpc.vx_min:g} m/s and ends {gap:.1f} m before its "
                        f"centre")
            x, y = nx, ny
            note = (f"obstacle[{j}] blocks the whole road (free gaps {block.gaps[0]:.2f} m left, "
                    f"{block.gaps[1]:.2f} m right) {where}: {plan}; the run has {steps} steps "
                    "(brake_for_blockage = false keeps the paper's behaviour)")
    if "path_margin" not in ctrl:
        # scenario files default to the LPVMPC's in-sample path margin (the NMPC's sampling margin is
        # on by default too): without it the LPVMPC rides the tangent rows at the samples and the
        # continuous path keeps only millimetres (2-4 mm on tests/scenarios; -4 mm with N = 5)
        mpc = mpc.with_(path_margin=True)
    embedding_note = None
    if auto_embedding:
        mpc, embedding_note = _resolve_auto_embedding(mpc, z0, kinematic_reference(x, y, mpc.ts))
        if embedding_note:
            note = f"{note}; also {embedding_note}" if note else embedding_note
    return Scenario(name=name, description=description, source=src, road_x=x, road_y=y,
                    width_right=width_right, width_left=width_left, obstacles=tuple(obstacles),
                    initial_state=z0, mpc=mpc, steps=steps, note=note, lpvmpc_note=embedding_note,
                    standing_steps=standing)


def _resolve_auto_embedding(mpc: MPCParams, z0: np.ndarray, reference: np.ndarray) -> tuple[MPCParams, str | None]:
    """``embedding = "auto"`` (the scenario files' default): the paper's eq. (12) unless it is unstable.

    Chapter 7 linearises the paper's LPVMPC (Algorithm 1) about a straight reference: with the
    paper's settings it is stable only up to about 26 m/s. Above that the car leaves the road
    (measured: 13 m at 30 m/s). When the scenario's top speed lies beyond the limit for its own
    settings, ``auto`` takes the secant embedding with the path margin (chapter 8), which keeps
    the heading-to-position coupling, and says so in the scenario's note. Everywhere else,
    the paper built-ins included, ``auto`` is the paper's embedding.
    """
    from .analysis.closed_loop import mpc_closed_loop_matrix

    paper = mpc.with_(embedding="paper")
    v_top = float(max(z0[2], np.max(reference[:, 2])))
    try:
        with np.errstate(all="ignore"):
            rho = float(np.max(np.abs(np.linalg.eigvals(mpc_closed_loop_matrix(v_top, paper)))))
    except (ValueError, np.linalg.LinAlgError):  # an analysis that cannot be made changes nothing
        return paper, None
    if not np.isfinite(rho) or rho <= 1.0:  # (settings so extreme the Riccati recursion overflows)
        return paper, None
    note = (f"speeds reach {v_top:.1f} m/s, where the paper's LPVMPC (eq. 12 embedding) is linearly unstable "
            f"(spectral radius {rho:.3f}, chapter 7): the LPVMPC uses embedding = \"secant\" with path_margin "
            "(chapter 8); set embedding = \"paper\" to run the paper's anyway")
    return mpc.with_(embedding="secant", path_margin=True), note


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names and their one-line descriptions."""
    out = {}
    for entry in sorted(resources.files("mpcbook.scenarios").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name[:-5]] = data.get("description", "")
    return out


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name (``paper-rt``, ``paper-obstacle``) or a TOML file.

    Raises
    ------
    ScenarioError
        One line naming the file, the field and the problem.
    """
    text_name = str(name_or_path)
    builtin = resources.files("mpcbook.scenarios").joinpath(f"{text_name}.toml")
    if "/" not in text_name and not text_name.endswith(".toml") and builtin.is_file():
        source, text, base = f"builtin:{text_name}", builtin.read_text(), None
    else:
        path = Path(text_name)
        source = str(path)
        if not path.exists():
            known = ", ".join(builtin_scenarios())
            raise ScenarioError(source, "file", f"no such file or built-in scenario (built-ins: {known})")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise ScenarioError(source, "file", f"cannot read: {err}") from None
        base = path.parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(source, "toml", f"not valid TOML: {err}") from None
    return parse_scenario(data, source, base)
