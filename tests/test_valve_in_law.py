"""The valve in the law (docs/smc-design.md, issue 24 step 3): the smoothed dead-band
inverse, the one-tick spool prediction, their python-control block, and the sampled
path and compiled kernel running them alike."""
import math

import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.model import valve as V
from pfpa_blocks.model.params import PIDSMCGains, SMCGains
from pfpa_blocks.sim import sampled

D = 0.05


def test_the_inverse_undoes_the_dead_band_away_from_null_and_is_smooth_at_it():
    w = np.linspace(-1.0, 1.0, 2001)
    y = np.array([V.deadband_inverse(q, D, D) for q in w])
    opened = V.deadband_opening(y, D)
    far = np.abs(w) >= 10 * D   # tanh(10) = 1 - 4e-9: exact there up to d (1 - tanh)
    assert np.max(np.abs(opened[far] - w[far])) <= D * (1 - math.tanh(10.0)) / (1 - D) + 1e-12
    assert np.all(np.diff(y) > 0)                      # monotonic, no jump at null
    slope0 = (V.deadband_inverse(1e-7, D, D) - V.deadband_inverse(-1e-7, D, D)) / 2e-7
    assert slope0 == pytest.approx(2.0 - D, rel=1e-6)  # the width rule: at most 2x
    assert V.deadband_inverse(0.3, 0.0, 0.0) == 0.3     # off


def test_the_one_tick_prediction_puts_the_spool_model_on_the_target():
    tau, Ts = 5e-3, 1e-3
    alpha = V.spool_step_factor(tau, Ts)
    assert alpha == pytest.approx(1 - math.exp(-0.2))
    u, y = V.compensate_valve(0.1, 0.0, 0.0, 0.0, alpha)    # reachable in one tick
    assert y == pytest.approx(0.1, abs=1e-15) and u == pytest.approx(0.1 / alpha)
    u, y = V.compensate_valve(0.9, 0.0, 0.0, 0.0, alpha)    # not: the command saturates
    assert u == 1.0 and y == pytest.approx(alpha)
    # the spool model is the plant's spool under the same command (exact ZOH of the lag)
    spool = 0.0
    for _ in range(8):
        spool += 1e-3 / 8 * V.spool_rate(1.0, spool, tau)   # fine Euler of tau y' = u - y
    assert spool == pytest.approx(alpha, rel=0.02)


@pytest.mark.parametrize("controller, gains", [
    ("smc", SMCGains(deadband_comp=D, deadband_width=D, spool_tau=5e-3)),
    ("pidsmc", PIDSMCGains(deadband_comp=D, deadband_width=D)),
    ("smc", SMCGains(spool_tau=5e-3))])
def test_the_compiled_kernel_runs_the_valve_in_the_law_as_the_python_tick(numba_present,
                                                                          controller, gains):
    kw = dict(gains=gains, sensor_suite="realistic", duration=0.3, seed=5)
    fast = sampled.simulate_sampled(controller, kernel="compiled", **kw)
    slow = sampled.simulate_sampled(controller, kernel="python", **kw)
    np.testing.assert_allclose(np.asarray(fast.outputs), np.asarray(slow.outputs),
                               rtol=1e-9, atol=1e-12, equal_nan=True)
    off = sampled.simulate_sampled(controller, kernel="compiled", **{
        **kw, "gains": type(gains)()})
    assert np.max(np.abs(off["u"] - fast["u"])) > 1e-3   # the option changes the command


def test_the_python_control_chain_has_the_block_and_the_paper_gains_do_not():
    loop = pb.closed_loop("pidsmc", gains=PIDSMCGains(deadband_comp=D, deadband_width=D,
                                                      spool_tau=5e-3))
    assert "valve_compensation_spool_hat" in loop.state_labels
    assert not any("valve_compensation" in s for s in pb.closed_loop("pidsmc").state_labels)
    res = pb.simulate(loop, duration=0.3)
    assert np.all(np.isfinite(res["x"])) and np.ptp(res["x"]) > 1e-4


@pytest.mark.parametrize("kwargs, name", [
    ({"deadband_comp": 1.0, "deadband_width": 0.1}, "deadband_comp"),
    ({"deadband_comp": 0.05, "deadband_width": 0.0}, "deadband_width"),
    ({"spool_tau": -1e-3}, "spool_tau")])
def test_bad_valve_options_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=f"{name}=.*allowed range"):
        SMCGains(**kwargs)
