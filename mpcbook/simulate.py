"""The closed loop: a controller on the accurate nonlinear plant, and its result.

``mpcbook.simulate`` is both this module and, called, the function :func:`simulate`::

    import mpcbook as mb
    res = mb.simulate(mb.load_scenario("paper-obstacle"), "lpvmpc")   # a SimulationResult
    res.plot(); res.save("results/mine"); mb.load_result("results/mine")

Per sample ``k`` (Algorithm 1, steps 3-7, for either controller):

1. the controller receives the measured plant state ``z_k`` and the input applied at
   ``k - 1`` (zero at ``k = 0``) and returns ``u_k``; the whole call is timed with
   ``time.perf_counter`` (``solve_time_s`` of ``result.json``, docs/file-formats.md);
2. the plant, eq. (3) integrated accurately under the held input
   (:func:`mpcbook.model.plant_step`), moves to ``z_{k+1}``.

Nothing is lost: a controller that raises is recorded as ``solver_error`` with a held,
rate-limited input; Ctrl-C stops the loop after the current step (a second Ctrl-C at
once) and the result keeps the completed steps with ``interrupted = True`` (the loop
installs its own SIGINT handler because a signal that arrives inside a native solver can
otherwise be swallowed there); a plant that leaves the model's domain (a state that is not
finite, speeds or yaw rates beyond their bounds, the car rolling backwards) ends the run early
with the reason in ``terminated``. Standing still is inside the domain: the low-speed model
(:func:`mpcbook.model.slip_angles`) and the plant's brakes (:func:`mpcbook.model.plant_dynamics`)
describe a car that stops.
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import sys
import threading
import time
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controllers.base import Controller, ControlProblem, ControlStep, fallback_input
from .metrics import PathMetrics, summarize
from .model import plant_step
from .params import MPCParams

__all__ = ["SimulationResult", "ResultError", "run_closed_loop", "simulate", "load_result", "VX_PLANT_MIN",
           "divergence"]

#: Below this speed (m/s) the run ends: the car would be rolling backwards, which the model does not
#: describe (its brakes hold a standing car, :func:`mpcbook.model.plant_dynamics`).
VX_PLANT_MIN = -0.1
#: Steps between two checkpoints of the partial ``result.json``, at least.
CHECKPOINT_EVERY = 50
#: A checkpoint waits this many times as long as the previous one took to write (its cost stays below 5%).
CHECKPOINT_COST_RATIO = 19.0
_clock = time.perf_counter  # the checkpoints' clock (a test replaces it)


@dataclass
class SimulationResult:
    """A closed-loop run: raw data, per-step records and the summary (docs/file-formats.md).

    Attributes
    ----------
    time : numpy.ndarray, shape (K + 1,)
        Sample times, s.
    states : numpy.ndarray, shape (K + 1, 6)
        Plant state at each sample, starting with z0.
    inputs : numpy.ndarray, shape (K, 2)
        Input applied on ``[t_k, t_k+1)``.
    reference : numpy.ndarray, shape (K + 1, 6)
        Reference row of each sample.
    solve_time_s : list of float
        Wall time of each whole controller step, s.
    status : list of str
        Per-step status (:data:`mpcbook.controllers.STATUSES`).
    plans : list of numpy.ndarray
        Predicted ``(X, Y)`` over the horizon at each step, shape (N + 1, 2) each.
    checkpoints : int
        How many times the closed loop wrote the (partial) ``result.json``, the last write included
        (not itself in the file).
    """

    scenario: str
    controller: str
    solver: str
    ts: float
    horizon: int
    obstacles: list[dict]
    width_right: float
    width_left: float
    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    reference: np.ndarray
    solve_time_s: list[float]
    status: list[str]
    plans: list[np.ndarray] = field(default_factory=list)
    infos: list[dict] = field(default_factory=list)
    interrupted: bool = False
    terminated: str | None = None
    summary: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    checkpoints: int = 0

    def to_dict(self) -> dict:
        """Plain-JSON dictionary in the layout of ``result.json`` (docs/file-formats.md)."""
        out = {
            "scenario": self.scenario, "controller": self.controller, "solver": self.solver,
            "ts": self.ts, "horizon": self.horizon, "obstacles": self.obstacles,
            "road": {"width_right": self.width_right, "width_left": self.width_left},
            "time": _finite_list(self.time), "states": _finite_list(self.states),
            "inputs": _finite_list(self.inputs), "reference": _finite_list(self.reference),
            "solve_time_s": _finite_list(self.solve_time_s), "status": list(self.status),
            "summary": _finite_json(self.summary), "interrupted": self.interrupted,
            "settings": _finite_json(self.settings),
            "plans": _finite_list(self.plans) if self.plans else [],
        }
        own = [i.get("solver_time_s") for i in self.infos]
        if any(t is not None for t in own):  # the solver's own share of each solve_time_s
            out["solver_own_time_s"] = [None if t is None or not math.isfinite(t) else float(t) for t in own]
        if self.terminated:
            out["terminated"] = self.terminated
        return _finite_json(out, arrays_done=True)

    def to_json(self, path: str | Path) -> Path:
        """Write ``result.json`` (creating folders); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.to_dict(), allow_nan=False))
        tmp.replace(path)
        return path

    def save(self, directory: str | Path) -> Path:
        """Write ``directory/result.json`` (the folder is created); returns the file's path."""
        return self.to_json(Path(directory) / RESULT_FILE)

    @property
    def label(self) -> str:
        """``"<controller> (<solver>)"``: how figures name this run."""
        return f"{self.controller} ({self.solver})" if self.solver else self.controller

    def plot(self, title: str | None = None):
        """One figure of the run: the path over the road band, the inputs with their bounds, step times.

        Returns
        -------
        matplotlib.figure.Figure
            Made with :func:`mpcbook.plots.overview`; nothing is shown or saved.
        """
        from .plots import overview

        return overview(self, title=title)

    @classmethod
    def from_dict(cls, data: dict, source: str = "result") -> SimulationResult:
        """The result a ``result.json`` dictionary describes (the inverse of :meth:`to_dict`).

        Raises
        ------
        ResultError
            A required key is missing or has the wrong shape; the message names ``source`` and the key.
        """
        if not isinstance(data, dict):
            raise ResultError(source, "(top level)", "must be a JSON object")
        for key in _REQUIRED_KEYS:
            if key not in data:
                raise ResultError(source, key, "missing (required)")

        def numbers(key: str, value, what: str, width: int | None = None) -> np.ndarray:
            """``value`` as floats (``null``, how the writer stores a non-finite number, read as NaN)."""
            try:
                a = np.asarray(_null_as_nan(value), dtype=float)
                return a if width is None else a.reshape(-1, width)
            except (TypeError, ValueError):
                raise ResultError(source, key, f"must be {what}") from None

        def number(key: str, value, integer: bool = False) -> float:
            a = numbers(key, value, "an integer" if integer else "a number")
            if a.ndim or not np.isfinite(a) or (integer and a != np.round(a)):
                raise ResultError(source, key, "must be an integer" if integer else "must be a finite number")
            return float(a)

        arrays = {key: numbers(key, data[key], f"a list of rows of {width} numbers", width)
                  for key, width in (("states", 6), ("inputs", 2), ("reference", 6))}
        steps = len(arrays["inputs"])
        if len(arrays["states"]) != steps + 1:
            raise ResultError(source, "states", f"has {len(arrays['states'])} rows, expected steps + 1 = {steps + 1}")
        for key in ("solve_time_s", "status"):
            if not isinstance(data[key], list):
                raise ResultError(source, key, f"must be a list, one entry per step ({steps})")
            if len(data[key]) != steps:
                raise ResultError(source, key, f"has {len(data[key])} entries, expected one per step ({steps})")
        ts = number("ts", data["ts"])
        road = data.get("road", {})
        if not isinstance(road, dict):
            raise ResultError(source, "road", "must be an object {width_right, width_left}")
        widths = [number(f"road.{key}", road[key]) if road.get(key) is not None else math.nan
                  for key in ("width_right", "width_left")]  # null: not known (a file from elsewhere)
        time_ = numbers("time", data["time"], "a list of numbers") if "time" in data else np.arange(steps + 1) * ts
        if time_.shape != (steps + 1,):
            raise ResultError(source, "time", f"has {time_.size} entries, expected steps + 1 = {steps + 1}")
        own = data.get("solver_own_time_s")
        return cls(scenario=str(data["scenario"]), controller=str(data["controller"]),
                   solver=str(data.get("solver", "")), ts=ts, horizon=int(number("horizon", data["horizon"], True)),
                   obstacles=list(data.get("obstacles", [])), width_right=widths[0], width_left=widths[1],
                   time=time_,
                   states=arrays["states"], inputs=arrays["inputs"], reference=arrays["reference"],
                   solve_time_s=[float(x) for x in numbers("solve_time_s", data["solve_time_s"], "a list of numbers")],
                   status=[str(s) for s in data["status"]],
                   plans=[numbers("plans", p, "a list of rows of [X, Y]", 2) for p in data.get("plans", [])],
                   infos=[{"solver_time_s": t} for t in own] if own else [],
                   interrupted=bool(data.get("interrupted", False)), terminated=data.get("terminated"),
                   summary=dict(data.get("summary", {})), settings=dict(data.get("settings", {})))


