"""Faults on the link: corrupted and dropped bytes, a stalled link, a link closed mid-run,
Ctrl-C, a silent device, and a firmware speaking another protocol version.

Each must end in a clear error or a counted, reported loss, and the log on disk must hold
every sample that arrived, readable afterwards. The emulated rig is used: its bytes are
real protocol frames, damaged by :class:`~pfpa_blocks.rig.transport.FaultyTransport` on
their way to the host.
"""
import time

import numpy as np
import pytest

from pfpa_blocks.model import sensors
from pfpa_blocks.rig import (FirmwareVersionError, LinkLost, RigError, RigNotFound,
                             RigTimeout, RunIncomplete, find_mega, list_ports, read_log)
from pfpa_blocks.rig import emulator
from pfpa_blocks.rig import protocol as P
from pfpa_blocks.rig.emulator import SampledTickModel, SimulatedRig
from pfpa_blocks.rig import serial_rig
from pfpa_blocks.rig.serial_rig import Rig, check_set_params
from pfpa_blocks.rig.transport import FaultyTransport, LockstepTransport, memory_pair
from pfpa_blocks.rig.valve_pwm import VALVE_COUNTS_NONE
from pfpa_blocks.control.sensing import SensorSuite


def _faulty_rig(**faults):
    box = {}

    def wrap(host):
        box["t"] = FaultyTransport(host, **faults)
        return box["t"]
    rig = SimulatedRig(transport_wrapper=wrap, stall_s=0.5, timeout=1.0)
    return rig, box["t"]


def _assert_log_holds(out, result):
    cols, meta = read_log(out)
    assert len(cols["seq"]) == len(result.time)
    assert np.array_equal(cols["tick"], result.tick)
    assert np.allclose(cols["x_mm"] * 1e-3, result["x"], rtol=0, atol=1e-9)
    return cols, meta


@pytest.mark.parametrize("faults", [{"corrupt_rate": 2e-4}, {"drop_rate": 2e-4}])
def test_damaged_bytes_are_counted_and_every_good_sample_is_logged(tmp_path, faults):
    rig, faulty = _faulty_rig(seed=3, **faults)
    out = tmp_path / "damaged.csv"
    expected = 2001
    with rig:
        try:
            res = rig.run("pidsmc", duration=2.0, out=out)
            complete = True
        except RunIncomplete as exc:   # a damaged ACK can end the run: a clear error
            res, complete = exc.result, False
            assert exc.reason
    damaged = faulty.corrupted + faulty.dropped
    assert damaged > 0
    cols, meta = _assert_log_holds(out, res)
    assert meta["complete"] is complete
    link = meta["link"]
    # losses are reported, not hidden: damaged frames show up as CRC errors/sequence gaps
    assert link["crc_errors"] + link["seq_gaps"] + link["discarded_bytes"] > 0
    assert link["lossless"] is False
    if complete:
        # every tick is either logged or counted missing
        assert len(res.time) + res.stats.missing_ticks == expected
        assert res.stats.missing_ticks > 0
        assert len(np.unique(res.tick)) == len(res.tick)


def _arm_after(faulty, samples, **fault):
    """A live callback that switches a fault on once `samples` samples have arrived."""
    def live(partial):
        if len(partial.time) >= samples and faulty.stall_after is None and faulty.close_after is None:
            for key, nbytes in fault.items():
                setattr(faulty, key, faulty.received + nbytes)
    return live


def test_stalled_link_ends_the_run_with_a_clear_error_and_keeps_the_samples(tmp_path):
    rig, faulty = _faulty_rig()
    out = tmp_path / "stall.csv"
    with rig:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("pidsmc", duration=30.0, out=out, live=_arm_after(faulty, 200, stall_after=0),
                    live_period_s=0.05)
    assert "stalled" in exc.value.reason
    res = exc.value.result
    assert len(res.time) >= 200
    cols, meta = _assert_log_holds(out, res)
    assert meta["complete"] is False and "stalled" in meta["reason"]
    assert np.all(np.diff(cols["tick"]) == 1)


def test_link_closed_mid_run_raises_and_the_log_keeps_what_arrived(tmp_path):
    rig, faulty = _faulty_rig()
    out = tmp_path / "closed.csv"
    with pytest.raises(RunIncomplete) as exc:
        rig.run("pidsmc", duration=30.0, out=out, live=_arm_after(faulty, 200, close_after=1000),
                live_period_s=0.05)
    rig.close()
    assert "link lost" in exc.value.reason
    res = exc.value.result
    assert len(res.time) >= 200
    cols, meta = _assert_log_holds(out, res)
    assert meta["complete"] is False
    with pytest.raises(LinkLost):
        rig.run("pidsmc", duration=1.0)


