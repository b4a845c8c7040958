"""The SET_PARAMS estimator fields: the gains the host sends are the simulation's, and the
rules that keep them sane accept exactly the stable estimators (issue 11)."""
from __future__ import annotations

import numpy as np
import pytest

from pfpa_blocks.control import estimators
from pfpa_blocks.model import sensors
from pfpa_blocks.rig import protocol as P


# --- the estimator fields --------------------------------------------------------------

def test_estimator_fields_carry_the_simulations_gains():
    for name, code in P.FIRMWARE_ESTIMATORS.items():
        est = estimators.make_estimator(name)
        vals = P.set_params_from(estimator=name)
        assert vals["estimator"] == code
        assert P.validate_set_params(vals).ack == (P.ACK_RESULTS["OK"], P.NO_FIELD)
        if code:
            assert (vals["est_k1"], vals["est_k2"], vals["est_k3"]) == est.gains(1.0 / P.TICK_HZ)
        else:
            assert (vals["est_fv"], vals["est_fa"]) == (est.f_v, est.f_a)


def test_estimator_gain_rules_accept_exactly_the_stable_filters():
    """The three gain rules against the eigenvalues of the error dynamics (I - K C) A."""
    A = estimators.kinematic_matrix(1.0 / P.TICK_HZ)
    rng = np.random.default_rng(3)
    base = P.set_params_defaults()
    seen = {True: 0, False: 0}
    for _ in range(3000):
        k = np.float32([rng.uniform(0, 2), rng.uniform(0, 4000), 10 ** rng.uniform(0, 7)])
        rho = max(abs(np.linalg.eigvals((np.eye(3) - np.outer(k, [1, 0, 0])) @ A)))
        if abs(rho - 1.0) < 1e-4:        # on the circle within float32 rounding: either
            continue
        verdict = P.validate_set_params(dict(base, est_k1=k[0], est_k2=k[1], est_k3=k[2]))
        assert (verdict.result == P.ACK_RESULTS["OK"]) == (rho < 1.0), (k, rho, verdict)
        seen[rho < 1.0] += 1
    assert min(seen.values()) > 100


@pytest.mark.parametrize("estimator, words", [
    ("model", ["estimator='model'", "differences", "kalman", "tracking"]),
    ("nope", ["estimator='nope'", "allowed"]),
])
def test_an_estimator_the_firmware_cannot_run_is_a_value_error(estimator, words):
    with pytest.raises(ValueError) as exc:
        P.set_params_from(estimator=estimator)
    for w in words:
        assert w in str(exc.value)


def test_a_tracker_bandwidth_above_nyquist_is_a_value_error():
    with pytest.raises(ValueError, match=r"bandwidth_hz=600.*500"):
        P.set_params_from(estimator=estimators.TrackingEstimator(600.0))
