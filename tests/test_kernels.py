"""The compiled sampled-data kernel (pfpa_blocks.sim.kernels) against the Python tick.

The kernel compiles the package's own functions, so for the same seed the two paths
must give the same run (to rounding): every controller x estimator x setting here, with
short runs. Also: which loops fall back to Python and why, and that importing the
package compiles (and imports) nothing.
"""
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.control import controllers
from pfpa_blocks.sim import discrete, kernels, sampled
from pfpa_blocks.model import blocks, physics, sensors
from pfpa_blocks.control.sensing import SensorSuite
from pfpa_blocks.model.valve import ValveDynamics
from pfpa_blocks.control.estimators import Estimator, tracker_step

TR1 = pb.Trajectory(freq_hz=1.0)
DURATION = 0.2


def _both(controller, **kw):
    kw = {"trajectory": TR1, "duration": DURATION, **kw}
    fast = sampled.simulate_sampled(controller, kernel="compiled", **kw)
    slow = sampled.simulate_sampled(controller, kernel="python", **kw)
    return fast, slow


@pytest.mark.parametrize("controller", ["pidsmc", "smc", "pid"])
@pytest.mark.parametrize("setting", ["sampled", "realistic"])
@pytest.mark.parametrize("estimator", [None, "differences", "tracking", "kalman", "model"])
def test_compiled_equals_python_for_the_same_seed(numba_present, controller, setting,
                                                   estimator):
    fast, slow = _both(controller, sensor_suite=setting, estimator=estimator, seed=7)
    assert (fast.kernel, slow.kernel) == ("compiled", "python")
    assert fast.kernel_reason is None
    assert np.max(np.abs(fast["x"] - slow["x"])) <= 1e-9
    # every logged signal (NaN where the law has no sliding surface, in both)
    a, b = np.asarray(fast.outputs), np.asarray(slow.outputs)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=True)
    assert list(fast.output_labels) == list(slow.output_labels)
    assert np.ptp(fast["x"]) > 1e-4  # the run moved: the comparison is not of two rests


def test_compiled_noise_follows_the_seed(numba_present):
    a = sampled.simulate_sampled("pidsmc", sensor_suite="realistic", duration=DURATION,
                                 seed=1, kernel="compiled")
    b = sampled.simulate_sampled("pidsmc", sensor_suite="realistic", duration=DURATION,
                                 seed=2, kernel="compiled")
    assert np.any(a["x_meas"] != b["x_meas"])


def test_compiled_runs_the_realistic_valve_a_load_and_a_delay(numba_present):
    suite = SensorSuite(delay_ticks=3, estimator=Estimator())
    load = np.linspace(0.0, 5.0, int(DURATION / 1e-3) + 1)
    fast, slow = _both("smc", sensor_suite=suite, valve=ValveDynamics(0.0, 0.1),
                       f_load=load)
    assert fast.kernel == "compiled"
    assert np.max(np.abs(fast["x"] - slow["x"])) <= 1e-9


def test_compiled_twin_runs_the_same_code_object(numba_present):
    for func in (physics.mass_flux, controllers.smc_law, tracker_step,
                 discrete.df2t_update):
        assert kernels.compiled(func).py_func.__code__ is func.__code__
    p = pb.PlantParams()
    rec = kernels.as_record(p, kernels.PlantRecord)
    for up, down in [(441.3e3, 2e5), (2e5, 101.3e3), (2e5, 1.9e5), (1e5, 2e5)]:
        assert kernels.compiled(physics.mass_flux)(up, down, rec) == pytest.approx(
            physics.mass_flux(up, down, p), rel=1e-14, abs=0.0)


def _plugged_law_controller():
    class ClosedValveLaw:
        def step(self, state, k, m, r, Ts):
            return 0.0, (state or 0) + 1, float("nan")

    return pb.register_controller(
        "closed_kernel_test", lambda m, g, f: [], lambda m: None,
        sampled_chain=lambda model, gains, fp: sampled.SampledChain(ClosedValveLaw(), fp))