def test_ctrl_c_during_a_run_keeps_every_sample_and_marks_the_log(tmp_path):
    out = tmp_path / "ctrlc.csv"

    def interrupt(partial):
        if len(partial.time) >= 100:
            raise KeyboardInterrupt
    with SimulatedRig() as rig:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("smc", duration=30.0, out=out, live=interrupt, live_period_s=0.05)
        assert isinstance(exc.value.__cause__, KeyboardInterrupt)
        assert "Ctrl-C" in exc.value.reason
        cols, meta = _assert_log_holds(out, exc.value.result)
        assert meta["complete"] is False
        # the rig was stopped: the valve is at its safe state again
        t = rig.read_telemetry()
        assert t["u"] == -1.0 and not t["flags"] & (1 << P.FLAGS["RUNNING"])


@pytest.mark.parametrize("theirs", [P.PROTOCOL_VERSION - 1, P.PROTOCOL_VERSION + 1])
def test_wrong_protocol_version_is_refused_naming_both_versions(theirs):
    with pytest.raises(FirmwareVersionError) as exc:
        SimulatedRig(protocol_version=theirs, firmware_version=(9, 8, 7))
    msg = str(exc.value)
    assert f"protocol version {theirs}" in msg
    assert f"protocol version {P.PROTOCOL_VERSION}" in msg
    assert "9.8.7" in msg
    assert "make -C firmware upload PORT=" in msg


def test_on_a_wall_clock_link_the_heartbeat_thread_beats_and_a_silent_device_times_out():
    # a link without a simulated clock (a board's serial port): the host's threads and
    # its deadlines run on wall time. A device that never answers: the handshake gives
    # up after `timeout` with advice, and meanwhile the heartbeat thread has sent a
    # HEARTBEAT every heartbeat_s, each stamped with the host's clock
    host, device = memory_pair()
    t0 = time.monotonic()
    with pytest.raises(RigTimeout) as exc:
        Rig(transport=host, timeout=0.5, heartbeat_s=0.05)
    waited = time.monotonic() - t0
    assert "HELLO" in str(exc.value)
    assert waited >= 0.5
    frames = P.StreamDecoder().feed(device.read(0.0))
    beats = [f.fields()["host_ms"] for f in frames if f.type_id == P.BY_NAME["HEARTBEAT"].type_id]
    assert len(beats) >= 2, beats               # a beat every 50 ms of the 0.5 s
    assert beats == sorted(beats) and beats[-1] - beats[0] >= 50, beats
    device.close()


class _Port:
    def __init__(self, device, vid, pid, description=""):
        self.device, self.vid, self.pid, self.description = device, vid, pid, description


def test_a_mega_clone_is_found_by_its_usb_ids():
    ports = [_Port("/dev/ttyS0", None, None), _Port("/dev/ttyUSB0", 0x1A86, 0x7523, "USB Serial")]
    assert find_mega(lambda: ports) == "/dev/ttyUSB0"
    assert list_ports(lambda: ports)[1]["board"].startswith("CH340")
    official = [_Port("/dev/ttyACM0", 0x2341, 0x0042)]
    assert find_mega(lambda: official) == "/dev/ttyACM0"


def test_no_board_names_the_ports_seen():
    with pytest.raises(RigNotFound) as exc:
        find_mega(lambda: [_Port("/dev/ttyS0", 0x1234, 0x5678)])
    assert "/dev/ttyS0" in str(exc.value) and "1234:5678" in str(exc.value)


@pytest.mark.parametrize("name", ["lam", "p_max", "hb_timeout"])
def test_host_check_names_the_field_and_its_allowed_range(name):
    f = next(f for f in P.SET_PARAMS_FIELDS if f.name == name)
    with pytest.raises(ValueError) as exc:
        check_set_params({name: f.hi * 2 + 1})
    msg = str(exc.value)
    assert name in msg and f"[{f.lo:g}, {f.hi:g}]" in msg


def test_host_check_refuses_unknown_fields_and_inconsistent_limits():
    with pytest.raises(ValueError, match="unknown"):
        check_set_params({"lambda": 1.0})
    with pytest.raises(ValueError, match="x_min"):
        check_set_params({"x_min": 0.02, "x_max": 0.01})
    rig = SimulatedRig(connect=False)
    with pytest.raises(ValueError, match="controller"):
        rig.run("bang-bang", duration=1.0)
    rig.close()


