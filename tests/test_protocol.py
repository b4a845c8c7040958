"""The rig protocol spec (pfpa_blocks.rig.protocol): frames, CRC, streaming decoder, the
generated C header, and agreement of the SET_PARAMS defaults with the package defaults."""
from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pfpa_blocks.model.params import (RIG_PLANT_FIELDS, FilterParams, PIDSMCGains,
                                      PlantParams, Trajectory)
from pfpa_blocks.rig import protocol as P
from pfpa_blocks.control.estimators import Estimator

ROOT = Path(__file__).resolve().parents[1]


def test_crc_is_ccitt_false():
    # the catalogue check value of CRC-16/CCITT-FALSE, and a hand-computed one-byte case
    assert P.crc16_ccitt_false(b"123456789") == 0x29B1
    assert P.crc16_ccitt_false(b"") == 0xFFFF
    crc = 0xFFFF ^ (0x41 << 8)
    for _ in range(8):
        crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    assert P.crc16_ccitt_false(b"A") == crc


def test_frame_layout_is_as_documented():
    f = P.encode_frame(0x83, 0x1234, b"\x01\x02\x03")
    assert f[:2] == b"\xa5\x5a"
    assert f[2] == 0x83 and f[3] == 3 and f[4:6] == b"\x34\x12"
    assert f[6:9] == b"\x01\x02\x03"
    assert struct.unpack("<H", f[9:11])[0] == P.crc16_ccitt_false(f[2:9])
    assert len(f) == P.HEADER_LEN + 3 + P.CRC_LEN


def test_message_ids_unique_and_directional():
    ids = [m.type_id for m in P.MESSAGES]
    assert len(ids) == len(set(ids))
    for m in P.MESSAGES:
        assert (m.type_id >= 0x80) == (m.direction == "fw->host"), m.name
        assert m.size <= P.MAX_PAYLOAD


def test_telemetry_fits_the_line_every_tick():
    frame = P.HEADER_LEN + P.BY_NAME["TELEMETRY"].size + P.CRC_LEN
    bytes_per_tick = P.BAUD / 10 / P.TICK_HZ           # 8N1: 10 bits per byte
    assert frame <= 0.5 * bytes_per_tick                # half the line left for replies
    names = [f.name for f in P.BY_NAME["TELEMETRY"].fields]
    for required in ("tick", "x", "p", "xd", "u", "flags"):
        assert required in names


def test_set_params_ranges_contain_defaults_and_floats_come_last():
    spec = P.BY_NAME["SET_PARAMS"]
    seen_float = False
    for f in spec.fields:
        assert f.lo is not None and f.hi is not None and f.default is not None, f.name
        assert f.lo <= f.default <= f.hi, f.name
        if f.ctype == "f32":
            seen_float = True
        else:
            assert not seen_float, "u8 fields must precede the floats"


def test_set_params_defaults_equal_the_package_defaults():
    d = P.set_params_defaults()
    plant = PlantParams()
    for name in set(RIG_PLANT_FIELDS) - {"stiffness_scale"}:
        assert d[name] == getattr(plant, name), name
    assert d["stiffness_scale"] == pytest.approx(plant.stiffness_scale, rel=1e-12)
    assert tuple(plant.stiffness_poly) == P.STIFFNESS_POLY
    g = PIDSMCGains()
    for name in ("lam", "eta", "phi", "kp", "ki", "kd"):
        assert d[name] == getattr(g, name), name
    filt = FilterParams()
    assert (d["filter_order"], d["filter_fc"]) == (filt.order, filt.cutoff_hz)
    traj = Trajectory()
    assert (d["traj_offset"], d["traj_amp"], d["traj_freq"], d["traj_phase"]) == \
        (traj.offset, traj.amplitude, traj.freq_hz, traj.phase)
    from pfpa_blocks.control import pid
    from pfpa_blocks.model import sensors
    pg = pid.default_gains()
    for ours, theirs in (("pid_kp", pg.kp), ("pid_ki", pg.ki), ("pid_kd", pg.kd),
                         ("pid_tf", pg.t_f)):
        assert d[ours] == pytest.approx(theirs, rel=1e-4), ours
    est = Estimator()
    assert (d["est_fv"], d["est_fa"]) == (est.f_v, est.f_a)
    pot = sensors.Potentiometer()
    assert d["pos_gain"] == pytest.approx(pot.stroke / 1024) and d["pos_offset"] == pot.x_zero
    # the trajectory stays inside the position limits, the limits inside the geometry
    assert d["x_min"] <= d["traj_offset"] - d["traj_amp"]
    assert d["traj_offset"] + d["traj_amp"] <= d["x_max"] < plant.x_max


def test_set_params_from_rejects_what_the_firmware_cannot_do():
    with pytest.raises(ValueError):
        P.set_params_from(filt=FilterParams(order=3))
    with pytest.raises(KeyError):
        P.set_params_from(not_a_field=1.0)
    v = P.set_params_from(plant=PlantParams().replace(damping=300.0), lam=200.0)
    assert v["damping"] == 300.0 and v["lam"] == 200.0


