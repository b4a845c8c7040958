"""The firmware's control and protocol sources, built for the host, against the Python side.

``make -C firmware host`` builds ``firmware/build/host/libpfpa_fw.so`` from the same
``pfpa_control.cpp``, ``pfpa_protocol.cpp`` and ``pfpa_excitation.cpp`` that run on the
ATmega2560; ctypes calls it.

Tolerance (the 1e-4 of the issue, and why it is not tighter or looser):
the firmware computes in float32 (24-bit mantissa, eps = 6e-8), Python in float64. Inputs
are rounded to float32 *before* both sides see them, so input rounding is not counted.
What remains is (a) float32 rounding inside the law, which is at most a few eps of the
*largest term* summed (the numerator ``x_d''' - f - 3 lam e'' - ...`` cancels terms of
~1e4 m/s^3 down to ~1e2, and ``eta sat(s/phi)`` amplifies the rounding of ``s`` by
``eta/phi`` = 5000 1/s inside the boundary layer), and (b) the flow-function table (129
points, linear interpolation in ``d = 1 - Pd/Pu`` of a function that is smooth there):
< 2e-6 relative for gamma = 1.4 (< 3e-6 up to 1.67), checked on its own below. So the error of ``u`` is measured relative to
``|u| + (the same sum with every term taken in absolute value) / g``: float32 rounding
alone is ~1e-6 of that, a missing or wrong term is of order 1, and 1e-4 leaves a factor
~100 for rounding while still catching any term or branch mistake larger than 1e-4 of the
law. A second assertion bounds the plain relative error ``|du|/|u|`` on the states where
cancellation is mild.
"""
from __future__ import annotations

import ctypes
import itertools
import math
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import require_tools
from pfpa_blocks.control import controllers
from pfpa_blocks.model import physics, sensors
from pfpa_blocks.sim import sampled
from pfpa_blocks.model.params import (RIG_PLANT_FIELDS, FilterParams, PIDSMCGains,
                                      PlantParams, SMCGains, Trajectory)
from pfpa_blocks.rig import protocol as P
from pfpa_blocks.rig.emulator import SimulatedRig
from pfpa_blocks.sim.excitation import PRBS, Chirp, SquareWave, Staircase
from pfpa_blocks.rig.serial_rig import (ParamsRejected, check_set_excitation,
                                        check_set_params)
from pfpa_blocks.rig.valve_pwm import PWM_TOP, applied_command
from pfpa_blocks.ident.simulated_logs import STANDARD_EXPERIMENTS

ROOT = Path(__file__).resolve().parents[1]
FW = ROOT / "firmware"
LIB = FW / "build" / "host" / "libpfpa_fw.so"
F32 = np.float32
N_RANDOM = 10_000


@pytest.fixture(scope="module")
def lib():
    require_tools("make", "g++")
    subprocess.run(["make", "-C", str(FW), "host"], check=True, capture_output=True)
    return load_lib(LIB)


def load_lib(path):
    """The host-built firmware library at path, with the ctypes signatures declared."""
    so = ctypes.CDLL(str(path))
    fp = ctypes.POINTER(ctypes.c_float)
    so.pfpa_cfg_size.restype = ctypes.c_uint16
    so.pfpa_state_size.restype = ctypes.c_uint16
    so.pfpa_cfg_load.restype = ctypes.c_uint8
    so.pfpa_cfg_load.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint8,
                                 ctypes.c_uint16, ctypes.POINTER(ctypes.c_uint8)]
    so.pfpa_smc_terms.argtypes = [ctypes.c_void_p] + [ctypes.c_float] * 4 + [fp] * 3
    so.pfpa_smc_law.restype = ctypes.c_float
    so.pfpa_smc_law.argtypes = ([ctypes.c_void_p] + [ctypes.c_float] * 9
                                + [fp, ctypes.POINTER(ctypes.c_uint8)])
    so.pfpa_smc_law_tab.restype = ctypes.c_float
    so.pfpa_smc_law_tab.argtypes = ([ctypes.c_void_p, ctypes.c_uint16, ctypes.c_uint16]
                                    + [ctypes.c_float] * 9 + [fp, ctypes.POINTER(ctypes.c_uint8)])
    so.pfpa_psi.restype = ctypes.c_float
    so.pfpa_psi.argtypes = [ctypes.c_void_p, ctypes.c_float, ctypes.c_float]
    so.pfpa_ctl_start.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    so.pfpa_ctl_tick.restype = ctypes.c_float
    so.pfpa_ctl_tick.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_float, ctypes.c_float]
    so.pfpa_ctl_tick_codes.restype = ctypes.c_float
    so.pfpa_ctl_tick_codes.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint16,
                                       ctypes.c_uint16]
    so.pfpa_state_get.argtypes = [ctypes.c_void_p, fp]
    so.pfpa_table_value.restype = ctypes.c_float
    so.pfpa_table_value.argtypes = [ctypes.c_uint8, ctypes.c_uint16]
    so.pfpa_cfg_fast.restype = ctypes.c_uint8
    so.pfpa_cfg_fast.argtypes = [ctypes.c_void_p]
    so.pfpa_cfg_hb_ticks.restype = ctypes.c_uint16
    so.pfpa_cfg_hb_ticks.argtypes = [ctypes.c_void_p]
    so.pfpa_position_from_adc.restype = ctypes.c_float
    so.pfpa_position_from_adc.argtypes = [ctypes.c_void_p, ctypes.c_uint16]
    so.pfpa_pressure_from_adc.restype = ctypes.c_float
    so.pfpa_pressure_from_adc.argtypes = [ctypes.c_void_p, ctypes.c_uint16]
    so.pfpa_limit_trip.restype = ctypes.c_uint8
    so.pfpa_limit_trip.argtypes = [ctypes.c_void_p, ctypes.c_uint16, ctypes.c_uint16]
    so.pfpa_valve_counts.restype = ctypes.c_uint16
    so.pfpa_valve_counts.argtypes = [ctypes.c_void_p, ctypes.c_float]
    so.pfpa_crc16.restype = ctypes.c_uint16
    so.pfpa_crc16.argtypes = [ctypes.c_char_p, ctypes.c_uint16]
    so.pfpa_decoder_size.restype = ctypes.c_uint16
    so.pfpa_decoder_init.argtypes = [ctypes.c_void_p]
    so.pfpa_decoder_counters.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32)]
    so.pfpa_decoder_feed_buf.restype = ctypes.c_uint32
    so.pfpa_decoder_feed_buf.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint32,
                                         ctypes.c_void_p, ctypes.c_uint32,
                                         ctypes.POINTER(ctypes.c_uint32)]
    so.pfpa_decoder_flush_buf.restype = ctypes.c_uint32
    so.pfpa_decoder_flush_buf.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint32,
                                          ctypes.POINTER(ctypes.c_uint32)]
    so.pfpa_exc_size.restype = ctypes.c_uint16
    so.pfpa_exc_load.restype = ctypes.c_uint8
    so.pfpa_exc_load.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint8,
                                 ctypes.POINTER(ctypes.c_uint8)]
    so.pfpa_exc_start.argtypes = [ctypes.c_void_p]
    so.pfpa_exc_tick.restype = ctypes.c_float
    so.pfpa_exc_tick.argtypes = [ctypes.c_void_p]
    so.pfpa_frame_encode.restype = ctypes.c_uint16
    so.pfpa_frame_encode.argtypes = [ctypes.c_uint8, ctypes.c_uint16, ctypes.c_char_p,
                                     ctypes.c_uint8, ctypes.c_void_p]
    return so




class Cfg:
    """A loaded firmware parameter set (the C struct as an opaque buffer)."""

    def __init__(self, lib, values: dict | None = None, payload: bytes | None = None):
        self.lib = lib
        self.buf = ctypes.create_string_buffer(lib.pfpa_cfg_size())
        if payload is None:
            payload = P.pack_payload("SET_PARAMS", values or {})
        field = ctypes.c_uint8(0)
        self.result = lib.pfpa_cfg_load(self.buf, payload, len(payload), PWM_TOP,
                                        ctypes.byref(field))
        self.field = field.value

    @property
    def ptr(self):
        return ctypes.cast(self.buf, ctypes.c_void_p)


def f32(v):
    return float(F32(v))


def plant_f32(plant: PlantParams) -> PlantParams:
    """The plant with every field the firmware receives rounded to float32."""
    return plant.replace(**{n: f32(getattr(plant, n)) for n in RIG_PLANT_FIELDS})


