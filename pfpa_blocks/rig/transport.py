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

A transport that runs its far end on simulated time (:class:`LockstepTransport`, the
emulated firmware) also has ``clock`` (its simulated time [s]); a
:class:`~pfpa_blocks.rig.serial_rig.Rig` on such a transport keeps its deadlines and its
heartbeat on that clock and advances the far end itself, one tick per ``read``.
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


class LockstepTransport(Transport):
    """The host end of a link to a device that runs on simulated time, one tick per read.

    ``read`` hands the device the bytes written since the last read (they arrive before
    its next tick, as bytes received during a millisecond reach the firmware before its
    next tick), runs that one tick and returns what the tick sent: tick k+1 runs only
    once the host has read tick k, so the host and the device advance in lock-step and a
    run is the same, byte for byte, however busy the computer is. ``timeout`` is not
    waited: one read is one tick of simulated time (:attr:`clock`).

    Parameters
    ----------
    step : callable
        ``step(host_bytes) -> device_bytes``: one device tick (e.g.
        :meth:`pfpa_blocks.rig.emulator.EmulatedFirmware.step`). An exception from it
        closes the link; :attr:`failure` keeps it and the next read raises
        :class:`TransportClosed` naming it.
    tick_s : float
        Simulated time of one tick [s] (the firmware's 1 ms).
    speed : float or None
        None: as fast as the computer allows; a number in (0, 1000]: ticks paced at
        ``speed`` x real time (a live demonstration), never faster.
    name : str
        For messages.
    """

    def __init__(self, step, tick_s: float = 1e-3, speed: float | None = None,
                 name: str = "lockstep"):
        if speed is not None and not (isinstance(speed, (int, float)) and 0 < speed <= 1000):
            raise ValueError(f"speed={speed!r} is outside the allowed range: None (as fast as "
                             "possible) or (0, 1000]")
        self._step, self.tick_s, self.speed, self.name = step, float(tick_s), speed, name
        self._to_device = bytearray()
        self.ticks = 0
        self.failure: BaseException | None = None
        self._closed = False
        self._pace0: tuple[float, int] | None = None

    @property
    def clock(self) -> float:
        """Simulated time [s]: ticks run so far times the tick."""
        return self.ticks * self.tick_s

    def write(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed(self._why_closed())
        self._to_device += data

    def read(self, timeout: float = 0.1) -> bytes:
        if self._closed:
            raise TransportClosed(self._why_closed())
        data = bytes(self._to_device)
        self._to_device.clear()
        try:
            out = self._step(data)
        except Exception as exc:  # noqa: BLE001 - the device failed: the "board" goes away
            self.failure = exc
            self._closed = True
            raise TransportClosed(self._why_closed()) from exc
        self.ticks += 1
        if self.speed is not None:
            self._pace()
        return out

    def _pace(self) -> None:
        """Sleep so that tick n ends no earlier than n ticks / speed after pacing began;
        after falling behind by more than 0.1 s (a busy computer) pace afresh rather
        than rush to catch up."""
        now = time.monotonic()
        if self._pace0 is None:
            self._pace0 = (now, self.ticks)
        t0, k0 = self._pace0
        ahead = t0 + (self.ticks - k0) * self.tick_s / self.speed - now
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -0.1:
            self._pace0 = None

    def _why_closed(self) -> str:
        if self.failure is not None:
            return (f"{self.name}: the device failed at tick {self.ticks}: "
                    f"{type(self.failure).__name__}: {self.failure}")
        return f"{self.name} is closed"

    def close(self) -> None:
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed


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
            if getattr(self.inner, "clock", None) is None:   # simulated time is not waited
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

    @property
    def clock(self):
        """The inner transport's simulated time [s], or None (wall-clock time)."""
        return getattr(self.inner, "clock", None)

    def close(self) -> None:
        self.inner.close()

    @property
    def closed(self) -> bool:
        return self.inner.closed
