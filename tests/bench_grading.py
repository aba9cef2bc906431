"""Benchmark (not a test): grade N copies of chapter 2 with the reference solutions filled in, and time it.

    .venv/bin/python tests/bench_grading.py [--copies 20] [--jobs 2] [--chapter 02]

Prints the wall time of the whole ``mpcbook grade`` run, the per-notebook times the grader
recorded, and the machine's load before and after (a figure taken on a shared, loaded
machine is not a quiet-machine figure).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from course_helpers import filled, write  # noqa: E402

from mpcbook.cli import main as mpcbook  # noqa: E402
from mpcbook.course.assign import build_student_edition  # noqa: E402


def run(copies: int, jobs: int, chapter: str) -> None:
    with tempfile.TemporaryDirectory(prefix="mpcbook-bench-grading-") as tmp:
        tmp = Path(tmp)
        (notebook_path,) = [p for p in build_student_edition(tmp / "edition") if p.name.startswith(chapter)]
        import nbformat

        notebook = filled(nbformat.read(notebook_path, as_version=4))
        for k in range(copies):
            write(notebook, tmp / "submissions" / f"student{k:02d}.ipynb")
        load_before = os.getloadavg()
        start = time.perf_counter()
        code = mpcbook(["grade", str(tmp / "submissions"), "--out", str(tmp / "graded"), "--jobs", str(jobs),
                        "--quiet"])
        wall = time.perf_counter() - start
        load_after = os.getloadavg()
        results = [json.loads(p.read_text()) for p in sorted((tmp / "graded" / "runs").glob("*.json"))]
        seconds = [r["seconds"] for r in results]
        full = sum(r["total"] == r["max_total"] for r in results)
        print(f"graded {len(results)} copies of chapter {chapter} with --jobs {jobs} on {os.cpu_count()} cores: "
              f"exit {code}, {full} with full marks")
        print(f"wall time {wall:.1f} s ({wall / copies:.1f} s per submission); per notebook median "
              f"{statistics.median(seconds):.1f} s, min {min(seconds):.1f} s, max {max(seconds):.1f} s")
        print(f"load average (1, 5, 15 min) before {load_before[0]:.1f}, {load_before[1]:.1f}, {load_before[2]:.1f}; "
              f"after {load_after[0]:.1f}, {load_after[1]:.1f}, {load_after[2]:.1f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--copies", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--chapter", default="02")
    args = parser.parse_args()
    run(args.copies, args.jobs, args.chapter)
