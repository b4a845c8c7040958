"""The valve's PWM counts: their one decoding, the logs that carry them, and the FIL's
sensors (the same SensorSuite code path as the emulated rig's)."""
import dataclasses

import numpy as np
import pytest

from pfpa_blocks.model import sensors
from pfpa_blocks.ident.identify import read_experiment
from pfpa_blocks.rig.emulator import SimulatedRig
from pfpa_blocks.rig.fil import FilPlant, FilProcess, fil_sensors
from pfpa_blocks.rig.log import RunLog, read_log
from pfpa_blocks.rig.valve_pwm import (PWM_TOP, VALVE_COUNTS_NONE, applied_command,
                                       has_counts)
from pfpa_blocks.ident.simulated_logs import realistic_sensors


def test_counts_decode_to_the_duty_over_the_span_clipped_to_the_valve():
    # the ends of the PWM are the ends of the valve; mid-scale is the null
    assert applied_command(0, 0.5, 0.5) == -1.0
    assert applied_command(PWM_TOP, 0.5, 0.5) == 1.0
    # a count is 1 / (span TOP) of command, whichever the calibration
    for null, span in ((0.5, 0.5), (0.6, 0.3)):
        step = applied_command(1000, null, span) - applied_command(999, null, span)
        assert step == pytest.approx(1.0 / (span * PWM_TOP))
    # duties beyond null +/- span are the valve's ends, and arrays decode elementwise
    got = applied_command(np.array([0, 800, PWM_TOP]), 0.6, 0.3)
    assert got[0] == -1.0 and got[2] == 1.0 and -1.0 < got[1] < 1.0


@pytest.mark.parametrize("kwargs, name", [
    (dict(counts=VALVE_COUNTS_NONE, valve_null=0.5, valve_span=0.5), "counts=65535"),
    (dict(counts=-1, valve_null=0.5, valve_span=0.5), "counts=-1"),
    (dict(counts=10, valve_null=0.5, valve_span=0.0), "valve_span=0.0"),
    (dict(counts=10, valve_null=0.5, valve_span=0.5, top=0), "top=0"),
])
def test_counts_without_a_meaning_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        applied_command(**kwargs)


def test_the_sentinel_means_no_counts():
    assert has_counts([0, 800, PWM_TOP])
    assert not has_counts([800, VALVE_COUNTS_NONE])
    assert not has_counts([])


def test_the_emulated_rig_logs_the_sentinel_and_no_applied_command(tmp_path):
    out = tmp_path / "emu.csv"
    with SimulatedRig() as rig:
        rig.run("pidsmc", duration=0.2, out=out)
    cols, meta = read_log(out)
    assert len(cols["valve_counts"]) == 201
    assert np.all(cols["valve_counts"] == VALVE_COUNTS_NONE)
    assert np.all(np.isnan(cols["u_valve"]))
    assert meta["units"]["valve_counts"] == "PWM counts"


def _open_loop_log(path, role, counts, u, params, u_valve=None):
    """A rig log as the host writes it: ``u_valve`` decoded from the counts with the
    run's calibration, unless given."""
    if u_valve is None:
        u_valve = [applied_command(c, params["valve_null"], params["valve_span"])
                   if c != VALVE_COUNTS_NONE else np.nan for c in counts]
    log = RunLog(path, {"identify_role": role, "controller": "open", "params": params})
    for k, (c, uk, seen) in enumerate(zip(counts, u, u_valve)):
        log.append(k, k, k * 1e-3, 0.0, 101.3e3, 0.0, uk, c, seen, 1, 0)
    log.finish(True)
    return path


