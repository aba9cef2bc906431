"""Figures: the paper's Fig. 2-8, the solve times, and one-call figures of a run.

Two layers:

* figures of runs, taking :class:`mpcbook.simulate.SimulationResult` objects (or ``result.json``
  dictionaries) directly, labelled from the runs themselves: :func:`paths`, :func:`inputs`,
  :func:`solve_times` and :func:`overview` (what ``SimulationResult.plot()`` and ``mpcbook plot``
  draw);
* the paper's figures from plain data (label -> result mappings, a reference, the road widths):
  :func:`fig_paths`, :func:`fig_inputs`, :func:`fig_tyre_usage`, :func:`fig_tangent_construction`,
  :func:`fig_solve_times`, :func:`animate_overtaking`.

Every function returns a ``Figure`` with labelled axes and units; nothing here runs a controller,
and importing this module selects no matplotlib backend (the command line picks a file backend
itself). Colours follow the order of the runs (matplotlib's colour cycle), never their labels.

A moving obstacle is drawn where it is: in a static figure at a few times (ghosts, fading into the
past, each labelled with its time, on its dotted track) with the cars' positions at the same times
marked on their paths; in the animation at each frame's time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from .constraints import Obstacle, tangent_halfspace
from .metrics import GRAVITY, tyre_usage
from .params import VehicleParams

__all__ = ["paths", "inputs", "solve_times", "overview", "save_figures", "named_runs", "road_edges", "draw_road",
           "draw_obstacles", "ghost_times", "fig_paths", "fig_inputs", "fig_tyre_usage", "fig_tangent_construction",
           "fig_solve_times", "animate_overtaking", "first_window_inside"]

#: Sample time drawn on the step-time axes, s (Table II).
_TS_LABEL = "sample time ts"


def _colors(n: int) -> list:
    """``n`` colours of matplotlib's cycle, in order (repeating when there are more runs than colours)."""
    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return [cycle[i % len(cycle)] for i in range(n)]


def _as_dict(result: Any) -> dict:
    return result.to_dict() if hasattr(result, "to_dict") else dict(result)


def named_runs(results: Any) -> list[tuple[str, dict]]:
    """``(label, result.json dictionary)`` pairs for the figure functions.

    Parameters
    ----------
    results : SimulationResult, dict, sequence of them, or mapping label -> result
        A mapping keeps its labels. Otherwise each run is labelled ``"<controller> (<solver>)"``,
        prefixed with ``"<scenario>: "`` when the runs come from different scenarios, with
        ``" #2"``, ``" #3"`` ... added when two labels would coincide.
    """
    if isinstance(results, Mapping) and "states" not in results:
        return [(str(label), _as_dict(res)) for label, res in results.items()]
    if hasattr(results, "to_dict") or isinstance(results, Mapping):
        results = [results]
    runs = [_as_dict(r) for r in results]
    scenarios = {r.get("scenario", "") for r in runs}
    labels = []
    for r in runs:
        label = f"{r['controller']} ({r['solver']})" if r.get("solver") else str(r["controller"])
        if len(scenarios) > 1:
            label = f"{r.get('scenario', '')}: {label}"
        labels.append(label)
    out = []
    for i, (label, r) in enumerate(zip(labels, runs, strict=True)):
        repeat = labels[:i].count(label)
        out.append((f"{label} #{repeat + 1}" if repeat else label, r))
    return out


def _road_of(run: dict) -> tuple[np.ndarray, float, float]:
    road = run.get("road", {})
    return (np.asarray(run["reference"], dtype=float).reshape(-1, 6),
            float(road.get("width_right", math.nan)), float(road.get("width_left", math.nan)))