def random_plant(rng) -> PlantParams:
    base = PlantParams()
    scale = lambda: rng.uniform(0.8, 1.2)  # noqa: E731
    return plant_f32(base.replace(
        mass=base.mass * scale(), damping=base.damping * scale(),
        stiffness_scale=base.stiffness_scale * scale(), p_tank=base.p_tank * scale(),
        gas_constant=base.gas_constant * rng.uniform(0.95, 1.05),
        temperature=rng.uniform(260.0, 320.0), gamma=rng.uniform(1.3, 1.67),
        discharge_coefficient=rng.uniform(0.2, 0.35),
        valve_area_max=base.valve_area_max * scale()))


def random_gains(rng) -> SMCGains:
    return SMCGains(lam=f32(rng.uniform(50.0, 400.0)), eta=f32(rng.uniform(0.1, 10.0)),
                    phi=f32(10 ** rng.uniform(-5, -2)), kp=f32(rng.uniform(0.2, 2.0)))


def random_state(rng, plant, x_range=(0.5e-3, 35e-3)):
    x = rng.uniform(*x_range)
    kind = rng.integers(0, 5)
    if kind == 0:      # just below the supply pressure (fill branch near Psi -> 0)
        p = plant.p_tank - rng.uniform(10.0, 3000.0)
    elif kind == 1:    # just above atmosphere (vent branch near Psi -> 0)
        p = plant.p_atm + rng.uniform(10.0, 3000.0)
    else:
        p = rng.uniform(plant.p_atm * 1.02, plant.p_tank * 0.98)
    v = rng.uniform(-0.3, 0.3)
    a = rng.uniform(-30.0, 30.0)
    xd = x + rng.normal(0.0, 2e-3)
    xd1 = v + rng.normal(0.0, 0.05)
    xd2 = a + rng.normal(0.0, 5.0)
    xd3 = rng.normal(0.0, 50.0)
    int_e = rng.normal(0.0, 1e-6)
    return [f32(z) for z in (x, v, a, p, xd, xd1, xd2, xd3, int_e)]


def law_scale(x, v, a, p, xd, xd1, xd2, xd3, int_e, plant, gains):
    """Sum of |terms| of the SMC numerator (with f's own terms and the boundary layer's
    amplification of s), divided by |g| and A_max: the size the float32 error scales with."""
    lam = gains.lam
    e, e1, e2 = x - xd, v - xd1, a - xd2
    s_terms = abs(e2) + abs(3 * lam * e1) + abs(3 * lam ** 2 * e) + abs(lam ** 3 * int_e)
    s = controllers.sliding_surface(e, e1, e2, int_e, lam)
    f_terms = (abs(physics.force_area_per_length(x, plant) * (p - plant.p_atm) * v)
               + abs(physics.force_area(x, plant) ** 2 * p * v / physics.volume(x, plant))
               + abs(plant.damping * a)
               + abs(physics.spring_force_gradient(x, plant) * v)) / plant.mass
    num_terms = (abs(xd3) + f_terms + abs(3 * lam * e2) + abs(3 * lam ** 2 * e1)
                 + abs(lam ** 3 * e) + abs(gains.eta))
    if abs(s) < gains.phi:
        num_terms += gains.eta * s_terms / gains.phi
    f, g_fill, g_vent = controllers.smc_terms(x, v, a, p, plant)
    return num_terms, float(f), float(g_fill), float(g_vent)


def c_law(lib, cfg, state):
    s = ctypes.c_float(0.0)
    guard = ctypes.c_uint8(0)
    u = lib.pfpa_smc_law(cfg.ptr, *state, ctypes.byref(s), ctypes.byref(guard))
    return u, s.value, guard.value


def test_crc_check_value_and_python_agreement(lib):
    assert lib.pfpa_crc16(b"123456789", 9) == 0x29B1
    rng = np.random.default_rng(1)
    for n in (0, 1, 7, 64, 200):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert lib.pfpa_crc16(data, n) == P.crc16_ccitt_false(data)


def test_frame_encoder_matches_python(lib):
    rng = np.random.default_rng(2)
    out = ctypes.create_string_buffer(P.HEADER_LEN + P.MAX_PAYLOAD + P.CRC_LEN)
    for _ in range(200):
        n = int(rng.integers(0, P.MAX_PAYLOAD + 1))
        payload = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        t, seq = int(rng.integers(0, 256)), int(rng.integers(0, 65536))
        m = lib.pfpa_frame_encode(t, seq, payload, n, out)
        assert out.raw[:m] == P.encode_frame(t, seq, payload)


def _c_decode(lib, data: bytes, dec=None):
    if dec is None:
        dec = ctypes.create_string_buffer(lib.pfpa_decoder_size())
        lib.pfpa_decoder_init(dec)
    cap = len(data) * 2 + 64
    out = ctypes.create_string_buffer(cap)
    nf = ctypes.c_uint32(0)
    w = lib.pfpa_decoder_feed_buf(dec, data, len(data), out, cap, ctypes.byref(nf))
    raw = out.raw[:w]
    frames, i = [], 0
    while i < w:
        t, ln, s0, s1 = raw[i:i + 4]
        frames.append((t, s0 | (s1 << 8), raw[i + 4:i + 4 + ln]))
        i += 4 + ln
    return frames, dec


def _unpack_frames(raw):
    frames, i = [], 0
    while i < len(raw):
        t, ln, s0, s1 = raw[i:i + 4]
        frames.append((t, s0 | (s1 << 8), raw[i + 4:i + 4 + ln]))
        i += 4 + ln
    return frames


def _c_flush(lib, dec):
    cap = 4096
    out = ctypes.create_string_buffer(cap)
    nf = ctypes.c_uint32(0)
    w = lib.pfpa_decoder_flush_buf(dec, out, cap, ctypes.byref(nf))
    return _unpack_frames(out.raw[:w])


def _counters(lib, dec):
    """(discarded, length_errors, crc_errors) of a C decoder."""
    out = (ctypes.c_uint32 * 3)()
    lib.pfpa_decoder_counters(dec, out)
    return tuple(out)


def _random_stream(rng, n_frames):
    """Valid frames, then damage: bit flips, truncation, garbage, concatenation."""
    frames, stream = [], bytearray()
    intact = []
    for i in range(n_frames):
        n = int(rng.integers(0, 40))
        payload = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        f = P.encode_frame(int(rng.integers(0, 256)), i, payload)
        kind = rng.integers(0, 6)
        if kind == 0:                                   # bit flip somewhere
            b = bytearray(f)
            j = int(rng.integers(0, len(b)))
            b[j] ^= 1 << int(rng.integers(0, 8))
            f = bytes(b)
            ok = False
        elif kind == 1:                                 # truncated
            f = f[:int(rng.integers(1, len(f)))]
            ok = False
        elif kind == 2:                                 # garbage before it
            stream += rng.integers(0, 256, int(rng.integers(1, 30)), dtype=np.uint8).tobytes()
            ok = True
        else:
            ok = True
        frames.append((f, ok))
        stream += f
    return bytes(stream), frames


def test_decoder_fuzz_c_equals_python_and_recovers_intact_frames(lib):
    rng = np.random.default_rng(3)
    for trial in range(60):
        stream, frames = _random_stream(rng, 40)
        py = P.StreamDecoder()
        # feed Python in random chunks, C byte stream in one go: same result expected
        out_py, i = [], 0
        while i < len(stream):
            j = i + int(rng.integers(1, 50))
            out_py += py.feed(stream[i:j])
            i = j
        out_c, dec = _c_decode(lib, stream)
        assert [(f.type_id, f.seq, f.payload) for f in out_py] == out_c
        assert _counters(lib, dec) == (py.discarded, py.length_errors, py.crc_errors)
        # the stream ends: a truncated frame may still hold the last ones back; the quiet
        # line flush (firmware: after 5 ms) releases them, identically on both sides
        tail_py = py.flush()
        tail_c = _c_flush(lib, dec)
        assert [(f.type_id, f.seq, f.payload) for f in tail_py] == tail_c
        assert _counters(lib, dec) == (py.discarded, py.length_errors, py.crc_errors)
        assert py.pending == 0
        out_c = out_c + tail_c
        got = {(t, s, pl) for t, s, pl in out_c}
        # every undamaged frame comes out (a damaged one before it cannot swallow it)
        for f, ok in frames:
            if ok:
                t, ln, seq = f[2], f[3], f[4] | (f[5] << 8)
                assert (t, seq, f[6:6 + ln]) in got
        # nothing comes out that was not sent intact (CRC-16 makes a false frame from
        # this much damage vanishingly unlikely)
        sent = {(f[2], f[4] | (f[5] << 8), f[6:6 + f[3]]) for f, ok in frames if ok}
        assert got <= sent


