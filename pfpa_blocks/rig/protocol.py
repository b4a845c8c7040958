"""The rig's binary serial protocol: the one source of truth for every message layout.

This module is the specification. The firmware's C header
``firmware/pfpa_rig/protocol_gen.h`` is *generated* from it
(``python -m pfpa_blocks.rig.protocol --header firmware/pfpa_rig/protocol_gen.h``) and a
test checks that the committed header equals the generated one. ``docs/protocol.md``
describes the same layouts in prose.

Frame (all multi-byte values little-endian, the AVR's native order)::

    +------+------+------+-----+---------+-----------------+---------+
    | 0xA5 | 0x5A | type | len | seq u16 | payload (len B) | crc u16 |
    +------+------+------+-----+---------+-----------------+---------+

* ``type``: message type (:data:`MESSAGES`); host->firmware types are < 0x80,
  firmware->host types are >= 0x80.
* ``len``: payload length in bytes, at most :data:`MAX_PAYLOAD`.
* ``seq``: per-direction frame counter, +1 for every frame the sender *tries* to send
  (a telemetry frame dropped for lack of buffer space still consumes a number, so the
  receiver sees the gap).
* ``crc``: CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0;
  check value 0x29B1 for ``b"123456789"``) over ``type, len, seq, payload``, sent low
  byte first.

Line: 1,000,000 baud, 8N1 (UBRR = 1 with U2X on a 16 MHz AVR: exact, 0 % error). One
telemetry frame is 38 bytes = 380 us of line time, so a frame every 1 ms tick uses
38 % of the line.
"""
from __future__ import annotations

import argparse
import binascii
import math
import struct
import sys
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import estimators, excitation
from ..params import PAPER_LAMBDA, RIG_PLANT_FIELDS
from ..sensors import ADC, MPX5700_OFFSET, MPX5700_SLOPE_PER_KPA, Potentiometer
from .valve_pwm import PWM_TOP, VALVE_COUNTS_NONE

from .. import registry as _registry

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

    @property
    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(f.fmt for f in self.fields))

    @property
    def size(self) -> int:
        return self.struct.size

    def field_index(self, name: str) -> int:
        for i, f in enumerate(self.fields):
            if f.name == name:
                return i
        raise KeyError(f"{self.name} has no field {name!r}")


# --- enumerations ------------------------------------------------------------------------

#: Controller selected at run time (SET_PARAMS.controller): the registry's firmware ids,
#: and OPEN, the open-loop excitation mode (:data:`pfpa_blocks.registry.OPEN_LOOP`: the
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
    "OVERRUN": 6,        # a control tick took longer than 1 ms (latched)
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
    "OVERRUN": 4,        # detail: 0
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


#: SET_PARAMS ``estimator``: the estimators of :data:`pfpa_blocks.estimators.ESTIMATORS`
#: the firmware runs, by code. 0 is the contract's filtered differences (``est_fv``,
#: ``est_fa``); the others are the predict-correct tracker of
#: :func:`pfpa_blocks.sensors.tracker_step` with the gains ``est_k1..3`` their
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

# --- SET_PARAMS consistency rules --------------------------------------------------------
#
# Each rule is a comparison of two float32 expressions over SET_PARAMS fields, written once
# here: :func:`validate_set_params` evaluates it in float32 (the firmware's arithmetic,
# exactly), :func:`generate_c_header` emits it as C into ``pfpa_sp_rules()``. A new rule is
# one line of SET_PARAMS_RULES.


class Expr:
    """A float32 expression over SET_PARAMS fields (``+``, ``-``, ``*``, ``abs``, constants).

    Evaluated in float32 in the written order, as the firmware's C evaluates it (no
    reassociation, no fused multiply-add: neither the AVR nor x86-64 without -mfma fuses).
    """

    def __add__(self, other): return _Bin("+", self, _lift(other))
    def __radd__(self, other): return _Bin("+", _lift(other), self)
    def __sub__(self, other): return _Bin("-", self, _lift(other))
    def __rsub__(self, other): return _Bin("-", _lift(other), self)
    def __mul__(self, other): return _Bin("*", self, _lift(other))
    def __rmul__(self, other): return _Bin("*", _lift(other), self)
    def __abs__(self): return _Abs(self)
    def __lt__(self, other): return Cond("<", self, _lift(other))
    def __le__(self, other): return Cond("<=", self, _lift(other))
    def __gt__(self, other): return Cond(">", self, _lift(other))
    def __ge__(self, other): return Cond(">=", self, _lift(other))


def _lift(v) -> Expr:
    return v if isinstance(v, Expr) else Const(float(v))


class F(Expr):
    """The value of a validated field ``name`` (as received: float32, or an integer as a
    float), element ``index`` of an array field."""

    def __init__(self, name: str, index: int | None = None):
        self.name, self.index = name, index

    def eval(self, vals):
        v = vals[self.name]
        return np.float32(v if self.index is None else v[self.index])

    def c(self):
        cast = "" if VALIDATED_FIELDS[self.name][2].ctype == "f32" else "(float)"
        return f"{cast}r->{self}"

    def fields(self): return {self.name}
    def __str__(self): return self.name + ("" if self.index is None else f"[{self.index}]")


class Const(Expr):
    """A constant (rounded to float32 in both languages)."""

    def __init__(self, value: float):
        self.value = value

    def eval(self, vals): return np.float32(self.value)
    def c(self): return _c_float(self.value)
    def fields(self): return set()
    def __str__(self): return f"{self.value:g}"


class _Bin(Expr):
    _OPS = {"+": np.add, "-": np.subtract, "*": np.multiply}

    def __init__(self, op, a, b):
        self.op, self.a, self.b = op, a, b

    def eval(self, vals): return self._OPS[self.op](self.a.eval(vals), self.b.eval(vals))
    def c(self): return f"({self.a.c()} {self.op} {self.b.c()})"
    def fields(self): return self.a.fields() | self.b.fields()
    def __str__(self): return f"({self.a} {self.op} {self.b})"


class _Abs(Expr):
    def __init__(self, a):
        self.a = a

    def eval(self, vals): return np.abs(self.a.eval(vals))
    def c(self): return f"fabsf({self.a.c()})"
    def fields(self): return self.a.fields()
    def __str__(self): return f"abs({self.a})"


class Pow2(Expr):
    """``2^n`` for an integer field ``n`` (a register length)."""

    def __init__(self, a):
        self.a = a

    def eval(self, vals): return np.float32(2.0 ** int(self.a.eval(vals)))
    def c(self): return f"(float)(1UL << r->{self.a.name})"
    def fields(self): return self.a.fields()
    def __str__(self): return f"2^{self.a}"


class OneOf:
    """``a`` is one of the integers ``values``."""

    def __init__(self, a, values):
        self.a, self.values = a, tuple(int(v) for v in values)

    def holds(self, vals) -> bool:
        return int(self.a.eval(vals)) in self.values

    def c(self): return " || ".join(f"r->{self.a.name} == {v}" for v in self.values)
    def fields(self): return self.a.fields()
    def __str__(self): return f"{self.a} in {set(self.values)}"


