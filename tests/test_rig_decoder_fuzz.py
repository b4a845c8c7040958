"""The host's frame decoder (protocol.StreamDecoder), fuzzed with arbitrary byte streams.

Properties: feeding any bytes in any chunking raises nothing (errors are counted); a
frame whose CRC fails is never returned; every valid frame that follows garbage is
recovered, in order, once the stream has moved on by one maximum-length frame (a
truncated header in the garbage can claim up to MAX_PAYLOAD bytes; the 1 kHz telemetry
stream always delivers them). Frames are built here from the spec's framing rules with
an independent CRC (binascii's CRC-CCITT), not with protocol.encode.
"""
import binascii
import struct

from hypothesis import given, settings, strategies as st

from pfpa_blocks.rig import protocol as P

TAIL = bytes(P.HEADER_LEN + P.MAX_PAYLOAD + P.CRC_LEN)   # idle bytes: zeros, never a sync


def frame(type_id: int, seq: int, payload: bytes) -> bytes:
    body = struct.pack("<BBH", type_id, len(payload), seq) + payload
    crc = binascii.crc_hqx(body, 0xFFFF)      # CRC-16/CCITT-FALSE
    return b"\xa5\x5a" + body + struct.pack("<H", crc)


frames_st = st.lists(st.tuples(st.integers(0, 255), st.integers(0, 0xFFFF),
                               st.binary(max_size=P.MAX_PAYLOAD)), max_size=6)


def chunked(data: bytes, cuts) -> list:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, last = [], 0
    for p in points + [len(data)]:
        out.append(data[last:p])
        last = p
    return out


def test_crc_is_the_documented_one():
    assert binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1
    assert P.crc16_ccitt_false(b"123456789") == 0x29B1


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=2000), cuts=st.lists(st.integers(0, 4000), max_size=20))
def test_arbitrary_bytes_never_raise(data, cuts):
    dec = P.StreamDecoder()
    frames = []
    for chunk in chunked(data, cuts):
        frames += dec.feed(chunk)
    for fr in frames:   # anything returned passed the CRC: re-encoding it gives the bytes back
        assert frame(fr.type_id, fr.seq, fr.payload) in data
    assert dec.pending <= P.HEADER_LEN + P.MAX_PAYLOAD + P.CRC_LEN
    assert dec.crc_errors >= 0 and dec.length_errors >= 0


@settings(max_examples=300, deadline=None)
@given(garbage=st.binary(max_size=600), frames=frames_st,
       cuts=st.lists(st.integers(0, 4000), max_size=20))
def test_every_valid_frame_after_garbage_is_recovered(garbage, frames, cuts):
    stream = garbage + b"".join(frame(*f) for f in frames) + TAIL
    dec = P.StreamDecoder()
    got = []
    for chunk in chunked(stream, cuts):
        got += dec.feed(chunk)
    want = [(t, s, p) for t, s, p in frames]
    # garbage may itself hold a valid frame; the real ones come last, in order
    assert [(f.type_id, f.seq, f.payload) for f in got[len(got) - len(want):]] == want


@settings(max_examples=200, deadline=None)
@given(frames=frames_st, flips=st.lists(st.tuples(st.integers(0, 10000), st.integers(1, 255)),
                                        min_size=1, max_size=3))
def test_a_corrupted_frame_is_dropped_and_its_neighbours_survive(frames, flips):
    if not frames:
        frames = [(0x83, 1, b"\x00" * 28)]
    encoded = [frame(*f) for f in frames]
    victim = flips[0][0] % len(encoded)
    bad = bytearray(encoded[victim])
    for pos, xor in flips:
        bad[pos % len(bad)] ^= xor
    stream = b"".join(encoded[:victim]) + bytes(bad) + b"".join(encoded[victim + 1:]) + TAIL
    dec = P.StreamDecoder()
    got = [(f.type_id, f.seq, f.payload) for f in dec.feed(stream)]
    others = [f for i, f in enumerate(frames) if i != victim]
    # the undamaged frames all arrive, in order (a damaged one may by chance still be valid)
    it = iter(got)
    assert all(any(g == o for g in it) for o in others)
    if bytes(bad) != encoded[victim] and frame(*frames[victim]) not in stream:
        assert dec.crc_errors + dec.length_errors + dec.discarded > 0


@settings(max_examples=300, deadline=None)
@given(type_id=st.integers(0, 255), seq=st.integers(0, 0xFFFF),
       payload=st.binary(max_size=P.MAX_PAYLOAD))
def test_payload_decoding_raises_only_its_documented_error(type_id, seq, payload):
    (fr,) = P.StreamDecoder().feed(frame(type_id, seq, payload) + TAIL)
    msg = P.BY_TYPE.get(type_id)
    if msg is not None and len(payload) == msg.size:
        assert set(fr.fields()) == {f.name for f in msg.fields}
    else:
        try:
            fr.fields()
        except P.ProtocolError as exc:
            assert exc.kind == ("unknown_type" if msg is None else "bad_length")
        else:
            raise AssertionError("a frame not matching the spec decoded without error")
