"""Batched sampled-data runs (pfpa_blocks.sim.batch) and the sweep behind them: each case of
a batch is the run simulate_sampled gives for that plant and seed."""
import concurrent.futures as cf

import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim import batch, kernels, sampled
from pfpa_blocks.sim.sweep import SweepConfig, mismatch_cases, run_case, run_cases, sweep

TR1 = pb.Trajectory(freq_hz=1.0)
NOMINAL = pb.PlantParams()


@pytest.mark.parametrize("controller, setting, estimator", [
    ("pidsmc", "realistic", "suite"), ("pid", "sampled", "suite"), ("smc", "realistic", "suite"),
    ("smc", "realistic", "model")])
def test_each_case_is_the_single_run(numba_present, controller, setting, estimator):
    cases = mismatch_cases(5, seed=9)
    plants = [c.plant(NOMINAL) for c in cases]
    res = batch.simulate_sampled_batch(plants, [c.seed for c in cases], controller,
                                       model=NOMINAL, trajectory=TR1, sensor_suite=setting,
                                       duration=0.3, workers=2, estimator=estimator)
    assert res.errors == [""] * 5
    for i in (0, 3, 4):
        one = sampled.simulate_sampled(controller, plant=plants[i], model=NOMINAL,
                                       trajectory=TR1, sensor_suite=setting, duration=0.3,
                                       seed=cases[i].seed, estimator=estimator)
        assert np.max(np.abs(one["x"] - res.x[i])) <= 1e-12
        np.testing.assert_array_equal(one["xd"], res.xd)
    assert np.ptp(res.x[:, -1]) > 0          # the plants differ, so do the runs


def test_sweep_rows_from_a_batch_equal_the_case_by_case_rows(numba_present):
    config = SweepConfig("pidsmc", "realistic", 1.0, 0.4, 0.1, NOMINAL, None)
    cases = mismatch_cases(4, seed=5)
    assert run_cases(cases, config, workers=2) == [run_case(c, config) for c in cases]


def test_a_case_that_fails_in_the_batch_is_a_row_and_the_others_run(numba_present):
    cases = mismatch_cases(3, seed=1)
    plants = [c.plant(NOMINAL) for c in cases]
    plants[1] = NOMINAL.replace(mass=1e-30)   # a plant that blows up at once
    res = batch.simulate_sampled_batch(plants, [1, 2, 3], "smc", model=NOMINAL,
                                       trajectory=TR1, sensor_suite="sampled", duration=0.2)
    assert res.errors[0] == res.errors[2] == ""
    assert "non-finite" in res.errors[1] and np.isnan(res.x[1, -1])
    assert np.all(np.isfinite(res.x[[0, 2]]))


def test_an_unsupported_batch_falls_back_to_case_by_case(monkeypatch):
    monkeypatch.setattr(kernels, "available", lambda: False)
    with pytest.raises(batch.BatchUnsupported, match="numba"):
        batch.simulate_sampled_batch([NOMINAL], [1], "smc", trajectory=TR1,
                                     sensor_suite="sampled", duration=0.05)
    config = SweepConfig("smc", "sampled", 1.0, 0.05, 0.01, NOMINAL, None)
    cases = mismatch_cases(2, seed=3)
    rows = run_cases(cases, config)
    assert rows == [run_case(c, config) for c in cases] and all(r["ok"] for r in rows)


@pytest.mark.parametrize("kwargs, name", [({"seeds": [1, 2]}, "seeds"),
                                          ({"duration": 0.0}, "duration")])
def test_bad_batch_arguments_name_the_parameter(kwargs, name):
    args = {"plants": [NOMINAL], "seeds": [1], "duration": 0.1, **kwargs}
    with pytest.raises(ValueError, match=name):
        batch.simulate_sampled_batch(args.pop("plants"), args.pop("seeds"), **args)


def test_the_sweep_table_does_not_depend_on_where_the_batches_run(numba_present):
    cases = mismatch_cases(40, seed=8)   # two batches
    kw = dict(controller="smc", setting="realistic", duration=0.1, t_start=0.02,
              progress=False)
    here = sweep(cases, max_workers=2, **kw)
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        threads = sweep(cases, executor=ex, **kw)
    assert here == threads and len(here) == 40 and all(r["ok"] for r in here)
