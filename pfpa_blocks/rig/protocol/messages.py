"""The rig protocol's message layouts: constants, enumerations, every message and its
fields with their ranges (layer ``rig``). The one source of truth, with the rules
(:mod:`.rules`), generated into ``firmware/pfpa_rig/protocol_gen.h`` (:mod:`.generate`)."""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import dataclasses
import functools
import struct

from ...model.sensors import ADC, Potentiometer
from ...model.params import PAPER_LAMBDA
from ...control import estimators, registry as _registry
from ...sim import excitation

PROTOCOL_VERSION = 5
SYNC = b"\xa5\x5a"
HEADER_LEN = 6          # sync(2) type(1) len(1) seq(2)
CRC_LEN = 2
MAX_PAYLOAD = 192       #: largest payload the firmware accepts (its RX frame buffer)
BAUD = 1_000_000
TICK_HZ = 1000
F_CPU = 16_000_000

#: Firmware version reported in HELLO (major, minor, patch).
FIRMWARE_VERSION = (5, 1, 0)

# --- link limits (firmware loop(); docs/firmware.md, the main loop under load) ------------
#: Line bytes per tick: 10 bits a byte (8N1).
LINE_BYTES_PER_TICK = BAUD // 10 // TICK_HZ
#: The longest frame on the line [B].
FRAME_MAX = HEADER_LEN + MAX_PAYLOAD + CRC_LEN
#: The TX ring holds at most this many bytes. loop() never runs during the control tick,
#: so this is the most the TX interrupt (37 cycles a byte) can add, nested, to one tick.
TX_WINDOW = 48
#: A decoder candidate that has not changed for more than this many ticks is stale and
#: abandoned (its first byte dropped, the rest rescanned): twice the longest frame's line
#: time, rounded up to whole ticks.
FRAME_STALE_TICKS = -(-2 * FRAME_MAX // LINE_BYTES_PER_TICK)

_CTYPES = {"u8": ("B", "uint8_t"), "u16": ("H", "uint16_t"), "u32": ("I", "uint32_t"),
           "u64": ("Q", "uint64_t"), "i64": ("q", "int64_t"), "i16": ("h", "int16_t"), "f32": ("f", "float")}


@dataclass(frozen=True)
class Field:
    """One payload field: name, type (u8/u16/u32/u64/i16/f32), unit and meaning.

    ``lo``/``hi`` (closed interval) and ``default`` are used for the fields of a message
    the firmware validates (SET_PARAMS, SET_EXCITATION): it rejects a value outside
    ``[lo, hi]`` (and any NaN/inf) and keeps its previous set. ``count`` > 1 makes the
    field an array of that many values (each checked against ``[lo, hi]``).
    """

    name: str
    ctype: str
    unit: str = "-"
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    default: float | None = None
    count: int = 1

    @property
    def fmt(self) -> str:
        return (str(self.count) if self.count > 1 else "") + _CTYPES[self.ctype][0]


@dataclass(frozen=True)
class Message:
    """A message type: id, direction, payload fields (packed, in order)."""

    name: str
    type_id: int
    direction: str  # "host->fw" or "fw->host"
    doc: str
    fields: tuple = field(default_factory=tuple)

    @functools.cached_property
    def struct(self) -> struct.Struct:
        # cached: the emulated rig packs and unpacks one TELEMETRY frame per tick
        return struct.Struct("<" + "".join(f.fmt for f in self.fields))

    @property
    def size(self) -> int:
        return self.struct.size

    @functools.cached_property
    def scalar_names(self) -> tuple | None:
        """The field names in order when every field is one value (else None)."""
        return tuple(f.name for f in self.fields) if all(f.count == 1 for f in self.fields) \
            else None

    def field_index(self, name: str) -> int:
        for i, f in enumerate(self.fields):
            if f.name == name:
                return i
        raise KeyError(f"{self.name} has no field {name!r}")


# --- enumerations ------------------------------------------------------------------------

#: Controller selected at run time (SET_PARAMS.controller): the registry's firmware ids,
#: and OPEN, the open-loop excitation mode (:data:`pfpa_blocks.control.registry.OPEN_LOOP`: the
#: valve command is the SET_EXCITATION program, no controller runs).
CONTROLLERS = {**{name.upper(): spec.firmware_id for name, spec in _registry.CONTROLLERS.items()
                  if spec.firmware_id is not None},
               _registry.OPEN_LOOP.upper(): _registry.OPEN_LOOP_FIRMWARE_ID}

#: Telemetry flag bits. Latched faults (HB_TIMEOUT .. OVERRUN) stay set until START.
FLAGS = {
    "RUNNING": 0,        # the controller drives the valve
    "SAFE_VALVE": 1,     # the valve is at its safe state (full vent), e.g. stopped
    "PARAMS_OK": 2,      # a validated parameter set is loaded
    "HB_TIMEOUT": 3,     # stopped because no host frame arrived within hb_timeout (latched)
    "OVERPRESSURE": 4,   # stopped and vented because P > p_max (latched)
    "POS_RANGE": 5,      # stopped because x left [x_min, x_max] (latched)
    "OVERRUN": 6,        # a control tick ran into the next one's start, its exit included
                         # (latched; ERROR OVERRUN is sent when it sets)
    "TX_DROPPED": 7,     # at least one frame was dropped (TX queue full) since the last telemetry
    "RX_ERROR": 8,       # the decoder saw a CRC/length error since the last telemetry
    "U_SATURATED": 9,    # the command was clipped to [-1, 1] this tick
    "WDT_RESET": 10,     # the last reset was caused by the watchdog
    "G_GUARD": 11,       # |g| <= G_MIN this tick: the SMC asked for full opening
    "RX_OVERFLOW": 12,   # received bytes were dropped (RX buffer full) since the last telemetry
    "RX_UNKNOWN": 13,    # a CRC-valid frame of no host->fw type, or of a wrong length, since
                         # the last telemetry (LINK_STATUS counts them)
}

#: ACK.result codes: 0 accepts, anything else is the reason for a rejection.
ACK_RESULTS = {
    "OK": 0,             # accepted
    "NOT_FINITE": 1,     # a float field is NaN or infinite (ACK.field says which)
    "OUT_OF_RANGE": 2,   # a field is outside [lo, hi] (ACK.field says which)
    "INCONSISTENT": 3,   # fields in range but inconsistent (ACK.field: first one involved)
    "BUSY": 4,           # SET_PARAMS or START while running: stop first
    "NO_PARAMS": 5,      # START before any accepted SET_PARAMS
    "UNSAFE": 6,         # START while x is out of range or P > p_max
    "BAD_LENGTH": 7,     # payload length does not match the message type
    "BAD_MAGIC": 8,      # WDT_TEST with a wrong key, or while running
    "MODEL_NOT_COMPILED": 9,  # START of SMC/PIDSMC with a model or calibration other than
                              # the compiled tables (the formula path would overrun 1 ms)
    "NO_EXCITATION": 10,  # START of OPEN before any accepted SET_EXCITATION
}

#: ACK.result names by code.
ACK_NAMES = {v: k for k, v in ACK_RESULTS.items()}

#: ERROR.code values (firmware->host, unsolicited).
ERROR_CODES = {
    "HB_TIMEOUT": 1,     # detail: 0
    "OVERPRESSURE": 2,   # detail: 0
    "POS_RANGE": 3,      # detail: POS_RANGE_DETAILS (0 below x_min, 1 above x_max, 2 raw
                         # code 0, 3 raw code 1023)
    "OVERRUN": 4,        # detail: 0; sent once when the OVERRUN flag latches (the run goes
                         # on; the flag stays set until START)
    "UNKNOWN_TYPE": 5,   # detail: the unknown type id (< 0x80 only: fw->host types, e.g.
                         # the firmware's own output looped back, are counted, not answered)
}

#: ERROR POS_RANGE detail values: which position check tripped.
POS_RANGE_DETAILS = {
    "BELOW_X_MIN": 0,    # x < x_min
    "ABOVE_X_MAX": 1,    # x > x_max
    "RAIL_LO": 2,        # raw potentiometer code 0 (a broken wire or the pot below its
                         # travel; trips whatever the calibration)
    "RAIL_HI": 3,        # raw potentiometer code 1023 (the wiper at the supply or the pot
                         # beyond its travel; trips whatever the calibration)
}

#: ACK.field value when no particular field is meant.
NO_FIELD = 0xFF

#: TELEMETRY run_tick of a frame whose tick did not run the controller (stopped, or a trip).
RUN_TICK_STOPPED = 0xFFFFFFFF

#: Sentinel below which the SMC input gain counts as zero (mirrors controllers.G_MIN).
G_MIN = 1e-12

# --- the messages ------------------------------------------------------------------------

_INCH = 0.0254


def _f(name, unit, lo, hi, default, doc):
    return Field(name, "f32", unit, doc, lo, hi, default)


#: SET_PARAMS ``estimator``: the estimators of :data:`pfpa_blocks.control.estimators.ESTIMATORS`
#: the firmware runs, by code. 0 is the contract's filtered differences (``est_fv``,
#: ``est_fa``); the others are the predict-correct tracker of
#: :func:`pfpa_blocks.control.estimators.tracker_step` with the gains ``est_k1..3`` their
#: ``gains(Ts)`` give (the same code the simulation runs).
FIRMWARE_ESTIMATORS = {"differences": 0, "tracking": 1, "kalman": 2}


def _predict_correct_defaults() -> tuple:
    """The default ``est_k1..3``: the firmware's default estimator's gains, or the
    tracking estimator's when that default is the filtered differences."""
    name = estimators.FIRMWARE_ESTIMATOR
    if FIRMWARE_ESTIMATORS[name] == 0:
        name = "tracking"
    return estimators.make_estimator(name).gains(1.0 / TICK_HZ)


_K_DEFAULT = _predict_correct_defaults()
#: The default position calibration: the package's potentiometer read by the rig's ADC
#: (pos_offset [m], pos_gain [m/code]), so that the firmware reads what the sensor model says.
_POS_DEFAULT = Potentiometer().code_calibration(ADC())


SET_PARAMS_FIELDS = (
    Field("controller", "u8", "-", ", ".join(f"{v} {k}" for k, v in CONTROLLERS.items())
          + " (OPEN: the SET_EXCITATION program drives the valve)", 0,
          max(CONTROLLERS.values()), 1),
    Field("filter_order", "u8", "-", "command filter: 0 none, 1 or 2 (Butterworth, Tustin, "
          "pre-warped)", 0, 2, 1),
    Field("pid_use_filter", "u8", "-", "PID only: 1 passes the PID output through the filter",
          0, 1, 1),
    Field("estimator", "u8", "-", "0 filtered differences (est_fv, est_fa), 1 tracking, "
          "2 kalman (predict-correct with est_k1..3; FIRMWARE_ESTIMATORS)", 0, 2,
          FIRMWARE_ESTIMATORS[estimators.FIRMWARE_ESTIMATOR]),
    _f("lam", "rad/s", 1.0, 5000.0, 125.0, "SMC lambda"),
    _f("eta", "m/s^3", 0.0, 1e4, 1.27, "SMC reaching gain"),
    _f("phi", "m/s^2", 1e-9, 10.0, 2.54e-4, "SMC boundary layer width"),
    _f("kp", "-", 0.0, 100.0, 1.0, "SMC command gain (u = kp A_v / A_max)"),
    _f("ki", "1/s", 0.0, 1e3, 0.01, "PIDSMC integral gain after the filter"),
    _f("kd", "s", 0.0, 1.0, 0.01, "PIDSMC derivative gain after the filter"),
    _f("pid_kp", "1/m", 0.0, 1e6, 493.42, "PID proportional gain on e_p = x_d - x "
       "(docs/sampled-data.md, PID)"),
    _f("pid_ki", "1/(m s)", 0.0, 1e8, 3100.27, "PID integral gain (conditional integration)"),
    _f("pid_kd", "s/m", 0.0, 1e4, 10.357, "PID derivative gain"),
    _f("pid_tf", "s", 0.0, 1.0, 3.1831e-3, "PID derivative filter time constant"),
    _f("filter_fc", "Hz", 0.1, 450.0, 20.0, "command filter cut-off"),
    _f("est_fv", "Hz", 0.1, 450.0, 100.0, "velocity estimator cut-off"),
    _f("est_fa", "Hz", 0.1, 450.0, 50.0, "acceleration estimator cut-off"),
    _f("traj_offset", "m", -0.05, 0.1, 12.7e-3, "reference offset"),
    _f("traj_amp", "m", 0.0, 0.05, 8.255e-3, "reference amplitude"),
    _f("traj_freq", "Hz", 0.0, 20.0, 0.5, "reference frequency"),
    _f("traj_phase", "rad", -7.0, 7.0, 0.0, "reference phase: x_d = off + A sin(w t + phase)"),
    _f("x_min", "m", -0.05, 0.1, -2e-3, "stop if x < x_min"),
    _f("x_max", "m", -0.05, 0.1, 35e-3, "stop if x > x_max"),
    _f("p_max", "Pa", 1.1e5, 8.0e5, 500e3, "vent and stop if P > p_max (absolute)"),
    _f("hb_timeout", "s", 0.02, 5.0, 0.25, "vent and stop if no host frame for this long "
       "while running"),
    _f("mass", "kg", 1e-3, 10.0, 0.05, "M"),
    _f("damping", "N s/m", 0.0, 1e5, 440.0, "c"),
    _f("length0", "m", 0.01, 1.0, 0.127, "L0"),
    _f("fiber_length", "m", 0.01, 2.0, 0.1519, "b"),
    _f("turns", "-", 0.1, 100.0, 1.0, "n"),
    _f("stiffness_scale", "N/m", 0.0, 1e5, 605.3038579165312, "k_s (poly in inches)"),
    _f("p_tank", "Pa", 1.1e5, 1e6, 441.3e3, "supply pressure, absolute"),
    _f("p_atm", "Pa", 5e4, 1.2e5, 101.3e3, "atmospheric pressure"),
    _f("gas_constant", "J/(kg K)", 100.0, 1000.0, 287.1, "R"),
    _f("temperature", "K", 100.0, 500.0, 273.0, "T"),
    _f("gamma", "-", 1.05, 1.8, 1.4, "ratio of specific heats"),
    _f("discharge_coefficient", "-", 0.01, 1.0, 0.28, "C_f"),
    _f("valve_area_max", "m^2", 1e-9, 1e-3, 5.161e-6, "A_max"),
    _f("pos_offset", "m", -1.0, 1.0, _POS_DEFAULT[0], "position at 0 V (default: "
       "sensors.Potentiometer's x_zero, the pot mounted below rest)"),
    _f("pos_gain", "m/count", -1e-3, 1e-3, _POS_DEFAULT[1], "x = pos_offset + pos_gain "
       "(code + 0.5): string pot, 50.8 mm over 1024 codes by default (nonzero)"),
    _f("pres_offset", "Pa", -5e4, 5e4, 0.0, "added to the MPX5700GP reading "
       "P = p_atm + ((code + 0.5)/1024 - 0.04)/0.0012858 kPa + pres_offset"),
    _f("valve_null", "duty", 0.05, 0.95, 0.5, "PWM duty at u = 0 (valve null/centre)"),
    _f("valve_span", "duty", 0.01, 0.5, 0.5, "duty = valve_null + valve_span * u"),
    _f("est_k1", "-", 0.0, 2.0, _K_DEFAULT[0], "predict-correct estimator: position gain "
       "(x += k1 r, r the position residual)"),
    _f("est_k2", "1/s", 0.0, 4000.0, _K_DEFAULT[1], "predict-correct estimator: velocity "
       "gain (v += k2 r)"),
    _f("est_k3", "1/s^2", 0.0, 1e7, _K_DEFAULT[2], "predict-correct estimator: "
       "acceleration gain (a += k3 r)"),
)

# --- SET_EXCITATION: the OPEN mode's program ---------------------------------------------
#
# The wire carries the program compiled to what the firmware counts and adds, so that its
# commands equal float32(program.commands(n)) (see excitation_fields):
#   square     exc_level[0] (high) for exc_hold_ticks, exc_level[1] (low) as long, repeated;
#   staircase  exc_level[i] for exc_dwell[i] ticks, i < exc_n_levels; the last one held;
#   prbs       exc_level[0] when the LFSR's output bit is 1, else exc_level[1], one bit per
#              exc_hold_ticks (register exc_prbs_order bits long, from exc_prbs_seed);
#   chirp      exc_offset + exc_amplitude sin(2 pi phi_k) while k < exc_hold_ticks, then
#              exc_offset; phi_k = (exc_chirp_a k + exc_chirp_b k^2) mod 2^64, in 2^-64
#              cycles (integer arithmetic: no phase error accumulates).
# Every scalar field is checked whatever the kind (the host sends valid values for unused
# ones); of the arrays only the elements the kind reads (EXC_USED_SLOTS): the others are
# neither checked nor read (a host may leave NaN or a zero dwell there).

#: SET_EXCITATION ``exc_kind``: the excitation programs by code (their registry's order).
EXCITATION_KINDS = {kind: i for i, kind in enumerate(excitation.EXCITATIONS)}

_EXC_HEAD = (
    Field("exc_kind", "u8", "-", ", ".join(f"{v} {k}" for k, v in EXCITATION_KINDS.items()),
          0, len(EXCITATION_KINDS) - 1, EXCITATION_KINDS["staircase"]),
    Field("exc_n_levels", "u8", "-", "staircase: levels used, exc_level[0 .. n-1] (square, "
          "PRBS: 2, high and low)", 1, None, 1),
    Field("exc_prbs_order", "u8", "-", "PRBS register length (excitation.LFSR_TAPS)", 5, 15, 9),
    Field("exc_prbs_seed", "u16", "-", "PRBS initial register (nonzero, < 2^order)", 1,
          2 ** 15 - 1, 1),
    Field("exc_hold_ticks", "u32", "ticks", "square: half period; PRBS: bit period; chirp: "
          "the first tick at exc_offset (sweep end)", 1, 2 ** 32 - 1, 500),
    _f("exc_amplitude", "-", 0.0, 1.0, 0.0, "chirp amplitude"),
    _f("exc_offset", "-", -1.0, 1.0, 0.0, "chirp mean command"),
    Field("exc_chirp_a", "u64", "2^-64 cycles/tick", "chirp: f0 Ts", 0, 2 ** 64 - 1, 0),
    Field("exc_chirp_b", "i64", "2^-64 cycles/tick^2", "chirp: (f1 - f0) Ts^2 / (2 T) "
          "(negative: a falling sweep)", -2 ** 63, 2 ** 63 - 1, 0),
)
#: The staircase levels a SET_EXCITATION carries: as many (f32 level, u16 dwell) pairs as
#: fit in MAX_PAYLOAD after the head.
EXC_MAX_LEVELS = (MAX_PAYLOAD - struct.calcsize("<" + "".join(f.fmt for f in _EXC_HEAD))) // 6

SET_EXCITATION_FIELDS = (
    _EXC_HEAD[0], dataclasses.replace(_EXC_HEAD[1], hi=EXC_MAX_LEVELS), *_EXC_HEAD[2:],
    Field("exc_level", "f32", "-", "commands: staircase levels; square, PRBS: [0] high, "
          "[1] low", -1.0, 1.0, 0.0, EXC_MAX_LEVELS),
    Field("exc_dwell", "u16", "ticks", "staircase: how long each level is held", 1,
          2 ** 16 - 1, 1, EXC_MAX_LEVELS),
)

#: The elements of each SET_EXCITATION array a program of each kind reads: a count, or the
#: name of the field that holds it. Unused elements are not checked (and never read).
EXC_USED_SLOTS = {
    "exc_level": {"staircase": "exc_n_levels", "square": 2, "prbs": 2, "chirp": 0},
    "exc_dwell": {"staircase": "exc_n_levels", "square": 0, "prbs": 0, "chirp": 0},
}
assert all(set(v) == set(EXCITATION_KINDS) for v in EXC_USED_SLOTS.values())


def used_slots(name: str, values: dict) -> int:
    """How many leading elements of array field ``name`` the program in ``values`` reads
    (all of them for an array outside :data:`EXC_USED_SLOTS`)."""
    if name not in EXC_USED_SLOTS:
        return VALIDATED_FIELDS[name][2].count
    kind = {code: k for k, code in EXCITATION_KINDS.items()}[int(values["exc_kind"])]
    n = EXC_USED_SLOTS[name][kind]
    return int(values[n]) if isinstance(n, str) else n


#: Every validated field by name: (message, index in its payload, Field).
VALIDATED_FIELDS = {f.name: (msg, i, f)
                    for msg, fields in (("SET_PARAMS", SET_PARAMS_FIELDS),
                                        ("SET_EXCITATION", SET_EXCITATION_FIELDS))
                    for i, f in enumerate(fields)}


MESSAGES = (
    Message("HELLO_REQ", 0x01, "host->fw", "Ask for HELLO. Reply: HELLO."),
    Message("SET_PARAMS", 0x02, "host->fw",
            "Load a complete parameter set (only while stopped). Reply: ACK; on "
            "rejection the previous set stays active.", SET_PARAMS_FIELDS),
    Message("START", 0x03, "host->fw", "Start the controller at t = 0. Reply: ACK. "
            "Clears latched faults. While running: BUSY (the run goes on; STOP first)."),
    Message("STOP", 0x04, "host->fw", "Stop: valve to safe state (vent). Reply: ACK."),
    Message("HEARTBEAT", 0x05, "host->fw",
            "Keep-alive. No reply. Every frame of a host->fw type of this table with its "
            "payload length resets the heartbeat timer; other frames (fw->host types, "
            "unknown types, wrong lengths) do not.",
            (Field("host_ms", "u32", "ms", "host clock, informational"),)),
    Message("LINK_STATUS_REQ", 0x06, "host->fw", "Ask for LINK_STATUS. Reply: LINK_STATUS."),
    Message("SET_EXCITATION", 0x07, "host->fw",
            "Load the OPEN mode's excitation program (only while stopped; see "
            "excitation_fields). Reply: ACK; on rejection the previous program stays.",
            SET_EXCITATION_FIELDS),
    Message("WDT_TEST", 0x7E, "host->fw",
            "Test hook: stop feeding the watchdog (only while stopped, with the key) so "
            "that it resets the MCU. Reply: ACK, then a reset.",
            (Field("magic", "u32", "-", "must be 0x57445420 ('WDT ')"),)),
    Message("HELLO", 0x81, "fw->host", "Identification, sent at boot and on HELLO_REQ.", (
        Field("protocol_version", "u8"),
        Field("fw_major", "u8"), Field("fw_minor", "u8"), Field("fw_patch", "u8"),
        Field("reset_cause", "u8", "-", "MCUSR at boot: 1 power-on, 2 external, 4 brown-out, "
              "8 watchdog"),
        Field("max_payload", "u8", "B"),
        Field("set_params_len", "u16", "B", "size of the SET_PARAMS payload"),
        Field("f_cpu", "u32", "Hz"),
        Field("tick_hz", "u16", "Hz"),
        Field("baud", "u32", "Bd"),
    )),
    Message("ACK", 0x82, "fw->host", "Answer to SET_PARAMS, START, STOP, WDT_TEST.", (
        Field("cmd_type", "u8", "-", "type of the frame answered"),
        Field("cmd_seq", "u16", "-", "seq of the frame answered"),
        Field("result", "u8", "-", "ACK_RESULTS: 0 accepted, else the reason"),
        Field("field", "u8", "-", "index of the offending SET_PARAMS field, 0xFF none"),
    )),
    Message("TELEMETRY", 0x83, "fw->host", "Sent every 1 ms tick from the control interrupt.", (
        Field("tick", "u32", "ms", "tick counter since boot (time = tick * 1 ms)"),
        Field("run_tick", "u32", "ms", "the controller tick k since START that this frame "
              "reports (0 at the first tick of a run, t = k * 1 ms); RUN_TICK_STOPPED "
              "when the controller did not run"),
        Field("x", "f32", "m", "measured position"),
        Field("p", "f32", "Pa", "measured absolute pressure"),
        Field("xd", "f32", "m", "reference (NaN-free; offset when stopped)"),
        Field("u", "f32", "-", "valve command after saturation, [-1, 1]"),
        Field("valve_counts", "u16", "counts", "the PWM compare value (OCR4A, TOP "
              "PWM_TOP) this tick wrote to the valve (valve_pwm.applied_command); "
              "VALVE_COUNTS_NONE: a rig whose valve takes u as is"),
        Field("flags", "u16", "-", "FLAGS bits"),
        Field("isr_cycles", "u16", "cycles", "duration of the previous control tick "
              "(Timer1, 8-cycle resolution)"),
    )),
    Message("LINK_STATUS", 0x85, "fw->host",
            "The firmware's link counters since boot (answer to LINK_STATUS_REQ; "
            "loop_max_ms: since the previous one). Every "
            "byte received is in exactly one of rx_overflow_bytes, rx_flushed_bytes, "
            "rx_frame_bytes, rx_discarded_bytes and rx_pending_bytes.", (
                Field("tick", "u32", "ms", "tick counter when the counters were read"),
                Field("rx_bytes", "u32", "B", "bytes the decoder took from the RX buffer"),
                Field("rx_overflow_bytes", "u32", "B", "bytes dropped: RX buffer full"),
                Field("rx_flushed_bytes", "u32", "B", "bytes of the RX buffer thrown away "
                      "unread after an overflow (the backlog is cut to pieces by then)"),
                Field("rx_frame_bytes", "u32", "B", "bytes in CRC-valid frames"),
                Field("rx_discarded_bytes", "u32", "B", "bytes dropped by the decoder: noise, "
                      "CRC and length errors"),
                Field("rx_pending_bytes", "u32", "B", "bytes in the decoder waiting for the "
                      "rest of a frame"),
                Field("crc_errors", "u32", "-", "candidate frames whose CRC did not match"),
                Field("length_errors", "u32", "-", "headers with a length above MAX_PAYLOAD"),
                Field("rx_frames", "u32", "-", "CRC-valid frames"),
                Field("unknown_type_frames", "u32", "-", "CRC-valid frames of no host->fw type "
                      "(fw->host types included: the firmware's own output looped back)"),
                Field("bad_length_frames", "u32", "-", "CRC-valid host->fw frames of a wrong "
                      "payload length"),
                Field("tx_dropped_frames", "u32", "-", "frames the firmware dropped: its TX "
                      "queue full"),
                Field("loop_max_ms", "u32", "ms", "the longest time between two passes of "
                      "the main loop since the previous LINK_STATUS (tick resolution)"),
            )),
    Message("ERROR", 0x84, "fw->host", "Unsolicited fault report.", (
        Field("code", "u8", "-", "ERROR_CODES"),
        Field("detail", "u8"),
        Field("tick", "u32", "ms"),
    )),
)

BY_NAME = {m.name: m for m in MESSAGES}
BY_TYPE = {m.type_id: m for m in MESSAGES}
WDT_MAGIC = 0x57445420


def frame_len(name: str) -> int:
    """The length of a ``name`` frame on the line [B]."""
    return HEADER_LEN + BY_NAME[name].size + CRC_LEN


#: The replies' budget: loop() frames replies (HELLO, ACK, ERROR, LINK_STATUS) of at most
#: this many bytes a tick on average, so that with the telemetry frame of every tick they
#: fit the TX window with two bytes a tick to spare (38 + 8 <= 48 - 2): no rate of
#: requests takes the line from the telemetry. Requests beyond it wait (HELLO_REQ and
#: LINK_STATUS_REQ are coalesced, the others back up into the RX ring).
REPLY_BYTES_PER_TICK = TX_WINDOW - 2 - frame_len("TELEMETRY")
#: The budget saved up while the host is quiet: one LINK_STATUS and one ACK at once.
REPLY_BURST_BYTES = frame_len("LINK_STATUS") + frame_len("ACK")


#: Table 1's stiffness polynomial (x in inches), compiled into the firmware.
STIFFNESS_POLY = PAPER_LAMBDA
