"""The compiled continuous loop (pfpa_blocks.sim.continuous) against python-control's
interconnection (the reference path).

Both integrate with LSODA at the same tolerances; the compiled one evaluates the same
package functions under other rounding, so the reference's trajectory and tracking
metrics (RMS / mean / max of the error after the first 2 s) lie within the spread the
loop shows under rounding-level changes of its initial state, on every registered
controller (a tolerance the test measures, not one a CPU met). Also: which loops fall back and why, and
parameter overrides.
"""
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim import continuous, kernels, loops
from pfpa_blocks.model import sensors
from pfpa_blocks.sim.metrics import response_metrics
from pfpa_blocks.model.valve import ValveDynamics, valve_block

TR1 = pb.Trajectory(freq_hz=1.0)


def _ulps(state, i, n):
    """``state`` with component i moved by n ulps (n < 0: down)."""
    out = np.array(state, dtype=float)
    for _ in range(abs(n)):
        out[i] = np.nextafter(out[i], np.sign(n) * np.inf)
    return out


#: The tracking metrics compared (response_metrics, after the first 2 s).
METRICS = ("rms", "mean", "max", "bias")
#: The rounding perturbations of the ensemble: the initial position and pressure (the
#: nonzero states) moved by 1 and 2 ulps either way; with the unperturbed run, 9 runs.
PERTURBATIONS = [(q, n) for q in ("plant_x", "plant_p") for n in (-2, -1, 1, 2)]


@pytest.fixture(scope="module")
def ensembles():
    """Per controller: the reference (Python path) 10 s run, and the compiled path's runs
    from the initial state and from its 8 rounding perturbations (computed once)."""
    cache = {}

    def ensemble(controller):
        if controller not in cache:
            loop = pb.closed_loop(controller, trajectory=TR1)
            x0 = loops.initial_state(loop)
            labels = list(loop.state_labels)
            ref = pb.simulate(loop, duration=10.0, kernel="python")
            runs = [pb.simulate(loop, duration=10.0, kernel="compiled")]
            runs += [pb.simulate(loop, duration=10.0, kernel="compiled",
                                 initial=_ulps(x0, labels.index(q), n)) for q, n in PERTURBATIONS]
            cache[controller] = ref, runs
        return cache[controller]
    return ensemble


@pytest.mark.parametrize("controller", ["smc", "pidsmc", "pid"])
def test_compiled_tracking_metrics_agree_with_the_reference(numba_present, ensembles, controller):
    # 10 s, the benchmark's run. PIDSMC chatters: rounding-level differences between the
    # paths (or CPUs) move its metrics by tenths of a percent, so no fixed tolerance is a
    # property of the code. What is: the compiled path is the reference's code under
    # other rounding, so the reference is one more draw from the spread the compiled run
    # shows under rounding-level changes of its initial state. The rule, set before
    # looking at any outcome: the reference lies inside the 9-run ensemble's [min, max]
    # widened on each side by its width (for n = 9 exchangeable draws a new one falls
    # outside [min, max] with probability 2/10; for a normal spread, outside the widened
    # band with probability ~1e-5). The Python fast path stands for the reference here:
    # tests/test_fast.py holds it to ct's to 1e-9 m.
    ref, runs = ensembles(controller)
    fast = runs[0]
    assert fast.kernel == "compiled" and fast.path == "compiled" and ref.kernel == "python"
    assert list(fast.output_labels) == list(ref.output_labels)
    m_ref = response_metrics(ref).to_dict()
    values = {k: [response_metrics(r).to_dict()[k] for r in runs] for k in METRICS}
    for key in METRICS:
        lo, hi = min(values[key]), max(values[key])
        width = hi - lo
        assert lo - width <= m_ref[key] <= hi + width, (key, m_ref[key], values[key])
    # the trajectory: the reference's distance from the compiled run is inside twice the
    # ensemble's own largest distance from it (the same widening)
    spread_x = max(float(np.max(np.abs(r["x"] - fast["x"]))) for r in runs[1:])
    assert spread_x > 0.0, "the perturbations changed nothing: the ensemble measures no spread"
    assert np.max(np.abs(ref["x"] - fast["x"])) <= 2.0 * spread_x, spread_x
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
