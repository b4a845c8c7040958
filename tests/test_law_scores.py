"""The estimate as the law sees it (pfpa_blocks.sim.law_scores): the replay is the law
that ran, exact states give no command error, and an estimator's error shows in it."""
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim import law_scores, sampled


@pytest.mark.parametrize("controller", ["smc", "pidsmc", "pid"])
def test_the_replay_reproduces_the_logged_command_and_exact_states_score_zero(controller):
    exact = sampled.simulate_sampled(controller, duration=0.3, sensor_suite="sampled")
    d = law_scores.law_command_difference(exact, controller, t_start=0.0)
    assert d["replay_err"] == 0.0
    assert d["du_rms"] == 0.0 and d["du_max"] == 0.0
    noisy = sampled.simulate_sampled(controller, duration=0.3, sensor_suite="realistic",
                                     estimator="differences", seed=2)
    d = law_scores.law_command_difference(noisy, controller, t_start=0.1)
    assert d["replay_err"] <= 1e-12
    assert d["du_rms"] > 1e-3   # the differences' noise reaches the command


def test_the_rest_noise_orders_a_noisy_and_a_smooth_estimator():
    noisy = law_scores.law_command_noise("smc", "differences", n=3000)
    smooth = law_scores.law_command_noise("smc", "tracking", n=3000)
    assert 0.0 < smooth < noisy
    assert law_scores.law_command_noise("smc", "tracking", n=3000, x_noise_std=1e-12) < 1e-3


def test_t_start_outside_the_run_is_refused():
    res = sampled.simulate_sampled("smc", duration=0.05)
    with pytest.raises(ValueError, match="t_start=1.*allowed range"):
        law_scores.law_command_difference(res, "smc", t_start=1.0)