def test_decoder_rejects_overlong_length_and_resyncs(lib):
    good = P.encode("HEARTBEAT", 7, {"host_ms": 1234})
    bad_header = bytes([0xA5, 0x5A, 0x05, P.MAX_PAYLOAD + 1, 0, 0])
    frames, dec = _c_decode(lib, bad_header + good)
    assert [(t, s) for t, s, _ in frames] == [(P.BY_NAME["HEARTBEAT"].type_id, 7)]
    discarded, length_errors, crc_errors = _counters(lib, dec)
    assert length_errors == 1 and crc_errors == 0


# --- parameters -----------------------------------------------------------------------

def test_default_parameters_are_accepted_and_use_the_tables(lib):
    cfg = Cfg(lib, P.set_params_defaults())
    assert cfg.result == P.ACK_RESULTS["OK"] and cfg.field == P.NO_FIELD
    assert lib.pfpa_cfg_fast(cfg.ptr) == 1
    assert lib.pfpa_cfg_hb_ticks(cfg.ptr) == 250
    other = Cfg(lib, dict(P.set_params_defaults(), mass=0.06))
    assert other.result == 0 and lib.pfpa_cfg_fast(other.ptr) == 0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_every_float_field_rejects_non_finite(lib, bad):
    spec = P.BY_NAME["SET_PARAMS"]
    for i, f in enumerate(spec.fields):
        if f.ctype != "f32":
            continue
        cfg = Cfg(lib, dict(P.set_params_defaults(), **{f.name: bad}))
        assert (cfg.result, cfg.field) == (P.ACK_RESULTS["NOT_FINITE"], i), f.name


def test_every_field_rejects_out_of_range(lib):
    spec = P.BY_NAME["SET_PARAMS"]
    for i, f in enumerate(spec.fields):
        for v in (f.lo - (abs(f.lo) * 0.01 + 1.0), f.hi + abs(f.hi) * 0.01 + 1.0):
            if f.ctype == "u8" and not 0 <= v <= 255:
                continue
            vals = dict(P.set_params_defaults(), **{f.name: int(v) if f.ctype == "u8" else v})
            cfg = Cfg(lib, vals)
            assert (cfg.result, cfg.field) == (P.ACK_RESULTS["OUT_OF_RANGE"], i), (f.name, v)


@pytest.mark.parametrize("change, field", [
    ({"x_min": 0.02, "x_max": 0.01}, "x_max"),
    ({"traj_offset": 0.03, "traj_amp": 0.01}, "traj_amp"),
    ({"x_max": 0.045}, "length0"),             # L0 - x_max below b / sqrt(3)
    ({"p_tank": 1.2e5, "p_atm": 1.15e5, "p_max": 1.1e5}, "p_max"),
    ({"valve_null": 0.3, "valve_span": 0.4}, "valve_span"),
    ({"pos_gain": 0.0}, "pos_gain"),
    # calibrations that would make the readings meaningless (issue 12): a full scale of
    # 1 um or a denormal gain, a full scale reaching outside POS_BAND, a pressure sensor
    # whose full scale reads below p_max (OVERPRESSURE could never trip)
    ({"pos_gain": 1e-9}, "pos_gain"),
    ({"pos_gain": 1e-40}, "pos_gain"),
    ({"pos_offset": 0.08}, "pos_offset"),
    ({"pos_gain": -4.96e-5, "pos_offset": 0.0}, "pos_offset"),
    ({"pres_offset": -5e4, "p_max": 8e5}, "pres_offset"),
    ({"p_atm": 5e4, "pres_offset": -4e4}, "pres_offset"),
    # estimator gains whose error dynamics are not stable (a pole on or outside |z| = 1)
    ({"est_k3": 0.0}, "est_k3"),
    ({"est_k2": 3500.0}, "est_k2"),
    ({"est_k3": 1e6}, "est_k3"),
])
def test_inconsistent_sets_are_rejected(lib, change, field):
    cfg = Cfg(lib, dict(P.set_params_defaults(), **change))
    idx = P.BY_NAME["SET_PARAMS"].field_index(field)
    assert (cfg.result, cfg.field) == (P.ACK_RESULTS["INCONSISTENT"], idx)


def test_wrong_length_is_rejected(lib):
    payload = P.pack_payload("SET_PARAMS", {})
    cfg = Cfg(lib, payload=payload[:-1])
    assert cfg.result == P.ACK_RESULTS["BAD_LENGTH"]


# --- one rule table: the firmware, the emulator and the host check agree ---------------

def _f32_key(v: float) -> int:
    """float32 v as an integer that orders like the float (adjacent floats differ by 1)."""
    b = int(np.array(v, dtype=F32).view(np.int32))
    return b if b >= 0 else -(b & 0x7FFFFFFF)


def _f32_of_key(k: int) -> float:
    b = k if k >= 0 else (-k) | -0x80000000
    return float(np.array(b, dtype=np.int32).view(F32))


def _boundary(holds, good: float, bad: float) -> tuple[float, float]:
    """Adjacent float32 values (g, b) between good and bad with holds(g) and not holds(b)."""
    kg, kb = _f32_key(good), _f32_key(bad)
    while abs(kb - kg) > 1:
        mid = (kg + kb) // 2
        if holds(_f32_of_key(mid)):
            kg = mid
        else:
            kb = mid
    return _f32_of_key(kg), _f32_of_key(kb)


def _field(name):
    return P.SET_PARAMS_FIELDS[P.Rule.index_of(name)]


def set_params_cases():
    """(kind, field or rule, values): both sides of every range bound, and for every rule
    and every field it reads, the two adjacent float32 values where the rule flips (found
    by bisection from the defaults, which keep every rule, towards a value that breaks it)."""
    base = P.set_params_defaults()
    cases = []
    for f in P.SET_PARAMS_FIELDS:
        if f.ctype == "u8":
            sides = [v for v in (f.lo - 1, f.lo, f.hi, f.hi + 1) if 0 <= v <= 255]
            sides = [int(v) for v in sides]
        else:
            lo, hi = f32(f.lo), f32(f.hi)
            sides = [float(np.nextafter(F32(lo), F32(-np.inf))), lo, hi,
                     float(np.nextafter(F32(hi), F32(np.inf)))]
        cases += [("range", f, dict(base, **{f.name: v})) for v in sides]
    base32 = {k: f32(v) for k, v in base.items()}
    for rule in P.SET_PARAMS_RULES:
        assert rule.cond.holds(base32), rule.doc
        names = sorted(rule.cond.fields())
        found = False
        for name in names:
            f = P.SET_PARAMS_FIELDS[P.Rule.index_of(name)]
            others = [n for n in names if n != name]
            # the other fields at their defaults first, then at corners of their ranges
            # (p_tank > p_atm cannot be broken by moving one field from the defaults)
            corners = itertools.product(*[(base[n], _field(n).lo, _field(n).hi) for n in others])
            for corner in corners:
                start = dict(base32, **{n: f32(v) for n, v in zip(others, corner)})
                def holds(v, start=start, name=name):
                    return rule.cond.holds(dict(start, **{name: v}))
                tries = sorted({min(max(f32(v), f32(f.lo)), f32(f.hi))
                                for v in [base[name], f.lo, f.hi, 0.0] + [base[n] for n in names]})
                good = [v for v in tries if holds(v)]
                bad = [v for v in tries if not holds(v)]
                if good and bad:
                    g, b = _boundary(holds, good[0], bad[0])
                    cases += [("rule", rule, {**start, name: v}) for v in (g, b)]
                    found = True
                    break
        assert found, f"no boundary found for rule {rule.cond}"
    # the calibrations of issue 12 that used to pass: a 1 um full scale, a denormal gain
    cases += [("issue", _field("pos_gain"), dict(base, pos_gain=g)) for g in (1e-9, 1e-40)]
    return cases


def _emulator_and_host_verdicts(upload, check, vals) -> tuple:
    """(result, field) of the emulator's ACK (``upload`` unchecked, over its wire) and of
    the host's ``check`` on ``vals``."""
    out = []
    for call in (lambda: upload(vals, check=False), lambda: check(vals)):
        try:
            call()
            out.append((P.ACK_RESULTS["OK"], P.NO_FIELD))
        except ParamsRejected as exc:
            out.append((P.ACK_RESULTS[exc.reason], P.Rule.index_of(exc.field)))
    return tuple(out)


