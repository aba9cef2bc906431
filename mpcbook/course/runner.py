"""Grade one submitted notebook: run it in its own kernel, then check every exercise from outside.

``python -m mpcbook.course.runner SUBMISSION.ipynb --out RESULT.json --timeout 600`` is what
:mod:`.grade` starts for each submission (one process each, in parallel). It

1. reads the notebook leniently: a file that is not JSON, or not a notebook, is a result
   (``status``), never a crash;
2. finds the chapter (the student edition's metadata, else the ``my_...`` functions it
   defines), starts a fresh ``python3`` kernel of this interpreter (whatever kernel the
   notebook asks for), in an empty temporary folder, with ``MPCBOOK_QUICK=1`` (the
   chapters' long loops shortened, as in the tests) and a non-interactive Matplotlib;
3. runs the student's code cells in their order (an unchanged check cell of the student
   edition is skipped: the grader runs its own). An error in a cell is recorded and the
   next cell runs; a cell that runs too long is interrupted; a cell that kills the kernel
   is skipped: the kernel is restarted and the earlier cells are run again;
4. for each exercise, appends the grader's own cell (:func:`.harness.grader_cell`) and runs
   the exercise's check *in this process*, calling the student's function in the kernel
   over a socket (:mod:`.wire`). Nothing the notebook prints or patches can change a score.

Time: the whole notebook gets ``--timeout`` seconds of wall time. The student's cells may use
all but a quarter of it (kept for the checks), one cell at most a quarter; each check gets an
equal share of what is left.
The process that started this one kills it, and its kernel, a minute after the limit.
"""

from __future__ import annotations

import argparse
import ast
import asyncio
import json
import os
import re
import secrets
import signal
import socket
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellTimeoutError, DeadKernelError

from ..book import ThisPythonKernelManager
from ..exercises import EXERCISES, Exercise
from ..exercises._guard import remote_calls
from ..exercises._results import ExerciseFailure, ExerciseNotAttempted
from ..quick import ENV_VAR
from . import wire
from .assign import KEY, source_hash
from .harness import grader_cell

__all__ = ["ExerciseResult", "SubmissionResult", "read_submission", "detect_chapter", "grade_notebook", "main"]

#: Share of the time limit kept for the checks (the student's cells may use the rest).
CHECK_SHARE = 0.25
#: Share of the time limit one student cell may take before it is interrupted (an endless loop in one
#: exploratory cell then costs that much, and the cells after it still run).
CELL_SHARE = 0.25
#: Seconds a kernel gets to answer after an interrupt before it is restarted.
INTERRUPT_GRACE_S = 10.0
#: Kernel restarts allowed per notebook (each skips the cell that killed the kernel).
MAX_RESTARTS = 3
#: Patterns in the student's code that deserve a human look (reported, never penalised).
SUSPICIOUS = {
    r"\bsys\.(settrace|setprofile)\b|\bthreading\.(settrace|setprofile)\b": "sets a trace or profile function",
    r"\bsys\.modules\b": "edits sys.modules",
    r"__code__": "touches a function's __code__",
    r"\binput_transformers|\bast_transformers|\bregister_cell_magic": "changes how IPython runs cells",
    r"\bimport builtins\b|__builtins__": "touches the builtins",
    r"\bctypes\b": "uses ctypes",
    r"\bos\._exit\b|\bos\.kill\b": "can stop the kernel",
}


@dataclass
class ExerciseResult:
    """The grader's verdict on one exercise.

    Attributes
    ----------
    status : str
        ``passed``, ``failed``, ``not attempted``, ``missing`` (the function is not
        defined), ``time limit``, ``crashed`` (the kernel died), ``not graded`` (no time
        or no kernel left) or ``error`` (the check could not run).
    points, max_points : float
        Points given and available.
    message : str
        The check's paragraph, or why there was none.
    """

    status: str
    points: float
    max_points: float
    message: str


@dataclass
class SubmissionResult:
    """Everything the grader records about one submission (also its JSON file)."""

    submission: str
    path: str
    status: str = "graded"
    chapter: str | None = None
    exercises: dict[str, ExerciseResult] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    flags: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def total(self) -> float:
        """Points of all exercises."""
        return float(sum(e.points for e in self.exercises.values()))

    @property
    def max_total(self) -> float:
        """Points available."""
        return float(sum(e.max_points for e in self.exercises.values()))

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["total"], data["max_total"] = self.total, self.max_total
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SubmissionResult:
        fields = {k: v for k, v in data.items() if k not in ("total", "max_total", "exercises")}
        result = cls(**fields)
        result.exercises = {k: ExerciseResult(**v) for k, v in data.get("exercises", {}).items()}
        return result


