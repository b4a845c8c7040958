"""Estimators (pfpa_blocks.control.estimators): the ct systems are the per-tick steps, the designs
are what they claim, bad input names itself."""

import control as ct
import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

import pfpa_blocks as pb
from pfpa_blocks.control import estimators as E
from pfpa_blocks.model import physics
from pfpa_blocks.sim import sampled
from pfpa_blocks.control.sensing import SensorSuite
from pfpa_blocks.control.registry import default_estimator

TS = 1e-3
P = pb.PlantParams()


def _inputs(n=400, seed=3):
    """A sinusoid through the realistic position quantisation, a pressure about its
    equilibrium and a random command (inputs x_meas, p_meas, u_prev)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    x = 12.7e-3 + 8.255e-3 * np.sin(2 * np.pi * 1.0 * t)
    lsb = 0.0508 / 1024
    x = np.floor(x / lsb + rng.uniform(0, 1, n)) * lsb
    p = np.array([physics.equilibrium_pressure(xi, P) for xi in x]) + rng.normal(0, 500, n)
    u = np.clip(rng.normal(0, 0.3, n), -1, 1)
    return x, p, u


def _run_step(est, x, p, u):
    gains = est.gains(TS)
    mem = (x[0], 0.0, 0.0)
    out = []
    for k in range(len(x)):
        mem, *y = est.step(mem, x[k], p[k], u[k], gains, TS)
        out.append(y)
    return np.array(out).T


@pytest.mark.parametrize("name", sorted(E.ESTIMATORS))
def test_ct_system_and_step_agree_sample_by_sample(name):
    est = E.bind_model(E.make_estimator(name), P)
    sys = E.estimator_system(est, TS)
    assert sys.dt == TS
    assert list(sys.output_labels) == ["x_hat", "v_hat", "a_hat"]
    x, p, u = _inputs()
    U = np.vstack([x, p, u])[:sys.ninputs]
    T = np.arange(len(x)) * TS
    resp = ct.input_output_response(sys, T, U, X0=[x[0], 0.0, 0.0])
    y_step = _run_step(est, x, p, u)
    for i in range(3):
        scale = max(np.max(np.abs(y_step[i])), 1e-12)
        assert np.max(np.abs(resp.outputs[i] - y_step[i])) <= 1e-9 * scale, i


def test_differences_transfer_function_is_the_contracts():
    # v_hat/x = alpha_v (1 - z^-1) / Ts / (1 - (1 - alpha_v) z^-1), a_hat/v_hat likewise
    sys = E.estimator_system("differences", TS)
    av, aa = E.Estimator().alphas(TS)
    for f in (1.0, 50.0, 300.0):
        z = np.exp(2j * np.pi * f * TS)
        hv = av * (1 - 1 / z) / TS / (1 - (1 - av) / z)
        ha = hv * aa * (1 - 1 / z) / TS / (1 - (1 - aa) / z)
        got = sys(z)
        assert got[1, 0] == pytest.approx(hv, rel=1e-9)
        assert got[2, 0] == pytest.approx(ha, rel=1e-9)
        assert got[0, 0] == pytest.approx(1.0)


def test_kalman_system_is_the_textbook_filter_and_its_gain_is_dlqes():
    est = E.KalmanEstimator()
    d = est.design(TS)
    A = E.kinematic_matrix(TS)
    # dlqe's predictor gain L is A times the filter gain M
    assert np.allclose(A @ d.M, d.L, rtol=1e-9, atol=0)
    sys = E.estimator_system(est, TS)
    F = (np.eye(3) - d.M @ d.C) @ A
    assert np.allclose(sys.A, F, atol=1e-12)
    assert np.allclose(sys.C, F, atol=1e-12)
    assert np.allclose(sys.B[:, 0], d.M[:, 0]) and np.allclose(sys.D[:, 0], d.M[:, 0])
    assert np.allclose(sys.B[:, 1], 0.0)     # the pressure does not enter
    assert np.all(np.abs(d.poles) < 1.0)


def test_measurement_noise_comes_from_the_sensor_model():
    suite = SensorSuite()
    lsb = 0.0508 / 1024
    expected = lsb ** 2 / 12 + (2.5e-3 * 0.0508 / 5.0) ** 2
    assert suite.position_noise_variance() == pytest.approx(expected, rel=1e-12)
    assert E.KalmanEstimator().design(TS).R == pytest.approx(expected, rel=1e-12)
    assert SensorSuite.exact().position_noise_variance() == 0.0


@pytest.mark.parametrize("name", ["differences", "tracking", "kalman"])
def test_noise_gain_matches_the_h2_norm_of_the_linear_system(name):
    sys = E.estimator_system(name, TS)
    sigma = 3e-5
    B, D = sys.B[:, :1], sys.D[:, :1]
    X = solve_discrete_lyapunov(sys.A, B @ B.T, method="bilinear")
    std = sigma * np.sqrt(np.diag(sys.C @ X @ sys.C.T + D @ D.T))
    v_std, a_std = E.noise_gain(name, TS, x_noise_std=sigma, n=40000)
    assert v_std == pytest.approx(std[1], rel=0.05)
    assert a_std == pytest.approx(std[2], rel=0.05)


def test_model_aided_estimator_is_exact_at_rest_and_follows_the_valve():
    est = E.ModelAidedEstimator(model=P)
    gains = est.gains(TS)
    x0 = 12.7e-3
    p0 = float(physics.equilibrium_pressure(x0, P))
    mem = (x0, 0.0, 0.0)
    for _ in range(50):
        mem, xh, vh, ah = est.step(mem, x0, p0, 0.0, gains, TS)
    assert (xh, vh, ah) == pytest.approx((x0, 0.0, 0.0), abs=1e-12)
    # filling from rest: the model predicts a positive acceleration before the position moves
    _, _, _, a_fill = est.step(mem, x0, p0, 0.5, gains, TS)
    _, _, _, a_vent = est.step(mem, x0, p0, -0.5, gains, TS)
    assert a_fill > 0.0 > a_vent


def test_sampled_controller_takes_an_estimator_name_and_binds_the_model():
    model = pb.PlantParams(mass=0.06)
    ctrl = sampled.sampled_controller("smc", model=model, estimator="model")
    assert isinstance(ctrl.estimator, E.ModelAidedEstimator)
    assert ctrl.estimator.model is model
    # the contract's default is what the firmware runs
    assert isinstance(sampled.sampled_controller("smc").estimator,
                      E.ESTIMATORS[E.FIRMWARE_ESTIMATOR])
    assert E.estimator_name(ctrl.estimator) == "model"


# --- bad input: ValueError naming the value and the allowed range ----------------------

@pytest.mark.parametrize("factory, pattern", [
    (lambda: E.KalmanEstimator(jerk_std=-1.0), r"jerk_std=-1\.0 is outside the allowed range \(0, inf\)"),
    (lambda: E.KalmanEstimator(x_noise_std=-2e-5), r"x_noise_std=-2e-05 is outside the allowed range \(0, inf\)"),
    (lambda: E.ModelAidedEstimator(jerk_std=-5.0), r"jerk_std=-5\.0 is outside the allowed range \(0, inf\)"),
    (lambda: SensorSuite(noise_volts=-1e-3), r"noise_volts=-0\.001 is outside the allowed range \[0, inf\)"),
    (lambda: E.noise_gain("kalman", x_noise_std=-1.0), r"x_noise_std=-1\.0 is outside the allowed range"),
])
def test_negative_noise_is_refused_with_its_range(factory, pattern):
    with pytest.raises(ValueError, match=pattern):
        factory()


@pytest.mark.parametrize("factory, pattern", [
    (lambda: E.make_estimator("tracking", bandwidth_hz=600.0).gains(TS),
     r"bandwidth_hz=600\.0 is outside the allowed range \(0, 500\)"),
    (lambda: E.make_estimator("differences", f_v=501.0).gains(TS),
     r"f_v=501\.0 is outside the allowed range \(0, 500\)"),
    (lambda: E.make_estimator("differences", f_a=800.0).gains(TS),
     r"f_a=800\.0 is outside the allowed range \(0, 500\)"),
    (lambda: sampled.sampled_controller("smc", estimator=E.TrackingEstimator(700.0)),
     r"bandwidth_hz=700\.0 is outside the allowed range \(0, 500\)"),
])
def test_a_bandwidth_above_nyquist_is_refused_with_its_range(factory, pattern):
    with pytest.raises(ValueError, match=pattern):
        factory()


@pytest.mark.parametrize("call", [
    lambda: E.make_estimator("luenberger"),
    lambda: sampled.sampled_controller("smc", estimator="luenberger"),
    lambda: sampled.simulate_sampled("smc", duration=0.01, estimator="luenberger"),
    lambda: E.estimator_system("luenberger"),
])
def test_an_unknown_estimator_name_lists_the_allowed_ones(call):
    with pytest.raises(ValueError) as exc:
        call()
    msg = str(exc.value)
    assert "estimator='luenberger'" in msg
    for name in ("differences", "kalman", "model", "tracking"):
        assert name in msg


def test_pfpa_compare_names_an_unknown_estimator(capsys):
    from pfpa_blocks.cli import main
    assert main(["compare", "--realistic", "--estimator", "luenberger", "--controllers",
                 "smc", "--duration", "0.05", "--t-start", "0.0"]) == 2
    err = capsys.readouterr().err
    assert "estimator='luenberger'" in err and "kalman" in err


def test_pfpa_compare_realistic_names_its_estimator_in_the_json_rows(capsys):
    import json
    from pfpa_blocks.cli import main
    rows = {}
    for arg in (None, "kalman"):
        extra = [] if arg is None else ["--estimator", arg]
        assert main(["compare", "--realistic", "--controllers", "smc", "--duration", "0.06",
                     "--t-start", "0.01", "--json", *extra]) == 0
        rows[arg] = json.loads(capsys.readouterr().out)
    for arg, want in ((None, default_estimator("smc")), ("kalman", "kalman")):
        by = {r["setting"]: r["estimator"] for r in rows[arg]}
        assert by == {"ideal": None, "sampled": None, "realistic": want}
    # the estimator really changes the realistic run, and nothing else
    real = {arg: [r for r in rows[arg] if r["setting"] == "realistic"] for arg in rows}
    assert default_estimator("smc") != "kalman"
    assert real[None][0]["rms_mm"] != real["kalman"][0]["rms_mm"]
    ideal = {arg: [r["rms_mm"] for r in rows[arg] if r["setting"] == "ideal"] for arg in rows}
    assert ideal[None] == ideal["kalman"]


def test_the_default_is_one_estimator_everywhere_and_the_rig_runs_it_too():
    default = E.make_estimator("default")
    assert default == SensorSuite().estimator == sampled.setting("realistic")[0].estimator
    assert E.estimator_name(default) == E.DEFAULT_ESTIMATOR
    # the discrete controller (what the firmware, the emulated rig and FIL run) runs the
    # firmware's estimator, which is the chosen default since the tick runs it
    assert E.FIRMWARE_ESTIMATOR == E.DEFAULT_ESTIMATOR
    assert sampled.sampled_controller("pidsmc").estimator == default
    from pfpa_blocks.rig import _sampled_adapter as adapter
    from pfpa_blocks.rig import protocol as P
    rig_est = adapter.sampled_controller_from(P.set_params_defaults()).estimator
    # the rig's estimator carries the gains SET_PARAMS sent, which the host designed
    # with the default's own gains(Ts)
    assert rig_est.gains(1e-3) == pytest.approx(default.gains(1e-3), rel=1e-6)