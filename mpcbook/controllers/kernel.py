"""Compiled CasADi functions for the numbers of a sample: the fast backends of the LPVMPC and the RTI.

A step of the LPVMPC is a few hundred small array operations (Algorithm 1's schedule, eq. (12),
the rows of eq. (6) and (8), the path margin, condensing). Each NumPy call costs a microsecond or
more in Python, whatever the array's size, so the bookkeeping, not the QP, would dominate a step.
Here the same functions (:meth:`~.algorithm1.Algorithm1.numbers`, written once for NumPy and
CasADi, :mod:`mpcbook.arrays`) are evaluated on CasADi symbols, once, at construction; the
resulting expression graph becomes one ``casadi.Function`` per controller, which

* is **compiled to machine code** when a C compiler is found (``cc``/``gcc``; CasADi generates the
  C, the compiler builds a shared library, cached in ``$MPCBOOK_CACHE``, default
  ``~/.cache/mpcbook``, under a hash of the function, so a configuration compiles once per
  machine; a few seconds), and otherwise
* runs in **CasADi's virtual machine** (no compiler needed; slower, the same numbers).

``MPCBOOK_COMPILE=0`` forces the virtual machine. A function is called through CasADi's buffer
interface: the inputs are written into one NumPy array, the outputs land in another, and the
:class:`~.qp.StageQP` is made of views into it, so a call copies nothing it does not have to.
The tests check every kernel against the NumPy evaluation of the same functions.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from .qp import StageQP

__all__ = ["Kernel", "StageKernel", "stage_fields", "compiler", "cache_dir", "compiled_function"]

#: Compiler flags for the generated code.
CFLAGS = ("-O1", "-fPIC", "-shared")  # -O2 compiles 2.4x longer for the same speed (measured)


def cache_dir() -> Path:
    """Where compiled kernels are kept (``$MPCBOOK_CACHE`` or ``~/.cache/mpcbook``)."""
    root = os.environ.get("MPCBOOK_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "mpcbook")
    return Path(root) / "kernels"


def compiler() -> str | None:
    """The C compiler used for kernels, or ``None`` (no compiler, or ``MPCBOOK_COMPILE=0``)."""
    if os.environ.get("MPCBOOK_COMPILE", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def _shared_library(function: ca.Function, key: str) -> Path | None:
    """Generate, compile and cache ``function``'s C code; ``None`` when that is not possible."""
    cc = compiler()
    if cc is None:
        return None
    target = cache_dir() / f"{key}.so"
    if target.exists():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            source = Path(tmp) / f"{key}.c"
            cwd = os.getcwd()
            try:
                os.chdir(tmp)
                function.generate(source.name, {"with_header": False})
            finally:
                os.chdir(cwd)
            built = Path(tmp) / f"{key}.so"
            subprocess.run([cc, *CFLAGS, str(source), "-o", str(built)], check=True, capture_output=True,
                           timeout=600)
            Kernel.builds += 1
            os.replace(built, target)  # atomic: a concurrent process sees the whole library or none
    except (OSError, subprocess.SubprocessError):
        return None
    return target


def compiled_function(name: str, inputs: list, outputs: list) -> ca.Function:
    """``casadi.Function(name, inputs, outputs)`` as machine code when a C compiler is found, else itself.

    Compiled and cached like every kernel (under a hash of the function); the same numbers either way.
    Used for functions CasADi calls many times itself (the plant's RK4 step under ``mapaccum``).
    """
    draft = ca.Function(name, inputs, outputs)
    key = name + "_" + hashlib.sha256((draft.serialize() + ca.__version__).encode()).hexdigest()[:20]
    function = ca.Function(key, inputs, outputs)
    library = _shared_library(function, key)
    return ca.external(key, str(library)) if library is not None else function


