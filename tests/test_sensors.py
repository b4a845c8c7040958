"""Sensors, ADC, estimator and valve realism (pfpa_blocks.model.sensors)."""
import math

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import pfpa_blocks as pb
from pfpa_blocks.model import physics, sensors
from pfpa_blocks.control.sensing import SensorSuite
from pfpa_blocks.model.valve import ValveDynamics, deadband_opening, valve_block
from pfpa_blocks.control.estimators import Estimator, TrackingEstimator, estimator_step

P = pb.PlantParams()


def test_mpx5700gp_datasheet_points():
    s = sensors.PressureSensor()
    # datasheet: Vout = Vs (0.0012858 P + 0.04), Vs = 5 V -> 0.2 V at 0 kPa gauge,
    # 4.7003 V at 700 kPa gauge
    assert s.voltage(101.3e3) == pytest.approx(0.2, abs=1e-12)
    assert s.voltage(101.3e3 + 700e3) == pytest.approx(4.7003, abs=1e-9)
    assert s.pressure(s.voltage(250e3)) == pytest.approx(250e3, rel=1e-12)


def test_adc_codes_follow_the_datasheet_formula():
    adc = sensors.ADC()
    assert adc.code(0.0) == 0
    assert adc.code(2.5) == 512            # 1024 * 2.5 / 5
    assert adc.code(4.999) == 1023
    assert adc.code(6.0) == 1023           # clipped
    assert adc.code(-1.0) == 0
    assert adc.lsb == pytest.approx(5.0 / 1024)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 0.999))
def test_potentiometer_quantization_within_half_a_code(frac):
    suite = SensorSuite(pressure=None, noise_volts=0.0)
    pot = suite.potentiometer
    x = pot.x_zero + frac * pot.stroke            # anywhere on the pot's full scale
    xm, _ = suite.measure(x, 2e5, None, P.p_atm)
    assert abs(xm - x) <= pot.stroke / 1024 / 2 * (1 + 1e-9)


def test_the_default_pot_reads_the_whole_stroke_off_the_adc_rails():
    """The firmware trips on the raw codes 0 and 1023 whatever the calibration, so with
    the default mount every position the actuator reaches must read inside codes
    1..1022: rest (x = 0, where a run starts), the geometric limit (L = b / sqrt(3)), and
    the SET_PARAMS position limits, x_min reading above code 0 (the limit trips before
    the rail)."""
    from pfpa_blocks.rig import protocol

    adc, pot = sensors.ADC(), sensors.Potentiometer()
    lims = protocol.set_params_defaults()
    lo, hi = physics.reachable_stroke(P)
    xs = np.linspace(min(lo, lims["x_min"]), max(P.x_max, lims["x_max"]), 2001)
    codes = adc.code(pot.voltage(xs))
    assert codes.min() >= 1 and codes.max() <= adc.levels - 2, (codes.min(), codes.max())
    assert adc.code(pot.voltage(0.0)) > 1            # rest: not one code off the rail
    # code 0 (what a broken wire reads) converts below the x_min limit
    assert float(pot.position(adc.volts(0))) < lims["x_min"]
    # the firmware's default calibration is this pot, read by this ADC
    assert (lims["pos_offset"], lims["pos_gain"]) == pytest.approx(pot.code_calibration(adc))


def test_codes_then_read_is_measure():
    suite = SensorSuite(noise_volts=2.5e-3, seed=3)
    x, p = np.linspace(0.0, 0.03, 7), np.linspace(1.2e5, 4e5, 7)
    m = suite.measure(x, p, suite.rng(), P.p_atm)
    cx, cp = suite.codes(x, p, suite.rng(), P.p_atm)
    r = suite.read((cx, cp), x, p)
    assert np.array_equal(m[0], r[0]) and np.array_equal(m[1], r[1])
    assert cx.dtype.kind == "i" and cx.min() >= 1      # x = 0 reads off the rail
    exact = SensorSuite.exact()
    assert exact.codes(x, p, None, P.p_atm) == (None, None)



@pytest.mark.parametrize("suite", [SensorSuite(noise_volts=2.5e-3, seed=5),
                                   SensorSuite(noise_volts=2.5e-3, seed=5,
                                                       pressure=None)])
def test_noise_drawn_up_front_is_the_tick_by_tick_stream(suite):
    """The compiled loop draws the noise up front (noise, measure_with_noise); the Python
    loop and the emulator draw it tick by tick (measure, codes): the same readings."""
    x, p = 0.0127, 2.5e5
    ahead = suite.noise(suite.rng(), 5)
    rng = suite.rng()
    for wx, wp in ahead:
        assert suite.measure(x, p, rng, P.p_atm) == \
            tuple(float(v) for v in suite.measure_with_noise(x, p, wx, wp, P.p_atm))

@settings(max_examples=200, deadline=None)
@given(st.floats(P.p_atm, P.p_atm + 690e3))
def test_pressure_quantization_within_half_a_code(p):
    suite = SensorSuite(potentiometer=None, noise_volts=0.0)
    _, pm = suite.measure(0.01, p, None, P.p_atm)
    half_code_pa = 5.0 / 1024 / (5.0 * 0.0012858) * 1e3 / 2     # 0.38 kPa
    assert abs(pm - p) <= half_code_pa * (1 + 1e-9)