@given(st.data())
@settings(max_examples=200, deadline=None)
def test_every_message_roundtrips(data):
    msg = data.draw(st.sampled_from(P.MESSAGES))
    values = {}
    for f in msg.fields:
        if f.ctype == "f32":
            draw = st.floats(width=32, allow_nan=False)
        else:
            bits = {"u8": 8, "u16": 16, "u32": 32, "u64": 64, "i64": 64}[f.ctype]
            low = -2 ** (bits - 1) if f.ctype.startswith("i") else 0
            draw = st.integers(low, low + 2 ** bits - 1)
        values[f.name] = (tuple(data.draw(st.lists(draw, min_size=f.count, max_size=f.count)))
                          if f.count > 1 else data.draw(draw))
    seq = data.draw(st.integers(0, 0xFFFF))
    frame = P.encode(msg.name, seq, values)
    out = P.StreamDecoder().feed(frame)
    assert len(out) == 1 and out[0].type_id == msg.type_id and out[0].seq == seq
    assert out[0].fields() == values


def test_unpack_reports_unknown_type_and_bad_length():
    with pytest.raises(P.ProtocolError) as e:
        P.unpack_payload(0x7F, b"")
    assert e.value.kind == "unknown_type"
    with pytest.raises(P.ProtocolError) as e:
        P.unpack_payload(P.BY_NAME["ACK"].type_id, b"\x00")
    assert e.value.kind == "bad_length"


@given(st.lists(st.binary(max_size=40), min_size=1, max_size=12), st.data())
@settings(max_examples=200, deadline=None)
def test_decoder_any_chunking_gives_the_same_frames(payloads, data):
    stream = b"".join(P.encode_frame(0x83, i, p) for i, p in enumerate(payloads))
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    dec = P.StreamDecoder()
    out, last = [], 0
    for c in cuts + [len(stream)]:
        out += dec.feed(stream[last:c])
        last = c
    assert [f.payload for f in out] == payloads
    assert [f.seq for f in out] == list(range(len(payloads)))
    assert dec.crc_errors == dec.length_errors == dec.discarded == 0


def test_decoder_recovers_after_corruption_truncation_and_noise():
    rng = np.random.default_rng(7)
    sent, stream = [], bytearray()
    for i in range(300):
        payload = rng.integers(0, 256, int(rng.integers(0, 30)), dtype=np.uint8).tobytes()
        f = bytearray(P.encode_frame(0x05, i, payload))
        r = rng.random()
        if r < 0.15:
            f[int(rng.integers(0, len(f)))] ^= 0x10          # corrupt
        elif r < 0.25:
            f = f[:int(rng.integers(1, len(f)))]              # truncate
        else:
            sent.append((i, payload))
        if rng.random() < 0.1:
            stream += bytes([0xA5]) + rng.integers(0, 256, 5, dtype=np.uint8).tobytes()
        stream += f
    dec = P.StreamDecoder()
    got = dec.feed(bytes(stream)) + dec.flush()
    got_set = {(f.seq, f.payload) for f in got}
    assert set(sent) <= got_set                      # every intact frame recovered
    assert got_set <= set(sent)                      # and nothing invented
    assert dec.crc_errors > 0 and dec.discarded > 0  # the damage was seen and counted


def test_overlong_length_is_counted_and_skipped():
    dec = P.StreamDecoder()
    frames = dec.feed(bytes([0xA5, 0x5A, 0x01, P.MAX_PAYLOAD + 1, 0, 0])
                      + P.encode("START", 9))
    assert [(f.name, f.seq) for f in frames] == [("START", 9)]
    assert dec.length_errors == 1


def test_flush_releases_frames_held_by_a_corrupted_length():
    good = P.encode("HEARTBEAT", 3, {"host_ms": 5})
    bad = bytearray(P.encode("HEARTBEAT", 2, {"host_ms": 4}))
    bad[3] = 150                                     # claims 150 payload bytes
    dec = P.StreamDecoder()
    assert dec.feed(bytes(bad) + good) == []         # held back: waiting for 150 bytes
    assert [f.seq for f in dec.flush()] == [3]
    assert dec.pending == 0


def test_committed_header_equals_generated():
    path = ROOT / "firmware" / "pfpa_rig" / "protocol_gen.h"
    assert path.read_text() == P.generate_c_header(), \
        "run: python -m pfpa_blocks.rig.protocol --header firmware/pfpa_rig/protocol_gen.h"


def test_header_carries_every_field_and_range():
    text = P.generate_c_header()
    for m in P.MESSAGES:
        assert f"#define PFPA_MSG_{m.name} 0x{m.type_id:02X}" in text
        assert f"#define PFPA_{m.name}_LEN {m.size}" in text
        for f in m.fields:
            assert f" {f.name}{f'[{f.count}]' if f.count > 1 else ''}; " in text
    sp = P.BY_NAME["SET_PARAMS"]
    floats = [f for f in sp.fields if f.ctype == "f32"]
    lo_line = next(line for line in text.splitlines() if line.startswith("static const float pfpa_sp_lo"))
    values = [float(v.strip().rstrip("f")) for v in lo_line.split("{")[1].split("}")[0].split(",")]
    assert values == pytest.approx([np.float32(f.lo) for f in floats], rel=1e-7)


def test_protocol_doc_names_every_message_and_field():
    doc = (ROOT / "docs" / "protocol.md").read_text()
    for m in P.MESSAGES:
        assert m.name in doc, m.name
        for f in m.fields:
            assert f"`{f.name}`" in doc, (m.name, f.name)
    for name in list(P.FLAGS) + list(P.ACK_RESULTS) + list(P.ERROR_CODES):
        assert name in doc, name
    assert "CCITT-FALSE" in doc and "0x29B1" in doc
    assert math.isclose(P.BAUD, 1e6)


def test_committed_protocol_doc_has_the_generated_message_tables():
    doc = (ROOT / "docs" / "protocol.md").read_text()
    assert P.generate_message_docs() in doc, \
        "run: python -m pfpa_blocks.rig.protocol --doc docs/protocol.md"