class Kernel:
    """A ``casadi.Function`` of one flat input vector to one flat output vector, compiled when possible.

    Parameters
    ----------
    name : str
        What it computes (a prefix of the compiled function's name).
    x : casadi.SX or casadi.MX
        The input symbol (a column vector).
    y : casadi.SX or casadi.MX
        The output expression (a column vector), of the same kind.

    Attributes
    ----------
    compiled : bool
        Whether the function runs as machine code (else in CasADi's virtual machine).
    n_in, n_out : int
        Sizes of the input and output vectors.
    builds : int
        Class-wide count of C compilations (a cached library is not compiled again).
    """

    builds = 0

    def __init__(self, name: str, x: ca.SX | ca.MX, y: ca.SX | ca.MX) -> None:
        draft = ca.Function(name, [x], [ca.densify(y)])
        key = name + "_" + hashlib.sha256((draft.serialize() + ca.__version__).encode()).hexdigest()[:20]
        self.function = ca.Function(key, [x], [ca.densify(y)])
        self.n_in, self.n_out = x.numel(), y.numel()
        library = _shared_library(self.function, key)
        self.compiled = library is not None
        evaluated = ca.external(key, str(library)) if library is not None else self.function
        self._evaluated = evaluated  # keeps the library loaded
        self._buffer, self._trigger = evaluated.buffer()
        self.x = np.zeros(self.n_in)
        self._buffer.set_arg(0, memoryview(self.x))

    def __call__(self, x: np.ndarray | None = None) -> np.ndarray:
        """Evaluate on ``x`` (default: the input buffer :attr:`x` as filled); returns a new output array."""
        if x is not None:
            self.x[:] = x
        y = np.empty(self.n_out)
        self._buffer.set_res(0, memoryview(y))
        self._trigger()
        self._y = y  # the buffer points into y: keep it alive until the next call rebinds it
        return y


class Field:
    """One named block of a flat vector: ``vector[start:start + size].reshape(shape)``."""

    __slots__ = ("name", "shape", "start", "size", "_slice")

    def __init__(self, name: str, shape: tuple[int, ...], start: int) -> None:
        self.name, self.shape, self.start = name, tuple(shape), start
        self.size = int(np.prod(self.shape)) if self.shape else 1
        self._slice = slice(start, start + self.size)

    def view(self, vector: np.ndarray) -> np.ndarray:
        """The block as an array of :attr:`shape` sharing ``vector``'s memory."""
        return vector[self._slice].reshape(self.shape)


def field_layout(specs: list[tuple[str, tuple[int, ...]]]) -> dict[str, Field]:
    """Consecutive :class:`Field` blocks of the given shapes."""
    out, start = {}, 0
    for name, shape in specs:
        out[name] = Field(name, shape, start)
        start += out[name].size
    return out


def stage_fields(N: int, n_obs: int) -> dict[str, Field]:
    """The flat layout of a :class:`~.qp.StageQP` (every field, row-major), as the stage kernel writes it."""
    return field_layout([("origin", (2,)), ("z0", (6,)), ("A", (N, 6, 6)), ("B", (N, 6, 2)), ("c", (N, 6)),
                   ("z_ref", (N + 1, 6)), ("u_prev", (2,)), ("box", (4,)), ("road_normal", (N, 2)),
                   ("road_upper", (N,)), ("road_lower", (N,)), ("obs_a", (n_obs, N)), ("obs_b", (n_obs, N)),
                   ("obs_c", (n_obs, N)), ("obs_active", (n_obs, N)), ("schedule", (N, 4)),
                   ("trust_states", (N + 1, 3)), ("trust_inputs", (N,))])


def _entry(value, i: int):
    """Entry ``i`` of a symbolic vector over the steps; constants (numbers, 1 x 1) stay themselves."""
    if isinstance(value, ca.SX) and value.shape != (1, 1):
        return value[i]
    return value


