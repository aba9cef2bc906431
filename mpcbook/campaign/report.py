"""``DIR/report.md`` of a campaign and its figures, in the manner of ``mpcbook reproduce``'s report.

Figures (PNG beside ``report.md``):

* ``success_vs_<key>.png`` for every varied quantity: each controller's success rate in bins of
  that quantity (one bin per value for an integer quantity with at most 12 values), with the
  95 % Wilson interval of each bin;
* ``clearance.png``: histograms of each run's minimum clearance along the continuous path (m);
* ``step_times.png``: histograms of each run's median step time (ms, log scale) against the
  sample time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .spec import CampaignSpec
from .summary import SUCCESS, wilson_interval

__all__ = ["write_report", "fig_success_against", "fig_clearances", "fig_step_times"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _color(controller: str, controllers: list[str] | tuple[str, ...]) -> str:
    """The colour of ``controller``: its place in the campaign's controllers on matplotlib's cycle."""
    cycle = _plt().rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return cycle[list(controllers).index(controller) % len(cycle)]


def _bins(values: np.ndarray, low: float, high: float, integer: bool, runs: int) -> tuple[np.ndarray, list[str]]:
    """Bin index of each value and the bins' labels."""
    if integer and high - low + 1 <= 12:
        edges = np.arange(low, high + 2) - 0.5
        labels = [str(v) for v in range(int(low), int(high) + 1)]
    else:
        count = int(min(8, max(2, runs // 20)))
        edges = np.linspace(low, high, count + 1) if high > low else np.array([low - 0.5, high + 0.5])
        labels = [f"{0.5 * (a + b):.3g}" for a, b in zip(edges[:-1], edges[1:], strict=True)]
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)
    return idx, labels


def fig_success_against(spec: CampaignSpec, records: list[dict], name: str):
    """Success rate of each controller against one varied quantity, with Wilson intervals per bin."""
    plt = _plt()
    key = spec.key(name)
    low, high = spec.vary[name]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    width = 0.8 / max(1, len(spec.controllers))
    labels: list[str] = []
    for m, c in enumerate(spec.controllers):
        recs = [r for r in records if r["controller"] == c and r["state"] != "missing"
                and r.get("values", {}).get(name) is not None]
        if not recs:
            continue
        vals = np.array([r["values"][name] for r in recs], dtype=float)
        ok = np.array([r["success"] for r in recs], dtype=bool)
        idx, labels = _bins(vals, low, high, key.integer, spec.runs)
        x, rate, err = [], [], []
        for b in range(len(labels)):
            n, k = int(np.sum(idx == b)), int(np.sum(ok[idx == b]))
            if n == 0:
                continue
            lo, hi = wilson_interval(k, n)
            x.append(b + (m - (len(spec.controllers) - 1) / 2) * width)
            rate.append(100.0 * k / n)
            err.append([100.0 * (k / n - lo), 100.0 * (hi - k / n)])
        if x:
            ax.errorbar(x, rate, yerr=np.array(err).T, fmt="o", color=_color(c, spec.controllers), capsize=3, label=c)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_xlabel(f"{name} ({key.unit})" if key.unit else name)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-5, 105)
    ax.set_title(f"success against {name} (bins; bars: 95 % Wilson interval)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _values(spec: CampaignSpec, records: list[dict], field: str) -> dict[str, np.ndarray]:
    """Each controller's finished runs' value of ``field`` (missing values left out)."""
    return {c: np.array([r[field] for r in records if r["controller"] == c and r["state"] == "finished"
                         and r.get(field) is not None], dtype=float) for c in spec.controllers}


def _histograms(data: dict[str, np.ndarray], edges: np.ndarray, marker: float, marker_text: str, xlabel: str,
                title: str, log: bool = False):
    """One step histogram per controller on shared bins, with a dotted line at ``marker``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for c, v in data.items():
        if v.size:
            ax.hist(v, bins=edges, histtype="step", lw=1.6, color=_color(c, list(data)), label=f"{c} ({v.size} runs)")
    ax.axvline(marker, color="0.2", ls=":", lw=1.0)
    ax.text(marker, ax.get_ylim()[1] * 0.95, marker_text, fontsize=7, va="top")
    if log:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("runs")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_clearances(spec: CampaignSpec, records: list[dict]):
    """Histograms of each run's minimum clearance along the continuous path, m."""
    data = _values(spec, records, "min_clearance_m")
    every = np.concatenate([v for v in data.values() if v.size] or [np.zeros(1)])
    return _histograms(data, np.histogram_bin_edges(every, bins=30), 0.0, " collision below 0",
                       "minimum clearance along the continuous path (m)", "minimum clearance per run")


def fig_step_times(spec: CampaignSpec, records: list[dict], ts: float):
    """Histograms of each run's median step time, ms (log scale), with the sample time ``ts`` (s)."""
    data = {c: 1e3 * v for c, v in _values(spec, records, "median_step_time_s").items()}
    every = np.concatenate([v for v in data.values() if v.size] or [np.ones(1)])
    edges = np.geomspace(max(every.min(), 1e-3) / 1.1, max(every.max(), 1e3 * ts) * 1.1, 30)
    return _histograms(data, edges, 1e3 * ts, f" ts = {1e3 * ts:g} ms",
                       "median wall time per controller step of a run (ms, log scale)", "median step time per run",
                       log=True)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f} %"


def _dist(d: dict | None, scale: float = 1.0, fmt: str = ".3f") -> str:
    if not d:
        return "-"
    return f"{scale * d['median']:{fmt}} [{scale * d['p05']:{fmt}}, {scale * d['p95']:{fmt}}]"


def write_report(spec: CampaignSpec, out: str | Path, summary: dict, records: list[dict],
                 sessions: list[dict]) -> Path:
    """Write ``report.md`` and its figures into ``out``; returns the report's path."""
    from ..report import machine_info
    from ..scenario import parse_scenario

    plt = _plt()
    out = Path(out)
    figures = []

    def save(fig, name):
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        figures.append(name)

    for name in spec.vary:
        save(fig_success_against(spec, records, name), f"success_vs_{name}.png")
    save(fig_clearances(spec, records), "clearance.png")
    ts = parse_scenario(spec.scenario_data, spec.scenario_source).mpc.ts
    save(fig_step_times(spec, records, ts), "step_times.png")

    info = machine_info()
    lines = [f"# mpcbook campaign: {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [f"Base scenario `{spec.scenario}` ({spec.scenario_source}); controllers "
              + ", ".join(f"`{c}`" + (f" ({spec.solvers[c]})" if c in spec.solvers else "") for c in spec.controllers)
              + f"; {spec.runs} draws (seed {spec.seed}), every controller on every draw"
              + (f"; {spec.steps} steps per run" if spec.steps else "") + ".", ""]
    if spec.vary:
        lines += ["| varied quantity | range (uniform per draw) | meaning |", "|---|---|---|"]
        for name, (low, high) in spec.vary.items():
            key = spec.key(name)
            lines.append(f"| `{name}` | [{low:g}, {high:g}] {key.unit} | {key.meaning} |")
        lines.append("")
    lines += [f"Machine: {info['cpu']}, {info['cores']} cores, {info['platform']}, Python {info['python']}.", "",
              "| session started | where | runs submitted | finished | wall time | load average (1 min) before / "
              "after |", "|---|---|---|---|---|---|"]
    for s in sessions:
        load = s.get("load_before"), s.get("load_after")
        lines.append(f"| {s['started']} | {s['where']} | {s['submitted']} | {s['finished']}"
                     + (" (interrupted)" if s.get("interrupted") else "") + f" | {s['wall_s']:.1f} s | "
                     + (f"{load[0]:.2f} / {load[1]:.2f}" if None not in load else "-") + " |")
    lines += ["", "Step times were measured under whatever else ran on the machine (the load average above).", "",
              "## Success", "", f"A run succeeds with {SUCCESS} (road tolerance {spec.road_tolerance:g} m).", "",
              "| controller | runs | successes | success rate | 95 % Wilson interval | collisions | road violations "
              "| runs with failed steps | raised | inside the tyre's range | min clearance (m), median [5 %, 95 %] "
              "| median step time (ms), median [5 %, 95 %] |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c, s in summary["controllers"].items():
        lo, hi = s["ci95"]
        tyre = "not reported" if s["tyre_range_share"] is None else _pct(s["tyre_range_share"])
        lines.append(f"| {c} | {s['runs']} | {s['successes']} | {_pct(s['success_rate'])} | "
                     f"{100 * lo:.1f}-{100 * hi:.1f} % | {s['collisions']} | {s['road_violations']} | "
                     f"{s['runs_with_failed_steps']} | {s['errors']} | {tyre} | {_dist(s['min_clearance_m'])} | "
                     f"{_dist(s['median_step_time_s'], 1e3, '.2f')} |")
    lines.append("")
    if "paired" in summary:
        p = summary["paired"]
        a, b = spec.controllers
        lines += [f"On the same {p['draws']} draws: both succeed on {p['both']}, only {a} on {p[f'only_{a}']}, "
                  f"only {b} on {p[f'only_{b}']}, neither on {p['neither']}.", ""]
    if not summary["complete"]:
        lines += [f"**Incomplete**: {summary['finished']} of {summary['expected']} runs finished; rerun the "
                  "campaign to finish it.", ""]
    lines += ["## Figures", ""] + [f"![{f[:-4]}]({f})" for f in figures] + [""]
    raised = [r for r in records if r["state"] == "error"]
    if raised:
        lines += ["## Runs whose task raised", ""]
        lines += [f"- draw {r['run']} / {r['controller']}: {r['error']}" for r in raised[:20]]
        if len(raised) > 20:
            lines.append(f"- ... and {len(raised) - 20} more (each run's `error.json`)")
        lines.append("")
    lines += ["## Files", "", "- `summary.json`: the figures above, per controller and per draw",
              "- `campaign.json`: the spec's fingerprint and the sessions",
              "- `runs/<draw>-<controller>/result.json` (or `error.json`): every run"] + [f"- `{f}`" for f in figures]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