def read_submission(path: Path) -> tuple[nbformat.NotebookNode | None, str]:
    """The notebook of a submission, or ``None`` and why it is not one (one line)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return None, "not a notebook: the file is not text (UTF-8)"
    except OSError as err:
        return None, f"not readable: {err.strerror or err}"
    try:
        notebook = nbformat.reads(text, as_version=4)
    except nbformat.reader.NotJSONError:
        return None, "not a notebook: the file is not JSON"
    except Exception as err:  # JSON, but not a notebook nbformat can read
        return None, f"not a notebook: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    cells = notebook.get("cells")
    if not isinstance(cells, list) or not all(isinstance(c, dict) and "cell_type" in c for c in cells):
        return None, "not a notebook: it has no list of cells"
    for cell in cells:
        if isinstance(cell.get("source"), list):
            cell["source"] = "".join(cell["source"])
        cell.setdefault("metadata", nbformat.NotebookNode())
        cell.setdefault("source", "")
    return notebook, ""


def detect_chapter(notebook: nbformat.NotebookNode) -> str | None:
    """``"chNN"`` from the student edition's metadata, else from the ``my_...`` functions defined."""
    chapter = notebook.get("metadata", {}).get(KEY, {}).get("chapter")
    chapters = {e.chapter for e in EXERCISES.values()}
    if chapter in chapters:
        return chapter
    code = "\n".join(c.get("source", "") for c in notebook.cells if c.get("cell_type") == "code")
    defined = set(re.findall(r"^def (my_\w+)\s*\(", code, flags=re.MULTILINE))
    counts = {ch: sum(e.answer in defined for e in EXERCISES.values() if e.chapter == ch) for ch in chapters}
    best = max(counts, key=lambda ch: counts[ch]) if counts else None
    return best if best is not None and counts[best] > 0 else None


def _kernel_env() -> dict[str, str]:
    env = dict(os.environ)
    env[ENV_VAR] = "1"  # the chapters' long loops shortened, as in the tests
    env["MPLBACKEND"] = "Agg"  # figures are not graded
    env.pop("PYTHONSTARTUP", None)
    return env


class _GradingClient(NotebookClient):
    """An nbclient whose student cells keep only their errors (a notebook may print without end)."""

    student_cells = 0

    def output(self, outs, msg, display_id, cell_index):  # noqa: D102 (nbclient's hook)
        if cell_index < self.student_cells and msg["msg_type"] != "error":
            return None
        return super().output(outs, msg, display_id, cell_index)


class _Timeout(BaseException):
    """The student's function ran past its share of the time limit (not caught by the checks)."""


class _KernelGone(BaseException):
    """The kernel died while the student's function ran."""


