"""The 1 kHz sampled-data loop (pfpa_blocks.sim.sampled) against docs/sampled-data.md."""
import math

import numpy as np
import pytest
from scipy import signal

import pfpa_blocks as pb
from pfpa_blocks.control import estimators
from pfpa_blocks.sim import sampled
from pfpa_blocks.sim.metrics import response_metrics
from pfpa_blocks.control.sensing import SensorSuite
from pfpa_blocks.model.valve import ValveDynamics, valve_block

TR1 = pb.Trajectory(freq_hz=1.0)


def test_filter_coefficients_are_prewarped_tustin():
    Ts, fc = 1e-3, 20.0
    K = math.tan(math.pi * fc * Ts)          # pre-warped bilinear, closed forms
    b, a = sampled.filter_coefficients(pb.FilterParams(cutoff_hz=fc, order=1), Ts)
    assert np.allclose(b, [K / (1 + K), K / (1 + K)], rtol=1e-12)
    assert np.allclose(a, [1.0, (K - 1) / (1 + K)], rtol=1e-12)
    b2, a2 = sampled.filter_coefficients(pb.FilterParams(cutoff_hz=fc, order=2), Ts)
    norm = 1 / (1 + math.sqrt(2) * K + K * K)
    assert np.allclose(b2, [K * K * norm, 2 * K * K * norm, K * K * norm], rtol=1e-10)
    assert np.allclose(a2, [1.0, 2 * (K * K - 1) * norm, (1 - math.sqrt(2) * K + K * K) * norm],
                       rtol=1e-10)


@pytest.mark.parametrize("order", [1, 2])
def test_df2t_filter_gain_at_dc_and_at_the_cutoff(order):
    Ts, fc = 1e-3, 20.0
    b, a = sampled.filter_coefficients(pb.FilterParams(cutoff_hz=fc, order=order), Ts)
    z = (0.0,) * order
    for _ in range(500):
        y, z = sampled.df2t_step(b, a, z, 1.0)
    assert y == pytest.approx(1.0, abs=1e-9)
    # pre-warping puts the -3 dB point exactly at f_c
    n = 3000
    k = np.arange(n)
    u = np.sin(2 * np.pi * fc * k * Ts)
    z, ys = (0.0,) * order, []
    for uk in u:
        y, z = sampled.df2t_step(b, a, z, uk)
        ys.append(y)
    ys = np.asarray(ys)[1000:]
    kk = k[1000:]
    M = np.column_stack([np.sin(2 * np.pi * fc * kk * Ts), np.cos(2 * np.pi * fc * kk * Ts)])
    amp = np.hypot(*np.linalg.lstsq(M, ys, rcond=None)[0])
    assert amp == pytest.approx(1 / math.sqrt(2), rel=1e-6)
    # and it matches scipy's own filter
    assert np.allclose(ys, signal.lfilter(b, a, u)[1000:], atol=1e-12)


def test_first_tick_starts_on_the_sliding_surface_and_filters_from_zero():
    ctrl = sampled.sampled_controller("smc", trajectory=TR1)
    x0 = 0.0127
    state = sampled.initial_tick_state(ctrl, x0)
    p0 = float(pb.physics.equilibrium_pressure(x0, pb.PlantParams()))
    u, state, info = sampled.controller_step(ctrl, state, x0, p0)
    assert abs(info.s) < 1e-9 * pb.SMCGains().lam ** 2 * 1e-3
    assert info.v == 0.0 and info.a == 0.0                  # x_{-1} = x_0
    K = math.tan(math.pi * 20.0 * 1e-3)
    assert info.u_f == pytest.approx(K / (1 + K) * info.u_law, rel=1e-12)   # zero state
    assert u == max(-1.0, min(1.0, info.u_f))
    assert state.k == 1


def test_integral_is_updated_before_the_law():
    ctrl = sampled.sampled_controller("smc", trajectory=TR1, estimator=None)
    law = ctrl.chain.law
    m = sampled.Measurement(0.0130, 0.01, 0.2, 2.1e5)
    r = sampled.Reference(0.0127, 0.05, 0.0, -1.0)
    u, st, s = law.step((1e-6,), 5, m, r, 1e-3)
    assert st[0] == pytest.approx(1e-6 + 1e-3 * (0.0130 - 0.0127))
    e, e1, e2 = 0.0130 - 0.0127, 0.01 - 0.05, 0.2
    lam = pb.SMCGains().lam
    assert s == pytest.approx(e2 + 3 * lam * e1 + 3 * lam ** 2 * e + lam ** 3 * st[0], rel=1e-12)


