"""Shared machinery of the exercise checks: seeded cases, the guarded call, plain-words comparison.

A chapter's check (for example :func:`mpcbook.exercises.check_lpv_matrices`) calls the
student's function on seeded cases and compares the answer with values it computes
*independently* of the code the exercise asks for: identities and properties the answer
must satisfy, another formulation (SciPy, CasADi's derivatives, cases built so that the
answer is known), or stored values (:mod:`._data`). It either returns a
:class:`CheckResult` (passed) or raises :class:`ExerciseFailure` whose message says, in
one short paragraph, which case, which term or entry and by how much the answer is wrong
before it gives a hint. A stub that still raises ``NotImplementedError`` raises
:class:`ExerciseNotAttempted`, and :func:`run_check` prints a note instead, so a chapter
with unfilled stubs still executes top to bottom.

Every call of the student's function goes through :func:`call_student`, which runs it
under the exercise's call guard (:mod:`._guard`).

Writing a new check::

    from ._checks import CheckResult, assert_close, call_student, seeded_rng
    from ._registry import Exercise, exercise_check

    EXERCISES = (Exercise("9.1", "something", "my_something", "check_something", points=2,
                          forbidden=("mpcbook.somewhere.something",)),)

    @exercise_check
    def check_something(student_function, seed=0, cases=50) -> CheckResult:
        rng = seeded_rng(seed)
        for case in range(cases):
            x = rng.uniform(-1, 1, 3)
            got = call_student(student_function, x, what="something(x)")
            assert_close(got, property_of(x), what="something(x)", case=f"case {case}, x = {x}")
        return CheckResult("check_something", cases, seed)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..params import INPUT_NAMES, STATE_NAMES, VehicleParams
from ._guard import watch
from ._results import CheckResult, ExerciseFailure, ExerciseNotAttempted, paragraph

__all__ = [
    "ExerciseFailure",
    "ExerciseNotAttempted",
    "CheckResult",
    "seeded_rng",
    "random_states",
    "random_inputs",
    "random_vehicles",
    "vehicle_text",
    "TABLE_I",
    "cars_for_cases",
    "state_case",
    "call_student",
    "as_array",
    "assert_close",
    "describe",
    "run_check",
    "STATE_NAMES",
    "INPUT_NAMES",
    "DERIVATIVE_NAMES",
]

#: Names of the rows of ``z_dot = f(z, u)`` (eq. 3), for messages about a wrong entry.
DERIVATIVE_NAMES: tuple[str, ...] = tuple(f"{name}_dot" for name in STATE_NAMES)


def seeded_rng(seed: int) -> np.random.Generator:
    """The case generator of every check: NumPy's PCG64 seeded with ``seed``."""
    return np.random.default_rng(seed)


def random_states(rng: np.random.Generator, n: int, vx: tuple[float, float] = (1.0, 40.0),
                  position: float = 200.0) -> np.ndarray:
    """``n`` random states ``[X, Y, vx, vy, psi, omega]`` (m, m, m/s, m/s, rad, rad/s).

    ``vx`` is uniform in the given range (m/s), ``vy`` in [-5, 5] m/s, ``psi`` in
    [-2 pi, 2 pi] rad, ``omega`` in [-2, 2] rad/s, positions in [-position, position] m.
    """
    return np.column_stack([
        rng.uniform(-position, position, n),
        rng.uniform(-position, position, n),
        rng.uniform(vx[0], vx[1], n),
        rng.uniform(-5.0, 5.0, n),
        rng.uniform(-2.0 * np.pi, 2.0 * np.pi, n),
        rng.uniform(-2.0, 2.0, n),
    ])


def random_inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random inputs ``[delta, a]`` inside Table II's bounds (rad, m/s^2)."""
    return np.column_stack([rng.uniform(-0.59, 0.59, n), rng.uniform(-6.0, 2.0, n)])