class StageKernel:
    """:meth:`Algorithm1.numbers <mpcbook.controllers.algorithm1.Algorithm1.numbers>` as one compiled function.

    Parameters
    ----------
    algorithm : Algorithm1
        Its problem fixes the sizes, the options and the static obstacle data (Euler only).
    extra : object, optional
        A backend's own form of the QP, fused into the same function: an object with ``specs``
        (a list of ``(name, shape)``) and ``outputs(q)`` (CasADi expressions of the stage fields
        ``q``, by name), e.g. :class:`~.backends.condensed.CondensedQP`. Its outputs follow the
        stage fields in the flat vector and are read with :meth:`StageQP.block`. Fused, the
        backend's expressions see the model's structural zeros, and a step makes one call.
    """

    def __init__(self, algorithm, extra=None) -> None:
        problem = algorithm.problem
        mpc, N, n_obs = problem.mpc, problem.mpc.horizon, len(problem.obstacles)
        if mpc.discretization != "euler":
            raise ValueError("discretization: the compiled kernel holds the Euler model (eq. 13) only")
        self.N, self.n_obs = N, n_obs
        self.inputs = field_layout([("z", (6,)), ("u_prev", (2,)), ("z_ref", (N + 1, 6)), ("plan_states", (N + 1, 6)),
                                    ("plan_inputs", (N, 2)), ("used", (N, 4)), ("flags", (4,)),
                                    ("scene", algorithm.scene.shape)])
        x = ca.SX.sym("x", sum(f.size for f in self.inputs.values()))
        sym = {name: _sx_view(x, f) for name, f in self.inputs.items()}
        w, use_reference, has_plan, t = (sym["flags"][i] for i in range(4))
        n = algorithm.numbers(sym["z"], sym["u_prev"], sym["z_ref"], sym["plan_states"], sym["plan_inputs"],
                              sym["used"], w, use_reference, has_plan, t, sym["scene"])
        self.fields = stage_fields(N, n_obs)
        entries = {
            "origin": list(n.origin), "z0": list(n.z0),
            "A": [_entry(n.A.get((r, c), 0.0), i) for i in range(N) for r in range(6) for c in range(6)],
            "B": [_entry(n.B.get((r, c), 0.0), i) for i in range(N) for r in range(6) for c in range(2)],
            "c": [_entry(n.c.get(r, 0.0), i) for i in range(N) for r in range(6)],
            "z_ref": [n.z_ref[col][i] for i in range(N + 1) for col in range(6)],
            "u_prev": [sym["u_prev"][0], sym["u_prev"][1]], "box": list(n.box),
            "road_normal": [n.road[col][i] for i in range(N) for col in range(2)],
            "road_upper": [n.road[2][i] for i in range(N)], "road_lower": [n.road[3][i] for i in range(N)],
            "schedule": [n.p[col][i] for i in range(N) for col in range(4)],
            "trust_states": [n.trust_states[col][i] for i in range(N + 1) for col in range(3)],
            "trust_inputs": [n.trust_inputs[i] for i in range(N)],
        }
        for k, name in enumerate(("obs_a", "obs_b", "obs_c", "obs_active")):
            entries[name] = [_entry(row[k], i) for row in n.obstacles for i in range(N)]
        y = ca.vertcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for name in self.fields
                         for v in entries[name]])
        name = "mpcbook_stage"
        if extra is not None:
            out = extra.outputs({field.name: _sx_view(y, field) for field in self.fields.values()})
            start = y.numel()
            for spec_name, shape in extra.specs:
                self.fields[spec_name] = Field(spec_name, shape, start)
                start += self.fields[spec_name].size
            y = ca.vertcat(y, *[out[spec_name] for spec_name, _ in extra.specs])
            name = "mpcbook_fused"
        self.kernel = Kernel(name, x, y)
        self._views = {name: f.view(self.kernel.x) for name, f in self.inputs.items()}
        self._views["scene"][:] = algorithm.scene  # the scenario's numbers: the same at every sample

    @property
    def compiled(self) -> bool:
        """Whether the kernel runs as machine code."""
        return self.kernel.compiled

    def __call__(self, z: np.ndarray, u_prev: np.ndarray, z_ref: np.ndarray, plan_states: np.ndarray,
                 plan_inputs: np.ndarray, used: np.ndarray, w: float, use_reference: bool, has_plan: bool,
                 t: float) -> StageQP:
        """The :class:`~.qp.StageQP` of one sample (the arguments of ``Algorithm1.numbers``)."""
        v = self._views
        v["z"][:] = z
        v["u_prev"][:] = u_prev
        v["z_ref"][:] = z_ref
        v["plan_states"][:] = plan_states
        v["plan_inputs"][:] = plan_inputs
        v["used"][:] = used
        v["flags"][:] = (w, float(use_reference), float(has_plan), t)
        return StageQP.from_flat(self.kernel(), self.fields)


def _sx_view(x: ca.SX, field: Field):
    """The symbolic block of ``x``: a column for 1-D fields, a matrix (row-major in ``x``) for 2-D ones."""
    block = x[field.start:field.start + field.size]
    if len(field.shape) == 2:
        rows, cols = field.shape
        return ca.reshape(block, cols, rows).T  # row-major: entry (i, j) at i * cols + j
    return block