#: File name of a saved result inside its folder.
RESULT_FILE = "result.json"
_REQUIRED_KEYS = ("scenario", "controller", "ts", "horizon", "states", "inputs", "reference", "solve_time_s",
                  "status")


class ResultError(ValueError):
    """An unreadable ``result.json``: ``str(err)`` is ``"<file>: <field>: <problem>"`` on one line."""

    def __init__(self, source: str, field_name: str, problem: str) -> None:
        self.source, self.field, self.problem = source, field_name, problem
        super().__init__(f"{source}: {field_name}: {problem}")


def load_result(path: str | Path) -> SimulationResult:
    """Read a saved run: a ``result.json`` file or the folder holding one.

    Raises
    ------
    ResultError
        The file is missing, not JSON, or lacks a required key (one line naming file and key).
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULT_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultError(str(path), "file", "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ResultError(str(path), "file", f"cannot read: {err}") from None
    except json.JSONDecodeError as err:
        raise ResultError(str(path), "json", f"not valid JSON: {err}") from None
    return SimulationResult.from_dict(data, str(path))


def _null_as_nan(obj):
    """The reverse of :func:`_finite_json` for numbers: each ``None`` (JSON ``null``) in nested lists as NaN."""
    if obj is None:
        return math.nan
    if isinstance(obj, list):
        return [_null_as_nan(v) for v in obj]
    return obj


def _finite_json(obj, arrays_done: bool = False):
    """Replace non-finite floats by ``None`` so the JSON never carries NaN (never silently:
    ``simulate`` never produces them, and the summary would flag a run that did). With
    ``arrays_done`` the long lists (made by :func:`_finite_list`) are not walked again."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: v if arrays_done and k in _ARRAY_KEYS else _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    return obj


