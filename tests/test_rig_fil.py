"""Firmware in the loop, the acceptance runs: PIDSMC, 0.5 Hz, 20 s, through the real ELF in
simavr, talked to by pyserial on the pseudo-terminal.

Each run must log one sample per millisecond with no sequence gaps. Agreement with the
package's sampled-data simulation is shown in two steps (docs/rig.md, "FIL vs the
simulation"):

1. The FIL is the contract's loop, exactly: its log equals, tick by tick, the host-built
   firmware tick run against the FIL's plant in the harness's order (tests/fil_replica.py;
   measured over 20 s: every position code equal, the command within 7e-7). So the
   harness adds no timing of its own: one tick of measurement delay, the command held
   from the next millisecond, as in ``simulate_sampled``.
2. What still differs from ``simulate_sampled`` is the firmware's arithmetic (float32,
   fixed-point tracker, model terms read at the nearest code) and its 1/800 PWM. Those
   are tiny per tick, but the closed loop chatters on the 0.05 mm position quantum and
   any difference reshuffles the chattering: over ten reference offsets spanning one code
   the per-run FIL - sim difference has a standard deviation of about 0.7 % (RMS, mean
   and max alike, scripts/fil_vs_sampled.py), so one run cannot resolve 1 %. The issue's
   1 % is therefore asserted on the mean over four reference offsets, the odd eighths of
   a code (chosen before any of them had been run), and each run within 2.5 % (over
   3 standard deviations of that spread).

This is the suite's one long test (~2 minutes of wall time: the harness runs at real time
so that the firmware's 250 ms heartbeat timeout means what it means on the bench).
"""
import numpy as np
import pytest

import fil_replica
from test_firmware_host import Cfg
from conftest import require_tools
from pfpa_blocks.model import sensors
from pfpa_blocks.control.estimators import FIRMWARE_ESTIMATOR, make_estimator
from pfpa_blocks.sim.metrics import response_metrics, tracking_metrics
from pfpa_blocks.model.params import Trajectory
from pfpa_blocks.rig import connect, read_log
from pfpa_blocks.rig import protocol as P
from pfpa_blocks.sim.sampled import simulate_sampled
from pfpa_blocks.control.sensing import SensorSuite

DURATION_S = 20.0
T_START_S = 2.0
N_TICKS = int(DURATION_S * 1000) + 1
LSB_M = sensors.Potentiometer().code_calibration(sensors.ADC())[1]
#: reference offsets [m]: 12.7 mm plus the odd eighths of one position code
OFFSETS = tuple(12.7e-3 + (2 * m + 1) * LSB_M / 8 for m in range(4))


@pytest.fixture(scope="module")
def fil_runs(tmp_path_factory):
    require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
    runs = []
    for i, offset in enumerate(OFFSETS):
        out = tmp_path_factory.mktemp("fil") / f"pidsmc_0.5hz_{i}.csv"
        with connect("fil", x0=offset) as rig:
            res = rig.run("pidsmc", Trajectory(freq_hz=0.5, offset=offset),
                          duration=DURATION_S, out=out)
            runs.append((offset, res, out, rig.firmware_version))
    return runs


def test_fil_logs_one_sample_per_millisecond_without_gaps(fil_runs):
    for _, res, out, _ in fil_runs:
        assert len(res.time) == N_TICKS
        assert np.all(np.diff(res.tick) == 1)
        assert res.stats.seq_gaps == 0 and res.stats.missing_ticks == 0
        assert res.stats.crc_errors == 0 and res.stats.tx_dropped_flags == 0
        cols, meta = read_log(out)
        assert meta["complete"] is True and len(cols["seq"]) == N_TICKS
        assert np.all(np.diff(cols["tick"]) == 1)


def test_fil_ran_the_real_firmware(fil_runs):
    _, res, out, fw = fil_runs[0]
    cols, meta = read_log(out)
    assert fw == ".".join(map(str, P.FIRMWARE_VERSION))
    # the simulated AVR timed its own control interrupt (Timer1): a real, nonzero
    # duration, within the 16,000-cycle tick on average (the budget itself is the
    # firmware's acceptance test, make -C firmware check)
    cycles = cols["isr_cycles"][1:]
    assert cycles.min() > 0
    assert cycles.mean() < 16000


def test_fil_is_the_host_built_tick_in_the_contracts_loop(fil_runs):
    require_tools("make", "g++")
    offset, res, out, _ = fil_runs[0]
    cols, meta = read_log(out)
    x_mm, u = fil_replica.replay(fil_replica.load(), meta["params"], offset, N_TICKS)
    # every tick reads the same position code (one code is 0.0496 mm; the log prints the
    # float32 value), and the commands differ by float rounding only (AVR vs host libm)
    assert np.abs(x_mm - cols["x_mm"]).max() < 1e-4
    assert np.abs(u - cols["u"]).max() < 1e-5
    # TELEMETRY valve_counts is what the tick wrote to OCR4A: the host-built
    # pfpa_valve_counts of the logged command, every tick
    lib = fil_replica.load()
    cfg = Cfg(lib, meta["params"])
    counts = [lib.pfpa_valve_counts(cfg.ptr, float(v)) for v in cols["u"]]
    assert np.array_equal(counts, cols["valve_counts"])


def _sim_metrics(offset):
    """The sampled-data simulation of the same case, the firmware's default estimator,
    noise-free 10-bit sensors; metrics of the measured position (what the rig logs)."""
    sim = simulate_sampled("pidsmc", trajectory=Trajectory(freq_hz=0.5, offset=offset),
                           duration=DURATION_S,
                           sensor_suite=SensorSuite(
                               noise_volts=0.0, estimator=make_estimator(FIRMWARE_ESTIMATOR)))
    return tracking_metrics(sim.time, sim["x_meas"], sim["xd"], T_START_S)


def test_fil_tracking_agrees_with_the_sampled_data_simulation(fil_runs):
    diffs = []
    for offset, res, _, _ in fil_runs:
        m_rig, m_sim = response_metrics(res, T_START_S), _sim_metrics(offset)
        d = {k: 100.0 * (getattr(m_rig, k) / getattr(m_sim, k) - 1.0)
             for k in ("rms", "mean", "max")}
        for k, v in d.items():
            assert abs(v) <= 2.5, (f"offset {offset * 1e3:.4f} mm, {k}: FIL "
                                   f"{getattr(m_rig, k) * 1e3:.4f} mm vs sampled "
                                   f"{getattr(m_sim, k) * 1e3:.4f} mm ({v:+.2f} %)")
        diffs.append(d)
    for k in ("rms", "mean", "max"):
        mean = np.mean([d[k] for d in diffs])
        assert abs(mean) <= 1.0, f"{k}: FIL - sampled {mean:+.2f} % on average over {OFFSETS}"


def test_the_replica_refuses_an_unknown_tick():
    with pytest.raises(ValueError, match=r"tick='avr'.*'firmware', 'python'"):
        fil_replica.replay(None, {}, 12.7e-3, 1, tick="avr")