def test_the_three_set_params_checkers_agree_on_every_boundary(lib):
    """The host-built firmware (pfpa_cfg_load with the generated pfpa_sp_rules), the
    emulator (over its wire, ACK frames) and the host check (check_set_params) give the
    same result and field on every case; the sides of a range bound fall on either side."""
    cases = set_params_cases()
    with SimulatedRig() as rig:
        for kind, what, vals in cases:
            cfg = Cfg(lib, vals)
            fw = (cfg.result, cfg.field)
            emu, host = _emulator_and_host_verdicts(rig.set_params, check_set_params, vals)
            label = (kind, getattr(what, "name", None) or str(what.cond),
                     {k: v for k, v in vals.items() if f32(v) != f32(P.set_params_defaults()[k])})
            assert fw == emu == host == P.validate_set_params(vals).ack, label
            if kind == "issue":
                assert fw == (P.ACK_RESULTS["INCONSISTENT"], P.Rule.index_of("pos_gain")), label
            if kind == "range":
                inside = f32(what.lo) <= vals[what.name] <= f32(what.hi)   # as sent
                rejected_here = fw == (P.ACK_RESULTS["OUT_OF_RANGE"], P.Rule.index_of(what.name))
                assert rejected_here != inside, label
    for rule in P.SET_PARAMS_RULES:     # every rule is seen deciding a case
        flips = [vals for kind, what, vals in cases if kind == "rule" and what is rule
                 and Cfg(lib, vals).result == P.ACK_RESULTS["INCONSISTENT"]
                 and Cfg(lib, vals).field == rule.index]
        assert flips, f"rule {rule.cond} never decided a case"


class Exc:
    """A loaded firmware excitation program (pfpa_exc_t as an opaque buffer)."""

    def __init__(self, lib, values: dict):
        self.lib = lib
        self.buf = ctypes.create_string_buffer(lib.pfpa_exc_size())
        payload = P.pack_payload("SET_EXCITATION", values)
        field = ctypes.c_uint8(0)
        self.result = lib.pfpa_exc_load(self.buf, payload, len(payload), ctypes.byref(field))
        self.field = field.value

    def commands(self, n: int) -> np.ndarray:
        self.lib.pfpa_exc_start(self.buf)
        return np.array([self.lib.pfpa_exc_tick(self.buf) for _ in range(n)], dtype=np.float32)


def _exc_field(name):
    return P.SET_EXCITATION_FIELDS[P.Rule.index_of(name)]


def _int_range(ctype):
    bits = {"u8": 8, "u16": 16, "u32": 32, "u64": 64, "i64": 64}[ctype]
    low = -2 ** (bits - 1) if ctype.startswith("i") else 0
    return low, low + 2 ** bits - 1


def set_excitation_cases():
    """(kind, field or rule, values): both sides of every range bound (an array's first
    and last element), and for every rule of RULES on SET_EXCITATION a pair of programs
    on either side of it, built from the rule's own fields."""
    chirp = P.excitation_fields(Chirp(amplitude=0.4, f0_hz=1.0, f1_hz=5.0, duration_s=2.0))
    base = P.set_excitation_defaults()
    cases = []
    for f in P.SET_EXCITATION_FIELDS:
        if f.ctype == "f32":
            lo, hi = f32(f.lo), f32(f.hi)
            sides = [float(np.nextafter(F32(lo), F32(-np.inf))), lo, hi,
                     float(np.nextafter(F32(hi), F32(np.inf)))]
        else:
            low, high = _int_range(f.ctype)
            sides = [int(v) for v in (f.lo - 1, f.lo, f.hi, f.hi + 1) if low <= v <= high]
        for v in sides:
            for at in ((0, f.count - 1) if f.count > 1 else (None,)):
                if at is None:
                    vals = dict(base, **{f.name: v})
                else:
                    arr = list(base[f.name])
                    arr[at] = v
                    vals = dict(base, **{f.name: tuple(arr)})
                cases.append(("range", f, vals))
    square = dict(base, exc_kind=P.EXCITATION_KINDS["square"])
    lv = lambda hi, lo: (hi, lo) + (0.0,) * (P.EXC_MAX_LEVELS - 2)     # noqa: E731
    # 0.25 + the float32 after 0.75 rounds back to 1 (a tie to even): two steps above
    above = float(np.nextafter(np.nextafter(F32(0.75), F32(1)), F32(1)))
    pairs = {   # rule (by field and doc prefix) -> (values that hold, values that break it)
        ("exc_prbs_order", "a maximal"): (dict(base, exc_prbs_order=9), dict(base, exc_prbs_order=8)),
        ("exc_prbs_seed", "the seed"): (dict(base, exc_prbs_order=5, exc_prbs_seed=31),
                                        dict(base, exc_prbs_order=5, exc_prbs_seed=32)),
        ("exc_level", "square"): (dict(square, exc_level=lv(0.5, float(np.nextafter(F32(0.5), F32(0))))),
                                  dict(square, exc_level=lv(0.5, 0.5))),
        ("exc_amplitude", "the chirp"): (dict(chirp, exc_offset=0.25, exc_amplitude=0.75),
                                         dict(chirp, exc_offset=0.25, exc_amplitude=above)),
        ("exc_amplitude", "chirp: amp"): (dict(chirp, exc_amplitude=1e-30),
                                          dict(chirp, exc_amplitude=0.0)),
        ("exc_chirp_a", "chirp: f0 >"): (dict(chirp, exc_chirp_a=1), dict(chirp, exc_chirp_a=0)),
        ("exc_chirp_a", "chirp: f0 below"): (dict(chirp, exc_chirp_a=2 ** 63 - 2 ** 40, exc_chirp_b=0),
                                             dict(chirp, exc_chirp_a=2 ** 63, exc_chirp_b=0)),
        ("exc_chirp_b", "chirp: f1 >"): (
            dict(chirp, exc_chirp_a=2 ** 40, exc_hold_ticks=1024, exc_chirp_b=-2 ** 29 + 2 ** 10),
            dict(chirp, exc_chirp_a=2 ** 40, exc_hold_ticks=1024, exc_chirp_b=-2 ** 29)),
        ("exc_chirp_b", "chirp: f1 below"): (
            dict(chirp, exc_chirp_a=2 ** 62, exc_hold_ticks=1024, exc_chirp_b=2 ** 51 - 2 ** 30),
            dict(chirp, exc_chirp_a=2 ** 62, exc_hold_ticks=1024, exc_chirp_b=2 ** 51)),
    }
    for rule in P.SET_EXCITATION_RULES:
        key = next(k for k in pairs if k[0] == rule.field and rule.doc.startswith(k[1]))
        good, bad = pairs.pop(key)
        assert rule.cond.holds(good) and not rule.cond.holds(bad), rule.doc
        cases += [("rule", rule, good), ("rule", rule, bad)]
    assert not pairs, f"cases for rules that are not in the table: {list(pairs)}"
    cases += [("nan", _exc_field(n), dict(base, **{n: float("nan")})) for n in ("exc_amplitude",)]
    cases.append(("nan", _exc_field("exc_level"), dict(base, exc_level=(float("inf"),) + base["exc_level"][1:])))
    for prog in [spec.program for spec in STANDARD_EXPERIMENTS.values()] + [Chirp()]:
        cases.append(("program", prog, P.excitation_fields(prog)))
    return cases


def test_the_three_set_excitation_checkers_agree_on_every_boundary(lib):
    """The same agreement for SET_EXCITATION: pfpa_exc_load (the generated
    pfpa_exc_check), the emulator over its wire and check_set_excitation, on both sides of
    every range and every rule; each rule is seen deciding its failing case, and the
    standard programs are accepted."""
    ok = (P.ACK_RESULTS["OK"], P.NO_FIELD)
    cases = set_excitation_cases()
    with SimulatedRig() as rig:
        for kind, what, vals in cases:
            c = Exc(lib, vals)
            fw = (c.result, c.field)
            emu, host = _emulator_and_host_verdicts(rig.set_excitation, check_set_excitation,
                                                    vals)
            label = (kind, getattr(what, "name", None) or getattr(what, "doc", what))
            assert fw == emu == host == P.validate_message("SET_EXCITATION", vals).ack, label
            if kind == "range":
                items = vals[what.name] if what.count > 1 else (vals[what.name],)
                inside = all(f32(what.lo) <= v <= f32(what.hi) if what.ctype == "f32"
                             else what.lo <= v <= what.hi for v in items)
                rejected_here = fw == (P.ACK_RESULTS["OUT_OF_RANGE"], P.Rule.index_of(what.name))
                assert rejected_here != inside, label
            if kind == "nan":
                assert fw == (P.ACK_RESULTS["NOT_FINITE"], P.Rule.index_of(what.name)), label
            if kind == "program":
                assert fw == ok, label
    for rule in P.SET_EXCITATION_RULES:
        fails = [v for k, w, v in cases if k == "rule" and w is rule and not rule.cond.holds(v)]
        assert [(Exc(lib, v).result, Exc(lib, v).field) for v in fails] == \
            [(P.ACK_RESULTS["INCONSISTENT"], rule.index)], rule.doc