@pytest.mark.parametrize("case, expect", [
    ("lsoda", "integrator='LSODA'"),
    ("valve", "valve"),
    ("law", "ClosedValveLaw"),
    ("python", "kernel='python'"),
])
def test_fallback_to_python_states_the_reason(numba_present, case, expect):
    kw = {"duration": 0.02}
    controller = "smc"
    if case == "lsoda":
        kw.update(integrator="LSODA")
    elif case == "valve":
        my_valve = blocks.valve(pb.PlantParams())
        controller = pb.closed_loop("smc", trajectory=TR1, replace={"valve": my_valve})
    elif case == "law":
        _plugged_law_controller()
        controller, kw["gains"] = "closed_kernel_test", object()
    elif case == "python":
        kw.update(kernel="python")
    try:
        if case == "python":  # asked for: no warning
            with warnings.catch_warnings():
                warnings.simplefilter("error", kernels.KernelFallbackWarning)
                res = sampled.simulate_sampled(controller, **kw)
        else:  # the default kernel fell back: a warning says why
            with pytest.warns(kernels.KernelFallbackWarning, match=expect.split("=")[0]):
                res = sampled.simulate_sampled(controller, **kw)
        assert res.kernel == "python"
        assert expect in res.kernel_reason
        if case != "python":
            with pytest.raises(ValueError, match="kernel='compiled'.*" + expect.split("=")[0]):
                sampled.simulate_sampled(controller, kernel="compiled", **kw)
    finally:
        pb.CONTROLLERS.pop("closed_kernel_test", None)


def test_without_numba_the_python_path_runs_and_says_why(monkeypatch):
    monkeypatch.setattr(kernels, "available", lambda: False)
    res = sampled.simulate_sampled("smc", duration=0.02)
    assert res.kernel == "python" and "numba is not installed" in res.kernel_reason
    with pytest.raises(ValueError, match="numba is not installed"):
        sampled.simulate_sampled("smc", duration=0.02, kernel="compiled")


def test_bad_kernel_names_the_parameter():
    with pytest.raises(ValueError, match="kernel='jit'.*auto"):
        sampled.simulate_sampled("smc", duration=0.02, kernel="jit")


def test_import_compiles_nothing_and_the_kernels_are_cached_on_disk(numba_present):
    code = ("import sys, pfpa_blocks; from pfpa_blocks import kernels, sampled; "
            "print('numba' in sys.modules, len(kernels._COMPILED))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ}, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "0"]
    twin = kernels.compiled(kernels.sampled_loop)
    assert type(twin._cache).__name__ == "FunctionCache"


def test_a_users_reference_block_is_evaluated_tick_by_tick_by_the_kernel(numba_present):
    slower = pb.Trajectory(freq_hz=0.5, amplitude=5e-3)
    loop = pb.closed_loop("smc", trajectory=TR1, replace={"reference": blocks.reference(slower)})
    fast = sampled.simulate_sampled(loop, duration=DURATION, kernel="compiled")
    slow = sampled.simulate_sampled(loop, duration=DURATION, kernel="python")
    assert np.max(np.abs(fast["x"] - slow["x"])) <= 1e-9
    np.testing.assert_allclose(fast["xd"], blocks.reference_signals(fast.time, slower)[0],
                               rtol=0, atol=1e-15)


def test_a_slow_first_compiled_call_says_it_is_compiling_and_a_quick_one_does_not():
    import io
    import threading

    from pfpa_blocks.sim import kernels as k

    said = io.StringIO()
    spoke = threading.Event()

    class Stream(io.StringIO):   # lets the "compiling" call wait until the notice is out
        def write(self, text):
            said.write(text)
            spoke.set()
            return len(text)
    with k.first_call_notice("test loop A", after_s=0.01, stream=Stream()):
        assert spoke.wait(30.0), "no notice while the first call went on"
    assert "compiling the test loop A" in said.getvalue()
    assert "compiled the test loop A in" in said.getvalue()
    quiet = io.StringIO()
    with k.first_call_notice("test loop B", after_s=600.0, stream=quiet):
        pass                                   # returns at once: loaded, not compiled
    with k.first_call_notice("test loop A", after_s=0.0, stream=quiet):
        threading.Event().wait(0.05)           # a later call is not watched
    assert quiet.getvalue() == ""

def test_the_model_aided_estimator_runs_compiled_with_the_controllers_model(numba_present):
    # a mismatched controller model: the estimator predicts with the controller's model,
    # not the plant's, on both paths
    plant = pb.PlantParams().replace(mass=0.06)
    fast, slow = _both("smc", plant=plant, model=pb.PlantParams(), sensor_suite="realistic",
                       estimator="model", seed=3)
    assert fast.kernel == "compiled" and fast.kernel_reason is None
    np.testing.assert_allclose(np.asarray(fast.outputs), np.asarray(slow.outputs),
                               rtol=1e-9, atol=1e-12, equal_nan=True)
    same_model = sampled.simulate_sampled("smc", plant=plant, model=plant, trajectory=TR1,
                                          duration=DURATION, sensor_suite="realistic",
                                          estimator="model", seed=3)
    assert np.max(np.abs(same_model["a_est"] - fast["a_est"])) > 0  # the model is used
