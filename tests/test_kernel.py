"""The compiled kernels: the same numbers as the NumPy evaluation of the same functions, cached, VM or C."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbook.controllers.algorithm1 import Algorithm1
from mpcbook.controllers.base import ControlProblem
from mpcbook.controllers.kernel import Kernel
from mpcbook.controllers.lpvmpc import LPVMPC
from mpcbook.scenario import load_scenario

FIELDS = ("origin", "z0", "A", "B", "c", "z_ref", "u_prev", "box", "road_normal", "road_upper", "road_lower",
          "obs_a", "obs_b", "obs_c", "schedule", "trust_states", "trust_inputs")


def with_mpc(problem, **changes):
    return ControlProblem(**{**problem.__dict__, "mpc": problem.mpc.with_(**changes)})


def assert_same_qp(a, b, tol=1e-12):
    for name in FIELDS:
        x, y = np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float)
        assert x.shape == y.shape, name
        np.testing.assert_allclose(x, y, rtol=tol, atol=tol * (1 + np.abs(y).max(initial=0)), err_msg=name)
    np.testing.assert_array_equal(a.obs_active, b.obs_active)


@pytest.mark.parametrize("name, changes", [
    ("paper-obstacle", {}),
    ("paper-obstacle", {"embedding": "secant", "obstacle_constraint": "hard"}),
    ("paper-obstacle", {"embedding": "ltv", "scheduling_iterations": 2, "schedule_relaxation": 0.0}),
    ("paper-obstacle", {"embedding": "sinc", "trust_region": 0.05, "sampling_margin": False}),
    ("paper-obstacle", {"initial_schedule": "reference", "path_margin": False}),
    ("tests/scenarios/two-obstacles.toml", {}),
    ("tests/scenarios/blocked-road.toml", {"brake_for_blockage": False}),
])
def test_the_kernel_computes_the_numpy_numbers_on_every_qp_of_a_closed_loop(name, changes):
    """Every QP (first, re-scheduled, retried) of 70 samples: kernel and NumPy agree to rounding."""
    sc = load_scenario(name)
    problem = with_mpc(sc.control_problem(), **changes)
    ctrl = LPVMPC(problem, solver="osqp-sparse")
    assert ctrl.algorithm.kernel is not None
    numpy_algorithm = Algorithm1(problem, compiled=False)
    compared = {"plan": 0, "reschedule": 0, "reference": 0}
    errors = []  # (the policy turns an exception inside a step into a fallback: collect them)
    original = ctrl.algorithm.data

    def data(k, z, u_prev, states=None, inputs=None, reference=False):
        reference_schedule = reference
        for attr in ("plan_states", "plan_inputs", "used_schedule"):
            setattr(numpy_algorithm, attr, getattr(ctrl.algorithm, attr))
        try:
            got = original(k, z, u_prev, states, inputs, reference_schedule)
            want = numpy_algorithm.data(k, z, u_prev, states, inputs, reference_schedule)
            assert_same_qp(got, want)
        except Exception as err:  # noqa: BLE001 - reported below
            errors.append(f"k = {k}: {type(err).__name__}: {err}")
            raise
        compared["reschedule" if states is not None else "reference" if reference_schedule else "plan"] += 1
        return got

    ctrl.algorithm.data = data
    z, u = sc.initial_state.copy(), np.zeros(2)
    for k in range(70):
        out = ctrl.step(k, z, u)
        z, u = out.predicted_states[1], out.u
    assert not errors, errors[0]
    assert compared["plan"] == 70
    if problem.mpc.scheduling_iterations > 1:
        assert compared["reschedule"] > 0


def test_a_retry_on_the_reference_schedule_is_computed_alike():
    sc = load_scenario("paper-obstacle")
    alg, ref = Algorithm1(sc.control_problem()), Algorithm1(sc.control_problem(), compiled=False)
    z = sc.initial_state + np.array([0.1, 0.2, 0.3, 0.05, 0.01, 0.02])
    for algorithm in (alg, ref):
        algorithm.data(0, z, np.array([0.02, 0.1]))
    assert_same_qp(alg.data(1, z, np.zeros(2), reference=True), ref.data(1, z, np.zeros(2), reference=True))


@pytest.mark.slow  # the C compiler: about 8 s
def test_compiled_and_virtual_machine_give_the_same_numbers_and_a_cached_library_is_reused(tmp_path, monkeypatch):
    """The C build (when a compiler is on the machine) equals CasADi's VM; a second controller reuses the library."""
    from mpcbook.controllers import kernel

    if kernel.compiler() is None and not __import__("shutil").which("cc"):
        pytest.skip("no C compiler on this machine: kernels run in CasADi's virtual machine")
    monkeypatch.setenv("MPCBOOK_CACHE", str(tmp_path))
    monkeypatch.setenv("MPCBOOK_COMPILE", "1")
    sc = load_scenario("paper-obstacle")
    problem = sc.control_problem()
    builds = Kernel.builds
    fast = LPVMPC(problem, solver="daqp")
    assert fast.algorithm.kernel.compiled and Kernel.builds == builds + 1  # one fused kernel
    again = LPVMPC(problem, solver="daqp")
    assert again.algorithm.kernel.compiled and Kernel.builds == builds + 1  # from the cache
    assert list((tmp_path / "kernels").glob("*.so"))
    monkeypatch.setenv("MPCBOOK_COMPILE", "0")
    slow = LPVMPC(problem, solver="daqp")
    assert not slow.algorithm.kernel.compiled
    z, u = sc.initial_state.copy(), np.zeros(2)
    for k in range(60):
        a, b = fast.step(k, z, u), slow.step(k, z, u)
        np.testing.assert_allclose(a.predicted_states, b.predicted_states, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.last_qp.flat, slow.last_qp.flat, rtol=1e-13, atol=1e-12)
        z, u = a.predicted_states[1], a.u


def test_the_zero_order_hold_runs_in_numpy():
    sc = load_scenario("paper-obstacle")
    problem = with_mpc(sc.control_problem(), discretization="zoh")
    assert Algorithm1(problem).kernel is None
    with pytest.raises(ValueError, match="discretization"):
        from mpcbook.controllers.kernel import StageKernel

        StageKernel(Algorithm1(problem, compiled=False))