#: Programs of every kind: the standard identification experiments, PRBS of every register
#: length, a staircase with a dwell per level, rising and falling chirps (one to Nyquist).
OPEN_PROGRAMS = ([spec.program for spec in STANDARD_EXPERIMENTS.values()]
                 + [PRBS(0.3, 0.003, seed=s, order=o, offset=0.1)
                    for o, s in ((5, 7), (7, 100), (9, 511), (11, 2000), (15, 32767))]
                 + [Staircase((0.1, -0.3, 0.7), (0.005, 0.001, 0.002)),
                    SquareWave(0.25, 0.002, -0.7)])
CHIRPS = (Chirp(), Chirp(0.4, 20.0, 0.5, 5.0, 0.1), Chirp(1.0, 0.1, 499.0, 10.0),
          Chirp(0.5, 1.0, 3.0, 2.0005))


@pytest.mark.parametrize("program", OPEN_PROGRAMS, ids=lambda p: p.kind)
def test_open_mode_commands_equal_the_program_exactly(lib, program):
    """Square wave, staircase, PRBS: the firmware's OPEN commands are float32 of
    program.commands(n), bit for bit (integer tick counts and LFSR, levels sent as the
    program's own commands), over more than a PRBS period where it is short."""
    n = 40_000 if program.kind == "prbs" else 6_000
    fw = Exc(lib, P.excitation_fields(program)).commands(n)
    assert np.array_equal(fw, program.commands(n).astype(np.float32))


@pytest.mark.parametrize("chirp", CHIRPS, ids=str)
def test_open_mode_chirp_is_the_program_to_the_sine_tables_error(lib, chirp):
    """The chirp: its phase is exact (integers mod 2^64), its sine the firmware's
    4096-point table with linear interpolation, whose error is at most (2 pi/4096)^2/8,
    plus the Q24 rounding of the table (2^-24) times the amplitude, plus the float32
    rounding of the sum (2^-23). The sweep ends on the program's own tick."""
    n = int(round(chirp.duration_s * 1000)) + 100
    fw = Exc(lib, P.excitation_fields(chirp)).commands(n).astype(float)
    py = chirp.commands(n)
    bound = chirp.amplitude * ((2 * np.pi / 4096) ** 2 / 8 + 2.0 ** -24) + 2.0 ** -23
    assert np.max(np.abs(fw - py)) <= bound
    end = P.excitation_fields(chirp)["exc_hold_ticks"]
    assert np.all(fw[end:] == f32(chirp.offset)) and fw[end - 1] != f32(chirp.offset)


# --- the flow function and the model terms ----------------------------------------------

def test_flow_function_table_error_below_3e_6(lib):
    for gamma in (1.3, 1.4, 1.67):
        plant = plant_f32(PlantParams().replace(gamma=gamma))
        cfg = Cfg(lib, P.set_params_from(plant=plant))
        assert cfg.result == 0
        _, _, cr = physics.flow_constants(plant)
        pu = plant.p_tank
        ratios = np.concatenate([np.linspace(cr * 1.0001, 0.999999, 4000),
                                 1.0 - np.geomspace(1e-6, 1e-2, 300)])
        pd = np.array([f32(pu * r) for r in ratios])
        exact = physics.mass_flux(pu, pd, plant)
        got = np.array([lib.pfpa_psi(cfg.ptr, pu, d) for d in pd])
        rel = np.abs(got / exact - 1.0)
        assert rel.max() < (2e-6 if gamma == 1.4 else 3e-6), (gamma, rel.max())
        # choked branch and no reverse flow
        assert lib.pfpa_psi(cfg.ptr, pu, pu * 0.3) == pytest.approx(
            float(physics.mass_flux(pu, pu * 0.3, plant)), rel=1e-6)
        assert lib.pfpa_psi(cfg.ptr, pu, pu * 1.01) == 0.0


def test_smc_terms_match_python_on_random_states(lib):
    rng = np.random.default_rng(10)
    worst_f = worst_g = 0.0
    for _ in range(2000):
        plant = random_plant(rng)
        cfg = Cfg(lib, P.set_params_from(plant=plant))
        assert cfg.result == 0
        x, v, a, p = random_state(rng, plant)[:4]
        out = [ctypes.c_float() for _ in range(3)]
        lib.pfpa_smc_terms(cfg.ptr, x, v, a, p, *[ctypes.byref(o) for o in out])
        f, gf, gv = (float(z) for z in controllers.smc_terms(x, v, a, p, plant))
        scale, *_ = law_scale(x, v, a, p, x, v, a, 0.0, 0.0, plant, SMCGains())
        worst_f = max(worst_f, abs(out[0].value - f) / scale)
        worst_g = max(worst_g, abs(out[1].value - gf) / abs(gf), abs(out[2].value - gv) / abs(gv))
    assert worst_f < 1e-5
    assert worst_g < 1e-5


def test_smc_law_matches_python_on_10000_random_states_and_parameter_sets(lib):
    """The direct path (model terms from the formulas), random plants and gains."""
    rng = np.random.default_rng(11)
    errs, plain = [], []
    guards = 0
    branches = {True: 0, False: 0}
    for _ in range(N_RANDOM):
        plant, gains = random_plant(rng), random_gains(rng)
        cfg = Cfg(lib, P.set_params_from(plant=plant, gains=gains))
        assert cfg.result == 0
        st = random_state(rng, plant)
        u_c, s_c, guard = c_law(lib, cfg, st)
        u_py, s_py = controllers.smc_law(*st, plant, gains)
        u_py = float(u_py)
        scale, f, gf, gv = law_scale(*st, plant, gains)
        if guard:
            guards += 1
            assert u_c == pytest.approx(u_py, rel=1e-6)
            continue
        num_py = u_py * plant.valve_area_max / gains.kp
        g = gf if num_py >= 0 else gv
        branches[num_py >= 0] += 1
        u_scale = gains.kp * scale / (g * plant.valve_area_max)
        errs.append(abs(u_c - u_py) / (abs(u_py) + u_scale))
        if abs(u_py) * 10 > u_scale:
            plain.append(abs(u_c - u_py) / abs(u_py))
    errs = np.array(errs)
    assert errs.max() < 1e-4, errs.max()
    assert np.percentile(errs, 99) < 1e-5
    assert len(plain) > 1000 and max(plain) < 1e-4
    assert min(branches.values()) > 1000          # both fill and vent branches exercised


def test_table_path_matches_python_on_random_codes(lib):
    """The fast path the ISR runs: model terms per ADC code (model_tables.h)."""
    rng = np.random.default_rng(12)
    plant = plant_f32(PlantParams())
    d = P.set_params_defaults()
    assert plant.stiffness_scale == f32(d["stiffness_scale"])
    errs = []
    x_codes = [c for c in range(1024) if lib.pfpa_table_value(0, c) < 0.036]
    for _ in range(N_RANDOM):
        gains = random_gains(rng)
        cfg = Cfg(lib, P.set_params_from(gains=gains))
        assert lib.pfpa_cfg_fast(cfg.ptr) == 1
        cx = int(rng.choice(x_codes))
        cp = int(rng.integers(0, 1024))
        x, p = lib.pfpa_table_value(0, cx), lib.pfpa_table_value(1, cp)
        _, v, a, _, xd, xd1, xd2, xd3, int_e = random_state(rng, plant)
        xd = f32(x + rng.normal(0, 2e-3))
        st = [x, v, a, p, xd, xd1, xd2, xd3, int_e]
        s = ctypes.c_float()
        guard = ctypes.c_uint8()
        u_c = lib.pfpa_smc_law_tab(cfg.ptr, cx, cp, *st, ctypes.byref(s), ctypes.byref(guard))
        u_py = float(controllers.smc_law(*st, plant, gains)[0])
        if guard.value:
            assert u_c == pytest.approx(u_py, rel=1e-6)
            continue
        scale, f, gf, gv = law_scale(*st, plant, gains)
        g = gf if u_py >= 0 else gv
        errs.append(abs(u_c - u_py) / (abs(u_py) + gains.kp * scale / (g * plant.valve_area_max)))
    assert max(errs) < 1e-4 and np.percentile(errs, 99) < 1e-5


