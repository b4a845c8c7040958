"""An emulated rig: :class:`SimulatedRig`, the same API as :class:`~pfpa_blocks.rig.Rig`
(layer ``rig``).

The host side is the real :class:`~pfpa_blocks.rig.serial_rig.Rig`; only the far end of
the wire differs. :class:`EmulatedFirmware` speaks the firmware's protocol
(:mod:`pfpa_blocks.rig.protocol` frames, byte for byte) on the device end of a
:class:`~pfpa_blocks.rig.transport.LockstepTransport`, so every byte the host sends is
encoded, decoded and CRC-checked exactly as with a board. Each emulated 1 ms tick
(:meth:`EmulatedFirmware.step`) it does what the firmware does, in the firmware's
order: take the bytes received since the last tick, sample the sensors,
apply the safety limits, run one controller tick, drive the valve, send TELEMETRY, then
one queued reply. The plant and the controller are the package's sampled-data loop
(:mod:`pfpa_blocks.sim.sampled`, through :class:`SampledTickModel`); nothing physical is
written here. The emulated valve takes the command as is (no PWM, no rounding to counts),
so its TELEMETRY ``valve_counts`` is :data:`~pfpa_blocks.rig.valve_pwm.VALVE_COUNTS_NONE`.

Time is simulated, as the firmware counts it: in ticks. The host-heartbeat timeout
counts the ticks since the last host frame (the firmware's ``hb_ms``: reset by a host
frame, tripping at ``round(hb_timeout * 1000)``), and the host's
:class:`~pfpa_blocks.rig.serial_rig.Rig` runs its heartbeat and deadlines on the link's
simulated clock, advancing the twin one tick per read: the two go in lock-step, so a
busy computer slows a run down but changes nothing in it, and the same plant, noise seed
and commands give the same log, byte for byte, tick numbers included. ``speed=None``
(default) runs as fast as the computer allows; ``speed=1.0`` paces the ticks at real
time (a live demonstration), ``speed=s`` at s x real time. A host that stops sending
heartbeats while the twin ticks (``Rig.heartbeat_enabled = False``) trips after
``hb_timeout`` of simulated time, as on a board.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from . import protocol as P
from ._sampled_adapter import SampledTickModel
from .model_file import CALIBRATION_FIELDS, TABLE_FIELDS, RigModel
from .serial_rig import Rig, RunIncomplete
from .transport import LockstepTransport
from .valve_pwm import VALVE_COUNTS_NONE

__all__ = ["TickModel", "EmulatedFirmware", "SampledTickModel", "SimulatedRig"]

_SAFE_U = -1.0


def _f32(v) -> float:
    """``v`` as the wire carries it (float32)."""
    return float(np.float32(v))


_FLAG = {name: 1 << bit for name, bit in P.FLAGS.items()}
_LATCHED = _FLAG["HB_TIMEOUT"] | _FLAG["OVERPRESSURE"] | _FLAG["POS_RANGE"] | _FLAG["OVERRUN"]
_TELEMETRY = P.BY_NAME["TELEMETRY"]
assert [f.name for f in _TELEMETRY.fields] == ["tick", "run_tick", "x", "p", "xd", "u",
                                               "valve_counts", "flags", "isr_cycles"]


class TickModel:
    """What the emulated firmware needs from a plant and controller, per 1 ms tick.

    ``measure()`` -> (x [m], P [Pa]) as the sensors read them now;
    ``position_code()`` -> the raw potentiometer ADC code behind the last ``measure()``,
    or None when the position is read exactly (no converter: no rail to trip on);
    ``pressure_code()`` (optional) -> the same for the pressure sensor;
    ``start(values)`` resets the controller for a run with SET_PARAMS ``values``;
    ``rest_vented()`` an open-loop program was loaded: a plant still held at its start
    position is released at rest, vented (as a rig rests, stopped), so that the open-loop
    run (OPEN: no controller) starts from there;
    ``control(x, p)`` -> (u saturated, xd, flags) one controller tick (flags: FLAGS bits
    such as U_SATURATED, G_GUARD);
    ``advance(u)`` integrates the plant over one tick with the valve at ``u``.
    """

    def measure(self):  # pragma: no cover - interface
        raise NotImplementedError

    def position_code(self):  # pragma: no cover - interface
        raise NotImplementedError

    def start(self, values: dict) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def rest_vented(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def control(self, x: float, p: float):  # pragma: no cover - interface
        raise NotImplementedError

    def advance(self, u: float) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class EmulatedFirmware:
    """The firmware's protocol and safety logic, in Python, one tick per :meth:`step`.

    Parameters
    ----------
    model : TickModel
        Plant and controller (see :class:`SampledTickModel`).
    protocol_version, firmware_version : optional
        What HELLO reports (tests use a wrong version to check the host refuses it).
    compiled_model : RigModel, optional
        The model the emulated firmware's SMC/PIDSMC tables are compiled for (default:
        the default build's, ``RigModel()``): as the firmware, START of SMC or PIDSMC with
        any other model or calibration is refused (``MODEL_NOT_COMPILED``), and a
        calibration other than its own reads the ADC codes with the SET_PARAMS
        ``pos_offset``, ``pos_gain``, ``pres_offset`` (the firmware's formula path).
    """

    def __init__(self, model: TickModel, protocol_version: int = P.PROTOCOL_VERSION,
                 firmware_version: tuple = P.FIRMWARE_VERSION,
                 compiled_model: RigModel | None = None):
        self.model = model
        self.protocol_version, self.firmware_version = protocol_version, firmware_version
        self.decoder = P.StreamDecoder()
        self.compiled = (RigModel() if compiled_model is None else compiled_model).table_values()
        self.values = P.set_params_defaults()
        self._own_calibration = True     # the compiled calibration: the sensors' own reading
        self.params_ok = False
        self.program = None             # the OPEN mode's program (SET_EXCITATION)
        self.running = False
        self.flags = 0
        self.tick = 0
        self.run_tick = 0               # the controller's k since START (TELEMETRY run_tick)
        self.tx_seq = 0
        self.replies: deque = deque()
        self.hb_ms = 0                  # ticks since the last host frame (the firmware's)
        self._host_frame_seen = False
        self._errors_seen = 0
        self.last_x, self.last_p = model.measure()
        self.last_cx = model.position_code()
        self.valve_u = _SAFE_U
        self._rx_error_seen = False
        self._rx_unknown_seen = False
        # LINK_STATUS: the counters the firmware keeps (its RX buffer cannot overflow here)
        self.link = {f.name: 0 for f in P.BY_NAME["LINK_STATUS"].fields}
        self._queue_hello(reset_cause=1)

    # -- frames ---------------------------------------------------------------------
    def _frame(self, name: str, values: dict) -> bytes:
        seq = self.tx_seq
        self.tx_seq = (self.tx_seq + 1) & 0xFFFF
        return P.encode(name, seq, values)

    def _queue_hello(self, reset_cause: int = 0) -> None:
        self.replies.append(("HELLO", {
            "protocol_version": self.protocol_version, "fw_major": self.firmware_version[0],
            "fw_minor": self.firmware_version[1], "fw_patch": self.firmware_version[2],
            "reset_cause": reset_cause, "max_payload": P.MAX_PAYLOAD,
            "set_params_len": P.BY_NAME["SET_PARAMS"].size, "f_cpu": P.F_CPU,
            "tick_hz": P.TICK_HZ, "baud": P.BAUD}))

    def _ack(self, frame, result: int, field: int = P.NO_FIELD) -> None:
        self.replies.append(("ACK", {"cmd_type": frame.type_id, "cmd_seq": frame.seq,
                                     "result": result, "field": field}))

    def _link_status(self) -> dict:
        d = self.decoder
        return {**self.link, "tick": self.tick, "rx_discarded_bytes": d.discarded,
                "rx_pending_bytes": d.pending, "crc_errors": d.crc_errors,
                "length_errors": d.length_errors}

    def _handle(self, fr) -> None:
        link = self.link
        link["rx_frames"] += 1
        link["rx_frame_bytes"] += P.HEADER_LEN + len(fr.payload) + P.CRC_LEN
        msg = P.BY_TYPE.get(fr.type_id)
        if P.is_host_frame(fr.type_id, len(fr.payload)):   # a heartbeat, as the firmware's
            self._host_frame_seen = True
        else:
            self._rx_unknown_seen = True
            known = msg is not None and msg.direction == "host->fw"
            link["bad_length_frames" if known else "unknown_type_frames"] += 1
        if msg is None or msg.direction != "host->fw":
            if fr.type_id < 0x80:   # not for fw->host types: each echo would breed a frame
                self.replies.append(("ERROR", {"code": P.ERROR_CODES["UNKNOWN_TYPE"],
                                               "detail": fr.type_id, "tick": self.tick}))
            return
        if len(fr.payload) != msg.size:
            self._ack(fr, P.ACK_RESULTS["BAD_LENGTH"])
            return
        name = msg.name
        if name == "HELLO_REQ":
            self._queue_hello()
        elif name == "LINK_STATUS_REQ":
            self.replies.append(("LINK_STATUS", self._link_status()))
        elif name in ("SET_PARAMS", "SET_EXCITATION"):
            if self.running:
                self._ack(fr, P.ACK_RESULTS["BUSY"])
                return
            values = fr.fields()
            result, field = P.validate_message(name, values).ack
            if result == P.ACK_RESULTS["OK"] and name == "SET_PARAMS":
                self.values, self.params_ok = values, True
                self._own_calibration = all(_f32(values[k]) == self.compiled[k]
                                            for k in CALIBRATION_FIELDS)
            elif result == P.ACK_RESULTS["OK"]:
                # the firmware's program, as the package's program class generates it
                self.program = P.excitation_from_fields(values, 1.0 / P.TICK_HZ)
                self.model.rest_vented()
            self._ack(fr, result, field)
        elif name == "START":
            if self.running or self._start_pending:
                self._ack(fr, P.ACK_RESULTS["BUSY"])    # the run goes on
            elif not self.params_ok:
                self._ack(fr, P.ACK_RESULTS["NO_PARAMS"])
            elif self._limit_trip() is not None:      # the firmware's order
                self._ack(fr, P.ACK_RESULTS["UNSAFE"])
            elif self._open_loop and self.program is None:
                self._ack(fr, P.ACK_RESULTS["NO_EXCITATION"])
            elif self._needs_tables and not self._tables_fit():
                self._ack(fr, P.ACK_RESULTS["MODEL_NOT_COMPILED"])
            else:
                self._start_pending = True
                self._ack(fr, P.ACK_RESULTS["OK"])
        elif name == "STOP":
            self._stop_pending = True
            self._ack(fr, P.ACK_RESULTS["OK"])
        elif name == "WDT_TEST":
            self._ack(fr, P.ACK_RESULTS["BAD_MAGIC"])  # the emulator has no watchdog to starve
        # HEARTBEAT: nothing more than the timestamp above

    # -- the tick ---------------------------------------------------------------------
    _start_pending = False
    _stop_pending = False
    _DETAIL = P.POS_RANGE_DETAILS
    _RAIL_CODES = {0: _DETAIL["RAIL_LO"], P.ADC_CODES - 1: _DETAIL["RAIL_HI"]}

    @property
    def _open_loop(self) -> bool:
        return int(self.values["controller"]) == P.CONTROLLERS["OPEN"]

    @property
    def _needs_tables(self) -> bool:
        """SMC and PIDSMC run on the compiled tables (PID and OPEN run with any model)."""
        return int(self.values["controller"]) not in (P.CONTROLLERS["PID"], P.CONTROLLERS["OPEN"])

    def _tables_fit(self) -> bool:
        """Every field the tables depend on equals the compiled model's, bit for bit."""
        return all(_f32(self.values[k]) == self.compiled[k] for k in TABLE_FIELDS)

    def _read(self):
        """(x, P) of the sensors now, as the firmware converts them: the sensors' own
        reading with the compiled calibration, else the SET_PARAMS calibration applied to
        the ADC codes (where the model has them)."""
        x, p = self.model.measure()
        if self._own_calibration:
            return x, p
        cp = getattr(self.model, "pressure_code", lambda: None)()
        rx, rp = P.reading_at(self.values, self.model.position_code(), cp)
        return (x if rx is None else rx), (p if rp is None else rp)

    def _limit_trip(self):
        """The limit the last sample breaks, as (ERROR code, FLAG, detail), or None; in
        the firmware's order (pfpa_limit_trip): P > p_max, the pot at a rail (raw code 0
        or 1023, whatever the calibration), x < x_min, x > x_max."""
        v, x, p = self.values, self.last_x, self.last_p
        if p > v["p_max"]:
            return ("OVERPRESSURE", "OVERPRESSURE", 0)
        if self.last_cx in self._RAIL_CODES:
            return ("POS_RANGE", "POS_RANGE", self._RAIL_CODES[self.last_cx])
        if x < v["x_min"]:
            return ("POS_RANGE", "POS_RANGE", self._DETAIL["BELOW_X_MIN"])
        if x > v["x_max"]:
            return ("POS_RANGE", "POS_RANGE", self._DETAIL["ABOVE_X_MAX"])
        return None

    def step(self, data: bytes) -> bytes:
        """One tick: take ``data`` (the bytes the host sent since the last tick), run the
        tick, return the bytes it sends (TELEMETRY, an ERROR on a trip, one reply)."""
        self.link["rx_bytes"] += len(data)
        for fr in self.decoder.feed(data):
            self._handle(fr)
        e = self.decoder.crc_errors + self.decoder.length_errors
        if e != self._errors_seen:
            self._errors_seen, self._rx_error_seen = e, True
        return self._tick()

    def _tick(self) -> bytes:
        v = self.values
        x, p = self._read()
        self.last_x, self.last_p, self.last_cx = x, p, self.model.position_code()
        if self._stop_pending:
            self._stop_pending = False
            self.running = False
        if self._start_pending:             # only set while stopped (START is BUSY running)
            self._start_pending = False
            if not self._open_loop:         # open loop: no controller to reset
                self.model.start(v)
            self.flags &= ~_LATCHED
            self.hb_ms = 0
            self.running = True
            self.run_tick = 0
        if self._host_frame_seen:           # as the firmware: reset, else count (u16)
            self._host_frame_seen, self.hb_ms = False, 0
        elif self.hb_ms != 0xFFFF:
            self.hb_ms += 1
        u, xd, extra = _SAFE_U, v["traj_offset"], 0
        trip, ran = None, False
        if self.running:
            trip = self._limit_trip()
            if trip is None and self.hb_ms >= int(v["hb_timeout"] * 1000.0 + 0.5):
                trip = ("HB_TIMEOUT", "HB_TIMEOUT", 0)
            if trip is None and self._open_loop:
                u, ran = self.program.command(self.run_tick, 1.0 / P.TICK_HZ), True
            elif trip is None:
                u, xd, extra = self.model.control(x, p)
                ran = True
        out = b""
        if trip is not None:
            code, flag, detail = trip
            self.running = False
            self.flags |= _FLAG[flag]
            out += self._frame("ERROR", {"code": P.ERROR_CODES[code], "detail": detail,
                                         "tick": self.tick})
        self.valve_u = u
        f = (self.flags & _LATCHED) | extra
        if self.running:
            f |= _FLAG["RUNNING"]
        elif u == _SAFE_U:
            f |= _FLAG["SAFE_VALVE"]
        if self.params_ok:
            f |= _FLAG["PARAMS_OK"]
        if self._rx_error_seen:
            f |= _FLAG["RX_ERROR"]
            self._rx_error_seen = False
        if self._rx_unknown_seen:
            f |= _FLAG["RX_UNKNOWN"]
            self._rx_unknown_seen = False
        # TELEMETRY every tick: packed straight in its field order (what P.encode does
        # for any message, without the per-field lookups)
        seq, self.tx_seq = self.tx_seq, (self.tx_seq + 1) & 0xFFFF
        out += P.encode_frame(_TELEMETRY.type_id, seq, _TELEMETRY.struct.pack(
            self.tick, self.run_tick if ran else P.RUN_TICK_STOPPED, x, p, xd, u,
            VALVE_COUNTS_NONE, f, 0))
        if ran:
            self.run_tick += 1
        if self.replies:
            name, values = self.replies.popleft()
            out += self._frame(name, values)
        self.model.advance(u)
        self.tick = (self.tick + 1) & 0xFFFFFFFF
        return out

class SimulatedRig(Rig):
    """An emulated rig with the same API as :class:`~pfpa_blocks.rig.Rig`.

    Parameters
    ----------
    speed : float or None
        None (default): faster than real time, as fast as possible; 1.0: real time.
    plant, sensors, x0, valve, substeps :
        Passed to :class:`SampledTickModel` (``sensors``, a
        :class:`~pfpa_blocks.control.sensing.SensorSuite`, as its ``sensor_suite``; ``valve``: a
        :class:`~pfpa_blocks.model.valve.ValveDynamics`, default the ideal valve, or a
        :class:`~pfpa_blocks.model.valve.SecondOrderSpool`: a spool with mass, the dynamic
        the identification's model lacks (``docs/identify.md``, E8);
        ``substeps``: RK4 steps per tick, default 4).
    model : TickModel, optional
        Replaces the sampled-data model (tests).
    transport_wrapper : callable, optional
        ``wrapper(host_transport) -> Transport`` (e.g. a
        :class:`~pfpa_blocks.rig.transport.FaultyTransport`) between the host and the
        emulated firmware.
    protocol_version, firmware_version :
        What the emulated firmware reports in HELLO.
    compiled_model : RigModel, optional
        The model the emulated firmware's tables are compiled for (default the default
        build's; see :class:`EmulatedFirmware`).
    **rig_kwargs :
        Passed to :class:`~pfpa_blocks.rig.Rig` (``timeout``, ``heartbeat_s``, ``stall_s``).
    """

    kind = "sim"

    def __init__(self, speed: float | None = None, *, plant=None, sensors=None, x0=None,
                 valve=None, substeps: int = 4, model: TickModel | None = None,
                 transport_wrapper=None,
                 protocol_version: int = P.PROTOCOL_VERSION,
                 firmware_version: tuple = P.FIRMWARE_VERSION, connect: bool = True,
                 compiled_model: RigModel | None = None, **rig_kwargs):
        link = LockstepTransport(lambda data: self.firmware.step(data), 1.0 / P.TICK_HZ,
                                 speed, "sim")
        model = (SampledTickModel(plant=plant, sensor_suite=sensors, x0=x0, valve=valve,
                                  substeps=substeps) if model is None else model)
        self.firmware = EmulatedFirmware(model, protocol_version=protocol_version,
                                         firmware_version=firmware_version,
                                         compiled_model=compiled_model)
        self.link = link
        transport = transport_wrapper(link) if transport_wrapper is not None else link
        super().__init__(port="sim", transport=transport, connect=connect, **rig_kwargs)

    def run(self, *args, **kwargs):
        try:
            return super().run(*args, **kwargs)
        except RunIncomplete as exc:
            fail = self.link.failure
            if fail is None:
                raise
            reason = f"the emulated plant/controller failed: {type(fail).__name__}: {fail}"
            raise RunIncomplete(f"{exc} -- {reason}", reason, exc.result, exc.log_path) from fail