class Either:
    """``a or b`` (two conditions): a rule that applies to some kinds only."""

    def __init__(self, a, b):
        self.a, self.b = a, b

    def holds(self, vals) -> bool: return self.a.holds(vals) or self.b.holds(vals)
    def c(self): return f"({self.a.c()}) || ({self.b.c()})"
    def fields(self): return self.a.fields() | self.b.fields()
    def __str__(self): return f"({self.a}) or ({self.b})"


class Cond:
    """``a op b``; it holds or fails (the operands are finite: the ranges come first)."""

    _OPS = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal,
            "!=": np.not_equal}

    def __init__(self, op, a, b):
        self.op, self.a, self.b = op, a, b

    def holds(self, vals) -> bool:
        return bool(self._OPS[self.op](self.a.eval(vals), self.b.eval(vals)))

    def c(self): return f"{self.a.c()} {self.op} {self.b.c()}"
    def fields(self): return self.a.fields() | self.b.fields()
    def __str__(self): return f"{self.a} {self.op} {self.b}"


@dataclass(frozen=True)
class Rule:
    """A cross-field rule: ``cond`` must hold; if not, ACK names ``field`` (INCONSISTENT)."""

    field: str
    cond: Cond
    doc: str

    @property
    def index(self) -> int:
        return self.index_of(self.field)

    @property
    def message(self) -> str:
        """The message whose field this rule reads (SET_PARAMS or SET_EXCITATION)."""
        return VALIDATED_FIELDS[self.field][0]

    @staticmethod
    def index_of(name: str) -> int:
        """The payload index of field ``name`` in its message (KeyError if there is none)."""
        if name not in VALIDATED_FIELDS:
            raise KeyError(f"no validated message has a field {name!r}")
        return VALIDATED_FIELDS[name][1]


#: 10-bit ADC: codes 0 .. ADC_CODES - 1; a reading is taken at mid-code (code + 0.5).
ADC_CODES = 1024
#: The MPX5700GP read through the ratiometric ADC, in float32 as the firmware computes it:
#: P = p_atm + pres_offset - PRES_ZERO + PRES_GAIN (code + 0.5) [Pa].
PRES_GAIN = float(np.float32(1000.0) / (np.float32(ADC_CODES) * np.float32(MPX5700_SLOPE_PER_KPA)))
PRES_ZERO = float(np.float32(1000.0) * np.float32(MPX5700_OFFSET) / np.float32(MPX5700_SLOPE_PER_KPA))
#: The band every position reading must fall in: the range allowed for x_min and x_max
#: (a reading outside it is of no use to any limit or trajectory) [m].
POS_BAND = (-0.05, 0.1)
#: The shortest potentiometer full scale accepted (1024 codes of at most 4.9 um) [m]:
#: below it the calibration is taken for an error (pos_gain = 1e-9 would read every
#: code as ~0 m and defeat the position limits).
POS_SPAN_MIN = 5e-3


def _x_at(code: float) -> Expr:
    """The position the firmware reads at ADC code ``code`` [m]."""
    return F("pos_offset") + F("pos_gain") * (code + 0.5)


def _p_at(code: float) -> Expr:
    """The pressure the firmware reads at ADC code ``code`` [Pa]."""
    return (F("p_atm") + F("pres_offset") - PRES_ZERO) + Const(PRES_GAIN) * (code + 0.5)


def reading_at(values: dict, code_x: int | None, code_p: int | None) -> tuple:
    """(x [m], P [Pa]) the firmware reads at ADC codes ``code_x``, ``code_p`` with the
    SET_PARAMS ``values``' calibration, in its float32 arithmetic (the formula path:
    ``x = pos_offset + pos_gain (code + 0.5)``, P as :data:`PRES_GAIN`); None for a code
    that is None."""
    return (None if code_x is None else float(_x_at(float(code_x)).eval(values)),
            None if code_p is None else float(_p_at(float(code_p)).eval(values)))


def _off_the_rails(value: Expr, edge) -> Cond:
    """``value`` falls on an ADC code strictly inside 1 .. ADC_CODES - 2: between the lower
    edge of code 1 and the lower edge of the top code, ``edge(1)`` and ``edge(ADC_CODES - 1)``
    (where the reading at mid-code is ``edge(code + 0.5)``). Written as a product of the two
    differences, negative between the edges whatever the calibration's sign."""
    return (value - edge(1.0)) * (value - edge(float(ADC_CODES - 1))) < 0.0


def _x_edge(code: float) -> Expr:
    return F("pos_offset") + F("pos_gain") * code


def _p_edge(code: float) -> Expr:
    return (F("p_atm") + F("pres_offset") - PRES_ZERO) + Const(PRES_GAIN) * code


_x_min, _x_max = F("x_min"), F("x_max")
_traj_lo, _traj_hi = F("traj_offset") - F("traj_amp"), F("traj_offset") + F("traj_amp")
_fiber = F("fiber_length")
_l_short, _l_long = F("length0") - _x_max, F("length0") - _x_min   # L = L0 - x at the limits
_duty_lo, _duty_hi = F("valve_null") - F("valve_span"), F("valve_null") + F("valve_span")
# The predict-correct estimator's error e_k = (I - K C) A e_{k-1} on the tick-scaled state
# (x, v Ts, a Ts^2/2), gains g = (k1, k2 Ts, k3 Ts^2/2), has the characteristic polynomial
# z^3 + a2 z^2 + a1 z + a0 with a2 = g1 + g2 + g3 - 3, a1 = 3 - 2 g1 - g2 + g3, a0 = g1 - 1.
# Jury's conditions for its three poles inside the unit circle reduce to p(1) = 2 g3 > 0,
# -p(-1) = 8 - 4 g1 - 2 g2 > 0 and 1 - a0^2 > |a0 a2 - a1|, whose two sides are
# g1 (4 - 2 g1 - g2) + g3 (2 - g1) > 0 (implied by the others) and g1 g2 > (2 - g1) g3
# (which also gives 0 < g1 < 2). The gains are checked whatever estimator runs.
_TS = 1.0 / TICK_HZ
_g1, _g2, _g3 = F("est_k1"), F("est_k2") * _TS, F("est_k3") * (0.5 * _TS * _TS)



def _kinds(*names) -> tuple:
    return tuple(EXCITATION_KINDS[n] for n in names)


def _not_kind(name: str) -> Cond:
    return Cond("!=", F("exc_kind"), Const(EXCITATION_KINDS[name]))


# the chirp's last frequency times Ts, 2^-64 cycles/tick: a + 2 b T / Ts at T = hold ticks
_chirp_f1 = F("exc_chirp_a") + 2.0 * F("exc_chirp_b") * F("exc_hold_ticks")

