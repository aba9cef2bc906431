"""The answer of a campaign: success rates with Wilson intervals, clearances and step times.

A run is a **success** when its car never collides (``min_clearance_m >= 0`` along the
continuous plant path, against the moving centre for a moving obstacle), never leaves the
road (``max_road_violation_m``, eq. 4 at the samples, at most the spec's ``road_tolerance``,
0 by default), has no failed step (every status ``optimal`` or ``optimal_inaccurate``) and
runs to its end (not ``terminated`` by the plant leaving the model's domain). A run whose
task raised counts as a run and not as a success.

The success rate ``k / n`` comes with the 95 % **Wilson score interval**

.. math::  \\frac{\\hat p + z^2/2n}{1 + z^2/n} \\pm \\frac{z}{1 + z^2/n}
           \\sqrt{\\frac{\\hat p (1 - \\hat p)}{n} + \\frac{z^2}{4 n^2}},
           \\qquad z = \\Phi^{-1}(0.975) \\approx 1.96,

which stays inside ``[0, 1]`` and keeps its coverage at rates near 0 or 1, where the normal
(Wald) interval collapses to a point.

``summary.json`` holds no wall-clock figure except the distribution of each controller's
per-run median step time (``median_step_time_s``), so two campaigns of the same spec agree
in everything else, whether interrupted and resumed or not.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from statistics import NormalDist

import numpy as np

from .layout import ERROR, RESULT, run_dir
from .spec import CampaignSpec

__all__ = ["wilson_interval", "distribution", "collect_runs", "summarize_campaign", "SUCCESS"]

SUCCESS = ("no collision (clearance >= 0 along the continuous path), road violation <= road_tolerance, "
           "no failed step, and the run not terminated early")
_OK = ("optimal", "optimal_inaccurate")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (module notes).

    Parameters
    ----------
    successes, n : int
        ``0 <= successes <= n``; ``n = 0`` gives ``(0, 1)``.
    confidence : float
        Two-sided level, in (0, 1).

    Returns
    -------
    (float, float)
        Lower and upper bound, inside ``[0, 1]``.
    """
    if not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    # the interval contains p exactly (at p = 0 or 1 the rounding of centre -/+ half could miss it by 1e-16)
    return max(0.0, min(centre - half, p)), min(1.0, max(centre + half, p))


