"""Run logs (CSV + JSON sidecar), the results adapter and the byte transports."""
import csv
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from pfpa_blocks.sim.metrics import tracking_metrics, response_metrics
from pfpa_blocks.rig.log import LinkStats, RunLog, read_log, sidecar_path
from pfpa_blocks.rig.results import load_result, rig_result
from pfpa_blocks.rig.transport import FaultyTransport, TransportClosed, memory_pair
from pfpa_blocks.rig.valve_pwm import VALVE_COUNTS_NONE
from pfpa_blocks.sim.simulate import SimulationResult


def _write(log, n, start=0):
    for k in range(start, start + n):
        log.append(seq=k & 0xFFFF, tick=1000 + k, t_s=k * 1e-3, x=0.01 + 1e-6 * k,
                   p=2e5 + k, xd=0.0127, u=-0.5, valve_counts=400, u_valve=-0.4997,
                   flags=5, isr_cycles=3000)


def test_csv_has_the_required_columns_and_sidecar_the_metadata(tmp_path):
    path = tmp_path / "a.csv"
    log = RunLog(path, {"params": {"lam": 125.0}, "firmware_version": "1.2.3"})
    _write(log, 5)
    log.finish(True, LinkStats(samples=5))
    with open(path) as fh:
        rows = list(csv.reader(fh))
    for col in ("seq", "t_s", "x_mm", "p_kpa", "ref_mm", "u", "valve_counts", "u_valve"):
        assert col in rows[0]
    assert len(rows) == 6
    assert float(rows[3][rows[0].index("x_mm")]) == pytest.approx(10.002)
    assert float(rows[3][rows[0].index("p_kpa")]) == pytest.approx(200.002)
    assert int(rows[3][rows[0].index("valve_counts")]) == 400
    assert float(rows[3][rows[0].index("u_valve")]) == pytest.approx(-0.4997)
    meta = json.loads(sidecar_path(path).read_text())
    assert meta["complete"] is True and meta["firmware_version"] == "1.2.3"
    assert meta["params"]["lam"] == 125.0
    assert meta["start_time"].startswith("20") and meta["end_time"] >= meta["start_time"]
    assert meta["link"]["samples"] == 5 and meta["link"]["lossless"] is True


def test_a_run_that_dies_is_marked_incomplete_on_disk_with_every_row(tmp_path):
    # a child process logs 250 rows and is killed without finishing the log
    path = tmp_path / "killed.csv"
    code = textwrap.dedent(f"""
        import os
        from pfpa_blocks.rig.log import RunLog
        from pfpa_blocks.rig.valve_pwm import VALVE_COUNTS_NONE
        log = RunLog({str(path)!r}, {{"controller": "smc"}})
        for k in range(250):
            log.append(k, k, k * 1e-3, 0.01, 2e5, 0.0127, 0.0, VALVE_COUNTS_NONE, float('nan'), 1, 0)
        log.flush()
        os._exit(9)
    """)
    r = subprocess.run([sys.executable, "-c", code])
    assert r.returncode == 9
    cols, meta = read_log(path)
    assert meta["complete"] is False
    assert len(cols["seq"]) == 250
    with pytest.raises(ValueError, match="incomplete"):
        read_log(path, allow_incomplete=False)


def test_a_torn_last_line_is_skipped_not_fatal(tmp_path):
    path = tmp_path / "torn.csv"
    log = RunLog(path)
    _write(log, 3)
    log.finish(False, reason="link lost")
    with open(path, "a") as fh:
        fh.write("3,1003,0.0")
    cols, meta = read_log(path)
    assert len(cols["tick"]) == 3 and meta["reason"] == "link lost"


def test_log_refuses_a_name_that_is_not_csv(tmp_path):
    with pytest.raises(ValueError, match="path"):
        RunLog(tmp_path / "run.txt")


def test_read_log_refuses_a_foreign_csv(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="header"):
        read_log(path)


