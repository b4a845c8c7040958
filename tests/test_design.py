"""Gains by the stated design rule (pfpa_blocks.control.design, docs/smc-design.md):
each number follows its rule from the loop's parts, the valve options follow the
valve, and bad input is refused naming the value."""
import math

import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.control import design, estimators
from pfpa_blocks.model.params import FilterParams, PIDSMCGains, SMCGains
from pfpa_blocks.model.valve import ValveDynamics


def test_lambda_is_a_third_of_the_slowest_unmodelled_bandwidth():
    # the tracker's poles are at its bandwidth by construction (20 Hz), the filter at 20 Hz:
    # nu_min = 2 pi 20 rad/s whichever is taken
    r = design.design_report(estimator="tracking")
    assert r.nu_min == pytest.approx(2 * math.pi * 20.0, rel=1e-3)
    assert r.lam == pytest.approx(2 * math.pi * 20.0 / 3.0, rel=1e-3)
    # a slower filter is then the slowest element
    slow = design.design_report(estimator="tracking", filter_params=FilterParams(cutoff_hz=5.0))
    assert slow.lam == pytest.approx(2 * math.pi * 5.0 / 3.0, rel=1e-9)
    assert slow.bandwidths["filter"] == pytest.approx(2 * math.pi * 5.0)
    # at a long period the delay and hold are the slowest: 1 / (1.5 Ts)
    coarse = design.design_report(estimator="tracking", ts=0.01, filter_params=None)
    assert coarse.lam == pytest.approx(1.0 / (1.5 * 0.01) / 3.0, rel=1e-12)


def test_the_estimator_bandwidth_is_its_slowest_error_pole():
    est = estimators.KalmanEstimator()
    poles = est.design(1e-3).poles
    assert estimators.error_bandwidth(est) == pytest.approx(
        -math.log(max(abs(poles))) / 1e-3, rel=1e-12)
    f_a = 50.0   # the differences' slowest low-pass
    assert estimators.error_bandwidth("differences") == pytest.approx(2 * math.pi * f_a,
                                                                       rel=1e-9)


def test_phi_is_three_sigma_of_the_estimates_noise_in_s_and_eta_balances_it():
    r = design.design_report(estimator="kalman")
    est_x, _ = estimators.rest_estimates("kalman")
    tail = est_x[len(est_x) // 10:]
    s = tail[:, 2] + 3 * r.lam * tail[:, 1] + 3 * r.lam ** 2 * (tail[:, 0] - 12.7e-3)
    assert r.phi == pytest.approx(3 * np.std(s), rel=1e-12)
    assert r.eta == pytest.approx(r.lam * r.phi, rel=1e-12)
    quiet = design.design_report(estimator="model")
    assert quiet.phi < r.phi   # the quieter estimate gets the thinner layer


def test_valve_options_follow_the_valve_and_pidsmc_action_its_band():
    g = design.design_smc()
    assert (g.deadband_comp, g.deadband_width, g.spool_tau) == (0.05, 0.05, 5e-3)
    ideal = design.design_smc(valve=None)
    assert ideal.valve_options() is None
    lag_only = design.design_smc(valve=ValveDynamics(tau=2e-3, deadband=0.0))
    assert lag_only.valve_options() == (0.0, 0.0, 2e-3)
    p = design.design_pidsmc()
    r = design.design_report(estimator="kalman")
    assert isinstance(p, PIDSMCGains)
    assert p.kd * r.nu_min == pytest.approx(0.1) and p.ki == pytest.approx(0.01 * r.lam)
    assert design.paper_gains("pidsmc") == PIDSMCGains() and design.paper_gains("smc") == SMCGains()


def test_the_gains_vocabulary_reaches_the_loops():
    assert pb.closed_loop("smc", gains="paper").pfpa.gains == SMCGains()
    designed = pb.closed_loop("pidsmc", gains="designed").pfpa.gains
    assert designed == design.design_pidsmc(estimator="kalman")
    with pytest.raises(ValueError, match="gains='tuned'.*allowed"):
        pb.closed_loop("smc", gains="tuned")


@pytest.mark.parametrize("kwargs, name", [
    ({"model": pb.PlantParams().replace(stiffness_scale=5000.0)}, "reachable stroke"),
    ({"model": "paper"}, "model="),
    ({"ts": 0.0}, "ts="),
    ({"ts": -1e-3}, "ts="),
    ({"filter_params": FilterParams(cutoff_hz=600.0)}, "cutoff_hz="),
    ({"estimator": "fancy"}, "estimator='fancy'.*allowed"),
    ({"estimator": None}, "estimator=None"),
    ({"valve": 5e-3}, "valve="),
])
def test_bad_design_input_is_refused_naming_the_value(kwargs, name):
    with pytest.raises(ValueError, match=name):
        design.design_smc(**kwargs)


def test_non_positive_filter_cutoff_and_valve_lag_are_refused():
    with pytest.raises(ValueError, match="cutoff_hz="):
        FilterParams(cutoff_hz=0.0)
    with pytest.raises(ValueError, match="tau="):
        ValveDynamics(tau=-1e-3)
    with pytest.raises(ValueError, match="filter_params=None"):
        design.design_pidsmc(filter_params=None)