@pytest.mark.parametrize("make, name", [
    (lambda: Rig(transport=memory_pair()[0], heartbeat_s=0.0, connect=False), "heartbeat_s"),
    (lambda: Rig(transport=memory_pair()[0], timeout=-1, connect=False), "timeout"),
    (lambda: SimulatedRig(speed=0.0), "speed"),
    (lambda: SimulatedRig(substeps=0), "substeps"),
    (lambda: __import__("pfpa_blocks.rig", fromlist=["connect"]).connect(""), "target"),
    (lambda: __import__("pfpa_blocks.rig.fil", fromlist=["FilProcess"]).FilProcess(
        speed=100, start=False), "speed"),
])
def test_bad_settings_are_refused_naming_them(make, name):
    with pytest.raises(ValueError, match=name):
        make()


def test_a_run_of_bad_duration_is_refused_before_anything_is_sent():
    with SimulatedRig() as rig:
        for d in (0.0, -1.0, float("nan"), 1e6):
            with pytest.raises(ValueError, match="duration"):
                rig.run("smc", duration=d)
        assert rig.run("smc", duration=0.05).complete


class _BrokenModel:
    """A tick model whose plant fails after a number of ticks (e.g. a non-finite state)."""

    def __init__(self, fail_after):
        self.n, self.fail_after = 0, fail_after

    def measure(self):
        return 0.0127, 2e5

    def position_code(self):
        return 300

    def start(self, values):
        self.n = 0

    def control(self, x, p):
        return 0.0, 0.0127, 0

    def advance(self, u):
        self.n += 1
        if u != -1.0 and self.n > self.fail_after:
            raise FloatingPointError("plant state became non-finite")


def test_a_failing_emulated_plant_ends_the_run_saying_why(tmp_path):
    out = tmp_path / "broken.csv"
    with SimulatedRig(model=_BrokenModel(300)) as rig:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("smc", duration=5.0, out=out)
    assert "non-finite" in str(exc.value)
    cols, meta = _assert_log_holds(out, exc.value.result)
    assert meta["complete"] is False and len(cols["seq"]) >= 290


def test_a_log_that_cannot_be_written_stops_the_run_with_the_reason(tmp_path, monkeypatch):
    from pfpa_blocks.rig.log import RunLog

    real_append = RunLog.append

    def append(self, *a, **k):
        if self.rows >= 150:
            raise OSError(28, "No space left on device")
        real_append(self, *a, **k)
    monkeypatch.setattr(RunLog, "append", append)
    out = tmp_path / "full.csv"
    with SimulatedRig() as rig:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("smc", duration=5.0, out=out)
    assert "No space left" in str(exc.value)
    cols, meta = read_log(out)
    assert len(cols["seq"]) == 150 and meta["complete"] is False


def test_a_failing_live_plot_does_not_lose_the_run(tmp_path):
    out = tmp_path / "plot.csv"

    def broken_plot(partial):
        if len(partial.time) > 50:
            raise RuntimeError("the plot window was closed")
    with SimulatedRig() as rig:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("smc", duration=10.0, out=out, live=broken_plot, live_period_s=0.05)
    assert "plot window" in exc.value.reason
    cols, meta = _assert_log_holds(out, exc.value.result)
    assert meta["complete"] is False and "plot window" in meta["reason"]


def test_losing_the_first_running_frames_does_not_shift_the_time_axis():
    # TELEMETRY says which controller tick k since START it reports (protocol 2), so frames
    # lost right after START, however many, leave the time axis where it is
    from pfpa_blocks.rig.serial_rig import _Recorder

    rec = _Recorder(n_samples=60, log=None, valve_null=0.5, valve_span=0.5)
    run = 1 << P.FLAGS["RUNNING"]

    def tel(tick, k, flags):
        return {"tick": tick, "run_tick": k if flags & run else P.RUN_TICK_STOPPED,
                "x": 0.0127, "p": 2e5, "xd": 0.0127, "u": 0.0,
                "valve_counts": VALVE_COUNTS_NONE, "flags": flags, "isr_cycles": 0}
    rec.on_telemetry(1, tel(100, 0, 0))                       # stopped
    # START took effect at tick 101 (k = 0); the frames of k = 0 .. 39 were lost
    for k in range(40, 60):
        rec.on_telemetry(2 + k, tel(101 + k, k, run))
    assert rec.cols["t"][0] == pytest.approx(0.040)
    assert rec.cols["t"][-1] == pytest.approx(0.059)
    assert rec.missing_ticks == 40
    assert rec.samples == 20 and rec.ended == "done"


