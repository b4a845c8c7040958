"""Model-mismatch sweeps (pfpa_blocks.sim.sweep)."""
import concurrent.futures as cf
import math

import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim.sweep import Case, mismatch_cases, perturbed_plant, sweep

P = pb.PlantParams()


def test_perturbed_plant_scales_the_named_parameters_only():
    q = perturbed_plant(P, {"damping": 1.1, "stiffness_scale": 0.9,
                            "discharge_coefficient": 1.2, "p_supply_gauge": 0.8})
    assert q.damping == pytest.approx(484.0)
    assert q.stiffness_scale == pytest.approx(0.9 * P.stiffness_scale)
    assert q.discharge_coefficient == pytest.approx(0.336)
    assert q.p_tank == pytest.approx(101.3e3 + 0.8 * (441.3e3 - 101.3e3))
    assert q.mass == P.mass and q.length0 == P.length0
    with pytest.raises(ValueError, match="allowed"):
        perturbed_plant(P, {"mass": 1.1})


def test_cases_are_seeded_and_inside_the_spread():
    a, b, c = mismatch_cases(64, seed=5), mismatch_cases(64, seed=5), mismatch_cases(64, seed=6)
    assert a == b and a != c
    f = np.array([[cs.factors[k] for k in sorted(cs.factors)] for cs in a])
    assert f.shape == (64, 4) and f.min() >= 0.8 and f.max() <= 1.2
    assert f.std(axis=0).min() > 0.05                     # they do vary
    assert len({cs.seed for cs in a}) == 64               # one noise seed per case
    grid = mismatch_cases(3, design="grid", factors=("damping", "stiffness_scale"))
    assert len(grid) == 9
    assert sorted({cs.factors["damping"] for cs in grid}) == pytest.approx([0.8, 1.0, 1.2])
    lhs = mismatch_cases(10, design="lhs", seed=1)
    d = np.array([cs.factors["damping"] for cs in lhs])
    strata = np.floor((d - 0.8) / 0.4 * 10).astype(int)
    assert sorted(strata) == list(range(10))               # one per stratum


@pytest.mark.parametrize("kwargs, name", [({"n": 0}, "n="), ({"spread": 1.5}, "spread"),
                                          ({"design": "sobol"}, "design"),
                                          ({"factors": ("mass",)}, "mass")])
def test_bad_case_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        mismatch_cases(**{"n": 4, **kwargs})


def test_64_cases_in_parallel_same_seed_same_table(capsys):
    cases = mismatch_cases(64, seed=11)
    kw = dict(controller="smc", setting="realistic", duration=0.12, t_start=0.02, max_workers=2)
    first = sweep(cases, **kw)
    err = capsys.readouterr().err
    assert "64/64" in err                                  # the progress bar ran to the end
    second = sweep(cases, progress=False, **kw)
    assert len(first) == 64 and [r["case"] for r in first] == list(range(64))
    assert all(r["ok"] for r in first), [r["error"] for r in first if not r["ok"]]
    assert first == second
    rms = first.column("rms_mm")
    assert np.all(np.isfinite(rms)) and np.ptp(rms) > 0    # the cases differ
    assert {"stiffness_scale_factor", "damping_factor", "discharge_coefficient_factor",
            "p_supply_gauge_factor", "rms_mm", "max_mm"} <= set(first.columns)


def test_any_executor_gives_the_same_table():
    cases = mismatch_cases(6, seed=2)
    kw = dict(controller="smc", setting="sampled", duration=0.1, t_start=0.02, progress=False)
    pool = sweep(cases, max_workers=2, **kw)
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        threads = sweep(cases, executor=ex, **kw)
    assert pool == threads


def test_dask_local_cluster_gives_the_same_table():
    from conftest import toolchain_required
    if toolchain_required():          # CI: a missing optional extra fails, never skips
        import distributed
    else:
        distributed = pytest.importorskip("distributed")   # optional extra: pfpa_blocks[dask]
    cases = mismatch_cases(6, seed=4)
    kw = dict(controller="pidsmc", setting="realistic", duration=0.1, t_start=0.02,
              progress=False)
    pool = sweep(cases, max_workers=2, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask_table = sweep(cases, executor=client.get_executor(), **kw)
    assert dask_table == pool


def test_a_failing_case_is_a_row_not_a_crash():
    cases = [Case(0, {"damping": 1.0}, 1), Case(1, {"damping": -1.0}, 2)]
    table = sweep(cases, controller="smc", setting="sampled", duration=0.05, t_start=0.0,
                  executor=cf.ThreadPoolExecutor(1), progress=False)
    assert table[0]["ok"] and not table[1]["ok"]
    assert "damping" in table[1]["error"] and math.isnan(table[1]["rms_mm"])


def test_ideal_setting_uses_the_continuous_loop():
    cases = [Case(0, {"damping": 1.0}, 1)]
    table = sweep(cases, controller="smc", setting="ideal", duration=0.2, t_start=0.05,
                  executor=cf.ThreadPoolExecutor(1), progress=False)
    res = pb.simulate(pb.closed_loop("smc", trajectory=pb.Trajectory(freq_hz=1.0)), duration=0.2)
    assert table[0]["rms_mm"] == pytest.approx(pb.response_metrics(res, 0.05).as_mm()["rms_mm"],
                                               rel=1e-12)