def road_edges(reference: np.ndarray, width_right: float, width_left: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right road edges: the reference shifted along its normal by ``R_2`` and ``-R_1``, m."""
    n = np.column_stack([-np.sin(reference[:, 4]), np.cos(reference[:, 4])])
    xy = reference[:, :2]
    return xy + width_left * n, xy - width_right * n


def draw_road(ax, reference: np.ndarray, width_right: float, width_left: float,
              obstacles=(), margin: float = 0.0, times=(0.0,)) -> None:
    """Road band (eq. 5), centre reference, and obstacles (eq. 7) on ``ax`` (no band when a width is NaN).

    ``obstacles`` are :class:`Obstacle` objects or their ``result.json`` dictionaries; a moving
    one is drawn at each of ``times`` (s, :func:`draw_obstacles`).
    """
    if math.isfinite(width_right) and math.isfinite(width_left):
        left, right = road_edges(reference, width_right, width_left)
        poly = np.vstack([left, right[::-1]])
        ax.fill(poly[:, 0], poly[:, 1], color="0.92", zorder=0, label="road band (eq. 5)")
        ax.plot(left[:, 0], left[:, 1], color="0.4", lw=1.0)
        ax.plot(right[:, 0], right[:, 1], color="0.4", lw=1.0)
    ax.plot(reference[:, 0], reference[:, 1], "k--", lw=0.8, label="reference")
    draw_obstacles(ax, obstacles, margin, times)


def _obstacle(ob) -> Obstacle:
    return ob if isinstance(ob, Obstacle) else Obstacle.from_dict(ob)


def draw_obstacles(ax, obstacles, margin: float = 0.0, times=(0.0,)) -> None:
    """Obstacle discs (eq. 7) on ``ax``; a moving one at each of ``times`` (s).

    A static obstacle is one dark disc. A moving one is drawn at every time in ``times``, the
    latest darkest and earlier ones fading (ghosts), each labelled ``t = ... s``, on the dotted
    track of its centre from the first to the last time.
    """
    times = np.atleast_1d(np.asarray(times, dtype=float))
    for j, ob in enumerate(map(_obstacle, obstacles)):
        label = "obstacle" if j == 0 else None
        if not ob.moving:
            ax.add_patch(Circle((ob.x, ob.y), ob.radius, color="0.25", zorder=3, label=label))
            if margin > 0:
                ax.add_patch(Circle((ob.x, ob.y), ob.radius + margin, fill=False, ls=":", color="0.25", zorder=3))
            continue
        centres = ob.center_at(times)
        if len(times) > 1:
            track = ob.center_at(np.linspace(times.min(), times.max(), 50))
            ax.plot(track[:, 0], track[:, 1], ":", color="0.25", lw=1.0, zorder=3,
                    label="moving obstacle's centre" if j == 0 else None)
        for m, (t, c) in enumerate(zip(times, centres, strict=True)):
            alpha = 0.85 if len(times) == 1 else 0.2 + 0.65 * m / (len(times) - 1)
            ax.add_patch(Circle(tuple(c), ob.radius, color="0.25", alpha=alpha, zorder=3,
                                label=label if m == len(times) - 1 else None))
            if margin > 0:
                ax.add_patch(Circle(tuple(c), ob.radius + margin, fill=False, ls=":", color="0.25", zorder=3))
            if len(times) > 1:
                ax.annotate(f"t = {t:.1f} s", tuple(c), fontsize=6, ha="center", va="center", color="white",
                            zorder=4, clip_on=True)


def ghost_times(duration: float, count: int = 5) -> np.ndarray:
    """``count`` evenly spaced times in ``[0, duration]`` (s) at which to draw moving obstacles."""
    return np.linspace(0.0, max(float(duration), 0.0), count)


def _draw_paths(ax, runs: list, reference: np.ndarray, width_right: float, width_left: float, obstacles,
                adjustable: str) -> None:
    """The runs' paths over the road band and the obstacles, on equal axes in m.

    A moving obstacle is drawn at a few times (:func:`ghost_times`) and each car's position at
    the same times is marked on its path.
    """
    moving = any(_obstacle(o).moving for o in obstacles)
    times = ghost_times(max((len(S) - 1) * res["ts"] for _, res, S, _, _ in runs)) if moving and runs else (0.0,)
    draw_road(ax, reference, width_right, width_left, obstacles, times=times)
    for label, res, S, _, color in runs:
        ax.plot(S[:, 0], S[:, 1], color=color, lw=1.6, label=label)
        if moving:
            k = np.minimum(np.round(np.asarray(times) / res["ts"]).astype(int), len(S) - 1)
            ax.plot(S[k, 0], S[k, 1], "o", color=color, ms=4, mec="k", mew=0.5, zorder=5,
                    label=f"{label} at the obstacle's times")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_aspect("equal", adjustable=adjustable)
    ax.grid(alpha=0.3)


def _runs(results: Any):
    runs = named_runs(results)
    for (label, res), color in zip(runs, _colors(len(runs)), strict=True):
        yield label, res, np.asarray(res["states"]), np.asarray(res["inputs"]).reshape(-1, 2), color


def fig_paths(results: Mapping[str, dict], reference: np.ndarray, width_right: float, width_left: float,
              title: str, zoom: tuple[float, float] | None = None, zoom_radius: float = 8.0):
    """Paths of the controllers over the road band (the paper's Fig. 3 and Fig. 6).

    Parameters
    ----------
    results : mapping or sequence
        Label -> result (``result.json`` dictionary or SimulationResult), or runs labelled by
        :func:`named_runs`.
    reference : numpy.ndarray, shape (n, 6)
        Full reference of the scenario.
    width_right, width_left : float
        ``R_1``, ``R_2``, m.
    title : str
        Figure title.
    zoom : (float, float), optional
        Centre of a zoomed panel (the overtaking), m.
    zoom_radius : float
        Half-width of the zoomed panel, m.
    """
    runs = list(_runs(results))
    obstacles = runs[0][1].get("obstacles", []) if runs else []
    ncols = 2 if zoom is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.5 * ncols, 5.0), squeeze=False)
    for ax in axes[0]:
        _draw_paths(ax, runs, reference, width_right, width_left, obstacles, adjustable="datalim")
    axes[0][0].set_title(title)
    axes[0][0].legend(loc="best", fontsize=8)
    if zoom is not None:
        ax = axes[0][1]
        ax.set_aspect("equal", adjustable="box")  # fixed limits: the box adapts, not the data
        ax.set_xlim(zoom[0] - zoom_radius, zoom[0] + zoom_radius)
        ax.set_ylim(zoom[1] - zoom_radius, zoom[1] + zoom_radius)
        ax.set_title("zoom on the overtaking")
    fig.tight_layout()
    return fig


def _input_bounds(run: dict, which: str) -> tuple[float, float] | None:
    """Bounds of Table II from a run's ``settings`` (rad for the steering, m/s^2), or ``None``."""
    s = run.get("settings", {})
    if which == "steering" and "delta_max" in s:
        return (-float(s["delta_max"]), float(s["delta_max"]))
    if which == "acceleration" and "a_min" in s and "a_max" in s:
        return (float(s["a_min"]), float(s["a_max"]))
    return None


def _draw_input(ax, runs: list, which: str, bounds: tuple[float, float] | None) -> None:
    col = 0 if which == "steering" else 1
    scale = 180.0 / math.pi if which == "steering" else 1.0  # the steering axis is in degrees
    for label, res, _, U, color in runs:
        t = np.arange(len(U)) * res["ts"]
        ax.step(t, U[:, col] * scale, where="post", color=color, lw=1.3, label=label)
    if bounds is None and runs:
        bounds = _input_bounds(runs[0][1], which)
    if bounds is not None:
        unit = "deg" if which == "steering" else "m/s²"
        for j, b in enumerate(bounds):
            ax.axhline(b * scale, color="0.3", ls=":", lw=1.0,
                       label=f"bounds {bounds[0] * scale:.3g} / {bounds[1] * scale:.3g} {unit}" if j == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("steering angle δ (deg)" if which == "steering" else "acceleration a (m/s²)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def fig_inputs(results: Any, which: str, bounds: tuple[float, float] | None = None, title: str = ""):
    """Steering angle or acceleration over time with its bounds (Figs. 4, 5, 7, 8).

    Parameters
    ----------
    results : mapping or sequence
        As :func:`fig_paths`.
    which : {"steering", "acceleration"}
    bounds : (float, float), optional
        Lower and upper input bound in the input's SI unit (rad for the steering, m/s^2); the
        steering and its bounds are drawn in degrees. ``None`` takes Table II's bounds from the
        first run's ``settings``.
    title : str
        Figure title.
    """
    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    _draw_input(ax, list(_runs(results)), which, bounds)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def fig_tyre_usage(results: Any, params: VehicleParams | None = None, title: str = ""):
    """Front and rear slip angles (deg) and lateral acceleration (m/s^2) of runs over time, with the tyre's limits.

    The figures of :func:`mpcbook.metrics.tyre_usage` at each sample under the step's input, the same
    numbers ``summary.model_validity`` takes its maxima of; dotted lines at the linear range of the tyre
    (``VehicleParams.slip_linear``) and at the friction limit ``mu g`` (``VehicleParams.mu``).

    Parameters
    ----------
    results : mapping or sequence
        As :func:`fig_paths`.
    params : VehicleParams, optional
        The car the runs drove (Table I when ``None``).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes sharing the time axis; in each, one line per run (in the order of the runs) before
        the limit lines.
    """
    p = params or VehicleParams()
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.2), sharex=True)
    keys = ("slip_front_rad", "slip_rear_rad", "lateral_accel_mps2")
    for label, res, S, U, color in _runs(results):
        use = tyre_usage(S, U, p)
        t = np.arange(len(U)) * res["ts"]
        for ax, key in zip(axes, keys, strict=True):
            scale = 180.0 / math.pi if key.endswith("_rad") else 1.0
            ax.plot(t, use[key] * scale, color=color, lw=1.3, label=label)
    slip_deg, friction = math.degrees(p.slip_linear), p.mu * GRAVITY
    linear = (slip_deg, f"linear tyre range ±{slip_deg:.1f} deg")
    limits = (linear, linear, (friction, f"friction limit ±μg = ±{friction:.1f} m/s²"))
    ylabels = ("front slip angle α_f (deg)", "rear slip angle α_r (deg)", "lateral acceleration (m/s²)")
    for ax, (limit, text), ylabel in zip(axes, limits, ylabels, strict=True):
        ax.axhline(limit, color="0.3", ls=":", lw=1.0, label=text)
        ax.axhline(-limit, color="0.3", ls=":", lw=1.0)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


def fig_tangent_construction(reference_window: np.ndarray, obstacle: Obstacle, side: int, margin: float = 0.0,
                             reference: np.ndarray | None = None, width_right: float | None = None,
                             width_left: float | None = None, title: str = ""):
    """The paper's missing Fig. 2: reference points inside the disc, touch points and half-spaces (eq. 8).

    Parameters
    ----------
    reference_window : numpy.ndarray, shape (N + 1, 6)
        A horizon window of the reference in which some points fall inside the obstacle.
    obstacle : Obstacle
        The circle of eq. (7).
    side : {+1, -1}
        Free side (:func:`mpcbook.constraints.free_side`).
    margin : float
        Added to the radius, m.
    reference, width_right, width_left : optional
        The full reference and road widths, to draw the road band behind.
    """
    fig, ax = plt.subplots(figsize=(6.2, 5.4))
    if reference is not None:
        draw_road(ax, reference, width_right, width_left, [obstacle], margin)
    else:
        ax.add_patch(Circle((obstacle.x, obstacle.y), obstacle.radius, color="0.25", zorder=3, label="obstacle"))
    R = obstacle.radius + margin
    W = reference_window
    inside = np.hypot(W[:, 0] - obstacle.x, W[:, 1] - obstacle.y) < R
    ax.plot(W[:, 0], W[:, 1], "ko-", ms=4, lw=1.0, label="reference points in the horizon", zorder=4)
    ax.plot(obstacle.x, obstacle.y, "o", color="tab:blue", ms=6, zorder=5, label="obstacle centre")
    L = 2.5 * R + 2.0
    colors = plt.cm.viridis(np.linspace(0.1, 0.9, max(1, int(inside.sum()))))
    for j, i in enumerate(np.flatnonzero(inside)):
        hs = tangent_halfspace(obstacle, W[i, 0], W[i, 1], W[i, 4], side, margin)
        d = np.array([-hs.b, hs.a])  # along the tangent line
        T = np.array(hs.touch)
        seg = np.array([T - L * d, T + L * d])
        ax.plot(seg[:, 0], seg[:, 1], color=colors[j], lw=1.5, label=f"h{j + 1}: tangent of step i = {i}")
        ax.annotate("", xy=T + 0.9 * np.array([hs.a, hs.b]), xytext=T,
                    arrowprops=dict(arrowstyle="->", color=colors[j]))
        ax.plot(*T, "o", color="tab:red", ms=5, zorder=6)
        ax.plot([W[i, 0], T[0]], [W[i, 1], T[1]], ":", color=colors[j], lw=1.0)
    ax.plot([], [], "o", color="tab:red", ms=5, label="touch points (red dots)")
    ax.set_xlim(obstacle.x - L, obstacle.x + L)
    ax.set_ylim(obstacle.y - L, obstacle.y + L)
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title(title or "Fig. 2 (reconstructed): tangent half-spaces of eq. (8)")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def first_window_inside(reference: np.ndarray, obstacle: Obstacle, horizon: int, margin: float = 0.0) -> int:
    """The first sample ``k`` whose horizon window holds the most reference points inside the disc."""
    inside = np.hypot(reference[:, 0] - obstacle.x, reference[:, 1] - obstacle.y) < obstacle.radius + margin
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return int(np.argmin(np.hypot(reference[:, 0] - obstacle.x, reference[:, 1] - obstacle.y)))
    return max(0, int(idx[0]) - horizon // 2)


def _log_time_axis(axis, values_ms: Iterable[float], ts_ms: float | None) -> tuple[float, float]:
    """Ticks at 1, 2, 5 x 10^k labelled plainly, minor ticks unlabelled; returns limits (ms) including ``ts``."""
    values = np.asarray(list(values_ms), dtype=float)
    values = values[np.isfinite(values) & (values > 0)]
    lo = values.min() if values.size else 0.1
    hi = max(values.max() if values.size else 1.0, ts_ms or 0.0)
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))  # 1, 2, 5, 10, 20, 50 ms ...
    axis.set_major_formatter(FuncFormatter(lambda value, _pos: f"{value:g}"))
    axis.set_minor_locator(LogLocator(base=10.0, subs=(3.0, 4.0, 6.0, 7.0, 8.0, 9.0)))
    axis.set_minor_formatter(NullFormatter())
    return lo / 1.6, hi * 1.6


def fig_solve_times(times: Mapping[str, np.ndarray], title: str = "per-step solve time", ts: float = 0.05):
    """Distributions of per-step solve times (log scale), one box per controller, ms.

    Parameters
    ----------
    times : mapping
        Label -> per-step times, s.
    title : str
        Figure title.
    ts : float
        Sample time, s, drawn as the real-time budget.
    """
    labels = list(times)
    data = [1e3 * np.asarray(times[k], dtype=float) for k in labels]
    fig, ax = plt.subplots(figsize=(7.0, 0.9 + 0.55 * max(2, len(labels))))
    ax.boxplot(data, vert=False, whis=(0, 100))
    ax.set_yticks(range(1, len(labels) + 1), labels)
    ax.set_xscale("log")
    ax.set_xlim(*_log_time_axis(ax.xaxis, np.concatenate(data) if data else [], 1e3 * ts))
    ax.set_xlabel("wall time per controller step (ms, log scale)")
    ax.axvline(1e3 * ts, color="0.3", ls=":", lw=1.0)
    ax.text(1e3 * ts, 0.97, f"{_TS_LABEL} = {1e3 * ts:g} ms ", transform=ax.get_xaxis_transform(), ha="right",
            va="top", fontsize=8)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def _draw_step_times(ax, runs: list) -> None:
    ts = runs[0][1]["ts"] if runs else 0.05
    everything = []
    for label, res, _, _, color in runs:
        t = 1e3 * np.asarray(res["solve_time_s"], dtype=float)
        everything.extend(t)
        ax.plot(np.arange(len(t)) * res["ts"], t, ".", ms=3, color=color, label=label)
    ax.set_yscale("log")
    ax.set_ylim(*_log_time_axis(ax.yaxis, everything, 1e3 * ts))
    ax.axhline(1e3 * ts, color="0.3", ls=":", lw=1.0, label=f"{_TS_LABEL} = {1e3 * ts:g} ms")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("step time (ms, log scale)")
    ax.grid(alpha=0.3, which="major")
    ax.legend(fontsize=8)


def paths(results: Any, title: str | None = None, zoom: tuple[float, float] | None = None,
          zoom_radius: float = 8.0):
    """Paths of one or more runs over the road band of the first, with its obstacles.

    Parameters
    ----------
    results : SimulationResult, dict, or a sequence or mapping of them
        Labelled by :func:`named_runs` (controller and solver, from the runs).
    title : str, optional
        Default: the scenario's name.
    zoom : (float, float), optional
        Centre of a second, zoomed panel, m.
    zoom_radius : float
        Half-width of the zoomed panel, m.
    """
    runs = named_runs(results)
    if not runs:
        raise ValueError("paths: no runs to draw")
    reference, width_right, width_left = _road_of(runs[0][1])
    return fig_paths(dict(runs), reference, width_right, width_left,
                     title if title is not None else str(runs[0][1].get("scenario", "")), zoom, zoom_radius)


def inputs(results: Any, title: str | None = None):
    """Steering (deg) and acceleration (m/s^2) of one or more runs, with Table II's bounds from the runs."""
    runs = list(_runs(results))
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.6), sharex=True)
    _draw_input(axes[0], runs, "steering", None)
    _draw_input(axes[1], runs, "acceleration", None)
    axes[0].set_xlabel("")
    axes[0].set_title(title if title is not None else "inputs")
    fig.tight_layout()
    return fig