def test_start_while_running_is_busy_and_the_run_goes_on():
    """START while running: BUSY (firmware and emulator alike); the run is not restarted."""
    with SimulatedRig() as rig:
        rig.set_params({})
        rig.start()
        k0 = rig.read_telemetry()["run_tick"]
        with pytest.raises(RigError, match="BUSY"):
            rig.start()
        t = rig.read_telemetry()
        assert t["flags"] & (1 << P.FLAGS["RUNNING"]) and t["run_tick"] > k0


def test_frames_that_are_no_heartbeat_do_not_keep_a_run_alive():
    """Echoed firmware frames, unknown types and wrong lengths keep coming every 10 ms,
    real heartbeats do not: the run trips HB_TIMEOUT."""
    hb_error = "HB_TIMEOUT"
    with SimulatedRig() as rig:
        rig.set_params({})
        rig.heartbeat_enabled = False
        rig.start()
        fakes = (P.encode_frame(P.BY_NAME["TELEMETRY"].type_id, 1,
                                P.pack_payload("TELEMETRY", {"tick": 1, "run_tick": 0, "x": 0.0,
                                                             "p": 1e5, "xd": 0.0, "u": 0.0,
                                                             "valve_counts": 800, "flags": 0,
                                                             "isr_cycles": 0}))
                 + P.encode_frame(0x10, 2, b"\0\0\0\0")
                 + P.encode_frame(P.BY_NAME["HEARTBEAT"].type_id, 3, b"\0\0\0"))
        for _ in range(100):             # 1 s of the rig's clock, fakes every 10 ms
            if any(e["code"] == hb_error for e in rig.errors):
                break
            rig.transport.write(fakes)
            for _ in range(10):
                rig.read_telemetry()
        assert any(e["code"] == hb_error for e in rig.errors), rig.errors
        assert not rig.read_telemetry()["flags"] & (1 << P.FLAGS["RUNNING"])



def test_the_firmware_counts_what_it_could_not_use():
    """LINK_STATUS (emulated firmware): foreign types, wrong lengths and damaged frames
    are counted, and every byte received is in a frame, discarded or pending."""
    with SimulatedRig() as rig:
        before = rig.link_status()
        hb = P.encode("HEARTBEAT", 7, {"host_ms": 1})
        damaged = bytearray(hb)
        damaged[7] ^= 0xFF
        rig.transport.write(P.encode_frame(0x83, 1, bytes(28)) + P.encode_frame(0x10, 2, b"")
                             + P.encode_frame(P.BY_NAME["HEARTBEAT"].type_id, 3, b"\0")
                             + bytes(damaged) + b"\x00\x11")
        after = rig.link_status()
        assert after["unknown_type_frames"] - before["unknown_type_frames"] == 2
        assert after["bad_length_frames"] - before["bad_length_frames"] == 1
        assert after["crc_errors"] - before["crc_errors"] == 1
        assert after["rx_bytes"] == (after["rx_frame_bytes"] + after["rx_discarded_bytes"]
                                     + after["rx_pending_bytes"])


def test_a_run_reports_both_ends_of_the_link():
    with SimulatedRig() as rig:
        res = rig.run("pidsmc", duration=0.3)
    fw = res.stats.firmware
    assert fw is not None and fw["rx_frames"] > 0        # at least START, STOP, heartbeats
    assert all(fw[k] == 0 for k in ("rx_overflow_bytes", "crc_errors", "unknown_type_frames"))
    assert res.stats.lossless
    assert "firmware:" in res.stats.summary() and "B dropped" in res.stats.summary()


# --- the potentiometer rails: the firmware's trip on the raw codes 0 and 1023 ---------------

_RUNNING = 1 << P.FLAGS["RUNNING"]
_SAFE = 1 << P.FLAGS["SAFE_VALVE"]


def test_start_from_rest_is_accepted_with_the_default_calibration():
    """An actuator at rest (x = 0, unpressurised) with the package's default sensors and
    SET_PARAMS reads a position code off the rails, inside [x_min, x_max]: START is OK."""
    with SimulatedRig(x0=0.0) as rig:
        rig.set_params({})
        t = rig.read_telemetry()
        assert t["x"] == pytest.approx(0.0, abs=P.set_params_defaults()["pos_gain"])
        rig.start()
        t = rig.read_telemetry()
        assert t["flags"] & _RUNNING and not rig.errors, rig.errors
        rig.stop()