#: The rule table: every rule between the fields of a validated message (SET_PARAMS,
#: SET_EXCITATION), each checked after every field's range, in this order within its
#: message (:attr:`Rule.message`).
RULES = (
    Rule("x_max", _x_min < _x_max, "the position limits are ordered"),
    Rule("traj_amp", _traj_lo >= _x_min, "the reference stays above x_min"),
    Rule("traj_amp", _traj_hi <= _x_max, "the reference stays below x_max"),
    Rule("length0", 3.0 * _l_short * _l_short > _fiber * _fiber,
         "the geometry holds at x_max: L > b / sqrt(3)"),
    Rule("length0", _l_long < _fiber, "the geometry holds at x_min: L < b"),
    Rule("p_tank", F("p_tank") > F("p_atm"), "the supply is above atmosphere"),
    Rule("p_max", F("p_max") > F("p_atm"), "the pressure limit is above atmosphere"),
    Rule("valve_span", _duty_lo >= 0.0, "the valve duty stays >= 0"),
    Rule("valve_span", _duty_hi <= 1.0, "the valve duty stays <= 1"),
    Rule("pos_gain", abs(F("pos_gain")) * float(ADC_CODES) >= POS_SPAN_MIN,
         "the potentiometer's full scale spans at least POS_SPAN_MIN"),
    Rule("pos_offset", _x_at(0) >= POS_BAND[0], "code 0 reads inside POS_BAND"),
    Rule("pos_offset", _x_at(0) <= POS_BAND[1], "code 0 reads inside POS_BAND"),
    Rule("pos_offset", _x_at(ADC_CODES - 1) >= POS_BAND[0], "code 1023 reads inside POS_BAND"),
    Rule("pos_offset", _x_at(ADC_CODES - 1) <= POS_BAND[1], "code 1023 reads inside POS_BAND"),
    Rule("pres_offset", _p_at(0) >= 0.0, "code 0 reads a non-negative absolute pressure"),
    Rule("pres_offset", _p_at(ADC_CODES - 1) > F("p_max"),
         "the sensor's full scale reads above p_max (OVERPRESSURE can trip)"),
    Rule("pos_gain", _off_the_rails(_x_min, _x_edge),
         "x_min falls on an ADC code inside 1..1022 (the converter can report it)"),
    Rule("pos_gain", _off_the_rails(_x_max, _x_edge),
         "x_max falls on an ADC code inside 1..1022 (the converter can report it)"),
    Rule("pos_offset", _off_the_rails(Const(0.0), _x_edge),
         "the rest position x = 0 falls on an ADC code inside 1..1022"),
    Rule("pres_offset", _off_the_rails(F("p_atm"), _p_edge),
         "atmosphere (gauge 0) falls on an ADC code inside 1..1022"),
    Rule("pres_offset", _off_the_rails(F("p_max"), _p_edge),
         "p_max falls on an ADC code inside 1..1022 (OVERPRESSURE trips before the rail)"),
    Rule("est_k3", _g3 > 0.0, "the estimator's error decays: p(1) = 2 k3 Ts^2/2 > 0"),
    Rule("est_k2", 2.0 * _g1 + _g2 < 4.0, "the estimator's error decays: p(-1) < 0, "
         "2 k1 + k2 Ts < 4"),
    Rule("est_k3", _g1 * _g2 > (2.0 - _g1) * _g3, "the estimator's error decays: Jury, "
         "k1 k2 Ts > (2 - k1) k3 Ts^2/2"),
    Rule("exc_prbs_order", OneOf(F("exc_prbs_order"), sorted(excitation.LFSR_TAPS)),
         "a maximal-length register of excitation.LFSR_TAPS"),
    Rule("exc_prbs_seed", F("exc_prbs_seed") < Pow2(F("exc_prbs_order")),
         "the seed fits the register"),
    Rule("exc_level", Either(OneOf(F("exc_kind"), _kinds("staircase", "chirp")),
                             F("exc_level", 0) > F("exc_level", 1)),
         "square, PRBS: the high level is above the low one (amplitude > 0)"),
    Rule("exc_amplitude", abs(F("exc_offset")) + F("exc_amplitude") <= 1.0,
         "the chirp stays inside [-1, 1]"),
    Rule("exc_amplitude", Either(_not_kind("chirp"), F("exc_amplitude") > 0.0),
         "chirp: amplitude > 0"),
    Rule("exc_chirp_a", Either(_not_kind("chirp"), F("exc_chirp_a") > 0.0),
         "chirp: f0 > 0"),
    Rule("exc_chirp_a", Either(_not_kind("chirp"), F("exc_chirp_a") < 2.0 ** 63),
         "chirp: f0 below Nyquist (half a cycle per tick)"),
    Rule("exc_chirp_b", Either(_not_kind("chirp"), _chirp_f1 > 0.0), "chirp: f1 > 0"),
    Rule("exc_chirp_b", Either(_not_kind("chirp"), _chirp_f1 < 2.0 ** 63),
         "chirp: f1 below Nyquist"),
)


def rules_of(message: str) -> tuple:
    """The rules of :data:`RULES` on ``message``'s fields, in order."""
    return tuple(r for r in RULES if r.message == message)


#: The SET_PARAMS rules (a view of :data:`RULES`).
SET_PARAMS_RULES = rules_of("SET_PARAMS")
#: The SET_EXCITATION rules (a view of :data:`RULES`).
SET_EXCITATION_RULES = rules_of("SET_EXCITATION")


class Verdict(NamedTuple):
    """What the firmware answers a SET_PARAMS: ACK ``result``, ACK ``field`` and, for
    INCONSISTENT, the :class:`Rule` that failed."""

    result: int
    field: int
    rule: Rule | None = None

    @property
    def ack(self) -> tuple[int, int]:
        return self.result, self.field


def _f32(v: float) -> np.float32:
    with np.errstate(over="ignore"):        # beyond float32: inf, outside every range
        return np.float32(v)


def validate_message(name: str, values: dict) -> Verdict:
    """The firmware's verdict on a complete SET_PARAMS or SET_EXCITATION dict, with its
    float32 arithmetic.

    Order (as ``pfpa_cfg_load`` and ``pfpa_exc_check``): each field in payload order
    (each element of an array in turn, those the program reads: :func:`used_slots`),
    non-finite then range ``[lo, hi]``; then the message's rules of :data:`RULES` in
    order. The first failure decides.
    """
    sent = {}
    for i, f in enumerate(BY_NAME[name].fields):
        items = tuple(values[f.name]) if f.count > 1 else (values[f.name],)
        if len(items) != f.count:
            raise ValueError(f"{name}.{f.name} has {len(items)} values; it takes {f.count}")
        checked = []
        # an array's elements the program reads (the kind and count before it are valid
        # by now); the others pass as sent
        used = used_slots(f.name, sent) if f.count > 1 else 1
        for v in items[:used]:
            if f.ctype == "f32":
                if not math.isfinite(v):
                    return Verdict(ACK_RESULTS["NOT_FINITE"], i)
                v = _f32(v)
                if not _f32(f.lo) <= v <= _f32(f.hi):
                    return Verdict(ACK_RESULTS["OUT_OF_RANGE"], i)
            elif not f.lo <= v <= f.hi:
                return Verdict(ACK_RESULTS["OUT_OF_RANGE"], i)
            checked.append(v)
        checked += items[used:]
        sent[f.name] = tuple(checked) if f.count > 1 else checked[0]
    for rule in rules_of(name):
        if not rule.cond.holds(sent):
            return Verdict(ACK_RESULTS["INCONSISTENT"], rule.index, rule)
    return Verdict(ACK_RESULTS["OK"], NO_FIELD)


def validate_set_params(values: dict) -> Verdict:
    """:func:`validate_message` of a SET_PARAMS dict."""
    return validate_message("SET_PARAMS", values)