def test_pidsmc_action_after_the_filter():
    ctrl = sampled.sampled_controller("pidsmc", trajectory=TR1, estimator=None)
    g = pb.PIDSMCGains()
    state = sampled.initial_tick_state(ctrl, 0.0127)
    ufs, us = [], []
    for k in range(200):
        u, state, info = sampled.controller_step(ctrl, state, 0.0127, 2.0e5, 0.0, 0.0)
        ufs.append(info.u_f)
        us.append(info.u if abs(info.u) < 1 else np.nan)
    ufs = np.asarray(ufs)
    J = 1e-3 * np.cumsum(ufs)                               # J_k = J_{k-1} + Ts u_f,k
    du = np.diff(np.concatenate([[0.0], ufs])) / 1e-3       # u_f,-1 = 0
    expect = ufs + g.ki * J + g.kd * du
    ok = ~np.isnan(us)
    assert ok.sum() > 10
    assert np.allclose(np.asarray(us)[ok], expect[ok], rtol=1e-12, atol=1e-15)


def test_unregistered_controller_is_refused_with_the_way_to_register():
    pb.register_controller("pid_test_only", lambda m, g, f: [], lambda m: None)
    try:
        with pytest.raises(ValueError, match="register_sampled_controller"):
            sampled.sampled_controller("pid_test_only")
    finally:
        pb.CONTROLLERS.pop("pid_test_only")
    with pytest.raises(ValueError, match="controller='nope'"):
        sampled.simulate_sampled("nope", duration=0.01)


def test_a_plugged_in_law_is_used_and_the_closed_valve_holds_the_plant():
    class ClosedValveLaw:
        def step(self, state, k, m, r, Ts):
            return 0.0, (state or 0) + 1, float("nan")

    pb.register_controller(
        "closed_test_only", lambda m, g, f: [], lambda m: None,
        sampled_chain=lambda model, gains, fp: sampled.SampledChain(ClosedValveLaw(), fp))
    try:
        res = sampled.simulate_sampled("closed_test_only", gains=object(), duration=0.1,
                                       sensor_suite="sampled")
    finally:
        pb.CONTROLLERS.pop("closed_test_only")
    assert np.all(res["u"] == 0.0)
    # valve closed, starting at rest at the equilibrium pressure: nothing moves
    assert np.max(np.abs(res["x"] - res["x"][0])) < 1e-12
    assert np.max(np.abs(res["mdot"])) == 0.0


def test_zero_order_hold_rk4_matches_an_adaptive_solver():
    for setting, tol in (("sampled", 2e-5), ("realistic", 1e-6)):
        a = sampled.simulate_sampled("pidsmc", trajectory=TR1, duration=0.15, sensor_suite=setting)
        b = sampled.simulate_sampled("pidsmc", trajectory=TR1, duration=0.15, sensor_suite=setting,
                                     integrator="LSODA")
        assert np.max(np.abs(a["x"] - b["x"])) < tol
        assert np.ptp(a["x"]) > 1e-4


def test_sampled_loop_approaches_the_continuous_loop_as_ts_shrinks():
    cont = {Ts: pb.simulate(pb.closed_loop("smc", trajectory=TR1), duration=0.2, dt=Ts)
            for Ts in (1e-3, 1e-4)}
    err = {}
    for Ts, sub in ((1e-3, 8), (1e-4, 1)):
        res = sampled.simulate_sampled("smc", trajectory=TR1, duration=0.2, Ts=Ts, substeps=sub,
                                       sensor_suite="sampled")
        err[Ts] = np.max(np.abs(res["x"] - cont[Ts]["x"]))
    assert err[1e-4] < 5e-5
    assert err[1e-4] < 0.3 * err[1e-3]


def _chattering(res, t0=0.1):
    """RMS of the tick-to-tick change of the valve command after t0 (the stated measure)."""
    keep = res.time >= t0
    return float(np.sqrt(np.mean(np.diff(res["u"][keep]) ** 2)))


def test_the_20hz_filter_reduces_command_chattering_with_realistic_sensors():
    # with the firmware's estimator (filtered differences) the estimates are noise-dominated
    kw = dict(trajectory=TR1, duration=0.4, sensor_suite="realistic", estimator="differences")
    filtered = sampled.simulate_sampled("smc", **kw)
    raw = sampled.simulate_sampled("smc", filter_params=None, **kw)
    c_f, c_r = _chattering(filtered), _chattering(raw)
    assert c_r > 0.3            # without the filter the command chatters (full-scale jumps)
    assert c_f < 0.3 * c_r
    # the default estimator removes most of that chattering before the filter
    raw_default = sampled.simulate_sampled("smc", trajectory=TR1, duration=0.4,
                                           sensor_suite="realistic", filter_params=None)
    assert _chattering(raw_default) < 0.3 * c_r