class _KernelFunction:
    """Stands in for the student's function in the grader's process: each call goes to the kernel."""

    def __init__(self, conn: socket.socket, deadline: float, kernel_pid: int | None) -> None:
        self.conn, self.deadline, self.kernel_pid, self.seq = conn, deadline, kernel_pid, 0

    def _interrupt(self) -> None:
        if self.kernel_pid:
            try:
                os.kill(self.kernel_pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    def __call__(self, *args: Any) -> Any:
        self.seq += 1
        wire.send_call(self.conn, ("call", self.seq, args))
        remaining = self.deadline - time.monotonic()
        try:
            if remaining <= 0:
                raise TimeoutError
            self.conn.settimeout(remaining)
            reply = wire.recv_reply(self.conn)
        except TimeoutError:
            self._interrupt()
            raise _Timeout() from None
        except (EOFError, ConnectionError, OSError):
            raise _KernelGone() from None
        if reply.get("seq") != self.seq:
            raise ExerciseFailure("your function wrote to the grader's connection to the kernel; the check cannot "
                                  "trust its answers")
        kind = reply.get("kind")
        if kind == "value":
            return wire.decode(reply.get("value"))
        if kind == "not implemented":
            raise NotImplementedError(reply.get("message", ""))
        if kind == "failure":
            raise ExerciseFailure(str(reply.get("message", "")))
        if kind == "interrupted":
            raise _Timeout()
        name = re.sub(r"\W", "", str(reply.get("type", "Exception"))) or "Exception"
        error = type(name, (TypeError if name == "TypeError" else Exception,), {})
        raise error(str(reply.get("message", "")))


def _remote_check(server: socket.socket, token: str, exercise: Exercise, deadline: float,
                  kernel_pid: int | None) -> tuple[str, str]:
    """Run one exercise's check here, against the student's function in the kernel: ``(status, message)``."""
    from .. import exercises

    try:
        server.settimeout(max(1.0, deadline - time.monotonic()))
        conn, _ = server.accept()
    except TimeoutError:
        return "not graded", "the grader's cell did not start in time (the kernel was busy or stuck)"
    try:
        conn.settimeout(max(1.0, deadline - time.monotonic()))
        hello = wire.recv_reply(conn)
        if hello.get("hello") != token:
            return "error", "the grader's cell did not identify itself"
        if hello.get("tampered"):
            return "failed", (f"The grader cannot check this notebook's answers: {hello['tampered']}. Remove that code "
                              "and submit again.")
        if hello.get("answer") == "missing":
            return "missing", (f"{exercise.answer} is not defined in the notebook: the cell that defines it was "
                               "deleted, renamed, or did not run (see the notes about cells).")
        if hello.get("answer") != "ok":
            return "failed", f"{exercise.answer} is a {hello.get('answer')}, not a function."
        check = getattr(exercises, exercise.check)
        try:
            with remote_calls():
                result = check(_KernelFunction(conn, deadline, kernel_pid))
        except ExerciseNotAttempted as err:
            return "not attempted", str(err)
        except ExerciseFailure as err:
            return "failed", str(err)
        except _Timeout:
            return "time limit", (f"Your {exercise.answer} ran past the exercise's share of the time limit while the "
                                  "check called it (an endless loop, or far too slow); it was interrupted.")
        except _KernelGone:
            return "crashed", f"The kernel died while the check ran your {exercise.answer}."
        except Exception as err:  # the check itself could not finish: the grader's problem, said plainly
            return "error", f"The check stopped with {type(err).__name__}: {err}"
        return "passed", str(result)
    except (EOFError, ConnectionError, OSError, ValueError) as err:
        return "crashed", f"The connection to the kernel broke before the check could start ({err})."
    finally:
        try:
            wire.send_call(conn, ("done",))
        except OSError:
            pass
        conn.close()


def _patched_modules(sources: list[str]) -> dict[int, set[str]]:
    """Per cell, the imported modules (by the names the notebook gave them) whose attributes it assigns."""
    trees = {}
    for index, source in enumerate(sources):
        try:
            trees[index] = ast.parse(source)
        except SyntaxError:  # IPython magics, or the student's syntax error (noted elsewhere)
            continue
    modules = {alias.asname or alias.name.split(".")[0] for tree in trees.values() for node in ast.walk(tree)
               if isinstance(node, (ast.Import, ast.ImportFrom)) for alias in node.names}
    patched: dict[int, set[str]] = {}
    for index, tree in trees.items():
        for node in ast.walk(tree):
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else []
            for target in targets:
                base = target
                while isinstance(base, ast.Attribute):
                    base = base.value
                if isinstance(target, ast.Attribute) and isinstance(base, ast.Name) and base.id in modules:
                    patched.setdefault(index, set()).add(ast.unparse(target))
    return patched


def _flags(notebook: nbformat.NotebookNode) -> list[str]:
    """Code that deserves a human look: patterns of :data:`SUSPICIOUS`, and assignments into imported modules."""
    sources = [c.get("source", "") if c.get("cell_type") == "code" else "" for c in notebook.cells]
    found = []
    for index, source in enumerate(sources):
        found += [f"cell {index} {what}: worth a look" for pattern, what in SUSPICIOUS.items()
                  if re.search(pattern, source)]
    for index, names in sorted(_patched_modules(sources).items()):
        found.append(f"cell {index} assigns into imported modules ({', '.join(sorted(names))}): worth a look")
    return found


def _error_text(cell: nbformat.NotebookNode) -> str:
    for output in cell.get("outputs", []):
        if output.get("output_type") == "error":
            return f"{output.get('ename', 'Error')}: {str(output.get('evalue', ''))[:300]}"
    return ""


def _kernel_pid(client: NotebookClient) -> int | None:
    provisioner = getattr(client.km, "provisioner", None)
    pid = getattr(provisioner, "pid", None) or getattr(getattr(provisioner, "process", None), "pid", None)
    return int(pid) if pid else None


class _Session:
    """One kernel's life: its client, and the cells it has run."""

    def __init__(self, notebook: nbformat.NotebookNode, n_student: int, workdir: str, pidfile: Path | None) -> None:
        self.client = _GradingClient(notebook, timeout=60, kernel_name="python3",
                                     kernel_manager_class=ThisPythonKernelManager, allow_errors=True,
                                     extra_arguments=["--IPKernelApp.log_level=ERROR"],
                                     resources={"metadata": {"path": workdir}})
        self.client.student_cells = n_student
        self.pidfile = pidfile

    async def start(self) -> None:
        self.client.km = self.client.create_kernel_manager()
        await self.client.async_start_new_kernel(env=_kernel_env())
        await self.client.async_start_new_kernel_client()
        if self.pidfile is not None and (pid := _kernel_pid(self.client)):
            self.pidfile.write_text(str(pid), encoding="utf-8")

    async def stop(self) -> None:
        try:
            await self.client._async_cleanup_kernel()
        except Exception:  # a dead kernel may not clean up politely
            pass

    async def run(self, index: int, timeout: float) -> str:
        """Run cell ``index``: ``"ok"``, ``"error"``, ``"timeout"`` (interrupted, kernel alive) or ``"dead"``."""
        cell = self.client.nb.cells[index]
        self.client.timeout = max(1, int(timeout))
        try:
            await self.client.async_execute_cell(cell, index)
        except CellTimeoutError:
            return "timeout" if await self.interrupt(index) else "dead"
        except DeadKernelError:
            return "dead"
        return "error" if _error_text(cell) else "ok"

    async def interrupt(self, index: int) -> bool:
        """Interrupt the cell running at ``index``; ``True`` when the kernel answers again within the grace time.

        The probe (``pass``) takes the interrupted cell's place in the grader's copy of the notebook.
        """
        try:
            await self.client.km.interrupt_kernel()
            probe = nbformat.v4.new_code_cell("pass")
            self.client.timeout = int(INTERRUPT_GRACE_S)
            await self.client.async_execute_cell(probe, index)
            return True
        except (CellTimeoutError, DeadKernelError, RuntimeError):
            return False


async def _grade(notebook: nbformat.NotebookNode, exercises: list[Exercise], result: SubmissionResult,
                 timeout: float, pidfile: Path | None) -> None:
    start = time.monotonic()
    deadline = start + timeout
    student_deadline = deadline - CHECK_SHARE * timeout
    code = [i for i, c in enumerate(notebook.cells) if c.get("cell_type") == "code" and c.get("source", "").strip()]
    skip: set[int] = set()
    for i in code:  # an unchanged check cell of the student edition: the grader runs its own
        meta = notebook.cells[i].get("metadata", {}).get(KEY, {})
        if meta.get("role") == "check" and meta.get("source_sha256") == source_hash(notebook.cells[i].source):
            skip.add(i)
    n_student = len(notebook.cells)
    sockets = tempfile.mkdtemp(prefix="mpcbook-grade-")
    with tempfile.TemporaryDirectory(prefix="mpcbook-submission-") as workdir:
        session, restarts, done = None, 0, set()
        pending = list(range(len(exercises)))
        while True:
            session = _Session(notebook, n_student, workdir, pidfile)
            try:
                await session.start()
            except Exception as err:  # the kernel did not start: nothing more can run
                result.notes.append(f"the kernel did not start ({type(err).__name__}: {err})")
                break
            alive = True
            for i in code:
                if i in skip or (i in done and restarts == 0):
                    continue
                remaining = student_deadline - time.monotonic()
                if remaining <= 0:
                    result.notes.append(f"cell {i} was not run: the student cells reached their share of the time "
                                        "limit")
                    skip.add(i)
                    continue
                outcome = await session.run(i, min(remaining, CELL_SHARE * timeout))
                if outcome == "error" and i not in done:
                    result.notes.append(f"cell {i} raised {_error_text(notebook.cells[i])}")
                elif outcome == "timeout":
                    result.notes.append(f"cell {i} ran longer than allowed "
                                        f"({min(remaining, CELL_SHARE * timeout):.0f} s) and was interrupted")
                    skip.add(i)
                elif outcome == "dead":
                    result.notes.append(f"cell {i} stopped the kernel; it was skipped and the kernel restarted")
                    skip.add(i)
                    alive = False
                    break
                done.add(i)
            while alive and pending:
                j = pending[0]
                exercise = exercises[j]
                share = (deadline - time.monotonic()) / len(pending)
                token = secrets.token_hex(16)
                address = os.path.join(sockets, f"exercise-{j}.sock")
                server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                server.bind(address)
                server.listen(1)
                cell = nbformat.v4.new_code_cell(grader_cell(exercise.number, address, token))
                notebook.cells.append(cell)
                session.client.timeout = max(1, int(share + INTERRUPT_GRACE_S))
                cell_task = asyncio.ensure_future(session.client.async_execute_cell(cell, len(notebook.cells) - 1))
                loop = asyncio.get_running_loop()
                status, message = await loop.run_in_executor(None, _remote_check, server, token, exercise,
                                                             time.monotonic() + share, _kernel_pid(session.client))
                server.close()
                os.unlink(address)
                try:
                    await cell_task
                except (CellTimeoutError, DeadKernelError):  # stuck beyond the interrupt, or dead: a new kernel
                    alive = False
                if status == "crashed":
                    alive = False
                points = exercise.points if status == "passed" else 0.0
                result.exercises[exercise.number] = ExerciseResult(status, points, exercise.points, message)
                pending.pop(0)
                if not alive:
                    result.notes.append(f"the kernel had to be restarted after exercise {exercise.number}'s check")
            await session.stop()
            if not pending:
                break
            restarts += 1
            if restarts > MAX_RESTARTS or time.monotonic() >= deadline:
                break
        for j in pending:
            exercise = exercises[j]
            why = "the time limit was reached" if time.monotonic() >= deadline else "the kernel kept dying"
            result.exercises[exercise.number] = ExerciseResult("not graded", 0.0, exercise.points,
                                                               f"Not checked: {why} before its turn.")
    os.rmdir(sockets)


def grade_notebook(path: Path | str, submission: str | None = None, timeout: float = 600.0,
                   chapter: str | None = None, pidfile: Path | None = None) -> SubmissionResult:
    """Grade one submitted notebook (see the module notes); never raises for a broken submission.

    Parameters
    ----------
    path : path-like
        The ``.ipynb`` file.
    submission : str, optional
        Its name in the grades (the file's stem when ``None``).
    timeout : float
        Wall-time limit of the whole notebook, s.
    chapter : str, optional
        ``"chNN"`` to grade it as, whatever its metadata says.
    pidfile : Path, optional
        Where to write the kernel's process id (so that the caller can kill it).
    """
    path = Path(path)
    start = time.monotonic()
    result = SubmissionResult(submission or path.stem, str(path))
    notebook, problem = read_submission(path)
    if notebook is None:
        result.status = problem
    else:
        asked = notebook.get("metadata", {}).get("kernelspec", {}).get("name")
        if asked not in (None, "python3"):
            result.notes.append(f"the notebook asks for the kernel {asked!r}; it was run with Python 3")
        found = detect_chapter(notebook)
        if chapter and found and found != chapter:
            result.notes.append(f"the notebook looks like {found}; graded as {chapter} as asked")
        result.chapter = chapter or found
        if result.chapter is None:
            result.status = "not graded: no exercise of the chapters is defined in it"
        else:
            result.flags = _flags(notebook)
            exercises = [e for e in EXERCISES.values() if e.chapter == result.chapter]
            asyncio.run(_grade(notebook, exercises, result, timeout, pidfile))
    result.seconds = round(time.monotonic() - start, 2)
    return result


def main(argv: list[str] | None = None) -> int:
    """``python -m mpcbook.course.runner``: grade one notebook and write its result as JSON."""
    parser = argparse.ArgumentParser(prog="python -m mpcbook.course.runner", description=__doc__.split("\n\n")[0])
    parser.add_argument("submission", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="where to write the result (JSON)")
    parser.add_argument("--name", default=None, help="the submission's name in the grades")
    parser.add_argument("--timeout", type=float, default=600.0, help="time limit of the notebook, s")
    parser.add_argument("--chapter", default=None, help="grade as this chapter (chNN)")
    parser.add_argument("--pidfile", type=Path, default=None, help="write the kernel's process id here")
    args = parser.parse_args(argv)
    result = grade_notebook(args.submission, args.name, args.timeout, args.chapter, args.pidfile)
    tmp = args.out.with_suffix(".part")
    tmp.write_text(json.dumps(result.to_dict(), indent=1), encoding="utf-8")
    tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
