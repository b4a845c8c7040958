"""The rule table between the fields of a validated message (SET_PARAMS,
SET_EXCITATION), evaluated in float32 as the firmware does, and emitted as C by
:mod:`.generate` (layer ``rig``).

Each rule is a comparison of two float32 expressions over the fields, written once here:
:func:`validate_message` evaluates it in float32 (the firmware's arithmetic, exactly),
:func:`pfpa_blocks.rig.protocol.generate.generate_c_header` emits it as C into
``pfpa_sp_rules()``. A new rule is one line of :data:`RULES`."""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from typing import NamedTuple
import math

import numpy as np

from ...model.sensors import MPX5700_OFFSET, MPX5700_SLOPE_PER_KPA
from ...sim import excitation
from .messages import (ACK_NAMES, ACK_RESULTS, BY_NAME, EXCITATION_KINDS, NO_FIELD, TICK_HZ,
                       VALIDATED_FIELDS)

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
    (each element of an array in turn), non-finite then range ``[lo, hi]``; then the
    message's rules of :data:`RULES` in order. The first failure decides.
    """
    sent = {}
    for i, f in enumerate(BY_NAME[name].fields):
        items = tuple(values[f.name]) if f.count > 1 else (values[f.name],)
        if len(items) != f.count:
            raise ValueError(f"{name}.{f.name} has {len(items)} values; it takes {f.count}")
        checked = []
        for v in items:
            if f.ctype == "f32":
                if not math.isfinite(v):
                    return Verdict(ACK_RESULTS["NOT_FINITE"], i)
                v = _f32(v)
                if not _f32(f.lo) <= v <= _f32(f.hi):
                    return Verdict(ACK_RESULTS["OUT_OF_RANGE"], i)
            elif not f.lo <= v <= f.hi:
                return Verdict(ACK_RESULTS["OUT_OF_RANGE"], i)
            checked.append(v)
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

def _c_float(v: float) -> str:
    s = "%.9g" % float(v)
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"