#: The keys of ``result.json`` that :func:`_finite_list` writes.
_ARRAY_KEYS = frozenset({"time", "states", "inputs", "reference", "solve_time_s", "plans"})


def _finite_list(values) -> list:
    """An array (or a list of arrays) as nested lists, non-finite entries as ``None``."""
    try:
        a = np.asarray(values, dtype=float)
    except ValueError:  # arrays of different shapes (a controller whose plans change length)
        return [_finite_list(v) for v in values]
    if np.all(np.isfinite(a)):
        return a.tolist()
    return _finite_json(a.tolist())


class _Checkpoints:
    """When to write the partial ``result.json``: every :data:`CHECKPOINT_EVERY` steps at most, and at a
    bounded cost (the time since the last write at least :data:`CHECKPOINT_COST_RATIO` times what
    that write took), so a long run spends at most a few per cent of its time writing checkpoints;
    the summary of each is brought up to date incrementally (:class:`mpcbook.metrics.PathMetrics`)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = path
        self.last_step = 0
        self.ready_at = 0.0  # perf_counter time before which no checkpoint is written
        self.writes = 0

    def due(self, steps: int) -> bool:
        return self.path is not None and steps - self.last_step >= CHECKPOINT_EVERY and _clock() >= self.ready_at

    def write(self, result: SimulationResult, steps: int) -> None:
        t0 = _clock()
        result.to_json(self.path)
        done = _clock()
        self.last_step, self.ready_at, self.writes = steps, done + CHECKPOINT_COST_RATIO * (done - t0), self.writes + 1


def divergence(z: np.ndarray, z_next: np.ndarray, mpc: MPCParams) -> str | None:
    """Why the plant's state ``z_next``, one sample after ``z``, is outside its physical range; ``None`` if it is not.

    The run ends there (``SimulationResult.terminated``, ``"step k: <reason>"``): a state that is not
    finite, a speed ``vx`` above ``mpc.vx_max`` or below :data:`VX_PLANT_MIN` (rolling backwards),
    or a yaw rate ``|omega|`` above ``mpc.omega_max``. The reason gives the last valid
    state's figure beside the diverged one (a state that explodes within one sample is the
    integration leaving the model, not the car).

    Parameters
    ----------
    z, z_next : numpy.ndarray, shape (6,)
        The state at the sample and one sample later (m, m, m/s, m/s, rad, rad/s).
    mpc : MPCParams
        Gives ``vx_max`` (m/s) and ``omega_max`` (rad/s), the bounds of Table II.
    """
    if not np.all(np.isfinite(z_next)):
        return f"plant diverged: the state is no longer finite (vx was {_num(z[2])} m/s)"
    if z_next[2] < VX_PLANT_MIN:
        return (f"plant speed vx fell from {_num(z[2])} to {_num(z_next[2])} m/s (< {VX_PLANT_MIN}) in one sample:"
                " the car would roll backwards, which the model does not describe; the run stops here")
    if z_next[2] > mpc.vx_max:
        return f"plant diverged: vx rose from {_num(z[2])} to {_num(z_next[2])} m/s (> vx_max = {_num(mpc.vx_max)})"
    if abs(z_next[5]) > mpc.omega_max:
        return (f"plant diverged: |omega| rose from {_num(abs(z[5]))} to {_num(abs(z_next[5]))} rad/s"
                f" (> omega_max = {_num(mpc.omega_max)})")
    return None


def _num(value: float) -> str:
    """A plain number for a message (3 significant digits)."""
    return f"{float(value):.3g}"


class _Progress:
    def __init__(self, total: int, label: str, enabled: bool) -> None:
        self.total, self.label, self.enabled = total, label, enabled
        self.last = -1.0
        self.t0 = time.perf_counter()

    def update(self, k: int, status: str) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.last < 0.5 and k + 1 < self.total:
            return
        self.last = now
        frac = (k + 1) / self.total
        bar = "#" * int(24 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<24}] {k + 1}/{self.total} {status:<18}"
                         f" {now - self.t0:5.1f} s")
        if k + 1 == self.total:
            sys.stderr.write("\n")
            self.last = -1.0  # the line is finished
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.last >= 0:  # a line left open by an early stop
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.last = -1.0


def run_closed_loop(problem: ControlProblem, controller: Controller, z0: np.ndarray, steps: int,
                    scenario: str = "", progress: bool = False, plant=plant_step,
                    checkpoint: str | Path | None = None) -> SimulationResult:
    """Run ``steps`` samples of the closed loop and summarise them.

    Parameters
    ----------
    problem : ControlProblem
        Reference, road, obstacles and settings (the controller was built from it).
    controller : Controller
        Any object with ``step(k, z, u_prev) -> ControlStep``.
    z0 : numpy.ndarray, shape (6,)
        Initial plant state.
    steps : int
        Number of samples to run.
    scenario : str
        Name written to the result.
    progress : bool
        Show a progress bar on stderr.
    plant : callable
        ``plant(z, u, ts, params) -> z_next``; the accurate plant by default.
    checkpoint : path, optional
        Write the partial ``result.json`` there as the run goes (every :data:`CHECKPOINT_EVERY`
        steps at most, at a bounded cost: :class:`_Checkpoints`) and at the end.

    Returns
    -------
    SimulationResult
        With ``interrupted = True`` if Ctrl-C stopped the loop.
    """
    m = problem.mpc
    z = np.asarray(z0, dtype=float).copy()
    u_prev = np.zeros(2)
    states, inputs, statuses, times, plans, infos = [z.copy()], [], [], [], [], []
    interrupted, terminated = False, None
    bar = _Progress(steps, f"{scenario or 'run'} {controller.name}", progress)
    saves = _Checkpoints(checkpoint)
    path = PathMetrics(m.ts, problem.obstacles, problem.reference[:, :2], problem.width_right, problem.width_left,
                       problem.vehicle)

    def build() -> SimulationResult:
        return _result(problem, controller, scenario, states, inputs, statuses, times, plans, infos,
                       interrupted, terminated, path)

    sigints: list[int] = []

    def on_sigint(signum, frame):
        if sigints:  # a second Ctrl-C: stop at once
            raise KeyboardInterrupt
        sigints.append(signum)

    previous_handler = None
    if threading.current_thread() is threading.main_thread():
        previous_handler = signal.signal(signal.SIGINT, on_sigint)
    try:
        for k in range(steps):
            if sigints:
                interrupted = True
                break
            t0 = time.perf_counter()
            try:
                out: ControlStep = controller.step(k, z.copy(), u_prev.copy())
                u = np.asarray(out.u, dtype=float).reshape(2)
                status = out.status
                if not np.all(np.isfinite(u)):
                    raise FloatingPointError("controller returned a non-finite input")
                plan, info = np.asarray(out.predicted_states)[:, :2], out.info
            except KeyboardInterrupt:
                raise
            except Exception as err:  # recorded, handled, never lost
                u = fallback_input(u_prev, m)  # keep steering, brake within the rate limit
                status = "solver_error"
                plan = np.tile(z[:2], (m.horizon + 1, 1))  # no plan: the position held
                info = {"exception": f"{type(err).__name__}: {err}"}
            elapsed = time.perf_counter() - t0
            z_next = np.asarray(plant(z, u, m.ts, problem.vehicle), dtype=float)
            inputs.append(u)
            statuses.append(status)
            times.append(elapsed)
            plans.append(plan.copy())
            infos.append(_plain_info(info))
            bar.update(k, status)
            reason = divergence(z, z_next, m)
            if reason is not None:
                terminated = f"step {k}: {reason}"
                break
            z = z_next
            u_prev = u
            states.append(z.copy())
            if saves.due(k + 1):
                saves.write(build(), k + 1)
        interrupted = interrupted or bool(sigints)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if previous_handler is not None:
            signal.signal(signal.SIGINT, previous_handler)
        bar.close()
    if terminated:
        # the failed step's input stays recorded; its end state is not a valid plant state
        inputs.pop()
        statuses.pop()
        times.pop()
        plans.pop()
        infos.pop()
    result = build()
    if checkpoint is not None:
        result.to_json(checkpoint)
        result.checkpoints = saves.writes + 1
    return result


def _settings(problem: ControlProblem) -> dict:
    """Every controller setting of the run (MPCParams fields), as plain JSON values."""
    out = {}
    for f in dataclasses.fields(problem.mpc):
        value = getattr(problem.mpc, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    out["position_bounds"] = [float(b) for b in problem.position_bounds]
    return out


def _plain_info(info: dict) -> dict:
    out = {}
    for key, val in (info or {}).items():
        if isinstance(val, (str, bool, int)) or val is None:
            out[key] = val
        elif isinstance(val, float | np.floating):
            out[key] = float(val)
        elif isinstance(val, np.integer):
            out[key] = int(val)
    return out


def _result(problem: ControlProblem, controller: Controller, scenario: str, states, inputs, statuses,
            times, plans, infos, interrupted: bool, terminated: str | None,
            path: PathMetrics | None = None) -> SimulationResult:
    m = problem.mpc
    n = min(len(inputs), len(states) - 1)  # an interrupt may fall between the two appends
    S = np.array(states[: n + 1])
    U = np.array(inputs[:n]).reshape(-1, 2)
    idx = np.minimum(np.arange(n + 1), len(problem.reference) - 1)
    ref = problem.reference[idx]
    summary = summarize(S, U, ref, statuses[:n], times[:n], m.ts, problem.obstacles,
                        problem.width_right, problem.width_left, road_xy=problem.reference[:, :2],
                        params=problem.vehicle,
                        limits={"delta_max": m.delta_max, "a_bounds": (m.a_min, m.a_max),
                                "rate": (m.ddelta_max, m.da_max)}, path=path)
    if terminated:
        # said first: the figures below cover only the steps before the plant left its range
        step = int(terminated.split(":", 1)[0].removeprefix("step "))
        summary = {"terminated": {"step": step, "reason": terminated.split(": ", 1)[1]}, **summary}
    return SimulationResult(
        scenario=scenario, controller=controller.name, solver=getattr(controller, "solver", ""),
        ts=m.ts, horizon=m.horizon, obstacles=[o.to_dict() for o in problem.obstacles],
        width_right=problem.width_right, width_left=problem.width_left,
        time=np.arange(n + 1) * m.ts, states=S, inputs=U, reference=ref,
        solve_time_s=list(times[:n]), status=list(statuses[:n]), plans=list(plans[:n]),
        infos=list(infos[:n]), interrupted=interrupted, terminated=terminated, summary=summary,
        settings=_settings(problem),
    )


def simulate(scenario: Any, controller: str, steps: int | None = None, *, solver: str | None = None,
             progress: bool = False, checkpoint: str | Path | None = None, **options: Any) -> SimulationResult:
    """Run one scenario with one controller on the accurate plant: ``mb.simulate(sc, "lpvmpc")``.

    Parameters
    ----------
    scenario : Scenario or str or path
        A loaded :class:`mpcbook.scenario.Scenario`, a built-in name (``"paper-obstacle"``) or a TOML file.
    controller : {"lpvmpc", "nmpc"}
        Built with :func:`mpcbook.controllers.make_controller`.
    steps : int, optional
        Closed-loop samples; the scenario's own number when ``None``.
    solver : str, optional
        The LPVMPC's backend (``"osqp"`` by default, ``"clarabel"``, ``"osqp-sparse"``, ``"daqp"``;
        :data:`mpcbook.controllers.base.LPVMPC_SOLVERS`) or the NMPC's (``"ipopt"`` by default, ``"rti"``;
        :data:`mpcbook.controllers.base.NMPC_SOLVERS`).
    progress : bool
        Show a progress bar on stderr.
    checkpoint : path, optional
        Where to keep the partial ``result.json`` during the run (:func:`run_closed_loop`).
    **options
        Changes to the scenario's :class:`mpcbook.params.MPCParams` fields, e.g. ``horizon=12``,
        ``discretization="zoh"``, ``obstacle_constraint="hard"``.

    Returns
    -------
    SimulationResult
        ``.plot()`` draws it, ``.save(DIR)`` writes ``DIR/result.json``.

    Raises
    ------
    ValueError
        An unknown option, controller or solver (the message names it).
    mpcbook.scenario.ScenarioError
        The scenario file is invalid, or ``steps`` does not fit its road.
    """
    from .controllers import make_controller
    from .params import MPCParams
    from .scenario import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if steps is not None:
        sc = sc.with_steps(steps)
    fields = {f.name for f in dataclasses.fields(MPCParams)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise ValueError(f"simulate: unknown option(s) {', '.join(unknown)}: the options are MPCParams fields "
                         f"({', '.join(sorted(fields))})")
    problem = sc.control_problem(sc.mpc.with_(**options) if options else None)
    ctrl = make_controller(controller, problem, solver=solver)
    return run_closed_loop(problem, ctrl, sc.initial_state, sc.steps, scenario=sc.name, progress=progress,
                           checkpoint=checkpoint)


class _CallableModule(types.ModuleType):
    """``mpcbook.simulate`` is this module, and calling it calls :func:`simulate` (``mb.simulate(sc, "nmpc")``)."""

    def __call__(self, *args: Any, **kwargs: Any) -> SimulationResult:
        return simulate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
