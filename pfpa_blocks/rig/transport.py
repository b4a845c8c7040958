"""Byte transports between the host and a rig: a serial port, an in-memory pipe, and a
fault-injecting wrapper for tests (layer ``rig``).

A transport moves raw bytes; framing is :mod:`pfpa_blocks.rig.protocol`'s job. Every
transport has the same three calls, so :class:`~pfpa_blocks.rig.serial_rig.Rig` does not
care whether it talks to a board, to the emulator, or to the firmware in simavr:

``write(data)``
    send bytes (raises :class:`TransportClosed` once closed);
``read(timeout)``
    return the bytes available, waiting at most ``timeout`` seconds for the first one;
    ``b""`` on a timeout; raises :class:`TransportClosed` when the other end has gone and
    nothing is left to read;
``close()``
    idempotent.
"""
from __future__ import annotations

import random
import threading
import time

from .protocol import BAUD


class TransportClosed(ConnectionError):
    """The transport was closed (by us, by the other end, or by a disconnect)."""


class Transport:
    """Interface of a byte transport (see the module docstring)."""

    name = "transport"

    def write(self, data: bytes) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def read(self, timeout: float = 0.1) -> bytes:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def closed(self) -> bool:  # pragma: no cover - interface
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


class SerialTransport(Transport):
    """A serial port through pyserial (a board's USB serial, or a pty).

    Parameters
    ----------
    port : str
        Device name (``/dev/ttyACM0``, ``COM3``, a pty such as ``/dev/pts/5``) or a
        pyserial URL (``loop://``).
    baud : int
        Line rate [Bd] (default: the firmware's, 1,000,000).
    serial_factory : callable, optional
        Replaces ``serial.serial_for_url`` (tests).
    """

    def __init__(self, port: str, baud: int = BAUD, serial_factory=None):
        import serial  # pyserial; imported here so the rest of the package works without it

        if not isinstance(baud, int) or baud <= 0:
            raise ValueError(f"baud={baud!r} is outside the allowed range: a positive integer")
        factory = serial_factory or serial.serial_for_url
        self.name = str(port)
        self._serial_exc = serial.SerialException
        try:
            self._ser = factory(port, baudrate=baud, timeout=0.1, write_timeout=2.0)
        except (serial.SerialException, OSError) as exc:
            raise TransportClosed(f"cannot open serial port {port!r}: {exc}") from exc
        self._closed = False
        self._wlock = threading.Lock()

    def write(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed(f"{self.name} is closed")
        try:
            with self._wlock:
                self._ser.write(data)
        except (self._serial_exc, OSError) as exc:
            self._closed = True
            raise TransportClosed(f"write to {self.name} failed: {exc}") from exc

    def read(self, timeout: float = 0.1) -> bytes:
        if self._closed:
            raise TransportClosed(f"{self.name} is closed")
        try:
            self._ser.timeout = timeout
            first = self._ser.read(1)
            if not first:
                return b""
            n = self._ser.in_waiting
            return first + (self._ser.read(n) if n else b"")
        except (self._serial_exc, OSError, TypeError, AttributeError) as exc:
            # pyserial raises TypeError/AttributeError when the port is closed under it
            self._closed = True
            raise TransportClosed(f"read from {self.name} failed: {exc}") from exc

    def close(self) -> None:
        self._closed = True
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing is best effort
            pass

    @property
    def closed(self) -> bool:
        return self._closed


class _Pipe:
    """One direction of a :func:`memory_pair`: a byte queue with a condition variable."""

    def __init__(self):
        self.buf = bytearray()
        self.cond = threading.Condition()
        self.closed = False


class MemoryTransport(Transport):
    """One end of an in-memory, full-duplex byte pipe (see :func:`memory_pair`)."""

    def __init__(self, rx: _Pipe, tx: _Pipe, name: str):
        self._rx, self._tx, self.name = rx, tx, name

    def write(self, data: bytes) -> None:
        with self._tx.cond:
            if self._tx.closed:
                raise TransportClosed(f"{self.name} is closed")
            self._tx.buf += data
            self._tx.cond.notify_all()

    def read(self, timeout: float = 0.1) -> bytes:
        with self._rx.cond:
            if not self._rx.buf and not self._rx.closed:
                self._rx.cond.wait(timeout)
            if self._rx.buf:
                out = bytes(self._rx.buf)
                self._rx.buf.clear()
                return out
            if self._rx.closed:
                raise TransportClosed(f"{self.name}: the other end closed")
            return b""

    @property
    def pending(self) -> int:
        """Bytes waiting to be read by this end."""
        with self._rx.cond:
            return len(self._rx.buf)

    def close(self) -> None:
        for pipe in (self._rx, self._tx):
            with pipe.cond:
                pipe.closed = True
                pipe.cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._tx.closed


def memory_pair(name: str = "memory") -> tuple[MemoryTransport, MemoryTransport]:
    """Two connected transports ``(host_end, device_end)``: bytes written to one are read
    from the other. Closing either end closes both directions."""
    a_to_b, b_to_a = _Pipe(), _Pipe()
    return (MemoryTransport(b_to_a, a_to_b, f"{name}:host"),
            MemoryTransport(a_to_b, b_to_a, f"{name}:device"))


class FaultyTransport(Transport):
    """Wraps a transport and damages what is *read* through it, reproducibly.

    Parameters
    ----------
    inner : Transport
        The transport to wrap.
    corrupt_rate : float
        Probability in [0, 1] that a received byte is replaced by a random one.
    drop_rate : float
        Probability in [0, 1] that a received byte is lost.
    stall_after : int, optional
        After this many received bytes, deliver nothing more (the link goes silent but
        stays open).
    close_after : int, optional
        After this many received bytes, close the link (a cable pulled mid-run).
    seed : int
        Seed of the fault pattern.

    Attributes
    ----------
    corrupted, dropped, delivered : int
        Counts of received bytes replaced, lost and passed through, so a test can say
        what was done to the stream.
    """

    def __init__(self, inner: Transport, corrupt_rate: float = 0.0, drop_rate: float = 0.0,
                 stall_after: int | None = None, close_after: int | None = None,
                 seed: int = 0):
        for name, value in (("corrupt_rate", corrupt_rate), ("drop_rate", drop_rate)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}={value!r} is outside the allowed range [0, 1]")
        for name, value in (("stall_after", stall_after), ("close_after", close_after)):
            if value is not None and (not isinstance(value, int) or value < 0):
                raise ValueError(f"{name}={value!r} is outside the allowed range: "
                                 "None or an integer >= 0")
        self.inner = inner
        self.name = f"faulty({inner.name})"
        self.corrupt_rate, self.drop_rate = corrupt_rate, drop_rate
        self.stall_after, self.close_after = stall_after, close_after
        self._rng = random.Random(seed)
        self.corrupted = self.dropped = self.delivered = 0
        self._received = 0

    @property
    def received(self) -> int:
        """Bytes read from the inner transport so far (faults count from here)."""
        return self._received

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def read(self, timeout: float = 0.1) -> bytes:
        if self.stall_after is not None and self._received >= self.stall_after:
            time.sleep(timeout)
            try:
                self.inner.read(0.0)  # keep draining, deliver nothing
            except TransportClosed:
                pass
            return b""
        data = self.inner.read(timeout)
        out = bytearray()
        for b in data:
            limit = self.close_after if self.close_after is not None else self.stall_after
            if limit is not None and self._received >= limit:
                break
            self._received += 1
            r = self._rng.random()
            if r < self.drop_rate:
                self.dropped += 1
                continue
            if r < self.drop_rate + self.corrupt_rate:
                nb = self._rng.randrange(256)
                if nb != b:
                    self.corrupted += 1
                b = nb
            out.append(b)
        self.delivered += len(out)
        if self.close_after is not None and self._received >= self.close_after:
            self.inner.close()
            if not out:
                raise TransportClosed(f"{self.name}: closed after {self.close_after} bytes")
        return bytes(out)

    def close(self) -> None:
        self.inner.close()

    @property
    def closed(self) -> bool:
        return self.inner.closed