def test_noise_seed_reproducibility():
    a = sampled.simulate_sampled("smc", trajectory=TR1, duration=0.05, sensor_suite="realistic")
    b = sampled.simulate_sampled("smc", trajectory=TR1, duration=0.05, sensor_suite="realistic")
    c = sampled.simulate_sampled("smc", trajectory=TR1, duration=0.05, sensor_suite="realistic",
                                 seed=99)
    assert np.array_equal(a["x_meas"], b["x_meas"]) and np.array_equal(a["x"], b["x"])
    assert not np.array_equal(a["p_meas"], c["p_meas"])


def test_result_is_a_simulation_result_with_named_signals():
    res = sampled.simulate_sampled("pidsmc", trajectory=TR1, duration=0.3)
    assert isinstance(res, pb.SimulationResult)
    assert res.setting == "sampled" and res.Ts == 1e-3
    assert len(res.time) == 301 and res.time[1] == pytest.approx(1e-3)
    for name in ("x", "xd", "u", "u_f", "u_c", "s", "mdot", "x_meas", "p_meas", "v_est", "a_est"):
        assert res[name].shape == (301,)
    assert np.all(np.abs(res["u"]) <= 1.0)
    m = response_metrics(res, 0.1)
    assert m.max < 0.01


def test_takes_a_closed_loop_and_its_replaced_blocks():
    loop = pb.closed_loop("smc", trajectory=TR1,
                          replace={"valve": valve_block(ValveDynamics(0.02, 0.2))})
    slow = sampled.simulate_sampled(loop, duration=0.2)
    ideal = sampled.simulate_sampled("smc", trajectory=TR1, duration=0.2)
    assert "valve_spool" in slow.state_labels
    assert np.max(np.abs(slow["x"] - ideal["x"])) > 1e-4


@pytest.mark.parametrize("kwargs, name", [
    ({"Ts": 0.0}, "Ts"), ({"duration": -1.0}, "duration"), ({"substeps": 0}, "substeps"),
    ({"sensor_suite": "perfect"}, "setting"), ({"filter_params": "twenty"}, "filter_params"),
    ({"integrator": "euler"}, "integrator"),
])
def test_bad_arguments_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        sampled.simulate_sampled("smc", **{"duration": 0.01, **kwargs})


def test_pfpa_compare_realistic_reports_each_setting(capsys):
    import json
    from pfpa_blocks.cli import main
    assert main(["compare", "--realistic", "--controllers", "smc", "--duration", "0.3",
                 "--t-start", "0.1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert sorted({r["setting"] for r in rows}) == ["ideal", "realistic", "sampled"]
    assert len(rows) == 6 and all(r["controller"] == "smc" for r in rows)
    by = {(r["setting"], r["freq_hz"]): r for r in rows}
    # the settings are really different simulations
    assert by[("ideal", 1.0)]["rms_mm"] != by[("realistic", 1.0)]["rms_mm"]
    assert by[("ideal", 1.0)]["rms_mm"] != by[("sampled", 1.0)]["rms_mm"]


def test_tracking_estimator_plugs_into_the_tick_and_reduces_realistic_errors():
    tr = pb.Trajectory(freq_hz=0.5)
    runs = {}
    for name, est in (("contract", estimators.Estimator()),
                      ("tracker", estimators.TrackingEstimator(bandwidth_hz=40.0))):
        suite = SensorSuite(estimator=est)
        res = sampled.simulate_sampled("smc", trajectory=tr, duration=1.5, sensor_suite=suite,
                                       valve=ValveDynamics())
        runs[name] = response_metrics(res, 0.5)
    assert runs["tracker"].max < runs["contract"].max
    assert runs["tracker"].rms < runs["contract"].rms


@pytest.mark.parametrize("kernel", ["python", "compiled"])
@pytest.mark.parametrize("estimator", ["tracking", "differences"])
def test_the_estimator_starts_at_the_first_measurement_not_the_true_position(kernel, estimator):
    # the firmware can only start its estimator on the code it reads (x_{-1} = x_meas,0):
    # at rest on the reference the first tick then sees no motion. Starting from the true
    # x_0 instead read the 0-1 code quantisation step as a velocity kick
    suite = SensorSuite(noise_volts=0.0, estimator=estimators.make_estimator(estimator))
    sim = sampled.simulate_sampled("pidsmc", sensor_suite=suite, duration=0.01, kernel=kernel)
    assert sim["x_meas"][0] != sim["x"][0]          # the quantisation step is there
    assert sim["x_est"][0] == sim["x_meas"][0]
    assert sim["v_est"][0] == 0.0 and sim["a_est"][0] == 0.0