def test_read_experiment_simulates_what_the_valve_saw_where_the_log_has_counts(tmp_path):
    u = np.array([-1.0, 0.0, 0.6, 0.6, 1.0])
    counts = [0, 800, 1279, 1279, PWM_TOP]
    cal = {"valve_null": 0.5, "valve_span": 0.5}
    exp = read_experiment(_open_loop_log(tmp_path / "d.csv", "dynamic", counts, u, cal))
    # the log's u_valve, to its 9 printed digits: the counts decoded once, by the host
    np.testing.assert_allclose(exp.u, applied_command(np.array(counts), 0.5, 0.5),
                               rtol=0, atol=1e-9)
    assert exp.u[2] != 0.6 and abs(exp.u[2] - 0.6) <= 0.5 / (0.5 * PWM_TOP)
    # the column is what is fitted, not a second decoding of the counts
    odd = read_experiment(_open_loop_log(tmp_path / "o.csv", "dynamic", counts, u, cal,
                                         u_valve=0.99 * u))
    np.testing.assert_allclose(odd.u, 0.99 * u, rtol=1e-8)
    # a static experiment keeps the program's levels: they mark its rests (u = 0 closed)
    static = read_experiment(_open_loop_log(tmp_path / "s.csv", "static", counts, u, cal))
    assert np.array_equal(static.u, u)
    # no counts (a rig whose valve takes u as is): the logged command
    none = read_experiment(_open_loop_log(tmp_path / "n.csv", "dynamic",
                                          [VALVE_COUNTS_NONE] * 5, u, cal))
    assert np.array_equal(none.u, u)


def test_read_experiment_refuses_counts_without_the_command_they_decode_to(tmp_path):
    path = _open_loop_log(tmp_path / "d.csv", "dynamic", [0, 800], [-1.0, 0.0],
                          {"valve_null": 0.5, "valve_span": 0.5}, u_valve=[np.nan] * 2)
    with pytest.raises(ValueError, match="no u_valve in 2 rows"):
        read_experiment(path)


# --- the FIL's sensors ------------------------------------------------------------------

def test_the_fil_plant_reads_its_sensors_through_the_sensor_suite():
    """Noise-free by default (the codes of the exact x and P); with a suite, the codes
    are those SensorSuite.codes gives from the same generator, the noise included."""
    suite = realistic_sensors(5)
    plant, quiet = FilPlant(sensors=suite), FilPlant()
    rng = suite.rng()
    for ocr in (1200, 1200, 400, 1599):
        got, exact = plant.step(ocr, PWM_TOP), quiet.step(ocr, PWM_TOP)
        x, p, atm = plant.ticker.x, plant.ticker.p, plant.ticker.plant.p_atm
        assert got == suite.codes(x, p, rng, atm)
        assert exact == fil_sensors().codes(x, p, None, atm)
    # the noise changes codes over a run (2.5 mV is half a code)
    codes = [plant.step(1200, PWM_TOP) for _ in range(200)]
    assert len({c for c, _ in codes}) > 1


def test_the_fil_plant_hears_the_counts_as_the_host_decodes_them():
    plant = FilPlant(valve_null=0.6, valve_span=0.3)
    assert plant.valve_command(1000, PWM_TOP) == applied_command(1000, 0.6, 0.3)
    assert plant.valve_command(5, 0) == -1.0              # Timer4 not yet set up: duty 0
    assert plant.valve_command(PWM_TOP + 3, PWM_TOP) == 1.0   # OCR above TOP: pin high


def test_the_fil_takes_noise_and_seed_only_and_refuses_other_sensors():
    fil = FilProcess(start=False, sensors=realistic_sensors(3))
    assert (fil.noise_volts, fil.noise_seed) == (realistic_sensors(3).noise_volts, 3)
    other = dataclasses.replace(realistic_sensors(3), potentiometer=sensors.Potentiometer(
        stroke=0.1))
    with pytest.raises(ValueError, match="sensors.potentiometer"):
        FilProcess(start=False, sensors=other)
    with pytest.raises(ValueError, match="potentiometer"):
        FilPlant(sensors=dataclasses.replace(fil_sensors(), potentiometer=None))
