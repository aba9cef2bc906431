"""Figures: the paper's Fig. 2-8 and the solve-time distributions, as matplotlib figures.

Every function takes plain data (``result.json`` dictionaries or a
:class:`mpcbook.controllers.base.ControlProblem`) and returns a ``Figure`` with
labelled axes and units; nothing here runs a controller.

A moving obstacle is drawn where it is: in a static figure at a few times (ghosts, fading
into the past, each labelled with its time, on its dotted track) with the cars' positions
at the same times marked on their paths; in the animation at each frame's time.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import matplotlib

if "ipykernel" not in sys.modules:  # files for the command line; a notebook keeps its inline figures
    matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from .constraints import Obstacle, tangent_halfspace  # noqa: E402

__all__ = ["COLORS", "road_edges", "draw_road", "draw_obstacles", "ghost_times", "fig_paths", "fig_inputs",
           "fig_tangent_construction", "fig_solve_times", "animate_overtaking", "first_window_inside"]

#: The paper's colours: NMPC blue, LPVMPC red.
COLORS = {"nmpc": "tab:blue", "lpvmpc": "tab:red"}


def _color(name: str) -> str:
    return COLORS.get(name.split("/")[0].split(" ")[0], None) or "tab:green"


def road_edges(reference: np.ndarray, width_right: float, width_left: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right road edges: the reference shifted along its normal by ``R_2`` and ``-R_1``, m."""
    n = np.column_stack([-np.sin(reference[:, 4]), np.cos(reference[:, 4])])
    xy = reference[:, :2]
    return xy + width_left * n, xy - width_right * n


def draw_road(ax, reference: np.ndarray, width_right: float, width_left: float,
              obstacles=(), margin: float = 0.0, times=(0.0,)) -> None:
    """Road band (eq. 5), centre reference, and obstacles (eq. 7) on ``ax``.

    ``obstacles`` are :class:`Obstacle` objects or their ``result.json`` dictionaries; a moving
    one is drawn at each of ``times`` (s, :func:`draw_obstacles`).
    """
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


def _runs(results: Mapping[str, dict]):
    for label, res in results.items():
        yield label, res, np.asarray(res["states"]), np.asarray(res["inputs"]).reshape(-1, 2)


def fig_paths(results: Mapping[str, dict], reference: np.ndarray, width_right: float, width_left: float,
              title: str, zoom: tuple[float, float] | None = None, zoom_radius: float = 8.0):
    """Paths of the controllers over the road band (the paper's Fig. 3 and Fig. 6).

    Parameters
    ----------
    results : mapping
        Label -> ``result.json`` dictionary.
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
    obstacles = next(iter(results.values())).get("obstacles", []) if results else []
    moving = any(_obstacle(o).moving for o in obstacles)
    times = (0.0,)
    if moving:  # ghosts of the moving obstacles, and the cars at the same times
        times = ghost_times(max((len(r["states"]) - 1) * r["ts"] for r in results.values()))
    ncols = 2 if zoom is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.5 * ncols, 5.0), squeeze=False)
    for ax in axes[0]:
        draw_road(ax, reference, width_right, width_left, obstacles, times=times)
        for label, res, S, _ in _runs(results):
            ax.plot(S[:, 0], S[:, 1], color=_color(label), lw=1.6, label=label)
            if moving:
                k = np.minimum(np.round(np.asarray(times) / res["ts"]).astype(int), len(S) - 1)
                ax.plot(S[k, 0], S[k, 1], "o", color=_color(label), ms=4, mec="k", mew=0.5, zorder=5,
                        label=f"{label} at the obstacle's times")
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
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


def fig_inputs(results: Mapping[str, dict], which: str, bounds: tuple[float, float], title: str):
    """Steering angle or acceleration over time with its bounds (Figs. 4, 5, 7, 8).

    Parameters
    ----------
    which : {"steering", "acceleration"}
    bounds : (float, float)
        Lower and upper input bound (rad for steering, m/s^2 for acceleration); steering is
        drawn in degrees.
    """
    col = 0 if which == "steering" else 1
    scale = 180.0 / math.pi if which == "steering" else 1.0
    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    for label, res, _, U in _runs(results):
        t = np.arange(len(U)) * res["ts"]
        ax.step(t, U[:, col] * scale, where="post", color=_color(label), lw=1.3, label=label)
    for b in bounds:
        ax.axhline(b * scale, color="0.3", ls=":", lw=1.0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("steering angle δ (deg)" if which == "steering" else "acceleration a (m/s²)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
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


def fig_solve_times(times: Mapping[str, np.ndarray], title: str = "per-step solve time"):
    """Distributions of per-step solve times (log scale), one box per controller, ms."""
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    labels = list(times)
    data = [1e3 * np.asarray(times[k], dtype=float) for k in labels]
    ax.boxplot(data, vert=False, whis=(0, 100))
    ax.set_yticks(range(1, len(labels) + 1), labels)
    ax.set_xscale("log")
    ax.set_xlabel("wall time per controller step (ms, log scale)")
    ax.axvline(50.0, color="0.3", ls=":", lw=1.0)
    ax.text(50.0, len(labels) + 0.4, " ts = 50 ms", fontsize=8, va="center")
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def animate_overtaking(results: Mapping[str, dict], reference: np.ndarray, width_right: float,
                       width_left: float, path, frames: range | None = None, center=None,
                       half_width: float = 12.0, fps: int = 10) -> None:
    """GIF of the overtaking: each controller's car and its predicted horizon, frame by frame."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    obstacles = [_obstacle(o) for o in next(iter(results.values())).get("obstacles", [])]
    n = min(len(r["inputs"]) for r in results.values())
    frames = frames if frames is not None else range(n)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    draw_road(ax, reference, width_right, width_left, [o for o in obstacles if not o.moving])
    movers = [(o, ax.add_patch(Circle((o.x, o.y), o.radius, color="0.25", zorder=3,
                                      label="moving obstacle" if j == 0 else None)))
              for j, o in enumerate(o for o in obstacles if o.moving)]
    artists = {}
    for label in results:
        c = _color(label)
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