def test_table_path_equals_direct_path_for_quantised_states(lib):
    rng = np.random.default_rng(13)
    cfg = Cfg(lib, P.set_params_defaults())
    for _ in range(2000):
        cx, cp = int(rng.integers(10, 700)), int(rng.integers(0, 1024))
        x, p = lib.pfpa_table_value(0, cx), lib.pfpa_table_value(1, cp)
        v, a = f32(rng.uniform(-0.2, 0.2)), f32(rng.uniform(-20, 20))
        ref = [f32(x + rng.normal(0, 1e-3)), f32(v), f32(a), 0.0, 0.0]
        s = ctypes.c_float()
        gd = ctypes.c_uint8()
        u_tab = lib.pfpa_smc_law_tab(cfg.ptr, cx, cp, x, v, a, p, *ref[:4], ref[4],
                                     ctypes.byref(s), ctypes.byref(gd))
        u_dir, _, gd2 = c_law(lib, cfg, [x, v, a, p] + ref)
        assert gd.value == gd2
        if not gd.value:
            assert u_tab == pytest.approx(u_dir, rel=2e-4, abs=1e-6 * max(1.0, abs(u_dir)))


def test_sensor_conversions_match_the_sensor_models(lib):
    cfg = Cfg(lib, dict(P.set_params_defaults(), mass=0.06))     # formula path
    fast = Cfg(lib, P.set_params_defaults())                      # table path
    adc, pot, mpx = sensors.ADC(), sensors.Potentiometer(), sensors.PressureSensor()
    for code in (0, 1, 100, 511, 777, 1023):
        v = float(adc.volts(code))
        for c in (cfg, fast):
            assert lib.pfpa_position_from_adc(c.ptr, code) == pytest.approx(
                float(pot.position(v)), rel=1e-6, abs=1e-9)
            assert lib.pfpa_pressure_from_adc(c.ptr, code) == pytest.approx(
                float(mpx.pressure(v)), rel=1e-6)


@pytest.mark.parametrize("change", [
    {},                                                        # table path
    {"mass": 0.06},                                            # formula path
    {"x_min": 0.0031, "x_max": 0.0302, "p_max": 3.5e5},
    {"pos_gain": -4.96e-5, "pos_offset": 0.0508, "x_min": 0.01, "x_max": 0.03,
     "traj_offset": 0.02, "traj_amp": 0.005},                  # x decreasing in the code
    {"x_min": 0.0, "x_max": 0.036},
])
def test_limit_checks_on_codes_equal_the_float_comparisons(lib, change):
    """The tick compares ADC codes with thresholds found at load time; for every code
    pair that must give what the float comparisons of the converted values give, in the
    order P > p_max, x < x_min, x > x_max (1 over-pressure, 2 below, 3 above)."""
    vals = dict(P.set_params_defaults(), **change)
    cfg = Cfg(lib, vals)
    assert cfg.result == 0
    pmax, xmin, xmax = (f32(vals[k]) for k in ("p_max", "x_min", "x_max"))
    xs = [lib.pfpa_position_from_adc(cfg.ptr, c) for c in range(1024)]
    ps = [lib.pfpa_pressure_from_adc(cfg.ptr, c) for c in range(1024)]
    for cp in range(1024):
        for cx in range(0, 1024, 1 if cp % 97 == 0 else 61):
            rail = 4 if cx == 0 else 5 if cx == 1023 else 0     # the pot's rails
            want = (1 if ps[cp] > pmax else rail or
                    (2 if xs[cx] < xmin else 3 if xs[cx] > xmax else 0))
            assert lib.pfpa_limit_trip(cfg.ptr, cx, cp) == want, (cx, cp)


@pytest.mark.parametrize("change", [
    {}, {"pos_gain": -4.96e-5, "pos_offset": 0.0508, "x_min": 0.01, "x_max": 0.03,
         "traj_offset": 0.02, "traj_amp": 0.005},
    {"pos_offset": -0.04, "pos_gain": 1.3e-4, "x_min": -0.045, "x_max": 0.095,
     "length0": 0.34, "fiber_length": 0.4},       # limits beyond the pot's full scale
])
def test_the_pot_rails_trip_whatever_the_calibration(lib, change):
    """Raw position code 0 or 1023 (a broken wire, a pot beyond its travel) trips POS_RANGE
    for every accepted calibration, even where the converted x lies inside [x_min, x_max]."""
    cfg = Cfg(lib, dict(P.set_params_defaults(), **change))
    assert cfg.result == 0, cfg.field
    cp_ok = 300
    assert lib.pfpa_limit_trip(cfg.ptr, 512, cp_ok) == 0
    assert lib.pfpa_limit_trip(cfg.ptr, 0, cp_ok) == 4
    assert lib.pfpa_limit_trip(cfg.ptr, 1023, cp_ok) == 5
    for code in (1, 1022):
        assert lib.pfpa_limit_trip(cfg.ptr, code, cp_ok) not in (4, 5)


@pytest.mark.parametrize("controller", sorted(P.CONTROLLERS))
def test_start_from_rest_passes_the_start_checks_with_the_default_calibration(lib, controller):
    """The firmware's START checks (pfpa_limit_trip on the last codes, then the compiled
    tables for SMC/PIDSMC) on the codes the package's default sensors give for the
    actuator at rest (x = 0, atmospheric) and at rest anywhere on its reachable stroke:
    no limit trips and the tables are used, so START is accepted."""
    plant = PlantParams()
    cfg = Cfg(lib, dict(P.set_params_defaults(), controller=P.CONTROLLERS[controller]))
    assert cfg.result == 0 and lib.pfpa_cfg_fast(cfg.ptr) == 1
    adc, pot, mpx = sensors.ADC(), sensors.Potentiometer(), sensors.PressureSensor()
    lo, hi = physics.reachable_stroke(plant)
    for x in np.linspace(lo, hi, 41):
        cx = int(adc.code(float(pot.voltage(x))))
        cp = int(adc.code(float(mpx.voltage(physics.equilibrium_pressure(x, plant)))))
        assert lib.pfpa_limit_trip(cfg.ptr, cx, cp) == 0, (x, cx, cp)
    assert lo == 0.0 and int(adc.code(float(pot.voltage(0.0)))) not in (0, 1023)


def test_valve_mapping_null_span_and_safe_state(lib):
    cfg = Cfg(lib, dict(P.set_params_defaults(), valve_null=0.6, valve_span=0.3))
    assert lib.pfpa_valve_counts(cfg.ptr, 0.0) == round(0.6 * PWM_TOP)
    assert lib.pfpa_valve_counts(cfg.ptr, 1.0) == round(0.9 * PWM_TOP)
    assert lib.pfpa_valve_counts(cfg.ptr, -1.0) == round(0.3 * PWM_TOP)
    dflt = Cfg(lib, P.set_params_defaults())
    assert lib.pfpa_valve_counts(dflt.ptr, -1.0) == 0     # default vent = duty 0 = pin low


@pytest.mark.parametrize("null, span", [(0.5, 0.5), (0.6, 0.3), (0.37, 0.21)])
def test_valve_counts_are_the_rounded_duty_for_any_command(lib, null, span):
    # the firmware forms the duty in integers (fixed point from the bits of u): within
    # 0.05 PWM counts of null + span u, so it is the rounded exact duty except where that
    # lies within 0.05 of a half count; NaN vents (as u = -1)
    cfg = Cfg(lib, dict(P.set_params_defaults(), valve_null=null, valve_span=span))
    rng = np.random.default_rng(7)
    us = np.concatenate([rng.uniform(-1, 1, 20000), rng.uniform(-1e-3, 1e-3, 2000),
                         [0.0, -0.0, 1.0, -1.0, 2.0 ** -16, -2.0 ** -16]]).astype(np.float32)
    nf, sf = np.float32(null) * PWM_TOP, np.float32(span) * PWM_TOP
    exact = np.float64(nf) + np.float64(sf) * us.astype(np.float64)
    got = np.array([lib.pfpa_valve_counts(cfg.ptr, float(u)) for u in us])
    away = np.abs(exact - np.floor(exact) - 0.5) > 0.05
    assert away.mean() > 0.8
    assert np.array_equal(got[away], np.floor(exact[away] + 0.5).astype(int))
    assert np.all(np.abs(got - exact) <= 0.55)
    assert lib.pfpa_valve_counts(cfg.ptr, float("nan")) == lib.pfpa_valve_counts(cfg.ptr, -1.0)
    # the host's decoding of the counts (valve_pwm.applied_command, the FIL plant's and the
    # log's) gives back the command to within half a count (and the fixed point's 0.05)
    back = applied_command(got, null, span)
    assert np.all(np.abs(back - np.clip(us, -1, 1)) <= 0.55 / (span * PWM_TOP))