def _pot_reading(code_at_x: int, x: float):
    """A suite whose pot reads ADC code ``code_at_x`` at position x [m] (no noise)."""
    stroke = sensors.Potentiometer().stroke
    pot = sensors.Potentiometer(x_zero=x - stroke * (code_at_x + 0.5) / 1024)
    return SensorSuite(potentiometer=pot, noise_volts=0.0, estimator=None)


@pytest.mark.parametrize("code", [0, 1023])
def test_start_at_a_pot_rail_is_refused_even_with_x_inside_the_limits(code):
    """A pot mounted so that the start position reads the raw code 0 (or 1023): the
    converted x is inside [x_min, x_max], START is refused all the same (UNSAFE)."""
    x0 = 12.7e-3
    with SimulatedRig(x0=x0, sensors=_pot_reading(code, x0)) as rig:
        rig.set_params({})
        v = P.set_params_defaults()
        assert v["x_min"] < rig.read_telemetry()["x"] < v["x_max"]
        with pytest.raises(RigError, match="UNSAFE"):
            rig.start()
        assert not rig.read_telemetry()["flags"] & _RUNNING


class _PotWireBreaks(SampledTickModel):
    """The emulator's plant whose pot reads ``code`` from the ``after``-th tick of a run
    on (a broken wire: 0; the wiper shorted to the supply: 1023); x stays plausible."""

    def __init__(self, code, after):
        super().__init__()
        self.code, self.after, self.n = code, after, None

    def start(self, values):
        super().start(values)
        self.n = 0

    def advance(self, u):
        super().advance(u)
        if self.n is not None:
            self.n += 1

    def position_code(self):
        broken = self.n is not None and self.n >= self.after
        return self.code if broken else super().position_code()


@pytest.mark.parametrize("code, rail", [(0, "RAIL_LO"), (1023, "RAIL_HI")])
def test_a_pot_rail_during_a_run_trips_pos_range_in_that_tick(code, rail):
    after, detail = 200, P.POS_RANGE_DETAILS[rail]
    with SimulatedRig(model=_PotWireBreaks(code, after)) as rig:
        with pytest.raises(RunIncomplete) as exc:
            rig.run("pidsmc", duration=2.0)
        errs = [e for e in rig.errors if e["code"] == "POS_RANGE"]
        assert [e["detail"] for e in errs] == [detail], rig.errors
        assert len(exc.value.result.t) == after      # the ticks before the rail, no more
        t = rig.read_telemetry()
        assert t["flags"] & _SAFE and t["flags"] & (1 << P.FLAGS["POS_RANGE"])
        with pytest.raises(RigError, match="UNSAFE"):   # still at the rail: no restart
            rig.start()


class _RestingModel:
    """A plant resting on the reference's offset: what the heartbeat test needs, no more."""

    def measure(self):
        return 12.7e-3, 2.0e5

    def position_code(self):
        return 300

    def start(self, values):
        pass

    def rest_vented(self):
        pass

    def control(self, x, p):
        return 0.0, x, 0

    def advance(self, u):
        pass


def test_emulator_heartbeat_counts_ticks_as_the_firmware_does():
    # the firmware's hb_ms: reset by a host frame, +1 each tick without one, a trip at
    # round(hb_timeout * 1000) ticks; wall time plays no part (a paused process is not
    # a dead host: nothing ticks while it is paused)
    fw = emulator.EmulatedFirmware(_RestingModel())
    fw.values["hb_timeout"] = 0.1
    fw.running = True
    heartbeat = P.encode("HEARTBEAT", 0, {"host_ms": 0})
    fw.step(heartbeat)
    assert fw.hb_ms == 0
    time.sleep(0.3)                      # three timeouts of wall time, no tick
    for _ in range(99):
        fw.step(b"")
    assert fw.running and not fw.flags & (1 << P.FLAGS["HB_TIMEOUT"]), fw.hb_ms
    fw.step(heartbeat)                   # a host frame 99 ticks later: the count restarts
    for _ in range(99):
        fw.step(b"")
    assert fw.running, "tripped before hb_timeout of ticks"
    fw.step(b"")                         # the 100th silent tick
    assert not fw.running and fw.flags & (1 << P.FLAGS["HB_TIMEOUT"]), "a silent host did not trip"