def distribution(values) -> dict | None:
    """Count, min, 5/25/50/75/95 % quantiles (linear), max and mean of the finite values; None if none."""
    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return None
    q = np.quantile(x, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {"count": int(x.size), "min": float(x.min()), "p05": float(q[0]), "p25": float(q[1]),
            "median": float(q[2]), "p75": float(q[3]), "p95": float(q[4]), "max": float(x.max()),
            "mean": float(x.mean())}


def _record(run: int, controller: str, path: Path, tolerance: float) -> dict:
    rec = {"run": run, "controller": controller, "state": "missing"}
    if (path / RESULT).is_file():
        res = json.loads((path / RESULT).read_text())
        s = res["summary"]
        validity = s.get("model_validity")
        collision = bool(s.get("collision"))
        road = float(s.get("max_road_violation_m") or 0.0) > tolerance
        failed = int(s.get("failures", 0)) > 0 or any(x not in _OK for x in res.get("status", []))
        terminated = bool(res.get("terminated")) or bool(res.get("interrupted"))
        rec.update(state="finished", values=res["campaign"].get("values", {}),
                   obstacles_present=res["campaign"].get("obstacles_present"),
                   success=not (collision or road or failed or terminated), collision=collision,
                   road_violation=road, failed_steps=failed, terminated=terminated,
                   min_clearance_m=s.get("min_clearance_m"),
                   median_step_time_s=(s.get("solve_time_s") or {}).get("median"),
                   tyre_valid=None if not isinstance(validity, dict) else validity.get("valid"))
    elif (path / ERROR).is_file():
        err = json.loads((path / ERROR).read_text())
        rec.update(state="error", values=err["campaign"].get("values", {}),
                   obstacles_present=err["campaign"].get("obstacles_present"), success=False, error=err["error"])
    return rec


def collect_runs(spec: CampaignSpec, out: str | Path) -> list[dict]:
    """One record per draw ``r < spec.runs`` and controller, read from ``out/runs`` (``state``: ``finished``,
    ``error`` or ``missing``), with the outcome of each finished run."""
    return [_record(r, c, run_dir(out, r, c), spec.road_tolerance) for r in range(spec.runs) for c in spec.controllers]


def _controller_summary(recs: list[dict]) -> dict:
    done = [r for r in recs if r["state"] != "missing"]
    ok = [r for r in done if r["state"] == "finished"]
    n, k = len(done), sum(r["success"] for r in done)
    lo, hi = wilson_interval(k, n)
    known = [r["tyre_valid"] for r in ok if r.get("tyre_valid") is not None]
    return {
        "runs": n, "successes": k, "success_rate": k / n if n else None, "ci95": [lo, hi],
        "errors": len(done) - len(ok),
        "collisions": sum(r["collision"] for r in ok), "road_violations": sum(r["road_violation"] for r in ok),
        "runs_with_failed_steps": sum(r["failed_steps"] for r in ok), "terminated": sum(r["terminated"] for r in ok),
        "tyre_range_share": sum(bool(v) for v in known) / len(known) if known else None,
        "tyre_range_known": len(known),
        "min_clearance_m": distribution(r["min_clearance_m"] for r in ok),
        "median_step_time_s": distribution(r["median_step_time_s"] for r in ok),
    }


def summarize_campaign(spec: CampaignSpec, out: str | Path, records: list[dict] | None = None) -> dict:
    """The ``summary.json`` of a campaign folder (module notes).

    Returns
    -------
    dict
        ``campaign``, ``spec``, ``expected``, ``finished``, ``complete``, ``success`` (the definition),
        ``controllers`` (per controller: ``runs``, ``successes``, ``success_rate``, ``ci95``, ``errors``,
        ``collisions``, ``road_violations``, ``runs_with_failed_steps``, ``terminated``,
        ``tyre_range_share`` (null when no run reports ``summary.model_validity``), ``tyre_range_known``,
        ``min_clearance_m`` and ``median_step_time_s`` distributions), ``paired`` (with two
        controllers: draws both / only one / neither succeeded on) and ``draws`` (per draw: its values
        and each controller's outcome).
    """
    records = collect_runs(spec, out) if records is None else records
    by_c = {c: [r for r in records if r["controller"] == c] for c in spec.controllers}
    finished = sum(r["state"] != "missing" for r in records)
    draws = []
    for run in range(spec.runs):
        recs = [r for r in records if r["run"] == run]
        present = [r for r in recs if r["state"] != "missing"]
        if not present:
            continue
        draws.append({"run": run, "values": present[0]["values"], "obstacles_present": present[0]["obstacles_present"],
                      "outcomes": {r["controller"]: {"success": r["success"], "state": r["state"],
                                                     "min_clearance_m": r.get("min_clearance_m")}
                                   for r in present}})
    summary = {"campaign": spec.name, "spec": spec.to_dict(), "expected": len(records), "finished": finished,
               "complete": finished == len(records), "success": SUCCESS,
               "controllers": {c: _controller_summary(recs) for c, recs in by_c.items()}}
    if len(spec.controllers) == 2:
        a, b = spec.controllers
        both = [d["outcomes"] for d in draws if a in d["outcomes"] and b in d["outcomes"]]
        summary["paired"] = {"draws": len(both),
                             "both": sum(o[a]["success"] and o[b]["success"] for o in both),
                             f"only_{a}": sum(o[a]["success"] and not o[b]["success"] for o in both),
                             f"only_{b}": sum(o[b]["success"] and not o[a]["success"] for o in both),
                             "neither": sum(not o[a]["success"] and not o[b]["success"] for o in both)}
    summary["draws"] = draws
    return summary