def solve_times(results: Any, title: str | None = None):
    """Time per controller step of one or more runs against the time of a sample (log scale, ms)."""
    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    _draw_step_times(ax, list(_runs(results)))
    ax.set_title(title if title is not None else "time per controller step")
    fig.tight_layout()
    return fig


def overview(results: Any, title: str | None = None):
    """One figure of one or more runs: paths over the road band, steering, acceleration, step times."""
    runs = list(_runs(results))
    if not runs:
        raise ValueError("overview: no runs to draw")
    first = runs[0][1]
    fig = plt.figure(figsize=(11.0, 8.5))
    grid = fig.add_gridspec(3, 2, height_ratios=(1.5, 1.0, 1.0))
    ax = fig.add_subplot(grid[0, :])
    _draw_paths(ax, runs, *_road_of(first), first.get("obstacles", []), adjustable="box")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title if title is not None else f"{first.get('scenario', '')}: path over the road band")
    _draw_input(fig.add_subplot(grid[1, 0]), runs, "steering", None)
    _draw_input(fig.add_subplot(grid[1, 1]), runs, "acceleration", None)
    _draw_step_times(fig.add_subplot(grid[2, :]), runs)
    fig.tight_layout()
    return fig


def save_figures(results: Any, directory, gif: bool = False, dpi: int = 120) -> list:
    """Write the figures of one or more runs to ``directory`` as PNG files (and the GIF); returns the paths.

    ``paths.png`` (the runs over the road band, with a zoomed panel on the first obstacle),
    ``inputs.png`` (steering in degrees and acceleration, with Table II's bounds),
    ``solve_times.png`` (time per step against the sample time), ``overview.png`` (all three in one)
    and, with ``gif``, ``animation.gif`` (the cars and their predicted horizons, frame by frame).
    """
    from pathlib import Path

    runs = dict(named_runs(results))
    if not runs:
        raise ValueError("save_figures: no runs to draw")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(runs.values()))
    obstacles = first.get("obstacles", [])
    zoom = (obstacles[0]["x"], obstacles[0]["y"]) if obstacles else None
    figures = {"paths.png": paths(runs, zoom=zoom), "inputs.png": inputs(runs), "solve_times.png": solve_times(runs),
               "overview.png": overview(runs)}
    written = []
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=dpi)
        plt.close(fig)
        written.append(out / name)
    if gif:
        reference, width_right, width_left = _road_of(first)
        animate_overtaking(runs, reference, width_right, width_left, out / "animation.gif")
        written.append(out / "animation.gif")
    return written