def describe_rejection(values: dict, verdict: Verdict, message: str = "SET_PARAMS") -> str:
    """A sentence naming the rejected field of ``message``, its value and what is allowed."""
    name = ACK_NAMES.get(verdict.result, str(verdict.result))
    fields = BY_NAME[message].fields
    if verdict.field == NO_FIELD or verdict.field >= len(fields):
        return name
    f = fields[verdict.field]
    rules = [verdict.rule] if verdict.rule else [r for r in rules_of(message) if r.field == f.name]
    if verdict.result == ACK_RESULTS["INCONSISTENT"] and rules:
        involved = sorted(set().union(*(r.cond.fields() for r in rules)))
        return (f"{name}: {f.name}={values.get(f.name)!r} breaks "
                + "; ".join(f"{r.cond} ({r.doc})" for r in rules)
                + " with " + ", ".join(f"{n}={values.get(n)!r}" for n in involved))
    return (f"{name}: {f.name}={values.get(f.name)!r} is outside the allowed range "
            f"[{f.lo:g}, {f.hi:g}] {f.unit} ({f.doc})")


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

# --- CRC and frames ----------------------------------------------------------------------


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, MSB first, no final xor).

    ``binascii.crc_hqx`` is exactly this CRC (the XMODEM polynomial, unreflected) when
    seeded with 0xFFFF, in C: ~30x faster than a bitwise Python loop.
    """
    return binascii.crc_hqx(bytes(data), crc)


def crc16_table() -> list[int]:
    """The CRC's byte table: ``crc = (crc << 8) ^ table[(crc >> 8) ^ byte]`` (16 bit); the
    firmware's CRC (generated into protocol_gen.h) is this lookup, one per byte."""
    return [crc16_ccitt_false(bytes([b]), 0) for b in range(256)]


def encode_frame(type_id: int, seq: int, payload: bytes = b"") -> bytes:
    """One complete frame (sync, header, payload, CRC)."""
    if not 0 <= type_id <= 0xFF:
        raise ValueError(f"type {type_id} does not fit in a byte")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} B exceeds MAX_PAYLOAD={MAX_PAYLOAD}")
    body = struct.pack("<BBH", type_id, len(payload), seq & 0xFFFF) + bytes(payload)
    return SYNC + body + struct.pack("<H", crc16_ccitt_false(body))


def pack_payload(name: str, values: dict) -> bytes:
    """Pack a message's payload from a dict of field values (missing -> field default)."""
    msg = BY_NAME[name]
    vals = []
    for f in msg.fields:
        v = values.get(f.name, f.default)
        if v is None:
            raise KeyError(f"{name}.{f.name} has no value and no default")
        items = (v,) * f.count if f.count > 1 and not hasattr(v, "__len__") else \
            (tuple(v) if f.count > 1 else (v,))
        if len(items) != f.count:
            raise ValueError(f"{name}.{f.name} has {len(items)} values; it takes {f.count}")
        vals += [float(x) if f.ctype == "f32" else int(x) for x in items]
    return msg.struct.pack(*vals)


def encode(name: str, seq: int, values: dict | None = None) -> bytes:
    """Encode message ``name`` as a frame."""
    return encode_frame(BY_NAME[name].type_id, seq, pack_payload(name, values or {}))


def unpack_payload(type_id: int, payload: bytes) -> dict:
    """Decode a payload into a dict; raises :class:`ProtocolError` on unknown type/length."""
    msg = BY_TYPE.get(type_id)
    if msg is None:
        raise ProtocolError("unknown_type", f"unknown message type 0x{type_id:02x}")
    if len(payload) != msg.size:
        raise ProtocolError("bad_length", f"{msg.name} payload is {len(payload)} B, "
                            f"expected {msg.size}")
    flat, out = msg.struct.unpack(payload), {}
    for f in msg.fields:
        out[f.name] = tuple(flat[:f.count]) if f.count > 1 else flat[0]
        flat = flat[f.count:]
    return out


def is_host_frame(type_id: int, length: int) -> bool:
    """True for a frame that counts as a heartbeat: a host->fw type with its length."""
    msg = BY_TYPE.get(type_id)
    return msg is not None and msg.direction == "host->fw" and length == msg.size


