"""What the grader's own cell runs inside a student's kernel: :func:`serve` the student's function.

The grader appends one cell per exercise after the student's cells. The cell forgets every
mpcbook module the notebook imported (so a patched check or guard does not survive), imports
this module afresh and calls :func:`serve`: it connects to the grader's socket, and for each
call the grader sends, runs the student's function under the exercise's call guard and
sends back the value (or what went wrong) as JSON (:mod:`.wire`). The check itself, the
comparison and the points stay in the grader's process.
"""

from __future__ import annotations

import socket
import sys
import threading
from typing import Any

__all__ = ["serve", "grader_cell"]


def _tracing_state() -> str:
    """``""`` when Python's trace and profile hooks are the interpreter's own and unset, else why not."""
    for module, name in ((sys, "settrace"), (sys, "gettrace"), (sys, "setprofile"), (sys, "getprofile")):
        function = getattr(module, name, None)
        if getattr(function, "__self__", None) is not sys or getattr(function, "__name__", "") != name:
            return f"the notebook replaced sys.{name}"
    for name in ("settrace", "gettrace"):
        code = getattr(getattr(threading, name, None), "__code__", None)
        if code is None or code.co_filename != threading.__file__:
            return f"the notebook replaced threading.{name}"
    if sys.gettrace() is not None or sys.getprofile() is not None:
        return "a trace or profile function (a debugger, a profiler, or the notebook's own) is active in the kernel"
    return ""


def _text(err: BaseException) -> str:
    try:
        return str(err)[:2000]
    except Exception:  # a student's exception whose __str__ fails
        return "(its message could not be printed)"


def serve(number: str, namespace: dict[str, Any], address: str, token: str) -> None:
    """Run the answer to exercise ``number`` (looked up in ``namespace``) for the grader at ``address``.

    Parameters
    ----------
    number : str
        The exercise, e.g. ``"2.1"``.
    namespace : dict
        The notebook's globals.
    address : str
        Path of the grader's Unix socket.
    token : str
        The grader's token for this exercise, sent back first.
    """
    from ..exercises import EXERCISES
    from ..exercises._guard import forbid_folders, guarding, watch
    from ..exercises._results import ExerciseFailure
    from . import wire
    from .solutions import SOLUTIONS_DIR

    exercise = EXERCISES[number]
    function = namespace.get(exercise.answer)
    state = "missing" if function is None else ("ok" if callable(function) else type(function).__name__)
    tampered = _tracing_state()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(address)
    try:
        wire.send_reply(sock, {"hello": token, "answer": state, "tampered": tampered})
        if state != "ok" or tampered:
            return
        if SOLUTIONS_DIR.is_dir():  # grading happens in the instructors' checkout: its solutions are off limits
            forbid_folders(SOLUTIONS_DIR)
        with guarding(exercise.number, exercise.forbidden):
            while True:
                try:
                    message = wire.recv_call(sock)
                except EOFError:
                    return
                if message[0] != "call":
                    return
                _, seq, args = message
                try:
                    value = watch(function, *args)
                except ExerciseFailure as err:  # a forbidden call, or the guard switched off
                    reply = {"seq": seq, "kind": "failure", "type": type(err).__name__, "message": _text(err)}
                except NotImplementedError as err:
                    reply = {"seq": seq, "kind": "not implemented", "message": _text(err)}
                except KeyboardInterrupt:  # the grader's time limit: say so, then stop serving
                    wire.send_reply(sock, {"seq": seq, "kind": "interrupted"})
                    return
                except BaseException as err:  # the student's bug, SystemExit included
                    reply = {"seq": seq, "kind": "raised", "type": type(err).__name__, "message": _text(err)}
                else:
                    reply = {"seq": seq, "kind": "value", "value": wire.encode(value)}
                try:
                    wire.send_reply(sock, reply)
                except (TypeError, ValueError) as err:
                    wire.send_reply(sock, {"seq": seq, "kind": "raised", "type": "ValueError",
                                           "message": f"its value could not be sent to the grader ({_text(err)})"})
    finally:
        sock.close()


def grader_cell(number: str, address: str, token: str) -> str:
    """Source of the grader's cell for one exercise (appended after the student's cells)."""
    return (f"# mpcbook grader: exercise {number} (added by the grader; not part of the submission)\n"
            "import sys as _mpcbook_sys\n"
            "for _mpcbook_name in [_n for _n in list(_mpcbook_sys.modules) "
            "if _n == 'mpcbook' or _n.startswith('mpcbook.')]:\n"
            "    del _mpcbook_sys.modules[_mpcbook_name]\n"
            "from mpcbook.course.harness import serve as _mpcbook_serve\n"
            f"_mpcbook_serve({number!r}, globals(), {address!r}, {token!r})\n")
