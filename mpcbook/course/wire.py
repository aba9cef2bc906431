"""The grader's line to a student's kernel: framed messages over a Unix socket.

While the grader checks an exercise, the check runs in the grader's own process, not in the
student's kernel, so nothing the notebook did (patching NumPy, printing "10/10", replacing
the checks) reaches the comparison or the score. Each time the check calls the student's
function, the grader sends the arguments to the kernel, where :mod:`.harness` runs the
function under the exercise's call guard and sends back its value, or what went wrong.

Messages are length-prefixed. Grader to kernel: ``pickle`` (the kernel trusts the grader;
the arguments include mpcbook's parameter objects). Kernel to grader: JSON only, with NumPy
arrays as nested lists (:func:`encode`, :func:`decode`): the grader never unpickles what a
student's code produced.
"""

from __future__ import annotations

import json
import pickle
import socket
import struct
from typing import Any

import numpy as np

__all__ = ["send_bytes", "recv_bytes", "send_call", "recv_call", "send_reply", "recv_reply", "encode", "decode",
           "MAX_MESSAGE"]

#: Largest message either side accepts, bytes (a reply beyond it is the student's mistake).
MAX_MESSAGE = 64 * 2**20
_HEADER = struct.Struct("!Q")


def send_bytes(sock: socket.socket, payload: bytes) -> None:
    """Send one message (its length first)."""
    sock.sendall(_HEADER.pack(len(payload)) + payload)


def _exactly(sock: socket.socket, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = sock.recv(min(n - got, 2**20))
        if not chunk:
            raise EOFError("the other side closed the connection")
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def recv_bytes(sock: socket.socket) -> bytes:
    """Receive one message; :class:`EOFError` when the peer is gone, :class:`ValueError` when it is too long."""
    (length,) = _HEADER.unpack(_exactly(sock, _HEADER.size))
    if length > MAX_MESSAGE:
        raise ValueError(f"a message of {length} bytes (more than {MAX_MESSAGE})")
    return _exactly(sock, length)


def send_call(sock: socket.socket, message: tuple) -> None:
    """Grader to kernel: a pickled tuple such as ``("call", seq, args)`` or ``("done",)``."""
    send_bytes(sock, pickle.dumps(message))


def recv_call(sock: socket.socket) -> tuple:
    """The kernel's side of :func:`send_call`."""
    return pickle.loads(recv_bytes(sock))


def encode(value: Any, depth: int = 0) -> Any:
    """A student's return value as plain JSON data: numbers, strings, lists, arrays, type names.

    Arrays become ``{"array": nested lists, "dtype": kind}``, tuples ``{"tuple": [...]}``,
    anything else ``{"object": type name}`` (the check then explains what it expected).
    """
    if depth > 20:
        return {"object": "a structure nested too deeply"}
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)  # NaN and infinities travel as Python's JSON writes them
    if isinstance(value, (complex, np.complexfloating)):
        return {"complex": [float(value.real), float(value.imag)]}
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            return {"array": value.astype(float).tolist(), "shape": list(value.shape)}
        if value.dtype.kind == "c":
            return {"complex_array": [value.real.tolist(), value.imag.tolist()], "shape": list(value.shape)}
        return {"list": [encode(v, depth + 1) for v in value.ravel().tolist()], "shape": list(value.shape)}
    if isinstance(value, tuple):
        return {"tuple": [encode(v, depth + 1) for v in value]}
    if isinstance(value, list):
        return {"list": [encode(v, depth + 1) for v in value]}
    return {"object": type(value).__name__}


class _Opaque:
    """Stands in for a returned object the grader does not rebuild (its class name is kept)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return f"<{self.name}>"


def decode(data: Any) -> Any:
    """The grader's copy of an :func:`encode` d value: floats, arrays, tuples and lists again."""
    if isinstance(data, list):  # never produced by encode at the top level, but harmless
        return [decode(v) for v in data]
    if not isinstance(data, dict):
        return data
    if "array" in data:
        return np.array(data["array"], dtype=float).reshape(data["shape"])
    if "complex_array" in data:
        real, imag = data["complex_array"]
        return (np.array(real) + 1j * np.array(imag)).reshape(data["shape"])
    if "complex" in data:
        return complex(*data["complex"])
    if "tuple" in data:
        return tuple(decode(v) for v in data["tuple"])
    if "list" in data:
        items = [decode(v) for v in data["list"]]
        return np.array(items, dtype=object).reshape(data["shape"]) if "shape" in data else items
    if "object" in data:
        return _Opaque(str(data["object"]))
    return data


def send_reply(sock: socket.socket, reply: dict) -> None:
    """Kernel to grader: a JSON object such as ``{"seq": 3, "kind": "value", "value": ...}``."""
    send_bytes(sock, json.dumps(reply).encode("utf-8"))


def recv_reply(sock: socket.socket) -> dict:
    """The grader's side of :func:`send_reply` (a dict, or :class:`ValueError`)."""
    data = json.loads(recv_bytes(sock).decode("utf-8"))
    if not isinstance(data, dict):
        raise ValueError("a reply that is not a JSON object")
    return data
