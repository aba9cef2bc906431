"""The campaign folder: where each file goes, and how it is written (atomically).

``DIR/campaign.json`` (fingerprint and sessions), ``DIR/runs/<run>/result.json`` or
``DIR/runs/<run>/error.json`` per run (``<run>`` = ``<draw, 5 digits>-<controller>``),
``DIR/summary.json``, ``DIR/report.md`` and its figures ``DIR/*.png``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["run_name", "run_dir", "is_finished", "write_json", "RESULT", "ERROR"]

RESULT = "result.json"
ERROR = "error.json"


def run_name(run: int, controller: str) -> str:
    """Folder name of a run under ``DIR/runs``: ``<draw, 5 digits>-<controller>``."""
    return f"{run:05d}-{controller}"


def run_dir(out: str | Path, run: int, controller: str) -> Path:
    """``DIR/runs/<run>``."""
    return Path(out) / "runs" / run_name(run, controller)


def is_finished(out: str | Path, run: int, controller: str) -> bool:
    """Whether the run has its ``result.json`` or its ``error.json``."""
    d = run_dir(out, run, controller)
    return (d / RESULT).is_file() or (d / ERROR).is_file()


def write_json(path: str | Path, obj) -> None:
    """Write JSON atomically (a temporary file renamed into place): never a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, allow_nan=False))
    tmp.replace(path)
