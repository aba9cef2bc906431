"""The call guard: while a check runs an answer, the package's own code for it is switched off, however reached."""

import importlib.util
import sys
import threading
import types

import numpy as np
import pytest

import mpcbook.lpv
from mpcbook.course.solutions import load_solutions
from mpcbook.exercises import CHECKS, EXERCISES, ForbiddenCall, check_dynamics, check_lpv_matrices
from mpcbook.exercises._guard import GuardTampered, compile_rules, forbid_folders, guarding, remote_calls, watch
from mpcbook.lpv import continuous_matrices
from mpcbook.params import VehicleParams

solution = load_solutions("ch02")


def test_every_check_has_one_table_entry_and_every_entry_resolves():
    entries = {e.check: e for e in EXERCISES.values()}
    assert sorted(entries) == sorted(name for names in CHECKS.values() for name in names)
    assert len({e.answer for e in EXERCISES.values()}) == len(EXERCISES)
    for exercise in EXERCISES.values():
        assert exercise.forbidden and exercise.points > 0
        rules = compile_rules(exercise.forbidden)  # raises ImportError when a path no longer exists
        assert rules.files or rules.folders or rules.names


def test_a_stale_table_entry_is_a_clear_error():
    with pytest.raises(ImportError, match=r"names 'mpcbook\.lpv\.no_such_function', but mpcbook\.lpv has no "
                                          r"'no_such_function'"):
        compile_rules(("mpcbook.lpv.no_such_function",))
    with pytest.raises(ImportError, match="not an importable module path"):
        compile_rules(("nowhere.at_all",))


def test_a_copy_of_the_function_object_is_caught():
    clone = types.FunctionType(continuous_matrices.__code__, continuous_matrices.__globals__, "clone")
    with pytest.raises(ForbiddenCall, match="called mpcbook.lpv.continuous_matrices"):
        check_lpv_matrices(lambda p, params: clone(p, params))


def test_the_module_attribute_and_a_reloaded_module_are_caught():
    fresh = importlib.util.module_from_spec(importlib.util.find_spec("mpcbook.lpv"))
    fresh.__spec__.loader.exec_module(fresh)  # a second copy of the module: other objects, the same code location
    assert fresh.continuous_matrices is not continuous_matrices
    for borrowed in (lambda p, params: mpcbook.lpv.continuous_matrices(p, params),
                     lambda p, params: fresh.continuous_matrices(p, params)):
        with pytest.raises(ForbiddenCall, match="called mpcbook.lpv.continuous_matrices"):
            check_lpv_matrices(borrowed)


def test_catching_the_refusal_and_calling_again_still_fails():
    def persistent(p, params):
        for _ in range(3):
            try:
                return continuous_matrices(p, params)
            except Exception:
                pass
        return solution.lpv_matrices(p, params)

    with pytest.raises(ForbiddenCall, match="called mpcbook.lpv.continuous_matrices"):
        check_lpv_matrices(persistent)


def test_a_call_through_another_package_function_is_caught():
    from mpcbook.metrics import dense_path

    def through_metrics(z, u, params):  # the plant's derivative from a tiny step of the accurate integrator
        states = dense_path(np.array([z]), np.array([u]), 1e-9)
        return (states[-1] - z) / 1e-9

    with pytest.raises(ForbiddenCall, match=r"called mpcbook\.(model|metrics)\.\S+ \(mpcbook\.model\)"):
        check_dynamics(through_metrics)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the refused call, in the thread
def test_a_call_from_another_thread_is_caught():
    def threaded(p, params):
        out = {}
        worker = threading.Thread(target=lambda: out.setdefault("m", continuous_matrices(p, params)))
        worker.start()
        worker.join()
        return out.get("m", solution.lpv_matrices(p, params))

    with pytest.raises(ForbiddenCall, match="called mpcbook.lpv.continuous_matrices"):
        check_lpv_matrices(threaded)


def test_switching_the_tracer_off_is_reported():
    def unguarded(p, params):
        sys.settrace(None)
        return continuous_matrices(p, params)

    with pytest.raises(GuardTampered, match=r"changed Python's trace function \(sys\.settrace\)"):
        check_lpv_matrices(unguarded)


def test_a_cached_result_is_recomputed_under_the_guard():
    """lru_cache'd functions of a forbidden module are emptied, so a cache hit cannot hide the call."""
    from mpcbook.model import rk4_function

    rk4_function(2, VehicleParams())  # cached before the check

    def from_the_cache(z, u, params):
        rk4_function(2, params)
        return load_solutions_dynamics(z, u, params)

    with pytest.raises(ForbiddenCall, match=r"called mpcbook\.model\.rk4_function"):
        check_dynamics(from_the_cache)


_ch01 = load_solutions("ch01")


def load_solutions_dynamics(z, u, params):
    return _ch01.dynamics(z, u, params)


def test_the_guard_leaves_no_trace_behind():
    def tracer(frame, event, arg):
        return None

    sys.settrace(tracer)
    try:
        with pytest.raises(ForbiddenCall):
            check_lpv_matrices(lambda p, params: continuous_matrices(p, params))
        assert sys.gettrace() is tracer  # the tracer that was set before is back
    finally:
        sys.settrace(None)
    A, _ = continuous_matrices([10.0, 0.0, 0.0, 0.0])  # and the package works again outside the check
    assert A.shape == (6, 6)


def test_remote_calls_leave_the_guard_to_the_other_side():
    with guarding("2.1", EXERCISES["2.1"].forbidden):
        with pytest.raises(ForbiddenCall):
            watch(continuous_matrices, [10.0, 0.0, 0.0, 0.0])
        with remote_calls():
            A, _ = watch(continuous_matrices, [10.0, 0.0, 0.0, 0.0])
    assert A[4, 5] == 1.0


def test_forbidden_folders_cover_any_code_under_them(tmp_path):
    helper = tmp_path / "borrowed.py"
    helper.write_text("def answer(p, params):\n    return None\n", encoding="utf-8")
    spec = importlib.util.spec_from_file_location("borrowed_helper", helper)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    forbid_folders(tmp_path)
    try:
        with pytest.raises(ForbiddenCall, match=rf"called borrowed_helper\.answer \(code under {tmp_path}\)"):
            check_lpv_matrices(module.answer)
    finally:
        forbid_folders()
    assert check_lpv_matrices(solution.lpv_matrices).passed  # the solutions folder is allowed outside grading