def test_read_log_reads_a_format_1_log_without_the_valve_counts(tmp_path):
    # a log written before TELEMETRY carried the PWM counts (LOG_FORMAT 1): its columns
    # as they were, written here by hand, not by the current writer
    path = tmp_path / "old.csv"
    path.write_text("seq,tick,t_s,x_mm,p_kpa,ref_mm,u,flags,isr_cycles\n"
                    "0,10,0.000,0.0000,101.325,12.7,0.6,5,3000\n"
                    "1,11,0.001,0.0152,101.900,12.7,-0.6,5,3001\n")
    sidecar_path(path).write_text(json.dumps({"complete": True, "log_format": 1}))
    cols, meta = read_log(path)
    assert list(cols["tick"]) == [10, 11] and list(cols["u"]) == [0.6, -0.6]
    assert list(cols["p_kpa"]) == [101.325, 101.9] and list(cols["isr_cycles"]) == [3000, 3001]
    assert list(cols["valve_counts"]) == [VALVE_COUNTS_NONE] * 2     # not recorded then
    assert np.all(np.isnan(cols["u_valve"]))


def test_result_is_a_simulation_result_and_round_trips_through_the_log(tmp_path):
    t = np.arange(0, 3.001, 1e-3)
    xd = 0.0127 + 0.008 * np.sin(np.pi * t)
    x = xd + 1e-4 * np.cos(7 * t)
    res = rig_result(t, x, xd, np.zeros_like(t), np.full_like(t, 2e5))
    assert isinstance(res, SimulationResult)
    m = response_metrics(res, t_start=1.0)
    assert m.rms == pytest.approx(tracking_metrics(t, x, xd, 1.0).rms)
    path = tmp_path / "r.csv"
    log = RunLog(path)
    for k in range(len(t)):
        log.append(k, k, t[k], x[k], 2e5, xd[k], 0.0, VALVE_COUNTS_NONE, np.nan, 1, 0)
    log.finish(True)
    back = load_result(path)
    assert back.complete
    assert response_metrics(back, t_start=1.0).rms == pytest.approx(m.rms, rel=1e-6)


def test_memory_pair_moves_bytes_both_ways_and_reports_closing():
    a, b = memory_pair()
    a.write(b"hello")
    assert b.read(0.1) == b"hello"
    b.write(b"x")
    assert a.read(0.1) == b"x"
    assert a.read(0.01) == b""
    b.close()
    with pytest.raises(TransportClosed):
        a.read(0.01)
    with pytest.raises(TransportClosed):
        a.write(b"y")


def test_faulty_transport_counts_what_it_damaged():
    a, b = memory_pair()
    f = FaultyTransport(a, corrupt_rate=0.5, drop_rate=0.2, seed=1)
    b.write(bytes(range(256)) * 4)
    got = f.read(0.1)
    assert len(got) == 1024 - f.dropped
    assert f.dropped > 0 and f.corrupted > 0
    diff = sum(1 for x, y in zip(got, bytes(range(256)) * 4) if x != y)
    assert diff > 0


@pytest.mark.parametrize("kw", [{"corrupt_rate": 1.5}, {"drop_rate": -0.1},
                                {"stall_after": -1}, {"close_after": 2.5}])
def test_faulty_transport_rejects_bad_settings_naming_them(kw):
    a, _ = memory_pair()
    with pytest.raises(ValueError, match=next(iter(kw))):
        FaultyTransport(a, **kw)


def test_close_after_n_bytes_delivers_exactly_n_then_closes():
    a, b = memory_pair()
    f = FaultyTransport(a, close_after=10)
    b.write(bytes(30))
    assert len(f.read(0.1)) == 10
    with pytest.raises(TransportClosed):
        f.read(0.1)


def test_live_plot_follows_a_run_and_ends_with_every_sample():
    import matplotlib
    matplotlib.use("Agg")
    from pfpa_blocks.rig.emulator import SimulatedRig
    from pfpa_blocks.rig.live import LivePlot

    live = LivePlot(window_s=None)
    with SimulatedRig(speed=2.0) as rig:
        res = rig.run("pidsmc", duration=0.8, live=live, live_period_s=0.05)
    assert live.updates >= 2
    t, x = live.line_x.get_data()
    assert len(t) == len(res.time) == 801
    assert np.allclose(x, res["x"] * 1e3)
    with pytest.raises(ValueError, match="window_s"):
        LivePlot(window_s=0)
