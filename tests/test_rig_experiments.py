"""The same experiment tests against every rig: the emulator, the firmware in the loop
(real ELF in simavr behind a pty) and, when one is attached, a real board.

The board joins when ``PFPA_RIG_PORT`` names its port (or ``auto``); it is never
required. The FIL rig needs the AVR toolchain and simavr (``require_tools``: a skip on a
laptop, a failure in CI).
"""
import math
import os

import numpy as np
import pytest

import pfpa_blocks

from conftest import require_tools
from pfpa_blocks.model.params import Trajectory
from pfpa_blocks.rig import (ParamsRejected, RigNotFound, RunIncomplete, connect, find_mega,
                             load_result, read_log)
from pfpa_blocks.rig import protocol as P

RIGS = ["sim", "fil", "board"]


def _open(kind):
    if kind == "sim":
        return connect("sim", stall_s=2.0)
    if kind == "fil":
        require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
        return connect("fil")
    port = os.environ.get("PFPA_RIG_PORT")
    if not port:
        try:
            port = find_mega()
        except (RigNotFound, ImportError):
            pytest.skip("no board attached (none found by USB VID:PID; PFPA_RIG_PORT=... "
                        "names one explicitly)")
    return connect(port)


@pytest.fixture(params=RIGS, scope="module")
def rig(request):
    r = _open(request.param)
    yield r
    r.close()


def _reference(t, traj):
    # the sinusoid of the experiment, written from its definition (not from the package)
    return traj.offset + traj.amplitude * np.sin(2 * math.pi * traj.freq_hz * t + traj.phase)


def test_handshake_reports_the_protocol_this_host_speaks(rig):
    assert rig.hello["protocol_version"] == P.PROTOCOL_VERSION
    assert rig.hello["tick_hz"] == 1000
    assert rig.hello["baud"] == 1_000_000
    assert rig.firmware_version.count(".") == 2


def test_short_run_logs_one_row_per_tick_and_reads_back(rig, tmp_path):
    traj = Trajectory(freq_hz=1.0, amplitude=4e-3, offset=12.7e-3)
    out = tmp_path / "run.csv"
    res = rig.run("pidsmc", traj, duration=1.0, out=out)
    # 1 kHz for 1 s, both ends included, consecutive ticks, nothing lost
    assert len(res.time) == 1001
    assert np.all(np.diff(res.tick) == 1)
    assert res.stats.lossless, res.stats.summary()
    assert res.time[0] == 0.0 and res.time[-1] == pytest.approx(1.0)
    # the reference the firmware tracked is the sinusoid asked for (float32 on the AVR)
    assert np.max(np.abs(res["xd"] - _reference(res.time, traj))) < 2e-6
    # the controller moved the valve and the muscle follows the sinusoid
    assert np.ptp(res["u"]) > 0.1
    assert np.all(np.abs(res["u"]) <= 1.0)
    assert np.corrcoef(res["x"][200:], res["xd"][200:])[0, 1] > 0.5
    # on disk: every sample, complete, readable as the same result type
    cols, meta = read_log(out)
    assert meta["complete"] is True
    assert len(cols["seq"]) == 1001
    assert meta["firmware_version"] == rig.firmware_version
    assert meta["package_version"] == pfpa_blocks.__version__
    assert meta["start_time"] <= meta["end_time"]
    assert meta["params"]["traj_freq"] == 1.0
    back = load_result(out)
    assert np.allclose(back["x"], res["x"], rtol=0, atol=1e-9)
    assert np.allclose(back["p"], res["p"], rtol=1e-8)


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_result_works_with_the_metrics_of_simulations(rig, controller):
    from pfpa_blocks.sim.metrics import response_metrics

    res = rig.run(controller, Trajectory(), duration=0.6)
    assert res.meta["params"]["controller"] == P.CONTROLLERS[controller.upper()]
    assert np.all(np.diff(res.tick) == 1)
    m = response_metrics(res, t_start=0.3)
    assert m.samples == 301
    e = np.asarray(res["x"] - res["xd"])[300:]
    assert m.rms == pytest.approx(float(np.sqrt(np.mean(e ** 2))))


def test_out_of_range_parameter_is_refused_on_the_host_with_its_range(rig):
    lam = P.SET_PARAMS_FIELDS[[f.name for f in P.SET_PARAMS_FIELDS].index("lam")]
    with pytest.raises(ValueError) as exc:
        rig.run("smc", duration=0.1, lam=lam.hi * 10)
    assert "lam" in str(exc.value) and f"{lam.hi:g}" in str(exc.value)


@pytest.mark.parametrize("value, reason", [(float("nan"), "NOT_FINITE"), (1e9, "OUT_OF_RANGE")])
def test_firmware_rejects_bad_parameters_with_the_reason_and_keeps_the_old_set(rig, value, reason):
    good = rig.set_params({"controller": 0})
    with pytest.raises(ParamsRejected) as exc:
        rig.set_params({**good, "eta": value}, check=False)
    assert exc.value.reason == reason and exc.value.field == "eta"
    assert "eta" in str(exc.value)
    # the previous, valid set is still loaded
    assert rig.read_telemetry()["flags"] & (1 << P.FLAGS["PARAMS_OK"])


@pytest.mark.parametrize("kind", RIGS)
def test_leaving_the_context_puts_the_valve_in_its_safe_state(kind):
    r = _open(kind)
    with r:
        r.set_params({"controller": 1})
        r.start()
        # START is acknowledged when accepted; the controller runs from the next tick
        running = [r.read_telemetry()["flags"] & (1 << P.FLAGS["RUNNING"]) for _ in range(20)]
        assert any(running)
    assert r.valve_safe_confirmed
    assert r.last_telemetry["u"] == -1.0
    assert not r.last_telemetry["flags"] & (1 << P.FLAGS["RUNNING"])


def test_silent_host_trips_the_heartbeat_timeout_and_keeps_the_samples(rig, tmp_path):
    out = tmp_path / "hb.csv"
    rig.heartbeat_enabled = False
    try:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("pidsmc", duration=5.0, out=out, hb_timeout=0.1)
    finally:
        rig.heartbeat_enabled = True
    assert "HB_TIMEOUT" in exc.value.reason
    res = exc.value.result
    assert 0 < len(res.time) < 5001
    cols, meta = read_log(out)
    assert meta["complete"] is False and "HB_TIMEOUT" in meta["reason"]
    assert len(cols["seq"]) == len(res.time)
    assert any(e["code"] == "HB_TIMEOUT" for e in meta["link"]["fw_errors"])
    # the firmware vented: the valve is back at its safe state
    t = rig.read_telemetry()
    assert t["u"] == -1.0 and t["flags"] & (1 << P.FLAGS["SAFE_VALVE"])


def test_fil_is_reached_by_pyserial_on_its_pty_like_a_board():
    require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
    from pfpa_blocks.rig.fil import FilProcess
    from pfpa_blocks.rig.serial_rig import Rig
    from pfpa_blocks.rig.transport import SerialTransport

    with FilProcess() as fil:
        assert fil.port.startswith("/dev/")
        with Rig(port=fil.port) as rig:
            assert isinstance(rig.transport, SerialTransport)
            assert rig.hello["set_params_len"] == P.BY_NAME["SET_PARAMS"].size
            t = rig.read_telemetry()
            # at rest at the reference offset (the plant waits for START there)
            assert abs(t["x"] - 12.7e-3) < 1e-4
            assert t["u"] == -1.0