def test_a_twin_that_stops_ticking_fails_with_a_clear_error_not_a_hang(monkeypatch):
    # simulated time: the rig's deadlines are on the link's clock; a twin whose ticks
    # stop coming (here: each takes 50 ms of wall time and answers nothing) is caught by
    # the wall-clock backstop instead of waiting for simulated time that never comes
    monkeypatch.setattr(serial_rig, "SIMULATED_BACKSTOP_S", 0.3)

    def stuck(data):
        time.sleep(0.05)
        return b""
    t0 = time.monotonic()
    with pytest.raises(RigTimeout, match="not ticking"):
        Rig(transport=LockstepTransport(stuck, name="stuck"), timeout=10.0)
    assert time.monotonic() - t0 < 5.0


def test_a_twin_that_raises_closes_the_link_naming_the_failure():
    def broken(data):
        raise ZeroDivisionError("the plant blew up")
    with pytest.raises(LinkLost, match="ZeroDivisionError: the plant blew up"):
        Rig(transport=LockstepTransport(broken, name="broken"))


# --- the emulated firmware's START checks and calibration, as the firmware's ------------

def test_the_emulator_refuses_smc_and_pidsmc_on_a_model_it_has_no_tables_for():
    """As the firmware (MODEL_NOT_COMPILED): SMC and PIDSMC run only on the model the tables
    are compiled for; PID runs with any; an emulator compiled for the other model runs it."""
    from pfpa_blocks.model.params import PlantParams
    from pfpa_blocks.rig.model_file import RigModel
    other = PlantParams().replace(mass=0.06)
    with SimulatedRig() as rig:
        for controller in ("smc", "pidsmc"):
            with pytest.raises(RunIncomplete, match="MODEL_NOT_COMPILED"):
                rig.run(controller, duration=0.02, plant=other)
        assert rig.run("pid", duration=0.02, plant=other).complete
        assert rig.run("pidsmc", duration=0.02).complete
    with SimulatedRig(compiled_model=RigModel(plant=other)) as rig:
        assert rig.run("pidsmc", duration=0.02, plant=other).complete
        with pytest.raises(RunIncomplete, match="MODEL_NOT_COMPILED"):
            rig.run("pidsmc", duration=0.02)


def test_the_emulator_reads_its_codes_with_the_calibration_it_was_sent():
    """pos_offset, pos_gain, pres_offset of SET_PARAMS convert the ADC codes, as the
    firmware's formula path does: an offset 1 mm lower reads 1 mm less, a 1.5 kPa offset
    1.5 kPa more (float32: to a few ulps), at the same codes of the same resting plant."""
    base = P.set_params_defaults()
    with SimulatedRig() as rig:
        rig.set_params(base)
        t0 = rig.read_telemetry()
        t0 = rig.read_telemetry()
        moved = dict(base, pos_offset=base["pos_offset"] - 1e-3, pres_offset=1500.0)
        rig.set_params(moved)
        rig.read_telemetry()
        t1 = rig.read_telemetry()
        assert abs(t0["x"] - t1["x"] - 1e-3) < 1e-6, (t0["x"], t1["x"])
        assert abs(t1["p"] - t0["p"] - 1500.0) < 0.1, (t0["p"], t1["p"])
        # what the firmware would read at those codes, exactly
        cx = rig.firmware.model.position_code()
        cp = rig.firmware.model.pressure_code()
        assert (t1["x"], t1["p"]) == P.reading_at(moved, cx, cp)


class _StallsOnceAtRest(SampledTickModel):
    """The sampled-data model whose tick stalls once for 1.5 s while the plant rests
    vented (a loaded machine holding the emulator's thread up)."""

    stalled = False

    def rest_vented(self):
        super().rest_vented()
        self.ticks_at_rest = 0

    def advance(self, u):
        if hasattr(self, "ticks_at_rest"):
            self.ticks_at_rest += 1
            if self.ticks_at_rest == 50 and not self.stalled:   # the host is in its rest wait
                self.stalled = True
                time.sleep(1.5)
        super().advance(u)


def test_the_rest_before_an_open_loop_run_waits_out_a_telemetry_pause():
    """issue 26: Rig._rest_vented waited 1 s for each frame and raised "no telemetry
    within 1 s" under load; it waits as long as the rig's response timeout (3 s)."""
    from pfpa_blocks.sim.excitation import SquareWave
    model = _StallsOnceAtRest()
    with SimulatedRig(model=model, timeout=3.0) as rig:
        res = rig.run("open", excitation=SquareWave(0.2, 0.02), duration=0.05, rest_s=0.2)
    assert res.complete and model.stalled