def random_vehicles(rng: np.random.Generator, n: int) -> list[VehicleParams]:
    """``n`` seeded cars unlike Table I: wheelbase 2.2-3.2 m, the centre of gravity at 35-65 % of it,
    mass 900-2600 kg, yaw inertia ``m k^2`` with ``k`` in 1.0-1.6 m, stiffnesses 60-250 kN/rad.

    The checks of model-dependent exercises pass these to the student's function beside
    Table I, so that no function prebuilt for Table I's car can answer them.
    """
    cars = []
    for _ in range(n):
        L, share = rng.uniform(2.2, 3.2), rng.uniform(0.35, 0.65)
        m = rng.uniform(900.0, 2600.0)
        cars.append(replace(VehicleParams(), l_f=share * L, l_r=(1.0 - share) * L, m=m,
                            I_z=m * rng.uniform(1.0, 1.6) ** 2, C_af=rng.uniform(6e4, 2.5e5),
                            C_ar=rng.uniform(6e4, 2.5e5)))
    return cars


#: Table I's car.
TABLE_I = VehicleParams()


def cars_for_cases(rng: np.random.Generator, cases: int) -> list[VehicleParams]:
    """The car of each case: Table I for the even cases, eight seeded other cars in turn for the odd ones."""
    others = random_vehicles(rng, 8)
    return [TABLE_I if i % 2 == 0 else others[(i // 2) % len(others)] for i in range(cases)]


def state_case(z: np.ndarray, u: np.ndarray, car: VehicleParams, i: int) -> str:
    """``case i: z = [...], u = [...], <car>`` for a message."""
    return f"case {i}: z = [{describe(z, STATE_NAMES)}], u = [{describe(u, INPUT_NAMES)}], {vehicle_text(car)}"


def vehicle_text(params: VehicleParams) -> str:
    """``"Table I"`` or the parameters of another car, for a message."""
    if params == TABLE_I:
        return "Table I"
    return (f"a car with m = {params.m:.0f} kg, I_z = {params.I_z:.0f} kg m^2, l_f = {params.l_f:.3f} m, "
            f"l_r = {params.l_r:.3f} m, C_af = {params.C_af:.4g} N/rad, C_ar = {params.C_ar:.4g} N/rad")


def describe(values: Any, names: Sequence[str] | None = None) -> str:
    """A short readable form of a vector, e.g. ``X=1.2, Y=-3, vx=10``."""
    v = np.atleast_1d(np.asarray(values, dtype=float))
    if names is not None and len(names) == v.size:
        return ", ".join(f"{n}={x:.4g}" for n, x in zip(names, v, strict=True))
    return np.array2string(v, precision=4, separator=", ")


def call_student(function: Callable[..., Any], *args: Any, what: str) -> Any:
    """Call the student's function under the exercise's call guard, translating its exceptions.

    ``NotImplementedError`` becomes :class:`ExerciseNotAttempted`; a call into a package
    function the exercise forbids raises the guard's :class:`ExerciseFailure`; any other
    exception becomes :class:`ExerciseFailure` naming the call ``what`` and the original error.
    """
    if not callable(function):
        raise ExerciseFailure(f"expected a function for {what}, got {type(function).__name__}")
    try:
        return watch(function, *args)
    except ExerciseFailure:
        raise
    except NotImplementedError as err:
        raise ExerciseNotAttempted(f"{what} is not implemented yet (it raised NotImplementedError)") from err
    except TypeError as err:
        raise ExerciseFailure(f"{what} raised TypeError: {err}. Check that your function takes the arguments "
                              "the exercise statement lists, in that order.") from err
    except Exception as err:  # the student's bug, reported rather than crashing the check
        raise ExerciseFailure(f"{what} raised {type(err).__name__}: {err}") from err


def as_array(value: Any, shape: tuple[int, ...], what: str, hint: str = "") -> np.ndarray:
    """Convert a student's answer to a float array of the given shape, or explain why not."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ExerciseFailure(f"{what} should be a numeric array, got {type(value).__name__} "
                              f"({err})") from err
    if arr.shape != shape:
        if len(shape) <= 1 and arr.size == int(np.prod(shape)):  # (n, 1), (1, n) or [x] for a scalar
            arr = arr.reshape(shape)
        else:
            msg = f"{what} has shape {arr.shape}, expected {shape}"
            raise ExerciseFailure(f"{msg}. {hint}" if hint else msg)
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        where = f" at entry {list(bad)}" if bad else ""
        raise ExerciseFailure(f"{what} contains a non-finite value ({arr[bad]}){where}")
    return arr


def _entry_name(index: tuple[int, ...], row_names: Sequence[str] | None,
                col_names: Sequence[str] | None) -> str:
    if not index:
        return "the value"
    label = f"entry {list(index)}" if len(index) > 1 else f"entry {index[0]}"
    parts = []
    if row_names is not None and index[0] < len(row_names):
        parts.append(f"row {row_names[index[0]]}")
    if col_names is not None and len(index) > 1 and index[1] < len(col_names):
        parts.append(f"column {col_names[index[1]]}")
    return f"{label} ({', '.join(parts)})" if parts else label


def assert_close(got: Any, expected: Any, *, what: str, case: str = "", rtol: float = 1e-9,
                 atol: float = 1e-12, row_names: Sequence[str] | None = None,
                 col_names: Sequence[str] | None = None, hint: str = "") -> np.ndarray:
    """Compare a student's array with the expected one and say which entry is wrong.

    Parameters
    ----------
    got, expected : array_like
        The student's answer and the correct value (same shape).
    what : str
        What the array is, e.g. ``"A_c(p)"``.
    case : str
        The seeded case, described for the student.
    rtol, atol : float
        ``|got - expected| <= atol + rtol |expected|`` entry-wise.
    row_names, col_names : sequence of str, optional
        Names of rows (or vector entries) and columns for the message.
    hint : str
        Appended to the message on failure.

    Returns
    -------
    numpy.ndarray
        ``got`` as a float array (when it agrees).
    """
    expected = np.asarray(expected, dtype=float)
    arr = as_array(got, expected.shape, what)
    ratio = np.abs(arr - expected) / (atol + rtol * np.abs(expected))
    bad = ratio > 1.0
    if np.any(bad):
        # report the worst entry relative to its tolerance
        index = tuple(int(i) for i in np.unravel_index(np.argmax(ratio), expected.shape))
        n_bad = int(np.count_nonzero(bad))
        msg = (f"{what}: {_entry_name(index, row_names, col_names)} is {arr[index]:.6g}, expected "
               f"{expected[index]:.6g} (off by {arr[index] - expected[index]:+.3g}"
               + (f"; {n_bad} of {expected.size} entries wrong)" if expected.size > 1 else ")"))
        if case:
            msg += f" for {case}"
        raise ExerciseFailure(f"{msg}. {hint}" if hint else msg)
    return arr


def run_check(check: Callable[..., CheckResult], student_function: Callable[..., Any],
              **kwargs: Any) -> CheckResult | None:
    """Run a check from a chapter cell and print one short paragraph: passed, not attempted, or what is wrong.

    Returns the :class:`CheckResult` when the answer passes and ``None`` otherwise; a wrong
    answer prints the check's explanation, never a traceback.
    """
    exercise = getattr(check, "exercise", None)
    label = f"exercise {exercise.number}" if exercise else check.__name__
    try:
        result = check(student_function, **kwargs)
    except ExerciseNotAttempted as err:
        off = f" While it runs your function, the check switches off {', '.join(exercise.forbidden)}." \
            if exercise else ""
        print(paragraph(f"{err}. Fill in the function in the cell above, run it, then run this cell again "
                        f"(it calls mpcbook.exercises.{check.__name__}).{off}", f"Not attempted yet ({label}): "))
        return None
    except ExerciseFailure as err:
        print(paragraph(str(err), f"NOT YET ({label}): "))
        return None
    print(paragraph(str(result)))
    return result