# --- the whole tick against the Python sampled-data controller ------------------------

def _tick_compare(lib, controller, gains, filt, n_ticks=3000, seed=20, codes=False,
                  plant=None, overrides=None, estimator="differences"):
    rng = np.random.default_rng(seed)
    plant = plant_f32(PlantParams() if plant is None else plant)
    traj = Trajectory()
    values = P.set_params_from(plant=plant, gains=gains, filt=filt, trajectory=traj,
                               controller=P.CONTROLLERS[controller.upper()],
                               estimator=estimator, **(overrides or {}))
    cfg = Cfg(lib, values)
    assert cfg.result == 0
    st = ctypes.create_string_buffer(lib.pfpa_state_size())
    lib.pfpa_ctl_start(st, cfg.ptr)
    ctrl = sampled.sampled_controller(controller, model=plant, gains=gains, trajectory=traj,
                                      filter_params=filt, estimator=estimator)
    # measurements: a smooth path near the reference, quantised like the ADC
    t = np.arange(n_ticks) * 1e-3
    x_true = traj.offset + traj.amplitude * np.sin(2 * np.pi * traj.freq_hz * t + 0.3) * 0.9
    p_true = 2.0e5 + 6e4 * np.sin(2 * np.pi * 0.7 * t)
    adc, pot = sensors.ADC(), sensors.Potentiometer()
    lsb = pot.code_calibration(adc)[1]
    xs = [f32((np.floor(xv / lsb) + 0.5) * lsb + rng.normal(0, 0.0)) for xv in x_true]
    ps = [f32(pv) for pv in p_true]
    if codes:
        # the firmware's own path (pfpa_ctl_tick_codes, model terms from the per-code
        # tables): ADC codes in (the default pot's), and Python gets the values those
        # codes stand for
        cxs = [int(c) for c in adc.code(pot.voltage(x_true))]
        p_tab = np.array([lib.pfpa_table_value(1, c) for c in range(1024)])
        cps = [int(np.argmin(np.abs(p_tab - pv))) for pv in p_true]
        xs = [lib.pfpa_table_value(0, c) for c in cxs]
        ps = [float(p_tab[c]) for c in cps]
    state = sampled.initial_tick_state(ctrl, xs[0])
    out = (ctypes.c_float * 10)()
    worst = {"u_law": 0.0, "u_f": 0.0, "u": 0.0, "xd": 0.0, "v": 0.0, "a": 0.0,
             "u_law_at_code": 0.0}
    for k in range(n_ticks):
        u_py, state, info = sampled.controller_step(ctrl, state, xs[k], ps[k])
        if codes:
            u_c = lib.pfpa_ctl_tick_codes(st, cfg.ptr, cxs[k], cps[k])
        else:
            u_c = lib.pfpa_ctl_tick(st, cfg.ptr, xs[k], ps[k])
        lib.pfpa_state_get(st, out)
        v, a, xd, u_law, u_f = out[0], out[1], out[2], out[3], out[4]
        worst["xd"] = max(worst["xd"], abs(xd - info.ref.xd) / traj.amplitude)
        worst["v"] = max(worst["v"], abs(v - info.v) / (abs(info.v) + 1e-3))
        worst["a"] = max(worst["a"], abs(a - info.a) / (abs(info.a) + 1.0))
        worst["u_law"] = max(worst["u_law"], abs(u_law - info.u_law) / (abs(info.u_law) + 1.0))
        worst["u_f"] = max(worst["u_f"], abs(u_f - info.u_f) / (abs(info.u_f) + 1.0))
        worst["u"] = max(worst["u"], abs(u_c - u_py))
        if codes and controller != "pid":
            # the contract's law with its model terms at the code nearest x_hat (what the
            # table path reads; e stays x_hat - x_d): skipped where x_hat is within 1e-4
            # code of the middle between two codes (either is nearest)
            c = (info.x - xs[k]) / lsb + cxs[k]
            if abs(c - np.floor(c) - 0.5) < 1e-4:
                continue
            near = int(np.clip(np.floor(c + 0.5), 0, 1023))
            xq = lib.pfpa_table_value(0, near)
            r = info.ref
            u_at, _ = controllers.smc_law(xq, info.v, info.a, info.p, r.xd + (xq - info.x),
                                          r.xd1, r.xd2, r.xd3, state.law[0], plant, gains)
            worst["u_law_at_code"] = max(worst["u_law_at_code"],
                                         abs(u_law - float(u_at)) / (abs(float(u_at)) + 1.0))
    return worst


#: Tolerances of the tick against the contract, per estimator and path (docs/sampled-data.md,
#: "Parity"). The filtered differences are float32 like the law: 1e-4 everywhere (see the
#: module docstring). The predict-correct estimators run in fixed point (Q24 position
#: codes): the rounding of their states (2^-24 code, 3e-12 m) is amplified by the slow
#: error dynamics ((I - M)^-1, poles ~0.9) to ~1e-7 m/s and ~3e-5 m/s^2 (measured: v 1.0e-4,
#: a 3e-5 of the scales below), so v and a get 3e-4. On the table path their law reads the
#: model terms at the ADC code nearest x_hat, up to half a code (25 um) from x_hat, where
#: the contract evaluates them at x_hat itself: the law alone moves by up to 3.5e-4 of
#: |u| + 1 over half a code (measured in Python), so u gets 1e-3 there; against the
#: contract's law with the model terms at that code ("u_law_at_code") the law is held to
#: 1e-4 again.
PARITY = {
    ("differences", False): {"v": 1e-4, "a": 1e-4, "u": 1e-4},
    ("differences", True): {"v": 1e-4, "a": 1e-4, "u": 1e-4},
    ("tracking", False): {"v": 3e-4, "a": 3e-4, "u": 1e-4},
    ("tracking", True): {"v": 3e-4, "a": 3e-4, "u": 1e-3},
    ("kalman", False): {"v": 3e-4, "a": 3e-4, "u": 1e-4},
    ("kalman", True): {"v": 3e-4, "a": 3e-4, "u": 1e-3},
}
TICK_CASES = [("pidsmc", PIDSMCGains(), FilterParams(order=1)),
              ("pidsmc", PIDSMCGains(), FilterParams(order=2)),
              ("smc", SMCGains(), FilterParams(order=1))]


@pytest.mark.parametrize("estimator", sorted(P.FIRMWARE_ESTIMATORS))
@pytest.mark.parametrize("controller, gains, filt", TICK_CASES)
def test_tick_matches_the_sampled_data_contract(lib, controller, gains, filt, estimator):
    """docs/sampled-data.md steps 2-7, tick by tick, fed the same measurements."""
    worst = _tick_compare(lib, controller, gains, filt, estimator=estimator)
    tol = PARITY[estimator, False]
    assert worst["xd"] < 1e-6          # table + rotation vs exact sin
    assert worst["v"] < tol["v"] and worst["a"] < tol["a"], worst
    assert worst["u_law"] < tol["u"] and worst["u_f"] < tol["u"], worst
    assert worst["u"] < tol["u"], worst


@pytest.mark.parametrize("estimator", sorted(P.FIRMWARE_ESTIMATORS))
@pytest.mark.parametrize("controller, gains, filt", TICK_CASES)
def test_tick_from_adc_codes_matches_the_sampled_data_contract(lib, controller, gains, filt,
                                                               estimator):
    """The same, through the entry point the control interrupt calls (ADC codes in,
    model terms from model_tables.h); tolerances as PARITY states."""
    worst = _tick_compare(lib, controller, gains, filt, codes=True, estimator=estimator)
    tol = PARITY[estimator, True]
    assert worst["u_law_at_code"] < 1e-4, worst
    assert worst["xd"] < 1e-6
    assert worst["v"] < tol["v"] and worst["a"] < tol["a"], worst
    assert worst["u_law"] < tol["u"] and worst["u_f"] < tol["u"], worst
    assert worst["u"] < tol["u"], worst


