"""CRC-16/CCITT-FALSE, frames, payload packing and the streaming decoder of the rig
protocol (layer ``rig``)."""
from __future__ import annotations

from dataclasses import dataclass
import binascii
import struct

from .messages import BY_NAME, BY_TYPE, CRC_LEN, HEADER_LEN, MAX_PAYLOAD, SYNC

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
    if msg.scalar_names is not None:    # no array field: names and values pair up
        return dict(zip(msg.scalar_names, flat))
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
    call :meth:`flush` (the firmware abandons a candidate that has not changed for
    :data:`~pfpa_blocks.rig.protocol.messages.FRAME_STALE_TICKS` ms, whether the line is quiet or not).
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
