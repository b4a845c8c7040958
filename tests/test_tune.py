"""The fair comparison (pfpa_blocks.sim.tune): the same budget for every controller, the
default is a candidate, the held-out seeds are disjoint, bad budgets are refused."""
import numpy as np
import pytest

from pfpa_blocks.sim import tune as T

CASES = T.draw_cases(1, 2, seed=3, seed_offset=0)


def test_cases_cover_the_stated_ranges_and_held_out_seeds_are_disjoint():
    train = T.draw_cases(4, 3, seed=1, seed_offset=0)
    held = T.draw_cases(8, 3, seed=2, seed_offset=100000)
    assert not {c.seed for c in train} & {c.seed for c in held}
    for c in train + held:
        assert 0.25 <= c.freq_hz <= 1.25 and 3e-3 <= c.amplitude <= 8.3e-3
        assert all(0.8 <= f <= 1.2 for f in c.factors.values())
    assert len({(c.freq_hz, c.amplitude) for c in train}) == 4


def test_tuning_never_ends_worse_than_the_default_on_its_training_set(numba_present):
    r = T.tune("smc", 3, cases=CASES, duration=1.5, t_start=0.5)
    assert r.evaluations == len(r.history) == 3
    assert min(r.history) <= r.history[0]
    again = T.evaluate("smc", r.default, CASES, 1.5, 0.5)
    assert float(np.median(again[:, 0])) == r.history[0]   # the default was candidate 0
    best = T.evaluate("smc", r.gains, CASES, 1.5, 0.5)
    assert float(np.median(best[:, 0])) == min(r.history)


@pytest.mark.parametrize("controller, budget", [("pidsmc", 4), ("smc", 2), ("pid", 0)])
def test_a_budget_below_one_evaluation_per_parameter_is_refused(controller, budget):
    n = len(T.PARAMETERS[controller])
    with pytest.raises(ValueError, match=f"budget={budget}.*allowed range {n}"):
        T.tune(controller, budget, cases=CASES)


def test_an_untunable_controller_is_refused():
    with pytest.raises(ValueError, match="controller='lqr'.*allowed"):
        T.tune("lqr", 10, cases=CASES)


def test_the_interval_brackets_its_estimate():
    est, lo, hi = T.interval(np.arange(20.0), np.median)
    assert lo <= est <= hi and est == 9.5


def test_an_executor_gives_the_same_scores_as_this_process(numba_present):
    import concurrent.futures as cf
    cases = T.draw_cases(2, 2, seed=4, seed_offset=0)
    here = T.evaluate("pid", None, cases, 1.0, 0.3)
    with cf.ThreadPoolExecutor(2) as ex:
        there = T.evaluate("pid", None, cases, 1.0, 0.3, executor=ex)
    np.testing.assert_array_equal(here, there)
    assert np.all(np.isfinite(here))