@pytest.mark.parametrize("codes", [False, True])
@pytest.mark.parametrize("estimator", sorted(P.FIRMWARE_ESTIMATORS))
def test_pid_tick_sees_each_estimator_as_the_contract_does(lib, estimator, codes):
    """PID's error is x_d - x_hat with the predict-correct estimators (the estimate, not
    the measurement); it reads no model terms, so both paths get the float path's
    tolerances."""
    from pfpa_blocks.control import pid
    g = pid.default_gains()
    worst = _tick_compare(lib, "pid", None, FilterParams(order=1), codes=codes,
                          estimator=estimator,
                          overrides=dict(pid_kp=g.kp, pid_ki=g.ki, pid_kd=g.kd, pid_tf=g.t_f))
    tol = PARITY[estimator, False]
    assert worst["v"] < tol["v"] and worst["a"] < tol["a"], worst
    assert worst["u_law"] < tol["u"] and worst["u_f"] < tol["u"] and worst["u"] < tol["u"], worst


@pytest.mark.parametrize("estimator", ["tracking", "kalman"])
def test_a_position_glitch_saturates_the_fixed_point_estimator_and_it_recovers(lib, estimator):
    """A code jumping by 600 for one tick (a sensor glitch) must not overflow the Q24
    states: the estimates stay finite and within the stated bounds (16 codes per tick and
    16 codes per tick^2 / 2), and return to rest as the contract's do."""
    values = P.set_params_from(estimator=estimator)
    cfg = Cfg(lib, values)
    assert cfg.result == 0
    st = ctypes.create_string_buffer(lib.pfpa_state_size())
    lib.pfpa_ctl_start(st, cfg.ptr)
    out = (ctypes.c_float * 10)()
    lsb, ts = values["pos_gain"], 1e-3
    vs, as_ = [], []
    for k in range(600):
        lib.pfpa_ctl_tick_codes(st, cfg.ptr, 900 if k == 100 else 300, 200)
        lib.pfpa_state_get(st, out)
        vs.append(out[0])
        as_.append(out[1])
    vs, as_ = np.array(vs), np.array(as_)
    assert np.all(np.isfinite(vs)) and np.all(np.isfinite(as_))
    assert np.max(np.abs(vs)) <= 16 * lsb / ts * 1.0001
    assert np.max(np.abs(as_)) <= 16 * lsb * 2 / ts ** 2 * 1.0001
    assert np.max(np.abs(vs[101:])) > 1e-3          # the glitch was seen
    assert abs(vs[-1]) < 1e-6 and abs(as_[-1]) < 1e-3


def test_tick_pid_matches_the_contract(lib):
    from pfpa_blocks.control import pid
    gains = pid.default_gains()
    plant = plant_f32(PlantParams())
    traj = Trajectory()
    # the PID law on the measured x: the contract's differences (x_hat = x)
    values = P.set_params_from(plant=plant, trajectory=traj, estimator="differences",
                               controller=P.CONTROLLERS["PID"], pid_kp=gains.kp,
                               pid_ki=gains.ki, pid_kd=gains.kd, pid_tf=gains.t_f)
    cfg = Cfg(lib, values)
    assert cfg.result == 0
    st = ctypes.create_string_buffer(lib.pfpa_state_size())
    lib.pfpa_ctl_start(st, cfg.ptr)
    dp = pid.DiscretePID(pid.PIDGains(kp=f32(gains.kp), ki=f32(gains.ki), kd=f32(gains.kd),
                                      t_f=f32(gains.t_f)))
    filt = sampled.filter_coefficients(FilterParams(), 1e-3)
    z = (0.0,)
    out = (ctypes.c_float * 10)()
    worst = 0.0
    t = np.arange(3000) * 1e-3
    for k, tk in enumerate(t):
        x = f32(traj.offset + 0.8 * traj.amplitude * math.sin(2 * math.pi * 0.5 * tk + 0.5))
        xd = traj.offset + traj.amplitude * math.sin(2 * math.pi * traj.freq_hz * tk)
        u_c = dp.step(x, xd)
        uf, z = sampled.df2t_step(filt[0], filt[1], z, u_c)
        u_fw = lib.pfpa_ctl_tick(st, cfg.ptr, x, 2e5)
        lib.pfpa_state_get(st, out)
        worst = max(worst, abs(out[3] - u_c), abs(u_fw - min(max(uf, -1), 1)))
    assert worst < 2e-4


# --- generated files are up to date ----------------------------------------------------

def _tool(name):
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, FW / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_tables_are_up_to_date():
    for name, target in (("gen_model_tables", "model_tables.h"),
                         ("gen_sine_table", "sine_table.h")):
        assert (FW / "pfpa_rig" / target).read_text() == _tool(name).generate(), \
            f"{target} is stale: run python firmware/tools/{name}.py"


# --- your own actuator: a rig model file compiled into the tables ------------------------

def test_a_rig_model_file_gives_tables_the_tick_uses(tmp_path, lib):
    # another actuator and pressure calibration, in a rig model file: its tables, built
    # into a copy of the firmware sources, make the table path (fast) run for exactly that
    # model, and the tick from ADC codes matches the contract for that plant
    import json
    import shutil
    from pfpa_blocks.rig import load_rig_model
    base = PlantParams()
    spec = {"mass": base.mass * 1.3, "damping": base.damping * 0.8,
            "discharge_coefficient": base.discharge_coefficient * 0.9,
            "p_tank": 400e3, "pres_offset": 1500.0}
    (tmp_path / "rig.json").write_text(json.dumps(spec))
    model = load_rig_model(tmp_path / "rig.json")
    src = tmp_path / "pfpa_rig"
    shutil.copytree(FW / "pfpa_rig", src)
    (src / "model_tables.h").write_text(_tool("gen_model_tables").generate(model))
    so = tmp_path / "libpfpa_fw.so"
    subprocess.run(["g++", "-std=c++11", "-O2", "-fPIC", "-shared", "-o", str(so),
                    *(str(src / f) for f in ("pfpa_control.cpp", "pfpa_protocol.cpp",
                                             "pfpa_excitation.cpp"))], check=True)
    mine = load_lib(so)
    ours = Cfg(mine, model.set_params())
    assert ours.result == 0 and mine.pfpa_cfg_fast(ours.ptr) == 1
    assert mine.pfpa_cfg_fast(Cfg(mine, P.set_params_defaults()).ptr) == 0
    assert lib.pfpa_cfg_fast(Cfg(lib, model.set_params()).ptr) == 0   # the paper's build
    worst = _tick_compare(mine, "pidsmc", PIDSMCGains(), FilterParams(order=1), codes=True,
                          plant=model.plant, overrides=model.calibration)
    assert worst["xd"] < 1e-6
    assert worst["v"] < 1e-4 and worst["a"] < 1e-4
    assert worst["u_law"] < 1e-4 and worst["u_f"] < 1e-4 and worst["u"] < 1e-4
    # the tables are the model's: B1 = (...)/M scales with 1/M (the geometry is the same),
    # and the pressure reading carries the calibration's offset
    codes = range(0, 1024, 7)
    b1 = np.array([[so_.pfpa_table_value(2, c) for c in codes] for so_ in (mine, lib)])
    assert np.allclose(b1[0] * 1.3, b1[1], rtol=1e-5)
    p = np.array([[so_.pfpa_table_value(1, c) for c in codes] for so_ in (mine, lib)])
    assert np.allclose(p[0] - p[1], 1500.0, atol=0.05)


def test_rig_model_file_errors_name_the_field(tmp_path):
    from pfpa_blocks.rig import load_rig_model
    cases = [({"mas": 1.0}, "mas"), ({"mass": -1.0}, "mass"), ({"pos_gain": 1.0}, "pos_gain"),
             ({"stiffness_poly": [1, 2, 3, 4, 5]}, "stiffness polynomial")]
    for i, (spec, word) in enumerate(cases):
        f = tmp_path / f"bad{i}.json"
        f.write_text(__import__("json").dumps(spec))
        with pytest.raises(ValueError, match=word):
            load_rig_model(f)
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="one JSON object"):
        load_rig_model(tmp_path / "list.json")