class ProtocolError(ValueError):
    """A frame that passed its CRC but does not match the spec. ``kind`` is
    ``"unknown_type"`` or ``"bad_length"``."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Frame:
    """A decoded frame whose CRC matched."""

    type_id: int
    seq: int
    payload: bytes

    @property
    def name(self) -> str:
        msg = BY_TYPE.get(self.type_id)
        return msg.name if msg else f"0x{self.type_id:02x}"

    def fields(self) -> dict:
        """The payload as a dict (raises :class:`ProtocolError` if it does not match)."""
        return unpack_payload(self.type_id, self.payload)


class StreamDecoder:
    """Incremental frame decoder; the firmware's C decoder runs the same algorithm.

    Feed it any chunking of the byte stream; it returns each frame as soon as its last
    byte arrives. Algorithm: keep a buffer that always starts at a candidate sync; drop
    bytes until ``0xA5 0x5A`` leads; when the header is in, reject a length above
    :data:`MAX_PAYLOAD`; when the whole frame is in, check the CRC. On any rejection drop
    *one* byte and rescan, so a frame following (or hidden inside) a corrupted one is still
    found. Errors are counted, never raised:

    ``discarded``
        bytes dropped while hunting for sync (noise, or the remains of a bad frame);
    ``length_errors``
        headers whose length field exceeded MAX_PAYLOAD;
    ``crc_errors``
        complete candidate frames whose CRC did not match.

    A truncated frame simply waits for more bytes; if a new frame starts in the meantime,
    the CRC fails once the claimed length has arrived and the rescan recovers the new one.
    So a corrupted length byte can hold later frames back until up to
    ``HEADER_LEN + MAX_PAYLOAD + CRC_LEN`` more bytes arrive; when the line goes quiet,
    call :meth:`flush` (the firmware does so after 5 ms without a byte).
    """

    def __init__(self):
        self._buf = bytearray()
        self.discarded = 0
        self.length_errors = 0
        self.crc_errors = 0

    def feed(self, data: bytes) -> list:
        """Append bytes; return the list of frames completed by them."""
        self._buf += data
        out = []
        buf = self._buf
        while True:
            # hunt: the buffer must start with SYNC
            while buf and buf[0] != SYNC[0]:
                del buf[0]
                self.discarded += 1
            if len(buf) >= 2 and buf[1] != SYNC[1]:
                del buf[0]
                self.discarded += 1
                continue
            if len(buf) < HEADER_LEN:
                break
            length = buf[3]
            if length > MAX_PAYLOAD:
                self.length_errors += 1
                del buf[0]
                self.discarded += 1
                continue
            end = HEADER_LEN + length + CRC_LEN
            if len(buf) < end:
                break
            body = bytes(buf[2:HEADER_LEN + length])
            crc = buf[end - 2] | (buf[end - 1] << 8)
            if crc16_ccitt_false(body) == crc:
                out.append(Frame(buf[2], buf[4] | (buf[5] << 8), bytes(buf[HEADER_LEN:end - 2])))
                del buf[:end]
            else:
                self.crc_errors += 1
                del buf[0]
                self.discarded += 1
        return out

    def flush(self) -> list:
        """Abandon a stale partial candidate (drop its first byte, rescan, repeat until
        the buffer is empty); return the frames this exposes."""
        out = []
        while self._buf:
            del self._buf[0]
            self.discarded += 1
            out += self.feed(b"")
        return out

    @property
    def pending(self) -> int:
        """Bytes buffered waiting for the rest of a frame."""
        return len(self._buf)


# --- SET_PARAMS helpers ------------------------------------------------------------------


def set_params_defaults() -> dict:
    """The default SET_PARAMS values (the package's defaults in SI)."""
    return {f.name: f.default for f in SET_PARAMS_FIELDS}


def estimator_fields(estimator) -> dict:
    """The SET_PARAMS fields that make the firmware run ``estimator``.

    Parameters
    ----------
    estimator : object or str
        An instance of :data:`pfpa_blocks.estimators.ESTIMATORS` or a registered name
        (``"default"``: :data:`~pfpa_blocks.estimators.FIRMWARE_ESTIMATOR`) of one the
        firmware runs (:data:`FIRMWARE_ESTIMATORS`).

    Returns
    -------
    dict
        ``estimator`` and, for the filtered differences, ``est_fv``, ``est_fa`` [Hz], else
        ``est_k1..3`` [-, 1/s, 1/s^2]: the instance's own ``gains(Ts)`` at the tick.
    """
    if isinstance(estimator, str):
        name = estimators.FIRMWARE_ESTIMATOR if estimator == "default" else estimator
        estimator = estimators.make_estimator(name)
    name = estimators.estimator_name(estimator)
    if name not in FIRMWARE_ESTIMATORS:
        raise ValueError(f"estimator={name!r} does not run in the firmware; allowed: "
                         f"{sorted(FIRMWARE_ESTIMATORS)}")
    code = FIRMWARE_ESTIMATORS[name]
    if code == 0:
        return {"estimator": code, "est_fv": float(estimator.f_v), "est_fa": float(estimator.f_a)}
    k1, k2, k3 = estimator.gains(1.0 / TICK_HZ)
    return {"estimator": code, "est_k1": k1, "est_k2": k2, "est_k3": k3}


def set_params_from(plant=None, gains=None, filt=None, trajectory=None, estimator=None,
                    **overrides) -> dict:
    """SET_PARAMS values from the package's parameter dataclasses.

    ``plant`` (:class:`~pfpa_blocks.params.PlantParams`), ``gains``
    (:class:`~pfpa_blocks.params.SMCGains`/``PIDSMCGains``), ``filt``
    (:class:`~pfpa_blocks.params.FilterParams`, order 1 or 2 only), ``trajectory``
    (:class:`~pfpa_blocks.params.Trajectory`), ``estimator`` (an instance or registry name,
    :func:`estimator_fields`); any field can be overridden by keyword.
    """
    vals = set_params_defaults()
    if plant is not None:
        for name in RIG_PLANT_FIELDS:
            vals[name] = float(getattr(plant, name))
        if tuple(plant.stiffness_poly) != STIFFNESS_POLY:
            raise ValueError("the firmware's stiffness polynomial is fixed to the paper's "
                             f"{STIFFNESS_POLY}; got {plant.stiffness_poly}")
    if gains is not None:
        for name in ("lam", "eta", "phi", "kp", "ki", "kd"):
            if hasattr(gains, name):
                vals[name] = float(getattr(gains, name))
    if filt is not None:
        if filt.order not in (1, 2):
            raise ValueError("the firmware's command filter has order 1 or 2")
        vals["filter_order"] = filt.order
        vals["filter_fc"] = float(filt.cutoff_hz)
    if trajectory is not None:
        vals["traj_offset"] = float(trajectory.offset)
        vals["traj_amp"] = float(trajectory.amplitude)
        vals["traj_freq"] = float(trajectory.freq_hz)
        vals["traj_phase"] = float(trajectory.phase)
    if estimator is not None:
        vals.update(estimator_fields(estimator))
    unknown = set(overrides) - set(vals)
    if unknown:
        raise KeyError(f"unknown SET_PARAMS fields {sorted(unknown)}")
    vals.update(overrides)
    return vals


# --- SET_EXCITATION helpers --------------------------------------------------------------

_Q64 = 2.0 ** 64


def set_excitation_defaults() -> dict:
    """The default SET_EXCITATION values (arrays as tuples)."""
    return {f.name: (f.default,) * f.count if f.count > 1 else f.default
            for f in SET_EXCITATION_FIELDS}


def _padded(values, count: int, fill) -> tuple:
    return tuple(values) + (fill,) * (count - len(values))


def _chirp_end_tick(program, Ts: float) -> int:
    """The first tick k at which ``program`` (a Chirp) holds its offset: k Ts >= T, as
    :meth:`~pfpa_blocks.excitation.Chirp.command` decides it."""
    k = max(1, math.ceil(program.duration_s / Ts))
    while k > 1 and (k - 1) * Ts >= program.duration_s:
        k -= 1
    while k * Ts < program.duration_s:
        k += 1
    return k


def excitation_fields(program, Ts: float = 1.0 / TICK_HZ) -> dict:
    """The SET_EXCITATION values that make the firmware's OPEN mode generate ``program``.

    The firmware's commands are then ``float32(program.commands(n))`` exactly for the
    square wave, the staircase and the PRBS (tick counts and the LFSR are integers, the
    levels are the program's own commands rounded once to float32), and within the sine
    table's error for the chirp (its phase is exact integer arithmetic, see the
    SET_EXCITATION notes above).

    Raises
    ------
    ValueError
        If the program does not fit the message: a staircase of more than
        :data:`EXC_MAX_LEVELS` levels, or a dwell above 65535 ticks (naming the field).
    """
    kind = program.kind
    if kind not in EXCITATION_KINDS:
        raise ValueError(f"program.kind={kind!r} is not one the firmware runs; allowed: "
                         f"{sorted(EXCITATION_KINDS)}")
    v = set_excitation_defaults()
    v["exc_kind"] = EXCITATION_KINDS[kind]
    n = EXC_MAX_LEVELS
    if kind in ("square", "prbs"):
        v["exc_level"] = _padded(program.high_low(), n, 0.0)
        v["exc_hold_ticks"] = (excitation.ticks(program.period_s / 2.0, Ts, "square.period_s/2")
                               if kind == "square" else
                               excitation.ticks(program.bit_period_s, Ts, "prbs.bit_period_s"))
        if kind == "prbs":
            v["exc_prbs_order"], v["exc_prbs_seed"] = int(program.order), int(program.seed)
    elif kind == "staircase":
        if len(program.levels) > n:
            raise ValueError(f"staircase.levels has {len(program.levels)} levels; the "
                             f"firmware takes at most {n} (one SET_EXCITATION frame)")
        dwell = program.dwell_ticks(Ts)
        for i, d in enumerate(dwell):
            if d > 2 ** 16 - 1:
                raise ValueError(f"staircase.dwell_s[{i}]={d * Ts!r} s is {d} ticks; the "
                                 f"allowed range is [1, {2 ** 16 - 1}] ticks")
        v["exc_n_levels"] = len(program.levels)
        v["exc_level"] = _padded(program.levels, n, 0.0)
        v["exc_dwell"] = _padded(dwell, n, 1)
    else:
        rate = (program.f1_hz - program.f0_hz) / program.duration_s
        v["exc_amplitude"], v["exc_offset"] = float(program.amplitude), float(program.offset)
        v["exc_chirp_a"] = int(round(program.f0_hz * Ts * _Q64))
        v["exc_chirp_b"] = int(round(0.5 * rate * Ts * Ts * _Q64))
        v["exc_hold_ticks"] = _chirp_end_tick(program, Ts)
    return v


def excitation_from_fields(values: dict, Ts: float = 1.0 / TICK_HZ):
    """The program (:data:`pfpa_blocks.excitation.EXCITATIONS`) that SET_EXCITATION
    ``values`` describe: :func:`excitation_fields` backwards.

    A chirp comes back with ``duration_s`` = its end tick times ``Ts`` and ``f1_hz`` such
    that its sweep rate is the wire's (its commands are the original's to ~1e-15).
    """
    kinds = {c: k for k, c in EXCITATION_KINDS.items()}
    kind = kinds[int(values["exc_kind"])]
    hold = int(values["exc_hold_ticks"])
    if kind in ("square", "prbs"):
        hi, lo = (float(x) for x in values["exc_level"][:2])
        shape = dict(amplitude=(hi - lo) / 2.0, offset=(hi + lo) / 2.0)
        if kind == "square":
            return excitation.SquareWave(period_s=2 * hold * Ts, **shape)
        return excitation.PRBS(bit_period_s=hold * Ts, seed=int(values["exc_prbs_seed"]),
                               order=int(values["exc_prbs_order"]), **shape)
    if kind == "staircase":
        n = int(values["exc_n_levels"])
        return excitation.Staircase(levels=tuple(float(x) for x in values["exc_level"][:n]),
                                    dwell_s=tuple(int(d) * Ts for d in values["exc_dwell"][:n]))
    f0 = int(values["exc_chirp_a"]) / _Q64 / Ts
    duration = hold * Ts
    f1 = f0 + 2.0 * int(values["exc_chirp_b"]) / _Q64 / (Ts * Ts) * duration
    return excitation.Chirp(amplitude=float(values["exc_amplitude"]), f0_hz=f0, f1_hz=f1,
                            duration_s=duration, offset=float(values["exc_offset"]))


#: Table 1's stiffness polynomial (x in inches), compiled into the firmware.
STIFFNESS_POLY = PAPER_LAMBDA

# --- C header generation -----------------------------------------------------------------


def _c_float(v: float) -> str:
    s = "%.9g" % float(v)
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


def _c_range_check(w, f: Field, index: int, elem: str) -> None:
    """C lines rejecting field ``f`` (element expression ``elem``) outside [lo, hi]."""
    out = f"{{ *field = {index}; return PFPA_ACK_OUT_OF_RANGE; }}"
    if f.ctype == "f32":
        w(f"        if (!pfpa_finite_f32({elem})) {{ *field = {index}; return PFPA_ACK_NOT_FINITE; }}")
        w(f"        if ({elem} < {_c_float(f.lo)} || {elem} > {_c_float(f.hi)}) {out}")
        return
    bits = struct.calcsize(_CTYPES[f.ctype][0]) * 8
    signed = f.ctype.startswith("i")
    low, high = (-2 ** (bits - 1), 2 ** (bits - 1) - 1) if signed else (0, 2 ** bits - 1)
    tests = ([f"{elem} < {int(f.lo)}"] if f.lo > low else []) + \
        ([f"{elem} > {int(f.hi)}u"] if f.hi < high else [])
    if tests:
        w(f"        if ({' || '.join(tests)}) {out}")


def _c_excitation_check(w) -> None:
    """``pfpa_exc_check`` (SET_EXCITATION's ranges and rules) and the LFSR tap masks."""
    w("static inline uint8_t pfpa_finite_f32(float v) {")
    w("    union { float f; uint32_t u; } b;")
    w("    b.f = v;")
    w("    return (uint8_t)((b.u & 0x7F800000UL) != 0x7F800000UL);")
    w("}")
    w("/* SET_EXCITATION: each field's range in payload order (every array element), then")
    w(" * its rules of RULES; the first failure is the ACK (result, field). */")
    w("static inline uint8_t pfpa_exc_check(const pfpa_set_excitation_t *r, uint8_t *field) {")
    codes = EXCITATION_KINDS
    for i, f in enumerate(SET_EXCITATION_FIELDS):
        w(f"    /* {f.name} */")
        lines = []
        _c_range_check(lines.append, f, i, f"r->{f.name}[i]" if f.count > 1 else f"r->{f.name}")
        if not lines:
            w("    /* (every value allowed) */")
        elif f.count > 1:
            slots = EXC_USED_SLOTS[f.name]      # the elements the kind reads (EXC_USED_SLOTS)
            w("    {")
            w("        uint8_t used;")
            w("        switch (r->exc_kind) {")
            for kind, n in slots.items():
                w(f"        case {codes[kind]}: used = {f'r->{n}' if isinstance(n, str) else n}; "
                  f"break;  /* {kind} */")
            w("        default: used = 0; break;")
            w("        }")
            w("    for (uint8_t i = 0; i < used; i++) {")
            for line in lines:
                w(line)
            w("    }")
            w("    }")
        else:
            for line in lines:
                w(line[4:])
    for rule in SET_EXCITATION_RULES:
        w(f"    /* {rule.doc} */")
        w(f"    if (!({rule.cond.c()})) {{ *field = {rule.index}; return PFPA_ACK_INCONSISTENT; }}")
    w("    *field = PFPA_NO_FIELD;")
    w("    return PFPA_ACK_OK;")
    w("}")
    for name, code in EXCITATION_KINDS.items():
        w(f"#define PFPA_EXC_{name.upper()} {code}")
    w(f"#define PFPA_EXC_MAX_LEVELS {EXC_MAX_LEVELS}")
    w("/* The PRBS register's feedback mask (excitation.LFSR_TAPS: bit order - t for tap t). */")
    w("static inline uint16_t pfpa_lfsr_mask(uint8_t order) {")
    w("    switch (order) {")
    for order, taps in excitation.LFSR_TAPS.items():
        mask = sum(1 << (order - t) for t in taps)
        w(f"    case {order}: return 0x{mask:04X}u;")
    w("    default: return 0u;")
    w("    }")
    w("}")
    w("")


def _c_preamble() -> list[str]:
    """Include guard, includes and the flash-read macros (AVR PROGMEM or plain memory)."""
    return [
        "/* protocol_gen.h -- GENERATED by `python -m pfpa_blocks.rig.protocol --header`.",
        " * Do not edit: the source of truth is pfpa_blocks/rig/protocol.py. */",
        "#ifndef PFPA_PROTOCOL_GEN_H",
        "#define PFPA_PROTOCOL_GEN_H",
        "#include <math.h>",
        "#include <stdint.h>",
        "",
        "#ifdef __AVR__",
        "#include <avr/pgmspace.h>",
        "#define PFPA_PROGMEM PROGMEM",
        "#define PFPA_READ_FLOAT(p) pgm_read_float(p)",
        "#define PFPA_READ_WORD(p) pgm_read_word(p)",
        "#define PFPA_READ_DWORD(p) pgm_read_dword(p)",
        "#define PFPA_READ_BYTE(p) pgm_read_byte(p)",
        "#else",
        "#define PFPA_PROGMEM",
        "#define PFPA_READ_FLOAT(p) (*(p))",
        "#define PFPA_READ_WORD(p) (*(p))",
        "#define PFPA_READ_DWORD(p) (*(p))",
        "#define PFPA_READ_BYTE(p) (*(p))",
        "#endif",
        "",
    ]


def _c_constants() -> list[str]:
    """Versions, framing, timing and sensor-conversion constants."""
    return [
        f"#define PFPA_PROTOCOL_VERSION {PROTOCOL_VERSION}",
        f"#define PFPA_FW_MAJOR {FIRMWARE_VERSION[0]}",
        f"#define PFPA_FW_MINOR {FIRMWARE_VERSION[1]}",
        f"#define PFPA_FW_PATCH {FIRMWARE_VERSION[2]}",
        f"#define PFPA_SYNC0 0x{SYNC[0]:02X}",
        f"#define PFPA_SYNC1 0x{SYNC[1]:02X}",
        f"#define PFPA_HEADER_LEN {HEADER_LEN}",
        f"#define PFPA_CRC_LEN {CRC_LEN}",
        f"#define PFPA_MAX_PAYLOAD {MAX_PAYLOAD}",
        f"#define PFPA_BAUD {BAUD}UL",
        f"#define PFPA_TICK_HZ {TICK_HZ}",
        f"#define PFPA_WDT_MAGIC 0x{WDT_MAGIC:08X}UL",
        f"#define PFPA_NO_FIELD 0x{NO_FIELD:02X}",
        f"#define PFPA_RUN_TICK_STOPPED 0x{RUN_TICK_STOPPED:08X}UL",
        f"#define PFPA_PWM_TOP {PWM_TOP}u /* Timer4 TOP (ICR4): the valve PWM's period - 1 */",
        f"#define PFPA_VALVE_COUNTS_NONE 0x{VALVE_COUNTS_NONE:04X}u",
        f"#define PFPA_TX_WINDOW {TX_WINDOW}u /* TX ring bytes at most */",
        f"#define PFPA_FRAME_STALE_TICKS {FRAME_STALE_TICKS}u "
        "/* a decoder candidate unchanged this long is stale */",
        f"#define PFPA_REPLY_BYTES_PER_TICK {REPLY_BYTES_PER_TICK}u /* the replies' budget */",
        f"#define PFPA_REPLY_BURST_BYTES {REPLY_BURST_BYTES}u /* ... saved up at most */",
        f"#define PFPA_G_MIN {_c_float(G_MIN)}",
        f"#define PFPA_PRES_GAIN {_c_float(PRES_GAIN)} /* Pa per ADC code */",
        f"#define PFPA_PRES_ZERO {_c_float(PRES_ZERO)} "
        "/* Pa: the reading at 0 V is p_atm + pres_offset - this */",
        "",
    ]


def _c_codes() -> list[str]:
    """Controller ids, flag bits, ACK results, error codes and the stiffness polynomial."""
    L = [f"#define PFPA_CTRL_{name} {value}" for name, value in CONTROLLERS.items()]
    L.append("")
    L += [f"#define PFPA_FLAG_{name} (1u << {bit})" for name, bit in FLAGS.items()]
    L.append("")
    L += [f"#define PFPA_ACK_{name} {value}" for name, value in ACK_RESULTS.items()]
    L.append("")
    L += [f"#define PFPA_ERR_{name} {value}" for name, value in ERROR_CODES.items()]
    L += [f"#define PFPA_POS_RANGE_{name} {value}" for name, value in POS_RANGE_DETAILS.items()]
    L.append("")
    L += [f"#define PFPA_STIFFNESS_POLY{i} {_c_float(c)}" for i, c in enumerate(STIFFNESS_POLY)]
    L.append("")
    return L


def _c_dim(f: Field) -> str:
    """The C array dimension of an array field (``[count]``), empty for a scalar."""
    return f"[{f.count}]" if f.count > 1 else ""


def _c_message(m: Message) -> list[str]:
    """One message's type id, payload length and packed payload struct (with a size check)."""
    L = [f"/* {m.name} ({m.direction}): {m.doc} */",
         f"#define PFPA_MSG_{m.name} 0x{m.type_id:02X}",
         f"#define PFPA_{m.name}_LEN {m.size}"]
    if m.fields:
        struct = f"pfpa_{m.name.lower()}"
        L.append("typedef struct __attribute__((packed)) {")
        L += [f"    {_CTYPES[f.ctype][1]} {f.name}{_c_dim(f)}; /* [{f.unit}] {f.doc} */"
              for f in m.fields]
        L.append(f"}} {struct}_t;")
        L.append(f"typedef char {struct}_size_check[(sizeof({struct}_t) == {m.size}) ? 1 : -1];")
    L.append("")
    return L


def _c_crc() -> list[str]:
    """The CRC-16/CCITT-FALSE byte table (in flash) and its update step."""
    tab = crc16_table()
    L = ["/* CRC-16/CCITT-FALSE byte table: crc = (crc << 8) ^ table[(crc >> 8) ^ byte]. */",
         "static const uint16_t pfpa_crc_table[256] PFPA_PROGMEM = {"]
    L += ["    " + ", ".join(f"0x{v:04X}" for v in tab[i:i + 8]) + "," for i in range(0, 256, 8)]
    L += ["};",
          "static inline uint16_t pfpa_crc16_update(uint16_t crc, uint8_t byte) {",
          "    return (uint16_t)((crc << 8) ^ "
          "PFPA_READ_WORD(&pfpa_crc_table[(uint8_t)(crc >> 8) ^ byte]));",
          "}",
          ""]
    return L


def _c_host_frames() -> list[str]:
    """The payload length of each host->fw type and the heartbeat test built on it."""
    L = ["/* The payload length of a host->fw type, PFPA_NO_LEN for any other type. */",
         "#define PFPA_NO_LEN 0xFFFFu",
         "static inline uint16_t pfpa_host_frame_len(uint8_t type) {",
         "    switch (type) {"]
    L += [f"    case PFPA_MSG_{m.name}: return PFPA_{m.name}_LEN;"
          for m in MESSAGES if m.direction == "host->fw"]
    L += ["    default: return PFPA_NO_LEN;",
          "    }",
          "}",
          "/* 1 for a frame that counts as a heartbeat: a host->fw type with its length. */",
          "static inline uint8_t pfpa_is_host_frame(uint8_t type, uint8_t len) {",
          "    return pfpa_host_frame_len(type) == len;",
          "}",
          ""]
    return L


def _c_array(ctype: str, name: str, size: str, items) -> str:
    """One flash-resident C array initialised from ``items`` (already C literals)."""
    return f"static const {ctype} {name}[{size}] PFPA_PROGMEM = {{" + ", ".join(items) + "};"


def _c_set_params() -> list[str]:
    """SET_PARAMS field indices, range and default tables, and the rules between fields.

    The u8 fields come first and the f32 fields last, so the firmware can check each kind
    against its own table by index.
    """
    sp = BY_NAME["SET_PARAMS"]
    first_float = next(i for i, f in enumerate(sp.fields) if f.ctype == "f32")
    floats = sp.fields[first_float:]
    assert all(f.ctype == "f32" for f in floats), "SET_PARAMS: floats must come last"
    ints = sp.fields[:first_float]
    assert all(f.ctype == "u8" for f in ints)
    L = ["/* SET_PARAMS field indices (ACK.field) and validation ranges [lo, hi]. */"]
    L += [f"#define PFPA_SP_{f.name.upper()} {i}" for i, f in enumerate(sp.fields)]
    L += [f"#define PFPA_SP_N_U8 {len(ints)}",
          f"#define PFPA_SP_FIRST_FLOAT {first_float}",
          f"#define PFPA_SP_N_FLOAT {len(floats)}",
          _c_array("uint8_t", "pfpa_sp_u8_lo", "PFPA_SP_N_U8", (str(int(f.lo)) for f in ints)),
          _c_array("uint8_t", "pfpa_sp_u8_hi", "PFPA_SP_N_U8", (str(int(f.hi)) for f in ints)),
          _c_array("float", "pfpa_sp_lo", "PFPA_SP_N_FLOAT", (_c_float(f.lo) for f in floats)),
          _c_array("float", "pfpa_sp_hi", "PFPA_SP_N_FLOAT", (_c_float(f.hi) for f in floats)),
          "/* SET_PARAMS_RULES: the rules between fields, after the ranges; the first that fails",
          " * names its field (ACK.field) with PFPA_ACK_INCONSISTENT. */",
          "static inline uint8_t pfpa_sp_rules(const pfpa_set_params_t *r, uint8_t *field) {"]
    for rule in SET_PARAMS_RULES:
        L.append(f"    /* {rule.doc} */")
        L.append(f"    if (!({rule.cond.c()})) {{ *field = PFPA_SP_{rule.field.upper()}; "
                 "return PFPA_ACK_INCONSISTENT; }")
    L += ["    return PFPA_ACK_OK;",
          "}"]
    _c_excitation_check(L.append)
    L += ["/* default parameter set (loaded at boot, reported as not yet validated by the host) */",
          _c_array("uint8_t", "pfpa_sp_u8_default", "PFPA_SP_N_U8",
                   (str(int(f.default)) for f in ints)),
          _c_array("float", "pfpa_sp_default", "PFPA_SP_N_FLOAT",
                   (_c_float(f.default) for f in floats)),
          ""]
    return L


def generate_c_header() -> str:
    """The text of ``firmware/pfpa_rig/protocol_gen.h``: the parts above, in order."""
    L = _c_preamble() + _c_constants() + _c_codes()
    for m in MESSAGES:
        L += _c_message(m)
    L += _c_crc() + _c_host_frames() + _c_set_params()
    L.append("#endif /* PFPA_PROTOCOL_GEN_H */")
    return "\n".join(L) + "\n"


DOC_BEGIN = "<!-- generated by `python -m pfpa_blocks.rig.protocol --doc docs/protocol.md`: begin -->"
DOC_END = "<!-- generated: end -->"


def _comment_of(table_name: str) -> dict:
    """The comments after each entry of a dict literal in this file (the meanings)."""
    src = Path(__file__).read_text().split(f"{table_name} = {{", 1)[1].split("\n}", 1)[0]
    out, last = {}, None
    for line in src.splitlines():
        key = line.split(":", 1)[0].strip().strip('"')
        text = line.split("#", 1)[1].strip() if "#" in line else ""
        if line.lstrip().startswith('"'):
            out[key], last = text, key
        elif last is not None and text:
            out[last] += " " + text
    return out


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def generate_message_docs() -> str:
    """The Messages section of docs/protocol.md (tables from MESSAGES, FLAGS, ACK_RESULTS,
    ERROR_CODES, RULES)."""
    L = [DOC_BEGIN, ""]
    w = L.append
    for m in MESSAGES:
        w(f"### {m.name} (0x{m.type_id:02X}, {m.direction}, {m.size} B)")
        w("")
        w(m.doc)
        w("")
        if not m.fields:
            w("Empty payload.")
        elif m.name in ("SET_PARAMS", "SET_EXCITATION"):
            w("| # | field | type | unit | range [lo, hi] | default | meaning |")
            w("|---|---|---|---|---|---|---|")
            for i, f in enumerate(m.fields):
                ctype = f.ctype + (f"[{f.count}]" if f.count > 1 else "")
                w(f"| {i} | `{f.name}` | {ctype} | {f.unit} | [{f.lo:g}, {f.hi:g}] | "
                  f"{f.default:g} | {_cell(f.doc)} |")
            w("")
            w(f"Rules between fields (`RULES` on {m.name}, checked in this order after "
              "every range; the first that fails is answered `INCONSISTENT` naming its "
              "field):")
            w("")
            w("| ACK.field | must hold | why |")
            w("|---|---|---|")
            for r in rules_of(m.name):
                w(f"| `{r.field}` | `{r.cond}` | {_cell(r.doc)} |")
        else:
            w("| field | type | unit | meaning |")
            w("|---|---|---|---|")
            for f in m.fields:
                w(f"| `{f.name}` | {f.ctype} | {f.unit} | {_cell(f.doc)} |")
        w("")
    for title, table, name, head in (
            ("Flags (TELEMETRY.flags)", FLAGS, "FLAGS", "| bit | name | meaning |"),
            ("ACK.result", ACK_RESULTS, "ACK_RESULTS", "| code | name | meaning |"),
            ("ERROR.code", ERROR_CODES, "ERROR_CODES", "| code | name | detail |"),
            ("ERROR POS_RANGE detail", POS_RANGE_DETAILS, "POS_RANGE_DETAILS",
             "| detail | name | meaning |")):
        notes = _comment_of(name)
        w(f"### {title}")
        w("")
        w(head)
        w("|---|---|---|")
        for key, value in table.items():
            w(f"| {value} | {key} | {_cell(notes.get(key, ''))} |")
        w("")
    w(DOC_END)
    return "\n".join(L) + "\n"


def doc_with_messages(text: str) -> str:
    """``text`` (docs/protocol.md) with its generated section replaced by the current one."""
    head, rest = text.split(DOC_BEGIN, 1)
    return head + generate_message_docs() + rest.split(DOC_END + "\n", 1)[1]


HEADER_PATH = Path("firmware/pfpa_rig/protocol_gen.h")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--header", type=Path, help="write the C header to this path")
    ap.add_argument("--check", type=Path, help="exit 1 if this header differs from the spec")
    ap.add_argument("--doc", type=Path, help="rewrite the generated section of this doc")
    args = ap.parse_args(argv)
    if args.doc:
        args.doc.write_text(doc_with_messages(args.doc.read_text()))
    text = generate_c_header()
    if args.header:
        args.header.write_text(text)
    if args.check:
        if not args.check.exists() or args.check.read_text() != text:
            print(f"{args.check} is out of date; regenerate it with "
                  "`python -m pfpa_blocks.rig.protocol --header ...`", file=sys.stderr)
            return 1
    if not args.header and not args.check and not args.doc:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
