"""Running a campaign on Dask: one task per draw and controller, every result kept as it arrives.

Layout of the output folder ``DIR``:

* ``campaign.json``: the spec's fingerprint and the history of invocations (when, how many
  workers or which scheduler, wall time, how many runs each finished);
* ``runs/<run>/result.json`` for a finished run (``<run>`` is ``<draw, 5 digits>-<controller>``, :mod:`.layout`): the
  closed loop's ``result.json`` plus a ``campaign`` block with the draw's values; or
  ``runs/<run>/error.json`` for a run whose task raised (building the scenario or the controller,
  the closed loop), with the error and its traceback. Both are written atomically by this
  process the moment Dask hands the run back, so the workers need no shared file system;
* ``summary.json`` and ``report.md`` (:mod:`.summary`, :mod:`.report`).

**Resuming.** A rerun with the same spec skips every run that has a ``result.json`` or an
``error.json`` (a failure is a result: delete its ``error.json`` to run it again) and submits
the rest. A different spec in the same folder is refused (:class:`~.spec.SpecError`); only
``runs`` may change, since draw ``r`` depends on the seed and ``r`` alone. Ctrl-C cancels what
is still queued and keeps everything written; a worker that dies has its task rerun by the
scheduler elsewhere (Dask's ``allowed-failures``), and a task lost for good is not recorded,
so the next rerun submits it again. Only one campaign process may use a folder at a time
(a lock on ``DIR/.lock``).

**Where it runs.** By default a ``distributed.LocalCluster`` of ``workers`` processes with one
thread each (default: the cores this process may use). With ``scheduler`` the tasks go to
an existing Dask cluster (``tcp://HOST:PORT``), whose workers must have mpcbook installed;
the draws are applied on the workers from the spec's self-contained scenario document.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import sys
import time
import traceback
import uuid
from pathlib import Path

from ..simulate import _Progress
from .draws import apply_draw, draw
from .layout import ERROR, RESULT, is_finished, run_dir, run_name, write_json
from .report import write_report
from .spec import CampaignSpec, SpecError, spec_hash
from .summary import collect_runs, summarize_campaign

__all__ = ["run_campaign", "execute_run", "DaskMissing"]

INSTALL_HINT = "pip install 'mpcbook[campaign]' (or: pip install 'dask[distributed]')"


class DaskMissing(RuntimeError):
    """Dask's distributed scheduler is not installed (the optional extra ``campaign``)."""


def execute_run(spec: CampaignSpec, run: int, controller: str) -> dict:
    """One run on a worker: apply draw ``run``, build the controller, run the closed loop; never raises.

    Returns
    -------
    dict
        ``{"result": result.json dictionary}`` with its ``campaign`` block, or ``{"error": ...}``
        with ``campaign``, ``error`` (one line) and ``traceback``.
    """
    from ..controllers import make_controller
    from ..simulate import run_closed_loop

    meta = {"campaign": spec.name, "fingerprint": spec_hash(spec), "run": run, "controller": controller,
            "solver": spec.solvers.get(controller)}
    try:
        values, subset = draw(spec, run)  # the draw first: a draw that is no valid scenario is recorded with it
        meta.update(values=values, obstacles_present=subset)
        scenario = apply_draw(spec, values, subset)
        meta["note"] = scenario.note
        problem = scenario.control_problem()
        ctrl = make_controller(controller, problem, solver=spec.solvers.get(controller))
        result = run_closed_loop(problem, ctrl, scenario.initial_state, scenario.steps, scenario=scenario.name)
    except Exception as err:  # noqa: BLE001  (a task that raises is a failed run, recorded with its error)
        return {"error": {"campaign": meta, "error": f"{type(err).__name__}: {err}",
                          "traceback": traceback.format_exc()}}
    out = result.to_dict()
    out["campaign"] = meta
    return {"result": out}


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def _check_folder(out: Path, spec: CampaignSpec) -> dict:
    """``campaign.json`` of the folder (created for a new campaign); a different spec is an error."""
    path = out / "campaign.json"
    if not path.exists():
        state = {"spec": spec.to_dict(), "fingerprint": spec.fingerprint(), "sessions": []}
        write_json(path, state)
        return state
    try:
        state = json.loads(path.read_text())
        old = state["fingerprint"]
    except (OSError, ValueError, KeyError, TypeError):
        raise SpecError(str(path), "campaign.json", "unreadable: not a campaign folder (use another --out)") from None
    new = spec.fingerprint()
    if old != new:
        differ = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise SpecError(spec.source, differ[0], f"differs from the campaign in {out} ({', '.join(differ)} changed); "
                        "use another --out, or restore the spec to resume")
    state["spec"] = spec.to_dict()
    return state


def _require_dask() -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise DaskMissing(f"mpcbook campaign needs Dask's distributed scheduler: {INSTALL_HINT}") from None


