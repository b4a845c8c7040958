"""The run options read one way everywhere: each sentinel parsed in one place, an
impossible combination refused naming both options, every result saying which path ran."""
import pytest

import pfpa_blocks as pb
from pfpa_blocks.control import estimators as E
from pfpa_blocks.control.sensing import SensorSuite
from pfpa_blocks.model.params import FilterParams, resolve_filter


def test_compiled_with_fast_false_is_refused_naming_both():
    loop = pb.closed_loop("smc")
    with pytest.raises(ValueError, match=r"kernel='compiled'.*fast=False"):
        pb.simulate(loop, duration=0.01, kernel="compiled", fast=False)


@pytest.mark.parametrize("options, path, kernel", [
    (dict(), "compiled", "compiled"),
    (dict(kernel="python"), "fast", "python"),
    (dict(fast=False), "reference", "python"),
])
def test_every_continuous_result_says_which_path_ran(options, path, kernel, numba_present):
    res = pb.simulate(pb.closed_loop("smc"), duration=0.02, **options)
    assert (res.path, res.kernel) == (path, kernel)
    assert (res.kernel_reason is None) == (kernel == "compiled")


def test_a_sampled_result_says_which_tick_ran():
    res = pb.simulate_sampled("smc", duration=0.02, kernel="python")
    assert (res.path, res.kernel) == ("sampled", "python")
    assert res.kernel_reason == "kernel='python' was asked for"


def test_the_filter_sentinel_has_one_reader():
    assert resolve_filter("default") == FilterParams()
    assert resolve_filter(None) is None
    custom = FilterParams(cutoff_hz=10.0)
    assert resolve_filter(custom) is custom
    with pytest.raises(ValueError, match="filter_params='20 Hz'"):
        resolve_filter("20 Hz")
    # the loop and the sampled loop read it the same way
    with pytest.raises(ValueError, match="filter_params='none'"):
        pb.closed_loop("smc", filter_params="none")
    with pytest.raises(ValueError, match="filter_params='none'"):
        pb.simulate_sampled("smc", duration=0.01, filter_params="none")


def test_estimator_none_means_the_exact_states_and_suite_keeps_the_suites_own():
    assert E.resolve_estimator(None) is None
    assert E.resolve_estimator("default") == E.make_estimator(E.DEFAULT_ESTIMATOR)
    kalman = E.make_estimator("kalman")
    suite = SensorSuite(potentiometer=None, pressure=None, noise_volts=0.0, delay_ticks=0,
                        estimator=kalman)
    kept = pb.simulate_sampled("smc", duration=0.02, sensor_suite=suite, kernel="python")
    exact = pb.simulate_sampled("smc", duration=0.02, sensor_suite=suite, estimator=None,
                                kernel="python")
    # exact v: the estimate the law used is the plant's own velocity, tick for tick
    assert list(exact["v_est"]) == list(exact["v"])
    assert list(kept["v_est"]) != list(kept["v"])
    with pytest.raises(ValueError, match="estimator='luenberger'"):
        pb.simulate_sampled("smc", duration=0.01, estimator="luenberger")