def test_noise_is_seeded_and_has_the_stated_size():
    suite = SensorSuite(potentiometer=None, noise_volts=2.5e-3, seed=7)
    p_true = 2.345678e5
    a = [suite.measure(0.01, p_true, r, P.p_atm)[1] for r in [suite.rng()] for _ in range(4000)]
    b = [suite.measure(0.01, p_true, r, P.p_atm)[1] for r in [suite.rng()] for _ in range(4000)]
    assert a == b                                          # same seed, same noise
    err = np.asarray(a) - p_true
    # 2.5 mV on the sensor output is 2.5e-3 / (5 * 0.0012858) kPa = 389 Pa rms, plus
    # the quantization (762 Pa / sqrt(12) = 220 Pa rms), independent: ~447 Pa in total
    assert np.std(err) == pytest.approx(math.hypot(389.0, 220.0), rel=0.1)
    other = SensorSuite(potentiometer=None, noise_volts=2.5e-3, seed=8)
    c = [other.measure(0.01, p_true, r, P.p_atm)[1] for r in [other.rng()] for _ in range(50)]
    assert c != a[:50]


def test_estimator_tracks_a_ramp_and_a_parabola():
    Ts = 1e-3
    av, aa = Estimator().alphas(Ts)
    # ramp at 0.03 m/s: v -> 0.03, a -> 0
    x_prev, v, a = 0.0, 0.0, 0.0
    for k in range(1, 400):
        x = 0.03 * k * Ts
        v, a = estimator_step(x, x_prev, v, a, av, aa, Ts)
        x_prev = x
    assert v == pytest.approx(0.03, rel=1e-9)
    assert abs(a) < 1e-6
    # constant acceleration 2 m/s^2: a -> 2
    x_prev, v, a = 0.0, 0.0, 0.0
    for k in range(1, 600):
        x = 0.5 * 2.0 * (k * Ts) ** 2
        v, a = estimator_step(x, x_prev, v, a, av, aa, Ts)
        x_prev = x
    assert a == pytest.approx(2.0, rel=1e-6)


def test_estimator_smoothing_factors():
    av, aa = Estimator(f_v=100.0, f_a=50.0).alphas(1e-3)
    assert av == pytest.approx(1 - math.exp(-2 * math.pi * 0.1))
    assert aa == pytest.approx(1 - math.exp(-2 * math.pi * 0.05))


def test_deadband_opening():
    d = 0.05
    assert deadband_opening(0.04, d) == 0.0
    assert deadband_opening(-0.049, d) == 0.0
    assert deadband_opening(1.0, d) == pytest.approx(1.0)
    assert deadband_opening(0.525, d) == pytest.approx(0.5)
    assert deadband_opening(-0.525, d) == pytest.approx(-0.5)
    arr = deadband_opening(np.array([-2.0, 0.0, 0.525]), d)
    assert np.allclose(arr, [-1.0, 0.0, 0.5])


def test_valve_block_spool_lag_and_flow():
    dyn = ValveDynamics(tau=5e-3, deadband=0.05)
    blk = valve_block(dyn, P)
    T = np.linspace(0, 0.02, 201)
    p = 2.0e5
    U = np.vstack([np.full_like(T, 0.6), np.full_like(T, p)])
    res = ct.input_output_response(blk, T, U, [0.0], solve_ivp_method="LSODA",
                                   solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    spool = 0.6 * (1 - np.exp(-T / 5e-3))                 # first-order lag, by hand
    opening = np.sign(spool) * np.maximum(np.abs(spool) - 0.05, 0) / 0.95
    expect = opening * P.valve_area_max * physics.mass_flux(P.p_tank, p, P)
    mdot = np.asarray(res.outputs).reshape(-1)
    assert np.allclose(mdot, expect, rtol=1e-6, atol=1e-12)
    inside = spool < 0.05
    assert inside[1:].any() and np.all(mdot[inside] == 0.0)   # closed inside the dead band


def test_static_valve_block_without_lag():
    blk = valve_block(ValveDynamics(tau=0.0, deadband=0.1), P)
    assert blk.nstates == 0
    y = blk.output(0, [], [0.05, 2e5])
    assert float(np.squeeze(y)) == 0.0


@pytest.mark.parametrize("factory, name", [
    (lambda: sensors.Potentiometer(stroke=0.0), "stroke"),
    (lambda: sensors.ADC(bits=0), "bits"),
    (lambda: ValveDynamics(deadband=1.0), "deadband"),
    (lambda: ValveDynamics(tau=-1.0), "tau"),
    (lambda: SensorSuite(noise_volts=-1.0), "noise_volts"),
    (lambda: SensorSuite(delay_ticks=11), "delay_ticks"),
    (lambda: Estimator(f_v=600.0).alphas(1e-3), "f_v"),
])
def test_bad_parameters_name_themselves(factory, name):
    with pytest.raises(ValueError, match=name):
        factory()


def test_tracking_estimator_poles_and_exactness_on_its_model():
    Ts, fb = 1e-3, 25.0
    est = TrackingEstimator(bandwidth_hz=fb)
    K = np.array(est.gains(Ts))
    A = np.array([[1, Ts, Ts * Ts / 2], [0, 1, Ts], [0, 0, 1]])
    C = np.array([[1.0, 0.0, 0.0]])
    poles = np.linalg.eigvals((np.eye(3) - K[:, None] @ C) @ A)
    assert np.allclose(poles, math.exp(-2 * math.pi * fb * Ts), atol=1e-4)
    # constant acceleration is the tracker's own model: it converges to the exact v and a
    mem = (0.0, 0.0, 0.0)
    for k in range(1, 1500):
        x = 0.01 + 0.02 * k * Ts + 0.5 * 3.0 * (k * Ts) ** 2
        mem, xh, vh, ah = est.step(mem, x, 2e5, 0.0, tuple(K), Ts)
    t = 1499 * Ts
    assert vh == pytest.approx(0.02 + 3.0 * t, rel=1e-6)
    assert ah == pytest.approx(3.0, rel=1e-6)
    with pytest.raises(ValueError, match="bandwidth_hz"):
        TrackingEstimator(bandwidth_hz=600.0).gains(1e-3)