def animate_overtaking(results: Mapping[str, dict], reference: np.ndarray, width_right: float,
                       width_left: float, path, frames: range | None = None, center=None,
                       half_width: float = 12.0, fps: int = 10) -> None:
    """GIF of the overtaking: each controller's car and its predicted horizon, frame by frame."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    results = dict(named_runs(results))
    obstacles = [_obstacle(o) for o in next(iter(results.values())).get("obstacles", [])]
    n = min(len(r["inputs"]) for r in results.values())
    frames = frames if frames is not None else range(n)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    draw_road(ax, reference, width_right, width_left, [o for o in obstacles if not o.moving])
    movers = [(o, ax.add_patch(Circle((o.x, o.y), o.radius, color="0.25", zorder=3,
                                      label="moving obstacle" if j == 0 else None)))
              for j, o in enumerate(o for o in obstacles if o.moving)]
    artists = {}
    for label, c in zip(results, _colors(len(results)), strict=True):
        artists[label] = (ax.plot([], [], "-", color=c, lw=1.2, alpha=0.6)[0],
                          ax.plot([], [], "o--", color=c, ms=2.5, lw=0.8, label=f"{label} plan")[0],
                          ax.plot([], [], "s", color=c, ms=7, label=label)[0])
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper left")
    title = ax.set_title("")

    def update(k):
        for label, res in results.items():
            S = np.asarray(res["states"])
            trail, plan, car = artists[label]
            trail.set_data(S[: k + 1, 0], S[: k + 1, 1])
            car.set_data([S[k, 0]], [S[k, 1]])
            plans = res.get("plans") or []
            if k < len(plans) and plans[k]:
                P = np.asarray(plans[k])
                plan.set_data(P[:, 0], P[:, 1])
        t_k = k * next(iter(results.values()))["ts"]
        for ob, disc in movers:  # where the obstacle is at this frame
            disc.center = tuple(ob.center_at(t_k))
        lead = np.asarray(next(iter(results.values()))["states"])[k]
        cx, cy = (lead[0], lead[1]) if center is None else center
        ax.set_xlim(cx - half_width, cx + half_width)
        ax.set_ylim(cy - 0.7 * half_width, cy + 0.7 * half_width)
        title.set_text(f"t = {t_k:.2f} s")
        return []

    anim = FuncAnimation(fig, update, frames=list(frames), blit=False)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)