def _client(workers: int | None, scheduler: str | None):
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="20s"), None
    cluster = LocalCluster(n_workers=workers or _cores(), threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR,
                           env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
    return Client(cluster), cluster


def run_campaign(spec: CampaignSpec, out: str | Path, workers: int | None = None, scheduler: str | None = None,
                 progress: bool = True) -> int:
    """Run (or resume) a campaign into ``out``; returns the exit code.

    Parameters
    ----------
    spec : CampaignSpec
    out : path
        The campaign folder (module notes).
    workers : int, optional
        Worker processes of the local cluster (default: the cores); not with ``scheduler``.
    scheduler : str, optional
        Address of an existing Dask scheduler, ``tcp://HOST:PORT``.
    progress : bool
        Progress bar over the runs on stderr.

    Returns
    -------
    int
        0 when every run is finished (``summary.json`` and ``report.md`` written), 130 after
        Ctrl-C, 1 when some runs were lost with their workers (rerun to resume).
    """
    _require_dask()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = open(out / ".lock", "w")  # noqa: SIM115  (held for the whole campaign)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise SpecError(str(out), "--out", "another mpcbook campaign is running in this folder") from None
    try:
        state = _check_folder(out, spec)
        todo = [(r, c) for r in range(spec.runs) for c in spec.controllers if not is_finished(out, r, c)]
        total = spec.runs * len(spec.controllers)
        where = scheduler or f"a local cluster of {workers or _cores()} worker processes"
        print(f"campaign {spec.name}: {total - len(todo)} of {total} runs already finished in {out}; "
              f"{len(todo)} to run on {where}", file=sys.stderr)
        started = _dt.datetime.now().isoformat(timespec="seconds")
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        done, lost, interrupted = (0, 0, False) if not todo else _execute(spec, todo, out, workers, scheduler,
                                                                           progress)
        wall = time.perf_counter() - t0
        state["sessions"].append({"started": started,
                                  "where": where, "workers": None if scheduler else (workers or _cores()),
                                  "scheduler": scheduler, "submitted": len(todo), "finished": done,
                                  "lost": lost, "interrupted": interrupted, "wall_s": wall,
                                  "load_before": load_before, "load_after": os.getloadavg()[0]})
        write_json(out / "campaign.json", state)
        records = collect_runs(spec, out)
        summary = summarize_campaign(spec, out, records)
        write_json(out / "summary.json", summary)
        if interrupted:
            print(f"interrupted: {done} runs finished in this session are kept ({summary['finished']} of "
                  f"{summary['expected']} in all); rerun the same command to resume", file=sys.stderr)
            return 130
        if lost:
            print(f"{lost} runs were lost with their workers and are not recorded; rerun the same command to run "
                  "them", file=sys.stderr)
            return 1
        report = write_report(spec, out, summary, records, state["sessions"])
        print(f"campaign {spec.name}: {done} runs in {wall:.1f} s; wrote {out / 'summary.json'} and {report}")
        for name, c in summary["controllers"].items():
            lo, hi = c["ci95"]
            print(f"  {name}: {c['successes']} / {c['runs']} successes, {100 * c['success_rate']:.1f} % "
                  f"(95 % Wilson interval {100 * lo:.1f}-{100 * hi:.1f} %)")
        return 0
    finally:
        lock.close()


def _execute(spec: CampaignSpec, todo: list[tuple[int, str]], out: Path, workers: int | None,
             scheduler: str | None, progress: bool) -> tuple[int, int, bool]:
    """Submit ``todo`` and write each run as it comes back; returns ``(finished, lost, interrupted)``."""
    client, cluster = _client(workers, scheduler)
    from distributed import as_completed

    bar = _Progress(len(todo), f"campaign {spec.name}", progress)
    done = lost = failed = 0
    interrupted = False
    futures = []
    try:
        # the spec travels with each task (not scattered: a lost worker would lose it); the keys are new
        # for each session, so no task of an earlier, killed client is ever mistaken for one of these
        tag = f"mpcbook-{spec_hash(spec)}-{uuid.uuid4().hex[:8]}"
        keys = {f"{tag}-{run_name(r, c)}": (r, c) for r, c in todo}
        futures = [client.submit(execute_run, spec, r, c, key=key, pure=False) for key, (r, c) in keys.items()]
        for future in as_completed(futures):
            r, c = keys[future.key]
            name = run_name(r, c)
            try:
                payload = future.result()
            except Exception as err:  # noqa: BLE001  (the task was lost with its worker: not a result)
                lost += 1
                print(f"\nrun {name} lost ({type(err).__name__}: {err}); it will be resubmitted by a rerun",
                      file=sys.stderr)
                continue
            finally:
                future.release()
            if "result" in payload:
                write_json(run_dir(out, r, c) / RESULT, payload["result"])
            else:
                failed += 1
                write_json(run_dir(out, r, c) / ERROR, payload["error"])
            done += 1
            bar.update(done + lost - 1, f"{failed} raised" if failed else "")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        try:
            client.cancel([f for f in futures if not f.done()])
        except Exception:  # noqa: BLE001,S110  (shutting down after Ctrl-C: nothing left to save)
            pass
        client.close()
        if cluster is not None:
            cluster.close()
    return done, lost, interrupted
