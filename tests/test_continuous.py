"""The compiled continuous loop (pfpa_blocks.sim.continuous) against python-control's
interconnection (the reference path).

Both integrate with LSODA at the same tolerances; the compiled one evaluates the same
package functions, so the trajectories agree to the solver's tolerance and the
tracking metrics (RMS / mean / max of the error after the first 2 s) to 0.1 %, on every
registered controller. Also: which loops fall back and why, and parameter overrides.
"""
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim import continuous, kernels
from pfpa_blocks.model import sensors
from pfpa_blocks.sim.metrics import response_metrics
from pfpa_blocks.model.valve import ValveDynamics, valve_block

TR1 = pb.Trajectory(freq_hz=1.0)


@pytest.mark.parametrize("controller", ["smc", "pidsmc", "pid"])
def test_compiled_tracking_metrics_agree_with_the_reference(numba_present, controller):
    # 10 s, the benchmark's run: PIDSMC's chattering makes a short window's metrics move
    # by ~0.3 % under rounding-level differences (docs/simulation.md). The Python fast
    # path stands for the reference here: tests/test_fast.py holds it to ct's to 1e-9 m.
    loop = pb.closed_loop(controller, trajectory=TR1)
    fast = pb.simulate(loop, duration=10.0, kernel="compiled")
    ref = pb.simulate(loop, duration=10.0, kernel="python")
    assert fast.kernel == "compiled" and fast.path == "compiled" and ref.kernel == "python"
    assert list(fast.output_labels) == list(ref.output_labels)
    m_fast, m_ref = response_metrics(fast).to_dict(), response_metrics(ref).to_dict()
    for key in m_ref:
        assert m_fast[key] == pytest.approx(m_ref[key], rel=1e-3), key
    # the same trajectory to well inside the tracking error (LSODA's own tolerance)
    assert np.max(np.abs(fast["x"] - ref["x"])) < 0.02 * np.max(np.abs(ref["x"] - ref["xd"]))
    assert np.ptp(fast["x"]) > 1e-3


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_compiled_without_a_filter_and_with_a_load(numba_present, controller):
    loop = pb.closed_loop(controller, trajectory=TR1, filter_params=None)
    f_load = 3.0 * np.sin(np.linspace(0.0, 6.0, 1001))
    fast = pb.simulate(loop, duration=1.0, f_load=f_load, kernel="compiled")
    ref = pb.simulate(loop, duration=1.0, f_load=f_load, fast=False)
    assert np.max(np.abs(fast["x"] - ref["x"])) < 2e-5
    unloaded = pb.simulate(loop, duration=1.0, kernel="compiled")
    assert np.max(np.abs(unloaded["x"] - fast["x"])) > 1e-5   # the load acted


def test_parameter_overrides_reach_the_compiled_loop(numba_present):
    loop = pb.closed_loop("pidsmc", trajectory=TR1)
    other = pb.PlantParams().replace(damping=380.0)
    prm = {"plant": other, "action_gains": pb.PIDSMCGains(ki=0.02, kd=0.005)}
    fast = pb.simulate(loop, duration=1.0, params=prm, kernel="compiled")
    ref = pb.simulate(loop, duration=1.0, params=prm, fast=False)
    nominal = pb.simulate(loop, duration=1.0, kernel="compiled")
    assert np.max(np.abs(fast["x"] - ref["x"])) < 2e-5
    assert np.max(np.abs(nominal["x"] - fast["x"])) > 1e-5


@pytest.mark.parametrize("case, expect", [
    ("replaced", "replace the package's"),
    ("method", "LSODA"),
    ("python", "kernel='python'"),
])
def test_fallback_states_the_reason(numba_present, case, expect):
    kw = {}
    loop = pb.closed_loop("smc", trajectory=TR1)
    if case == "replaced":
        loop = pb.closed_loop("smc", trajectory=TR1,
                              replace={"valve": valve_block(ValveDynamics())})
    elif case == "method":
        kw["method"] = "Radau"
    else:
        kw["kernel"] = "python"
    res = pb.simulate(loop, duration=0.05, **kw)
    assert res.kernel == "python" and expect in res.kernel_reason
    if case != "python":
        with pytest.raises(ValueError, match="kernel='compiled' cannot run"):
            pb.simulate(loop, duration=0.05, kernel="compiled", **kw)


def test_bad_kernel_names_the_parameter():
    with pytest.raises(ValueError, match="kernel='gpu'"):
        pb.simulate(pb.closed_loop("smc"), duration=0.05, kernel="gpu")


def test_without_numba_the_python_path_runs_and_says_why(monkeypatch):
    monkeypatch.setattr(kernels, "available", lambda: False)
    res = pb.simulate(pb.closed_loop("smc"), duration=0.05)
    assert res.kernel == "python" and "numba" in res.kernel_reason
