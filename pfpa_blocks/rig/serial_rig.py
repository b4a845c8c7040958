"""The host side of the rig: :class:`Rig`, one API for a board, the emulator and the
firmware in simavr (layer ``rig``).

::

    from pfpa_blocks.rig import connect
    with connect("auto") as rig:            # or "sim", "fil", "/dev/ttyACM0"
        res = rig.run("pidsmc", Trajectory(freq_hz=0.5), duration=20, out="run.csv")
    response_metrics(res)

What a :class:`Rig` does, in order: finds an Arduino MEGA by its USB VID:PID (official
boards and the usual CH340/CP210x/FTDI clones) unless given a port; opens it at the
firmware's baud; asks for HELLO and refuses a firmware whose protocol version differs
from :data:`~pfpa_blocks.rig.protocol.PROTOCOL_VERSION`, naming both; uploads a parameter
set (validated here first, then by the firmware, whose rejection reason is reported);
starts the run and records every telemetry frame to disk as it arrives
(:mod:`pfpa_blocks.rig.log`); sends a heartbeat from a thread so the firmware's watchdog
stays quiet while the host lives; and on leaving the ``with`` block (or on any error)
stops the controller, which puts the valve in its safe (vent) state.

Threads: a *reader* thread owns the decoder and the log (so a slow notebook never
delays a sample reaching the disk); a *heartbeat* thread sends HEARTBEAT every
``heartbeat_s``; the caller's thread sends commands and waits.

Simulated time: on a transport with a ``clock`` (the emulated firmware's
:class:`~pfpa_blocks.rig.transport.LockstepTransport`) there are no threads. Whenever the
caller waits, the rig itself reads the link, one device tick per read, processes the
frames, and sends its heartbeat every ``heartbeat_s`` of the *simulated* clock; every
deadline (``timeout``, ``stall_s``, ``live_period_s``) is on that clock too. The host and
the twin then advance in lock-step: the same commands give the same ticks, frames and
log, whatever the computer's load. A wall-clock backstop (:data:`SIMULATED_BACKSTOP_S`)
fails a wait whose simulated deadline does not come (a twin that stopped ticking) with a
:class:`RigTimeout` saying so.
"""
from __future__ import annotations

import math
import numbers
import threading
import time

from .. import __version__
from ..sim import excitation
from ..model.params import FilterParams, PlantParams, Trajectory
from . import protocol as P
from .log import LinkStats, RunLog
from .results import RigResult, rig_result
from .transport import SerialTransport, Transport, TransportClosed
from .valve_pwm import VALVE_COUNTS_NONE, applied_command

#: USB VID:PID of boards the firmware runs on (or of their USB-serial bridges).
MEGA_USB_IDS = {
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2A03, 0x0010): "Arduino Mega 2560 (arduino.org)",
    (0x2A03, 0x0042): "Arduino Mega 2560 R3 (arduino.org)",
    (0x1A86, 0x7523): "CH340 USB-serial (Mega clone)",
    (0x1A86, 0x5523): "CH341 USB-serial (Mega clone)",
    (0x10C4, 0xEA60): "CP210x USB-serial (Mega clone)",
    (0x0403, 0x6001): "FTDI FT232 USB-serial (Mega clone / early Mega)",
}


# --- errors ------------------------------------------------------------------------------

class RigError(RuntimeError):
    """Base class of the rig's errors."""


class RigNotFound(RigError):
    """No board found (the message lists the ports seen)."""


class FirmwareVersionError(RigError):
    """The firmware speaks another protocol version (the message names both)."""


class LinkLost(RigError, ConnectionError):
    """The serial link closed or stopped delivering data."""


class RigTimeout(RigError, TimeoutError):
    """No answer (or no telemetry) within the time allowed."""


class ParamsRejected(RigError, ValueError):
    """The firmware rejected a parameter set; ``reason``, ``field``, ``value`` say why."""

    def __init__(self, message, reason=None, field=None, value=None):
        super().__init__(message)
        self.reason, self.field, self.value = reason, field, value


class RunIncomplete(RigError):
    """A run ended before its duration. Every sample received is in ``result`` (and in
    the log on disk, marked incomplete); ``reason`` says what happened."""

    def __init__(self, message, reason, result, log_path=None):
        super().__init__(message)
        self.reason, self.result, self.log_path = reason, result, log_path


# --- ports ---------------------------------------------------------------------------------

def list_ports(comports=None) -> list[dict]:
    """Serial ports seen, each ``{"device", "description", "vid", "pid", "board"}``;
    ``board`` is the matching :data:`MEGA_USB_IDS` name or None."""
    if comports is None:
        from serial.tools import list_ports as _lp
        comports = _lp.comports
    out = []
    for p in comports():
        vid, pid = getattr(p, "vid", None), getattr(p, "pid", None)
        out.append({"device": p.device, "description": getattr(p, "description", ""),
                    "vid": vid, "pid": pid, "board": MEGA_USB_IDS.get((vid, pid))})
    return out


def find_mega(comports=None) -> str:
    """The device name of the first attached MEGA (or clone); raises :class:`RigNotFound`."""
    ports = list_ports(comports)
    boards = [p for p in ports if p["board"]]
    if not boards:
        seen = ", ".join(f"{p['device']} ({p['vid'] or 0:04x}:{p['pid'] or 0:04x})"
                         for p in ports) or "none"
        raise RigNotFound("no Arduino MEGA 2560 found by USB VID:PID (ports seen: "
                          f"{seen}); pass port='/dev/ttyACM0' (or COMx) explicitly, or "
                          "use connect('sim') / connect('fil') without a board")
    return boards[0]["device"]


# --- parameters ----------------------------------------------------------------------------

def _check_message(message: str, values: dict, defaults: dict) -> dict:
    """``defaults`` updated with ``values``, as the firmware reads them, validated with its
    own ranges and rules (:func:`~pfpa_blocks.rig.protocol.validate_message`)."""
    fields = P.BY_NAME[message].fields
    known = {f.name for f in fields}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown {message} fields {sorted(unknown)}; allowed: {sorted(known)}")
    out = {**defaults, **values}
    for f in fields:
        items = out[f.name] if f.count > 1 else (out[f.name],)
        if f.count > 1 and len(items) != f.count:
            raise ValueError(f"{f.name} has {len(items)} values; it takes {f.count}")
        clean = []
        for v in items:
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"{f.name}={v!r} is not a number (allowed range "
                                 f"[{f.lo:g}, {f.hi:g}] {f.unit})") from None
            if f.ctype != "f32" and math.isfinite(fv) and fv != int(fv):
                raise ValueError(f"{f.name}={v!r} must be an integer in [{f.lo:g}, {f.hi:g}]")
            if f.ctype == "f32" or not math.isfinite(fv):
                clean.append(fv)
            else:   # exact beyond 2^53 (the chirp's 64-bit phase coefficients)
                clean.append(int(v) if isinstance(v, numbers.Integral) else int(fv))
        out[f.name] = tuple(clean) if f.count > 1 else clean[0]
    verdict = P.validate_message(message, out)
    if verdict.result != P.ACK_RESULTS["OK"]:
        name = fields[verdict.field].name
        raise ParamsRejected(P.describe_rejection(out, verdict, message),
                             _ACK_NAMES[verdict.result], name, out[name])
    return out


def check_set_params(values: dict) -> dict:
    """Validate a SET_PARAMS dict on the host, with the firmware's own rules.

    Returns the complete dict (defaults filled in). Raises :class:`ParamsRejected` (a
    ValueError) naming the field, its value and the allowed range or the rule between
    fields it breaks (:func:`~pfpa_blocks.rig.protocol.validate_set_params`: the firmware
    would reject the same set, with the same reason and field).
    """
    return _check_message("SET_PARAMS", values, P.set_params_defaults())


def check_set_excitation(values: dict) -> dict:
    """Validate a SET_EXCITATION dict on the host, as :func:`check_set_params` does a
    SET_PARAMS one (the same rule table, :data:`~pfpa_blocks.rig.protocol.RULES`)."""
    return _check_message("SET_EXCITATION", values, P.set_excitation_defaults())


def check_open_loop_run(program, values: dict, plant, duration: float) -> dict:
    """Refuse, before START, an open-loop program that would leave the stroke or exceed
    the pressure limit, or that the firmware cannot run.

    :func:`pfpa_blocks.sim.excitation.check_excitation` simulates ``program`` from rest,
    vented, on ``plant`` (default the paper's) against the run's limits (SET_PARAMS
    ``x_max``, ``p_max``); the program must fit SET_EXCITATION
    (:func:`~pfpa_blocks.rig.protocol.excitation_fields`, :func:`check_set_excitation`).
    Each refusal is a ValueError naming the program's field.

    Returns
    -------
    dict
        The log's metadata: ``excitation`` (``program.to_dict()``, read back by
        :func:`pfpa_blocks.ident.identify.read_experiment`) and ``Ts`` [s].
    """
    if not isinstance(program, tuple(excitation.EXCITATIONS.values())):
        raise ValueError(f"excitation={program!r} is not a program of "
                         f"{sorted(excitation.EXCITATIONS)} (pfpa_blocks.sim.excitation)")
    check_set_excitation(P.excitation_fields(program))
    plant = PlantParams() if plant is None else plant
    excitation.check_excitation(program, plant, duration,
                                x_limit=min(float(values["x_max"]), plant.x_max),
                                p_limit=float(values["p_max"]), Ts=1.0 / P.TICK_HZ)
    return {"excitation": program.to_dict(), "Ts": 1.0 / P.TICK_HZ}


def _controller_id(controller) -> int:
    if isinstance(controller, int) and controller in P.CONTROLLERS.values():
        return controller
    name = str(controller).upper()
    if name not in P.CONTROLLERS:
        raise ValueError(f"controller={controller!r} is outside the allowed values "
                         f"{sorted(c.lower() for c in P.CONTROLLERS)}")
    return P.CONTROLLERS[name]


def run_params(controller="pidsmc", trajectory=None, gains=None, plant=None, filt=None,
               **overrides) -> dict:
    """The SET_PARAMS values for a run (package dataclasses -> firmware fields)."""
    trajectory = Trajectory() if trajectory is None else trajectory
    filt = FilterParams() if filt is None else filt
    values = P.set_params_from(plant=plant, gains=gains, filt=filt, trajectory=trajectory)
    values["controller"] = _controller_id(controller)
    values.update(overrides)
    return check_set_params(values)


#: Longest run [s] :meth:`Rig.run` accepts.
MAX_RUN_S = 3600.0


def check_run_duration(duration) -> None:
    """Raise ValueError unless ``duration`` [s] is a number in (0, MAX_RUN_S]."""
    if not (isinstance(duration, (int, float)) and math.isfinite(duration)
            and 0 < duration <= MAX_RUN_S):
        raise ValueError(f"duration={duration!r} is outside the allowed range "
                         f"(0, {MAX_RUN_S:g}] s")


_ACK_NAMES = P.ACK_NAMES
_START_HINTS = {
    "UNSAFE": ": the position is outside [x_min, x_max], the potentiometer reads its raw "
              "code 0 or 1023 (a broken wire, or a pot out of its travel: check its mounting "
              "and pos_offset) or the pressure is above p_max; check the sensors and the "
              "limits sent",
    "NO_PARAMS": ": upload a parameter set first (Rig.set_params or Rig.run)",
    "NO_EXCITATION": ": upload an excitation program first (Rig.set_excitation, or "
                     "Rig.run('open', excitation=program))",
    "MODEL_NOT_COMPILED": ": the firmware's SMC/PIDSMC tables are compiled for one plant "
                          "model and sensor calibration; send those, or compile yours: "
                          "python firmware/tools/gen_model_tables.py --model my_rig.json, "
                          "re-flash, and run with load_rig_model('my_rig.json')",
}
_ERROR_NAMES = {v: k for k, v in P.ERROR_CODES.items()}
_LATCHED = ("HB_TIMEOUT", "OVERPRESSURE", "POS_RANGE", "OVERRUN")


# --- the recorder of one run ---------------------------------------------------------------

#: Wall-clock time [s] a wait on simulated time may take beyond its simulated deadline
#: paced at the link's speed: past it the twin is not ticking (RigTimeout).
SIMULATED_BACKSTOP_S = 30.0


class _Recorder:
    """Collects the RUNNING telemetry of one run (reader-thread side)."""

    def __init__(self, n_samples: int, log: RunLog | None, valve_null: float,
                 valve_span: float, clock=time.monotonic):
        self.n_samples = n_samples
        self.log = log
        self.valve_null, self.valve_span = valve_null, valve_span
        self.cols = {k: [] for k in ("seq", "tick", "t", "x", "p", "xd", "u", "flags")}
        self.tick0 = None
        self.last_tick = None
        self.missing_ticks = 0
        self.tx_dropped = 0
        self.ended = None          # None while running; else "done" or a fault description
        self.event = threading.Event()
        self.clock = clock
        self.last_arrival = clock()

    def on_telemetry(self, seq: int, t: dict) -> None:
        if self.ended is not None:
            return
        flags = int(t["flags"])
        running = bool(flags & (1 << P.FLAGS["RUNNING"]))
        if self.tick0 is None:
            if not running:
                return
            # the frame says which controller tick k since START it reports: frames lost
            # right after START shift nothing (t = k * 1 ms), they are counted as missing
            k = int(t["run_tick"])
            self.tick0 = int(t["tick"]) - k
            self.missing_ticks += k
            self.last_tick = int(t["tick"])
        tick = int(t["tick"])
        if not running:
            latched = [n for n in _LATCHED if flags & (1 << P.FLAGS[n])]
            self.ended = ("firmware stopped the run: " + ", ".join(latched)) if latched else \
                "firmware stopped the run (RUNNING cleared)"
            self.event.set()
            return
        if self.last_tick is not None and tick - self.last_tick > 1:
            self.missing_ticks += tick - self.last_tick - 1
        self.last_tick = tick
        if flags & (1 << P.FLAGS["TX_DROPPED"]):
            self.tx_dropped += 1
        ts = (tick - self.tick0) * 1e-3
        c = self.cols
        c["seq"].append(seq)
        c["tick"].append(tick)
        c["t"].append(ts)
        c["x"].append(t["x"])
        c["p"].append(t["p"])
        c["xd"].append(t["xd"])
        c["u"].append(t["u"])
        c["flags"].append(flags)
        if self.log is not None:
            counts = int(t["valve_counts"])
            u_valve = math.nan if counts == VALVE_COUNTS_NONE else \
                applied_command(counts, self.valve_null, self.valve_span)
            self.log.append(seq, tick, ts, t["x"], t["p"], t["xd"], t["u"], counts, u_valve,
                            flags, t["isr_cycles"])
        self.last_arrival = self.clock()
        if tick - self.tick0 + 1 >= self.n_samples:
            self.ended = "done"
            self.event.set()

    @property
    def samples(self) -> int:
        return len(self.cols["flags"])   # the last list appended per sample


# --- the rig -------------------------------------------------------------------------------

class Rig:
    """A PFPA rig running the pfpa_rig firmware, over any byte transport.

    Parameters
    ----------
    port : str, optional
        ``"auto"`` (default: find a MEGA by USB VID:PID), a device name
        (``/dev/ttyACM0``, ``COM3``, a pty) or a pyserial URL. Ignored with ``transport``.
    transport : Transport, optional
        An already open byte transport (the emulator and the tests use this).
    baud : int
        Line rate (default the firmware's 1,000,000 Bd).
    timeout : float
        Time [s] to wait for an answer to a command (and for HELLO at connect: a real
        board resets when the port opens and its bootloader takes ~1-2 s).
    heartbeat_s : float
        Heartbeat period [s], in (0, 0.1] (the firmware's default timeout is 0.25 s).
    stall_s : float
        A run fails with :class:`LinkLost` if no telemetry arrives for this long [s].
    connect : bool
        Handshake now (default). Otherwise call :meth:`open`.
    """

    kind = "serial"

    def __init__(self, port: str | None = "auto", *, transport: Transport | None = None,
                 baud: int = P.BAUD, timeout: float = 3.0, heartbeat_s: float = 0.05,
                 stall_s: float = 1.0, connect: bool = True):
        if not (isinstance(heartbeat_s, (int, float)) and 0 < heartbeat_s <= 0.1):
            raise ValueError(f"heartbeat_s={heartbeat_s!r} is outside the allowed range (0, 0.1] s")
        if not (isinstance(timeout, (int, float)) and 0 < timeout <= 60):
            raise ValueError(f"timeout={timeout!r} is outside the allowed range (0, 60] s")
        if not (isinstance(stall_s, (int, float)) and 0 < stall_s <= 60):
            raise ValueError(f"stall_s={stall_s!r} is outside the allowed range (0, 60] s")
        self.port, self.baud, self.timeout = port, baud, float(timeout)
        self.heartbeat_s, self.stall_s = float(heartbeat_s), float(stall_s)
        self._transport = transport
        self.hello: dict | None = None
        self.stats = LinkStats()          # whole-connection counters
        self.errors: list[dict] = []      # ERROR frames received
        self.last_telemetry: dict | None = None
        self.valve_safe_confirmed = False
        self._decoder = P.StreamDecoder()
        self._tx_seq = 0
        self._rx_seq = None
        self._wlock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: list = []
        self._recorder: _Recorder | None = None
        self._link_error: Exception | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._telemetry_count = 0
        self._opened = False
        #: set False to stop sending heartbeats (tests the firmware's heartbeat timeout)
        self.heartbeat_enabled = True
        self._next_heartbeat = 0.0     # simulated time: when the next heartbeat is due [s]
        if connect:
            self.open()

    # -- connection -------------------------------------------------------------------
    @property
    def transport(self) -> Transport | None:
        """The byte transport the rig talks over (:mod:`pfpa_blocks.rig.transport`; None
        until :meth:`open` when none was given). Bytes written to it bypass the rig's
        frame numbering and write lock: it is there to inspect the link or inject raw
        frames (tests, diagnostics), not to send commands."""
        return self._transport

    def _make_transport(self) -> Transport:
        port = self.port
        if port in (None, "auto"):
            port = find_mega()
            self.port = port
        return SerialTransport(port, self.baud)

    @property
    def simulated(self) -> bool:
        """True when the link runs on simulated time (see the module docstring)."""
        return getattr(self._transport, "clock", None) is not None

    def now(self) -> float:
        """The rig's clock [s]: the link's simulated time, else ``time.monotonic()``."""
        clock = getattr(self._transport, "clock", None)
        return time.monotonic() if clock is None else clock

    def open(self) -> "Rig":
        """Open the transport, start the reader and heartbeat threads (none on simulated
        time: the waits advance the link), and handshake."""
        if self._opened:
            return self
        if self._transport is None:
            self._transport = self._make_transport()
        self._opened = True
        self._stop.clear()
        self._threads = [] if self.simulated else [
            threading.Thread(target=self._reader, daemon=True, name="rig-reader"),
            threading.Thread(target=self._heartbeat, daemon=True, name="rig-heartbeat")]
        self._next_heartbeat = self.now() + self.heartbeat_s
        for th in self._threads:
            th.start()
        try:
            self.handshake()
        except BaseException:
            self.close(stop_first=False)
            raise
        return self

    def handshake(self) -> dict:
        """Ask for HELLO until it comes (up to ``timeout``); check the protocol version.

        Raises :class:`FirmwareVersionError` naming both versions, :class:`RigTimeout`.
        """
        deadline = self.now() + self.timeout
        hello = None
        while hello is None:
            seq = self._send("HELLO_REQ")
            left = deadline - self.now()
            if left <= 0:
                break
            hello = self._wait_reply(lambda f: f.type_id == P.BY_NAME["HELLO"].type_id,
                                     min(0.25, left), seq=None)
        if hello is None:
            raise RigTimeout(f"no HELLO from {self.describe()} within {self.timeout:g} s: is the "
                             "pfpa_rig firmware flashed (make -C firmware upload) and the port right?")
        h = hello.fields()
        self.hello = h
        if h["protocol_version"] != P.PROTOCOL_VERSION:
            raise FirmwareVersionError(
                f"{self.describe()} runs firmware {h['fw_major']}.{h['fw_minor']}.{h['fw_patch']} "
                f"speaking protocol version {h['protocol_version']}, but this host "
                f"(pfpa_blocks {_package_version()}) speaks protocol version "
                f"{P.PROTOCOL_VERSION}: flash the firmware of this package "
                f"(firmware {'.'.join(map(str, P.FIRMWARE_VERSION))}, protocol "
                f"{P.PROTOCOL_VERSION}) with `make -C firmware upload PORT={self._upload_port()}` "
                "or the Arduino IDE")
        if h["set_params_len"] != P.BY_NAME["SET_PARAMS"].size:
            raise FirmwareVersionError(
                f"firmware SET_PARAMS is {h['set_params_len']} B, host's is "
                f"{P.BY_NAME['SET_PARAMS'].size} B although both claim protocol version "
                f"{P.PROTOCOL_VERSION}: rebuild and flash the firmware from this package")
        return h

    def _upload_port(self) -> str:
        """The port to name in the upload command (a serial port, else a placeholder)."""
        port = getattr(self._transport, "name", None) or self.port
        return port if isinstance(port, str) and port.startswith(("/dev/", "COM")) \
            else "/dev/ttyACM0"

    @property
    def firmware_version(self) -> str | None:
        """``"major.minor.patch"`` from HELLO."""
        h = self.hello
        return None if h is None else f"{h['fw_major']}.{h['fw_minor']}.{h['fw_patch']}"

    def describe(self) -> str:
        return f"{self.kind} rig on {getattr(self._transport, 'name', self.port)}"

    def __repr__(self) -> str:
        state = f"firmware {self.firmware_version}" if self.hello else "not connected"
        return f"<{type(self).__name__}: {self.describe()}, {state}>"

    def close(self, stop_first: bool = True) -> None:
        """Stop the controller (valve to its safe state), then close the link. Idempotent."""
        if not self._opened:
            return
        if stop_first and self._link_error is None:
            try:
                self.stop(timeout=min(self.timeout, 1.0))
                self.valve_safe_confirmed = self._wait_safe_valve(0.5)
            except RigError:
                self._emergency_stop()
        elif stop_first:
            self._emergency_stop()
        self._stop.set()
        try:
            self._transport.close()
        finally:
            for th in self._threads:
                if th is not threading.current_thread():
                    th.join(timeout=2.0)
            self._opened = False

    def __enter__(self) -> "Rig":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- sending and waiting ------------------------------------------------------------
    def _send(self, name: str, values: dict | None = None) -> int:
        self._check_link()
        with self._wlock:
            seq = self._tx_seq
            self._tx_seq = (self._tx_seq + 1) & 0xFFFF
            frame = P.encode(name, seq, values)
            try:
                self._transport.write(frame)
            except TransportClosed as exc:
                self._link_error = exc
                raise LinkLost(f"{self.describe()}: link closed ({exc})") from exc
        return seq

    def _emergency_stop(self) -> None:
        """Send STOP without waiting, whatever state the link is in (best effort; the
        firmware's heartbeat timeout vents anyway once the heartbeats stop)."""
        try:
            with self._wlock:
                seq = self._tx_seq
                self._tx_seq = (self._tx_seq + 1) & 0xFFFF
                self._transport.write(P.encode("STOP", seq))
        except Exception:  # noqa: BLE001 - best effort by definition
            pass

    def _check_link(self) -> None:
        if self._link_error is not None:
            raise LinkLost(f"{self.describe()}: link lost ({self._link_error})")

    def _wait_for(self, ready, timeout: float):
        """``ready()``'s first true value within ``timeout`` [s of :meth:`now`], or None.

        With threads, ``ready`` is evaluated under ``self._cond`` each time the reader
        notifies; on simulated time each evaluation is followed by one tick of the link
        (:meth:`_step`), so the wait takes exactly the ticks it needs.
        """
        deadline = self.now() + timeout
        if not self.simulated:
            with self._cond:
                while True:
                    value = ready()
                    if value:
                        return value
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return None
                    self._cond.wait(left)
        speed = getattr(self._transport, "speed", None) or 0.0
        wall_limit = time.monotonic() + SIMULATED_BACKSTOP_S + \
            (timeout / speed if speed else 0.0)
        while True:
            value = ready()
            if value:
                return value
            if self.now() >= deadline:
                return None
            if time.monotonic() > wall_limit:
                raise RigTimeout(
                    f"{self.describe()}: the link's simulated clock did not reach its "
                    f"deadline ({timeout:g} s) within {SIMULATED_BACKSTOP_S:g} s of wall time "
                    f"(at {self.now():.3f} s simulated): the twin is not ticking")
            self._step()

    def _step(self) -> None:
        """Simulated time: one tick of the link (read and process what it sent), and the
        heartbeat when it is due on the link's clock."""
        if self._link_error is not None:
            return
        self._read_once()
        if self._link_error is None and self.now() >= self._next_heartbeat:
            self._next_heartbeat += self.heartbeat_s
            if self.heartbeat_enabled:
                self._send_heartbeat()

    def _wait_reply(self, match, timeout: float, seq=None):
        def ready():
            for i, fr in enumerate(self._replies):
                if match(fr):
                    return self._replies.pop(i)
            if self._link_error is not None:
                raise LinkLost(f"{self.describe()}: link lost ({self._link_error})")
            return None
        return self._wait_for(ready, timeout)

    def _command(self, name: str, values: dict | None = None, timeout: float | None = None,
                 attempts: int = 3, ok_on_retry: tuple = ()) -> dict:
        """Send a command and return its ACK fields (any result).

        A lost frame or ACK (a damaged link) is retried: SET_PARAMS replaces the whole set
        and STOP while stopped changes nothing; START while running answers BUSY and the
        run goes on, so a START whose ACK was lost is retried with ``ok_on_retry=
        ("BUSY",)``: on a retry those results count as OK.
        """
        type_id = P.BY_NAME[name].type_id
        ack_id = P.BY_NAME["ACK"].type_id
        wait = (self.timeout if timeout is None else timeout) / attempts
        for attempt in range(attempts):
            seq = self._send(name, values)

            def is_ack(f, seq=seq):
                if f.type_id != ack_id:
                    return False
                try:
                    a = f.fields()
                except P.ProtocolError:
                    return False
                return a["cmd_type"] == type_id and a["cmd_seq"] == seq
            fr = self._wait_reply(is_ack, wait)
            if fr is not None:
                ack = fr.fields()
                if attempt and _ACK_NAMES.get(ack["result"]) in ok_on_retry:
                    ack["result"] = P.ACK_RESULTS["OK"]
                return ack
        raise RigTimeout(f"no ACK to {name} from {self.describe()} after {attempts} attempts "
                         f"within {wait * attempts:g} s")

    def _wait_safe_valve(self, timeout: float) -> bool:
        safe = 1 << P.FLAGS["SAFE_VALVE"]
        n0 = self._telemetry_count

        def ready():
            t = self.last_telemetry
            return t is not None and self._telemetry_count > n0 and bool(t["flags"] & safe)
        return bool(self._wait_for(ready, timeout))

    # -- threads ------------------------------------------------------------------------
    def _reader(self) -> None:
        try:
            self._read_loop()
        except Exception as exc:  # noqa: BLE001 - e.g. the disk is full: say so, stop the run
            self._link_error = RigError(f"the reader thread failed: {type(exc).__name__}: {exc}")
            with self._cond:
                self._cond.notify_all()
            rec = self._recorder
            if rec is not None:
                rec.event.set()

    def _read_loop(self) -> None:
        while not self._stop.is_set() and self._read_once():
            pass

    def _read_once(self) -> bool:
        """Read the link once (up to 50 ms) and process what came; False once it closed."""
        try:
            data = self._transport.read(0.05)
        except TransportClosed as exc:
            if not self._stop.is_set():
                self._link_error = exc
            with self._cond:
                self._cond.notify_all()
            rec = self._recorder
            if rec is not None:
                rec.event.set()
            return False
        if data and not self.simulated:
            self._process(data)
        elif data:
            try:
                self._process(data)
            except Exception as exc:  # noqa: BLE001 - as the reader thread reports it
                self._link_error = RigError(f"processing the link's data failed: "
                                            f"{type(exc).__name__}: {exc}")
                rec = self._recorder
                if rec is not None:
                    rec.event.set()
                return False
        return True

    def _process(self, data: bytes) -> None:
        """Decode bytes from the link: telemetry to the recorder, errors, replies."""
        telemetry_id = P.BY_NAME["TELEMETRY"].type_id
        error_id = P.BY_NAME["ERROR"].type_id
        frames = self._decoder.feed(data)
        d = self._decoder
        self.stats.crc_errors, self.stats.length_errors = d.crc_errors, d.length_errors
        self.stats.discarded_bytes = d.discarded
        rec = self._recorder
        notify = False
        for fr in frames:
            if fr.type_id < 0x80:
                self.stats.protocol_errors += 1   # a host->fw type coming back: not ours
                continue
            gap = 0
            if self._rx_seq is not None:
                gap = (fr.seq - self._rx_seq - 1) & 0xFFFF
                self.stats.seq_gaps += gap
            self._rx_seq = fr.seq
            try:
                fields = fr.fields()
            except P.ProtocolError:
                self.stats.protocol_errors += 1
                continue
            if fr.type_id == telemetry_id:
                self.last_telemetry = fields
                self._telemetry_count += 1
                if rec is not None:
                    rec.on_telemetry(fr.seq, fields)
                notify = True
            elif fr.type_id == error_id:
                err = {"code": _ERROR_NAMES.get(fields["code"], fields["code"]),
                       "detail": fields["detail"], "tick": fields["tick"]}
                self.errors.append(err)
                self.stats.fw_errors.append(err)
            else:
                with self._cond:
                    self._replies.append(fr)
                    del self._replies[:-64]
                notify = True
        if rec is not None and rec.log is not None and (
                not self.simulated or rec.samples % 256 == 0):
            rec.log.flush()     # simulated time: every 256 ticks (the run's end flushes too)
        if notify:
            with self._cond:
                self._cond.notify_all()

    #: Firmware ticks (telemetry) that must pass between two heartbeats of the thread, or
    #: None: a simulated firmware slower than real time (the FIL on a busy computer) is
    #: then not flooded with heartbeats its RX buffer cannot take.
    heartbeat_min_ticks: int | None = None

    def _heartbeat(self) -> None:
        last = None
        while not self._stop.wait(self.heartbeat_s):
            if self._link_error is not None:
                return
            if not self.heartbeat_enabled:
                continue
            t = self.last_telemetry
            tick = None if t is None else int(t["tick"])
            if (self.heartbeat_min_ticks is not None and last is not None and tick is not None
                    and (tick - last) & 0xFFFFFFFF < self.heartbeat_min_ticks):
                continue
            last = tick
            if not self._send_heartbeat():
                return

    def _send_heartbeat(self) -> bool:
        """Send one HEARTBEAT (``host_ms``: the rig's clock); False if the link is gone."""
        try:
            self._send("HEARTBEAT", {"host_ms": int(self.now() * 1000) & 0xFFFFFFFF})
        except (LinkLost, RigError):
            return False
        return True

    # -- commands -----------------------------------------------------------------------
    def set_params(self, values: dict | None = None, check: bool = True) -> dict:
        """Upload a complete parameter set (missing fields take their defaults).

        With ``check`` (default) the values are validated here first (ValueError naming
        the field and range). The firmware validates again; its rejection raises
        :class:`ParamsRejected` with the reason and the field. Returns the values sent.
        """
        vals = check_set_params(values or {}) if check else {**P.set_params_defaults(), **(values or {})}
        return self._upload("SET_PARAMS", vals, "parameters", "parameter set")

    def set_excitation(self, program, check: bool = True) -> dict:
        """Upload the OPEN mode's excitation program (only while stopped).

        ``program`` is a program of :data:`pfpa_blocks.sim.excitation.EXCITATIONS` (sent as
        :func:`~pfpa_blocks.rig.protocol.excitation_fields`) or a dict of SET_EXCITATION
        values. Validation and rejection as :meth:`set_params`. Returns the values sent.
        """
        vals = dict(program) if isinstance(program, dict) else P.excitation_fields(program)
        vals = check_set_excitation(vals) if check else {**P.set_excitation_defaults(), **vals}
        return self._upload("SET_EXCITATION", vals, "excitation program", "program")

    def _upload(self, message: str, vals: dict, what: str, kept: str) -> dict:
        ack = self._command(message, vals)
        if ack["result"] != P.ACK_RESULTS["OK"]:
            reason = _ACK_NAMES.get(ack["result"], f"code {ack['result']}")
            fld, fields = ack["field"], P.BY_NAME[message].fields
            if fld != P.NO_FIELD and fld < len(fields):
                f = fields[fld]
                why = P.describe_rejection(vals, P.Verdict(ack["result"], fld), message)
                raise ParamsRejected(f"firmware rejected the {what}: {why}; the previous "
                                     f"{kept} stays active", reason, f.name, vals.get(f.name))
            raise ParamsRejected(f"firmware rejected the {what}: {reason}; the previous "
                                 f"{kept} stays active", reason)
        return vals

    def link_status(self, timeout: float | None = None) -> dict:
        """The firmware's link counters (LINK_STATUS fields; see docs/protocol.md).

        Raises :class:`RigTimeout` when no answer comes within ``timeout`` (default the
        rig's) over three requests.
        """
        timeout = self.timeout if timeout is None else timeout
        status_id = P.BY_NAME["LINK_STATUS"].type_id
        with self._cond:    # an answer to an earlier, repeated request is stale now
            self._replies[:] = [f for f in self._replies if f.type_id != status_id]
        for _ in range(3):
            self._send("LINK_STATUS_REQ")
            fr = self._wait_reply(lambda f: f.type_id == status_id, timeout / 3)
            if fr is not None:
                return fr.fields()
        raise RigTimeout(f"no LINK_STATUS from {self.describe()} within {timeout:g} s")

    def _link_status_or_none(self) -> dict | None:
        try:
            return self.link_status(timeout=min(self.timeout, 0.5))
        except RigError:
            return None     # a diagnostic: a run never fails for want of it

    def start(self) -> None:
        """Start the loaded controller (raises :class:`RigError` with the reason if refused)."""
        ack = self._command("START", ok_on_retry=("BUSY",))
        if ack["result"] != P.ACK_RESULTS["OK"]:
            reason = _ACK_NAMES.get(ack["result"], f"code {ack['result']}")
            t = self.last_telemetry or {}
            hint = _START_HINTS.get(reason, "")
            raise RigError(f"firmware refused START: {reason} (x={t.get('x', float('nan')) * 1e3:.3f} mm, "
                           f"P={t.get('p', float('nan')) * 1e-3:.1f} kPa){hint}")

    def stop(self, timeout: float | None = None) -> None:
        """Stop the controller: the valve goes to its safe (vent) state."""
        ack = self._command("STOP", timeout=timeout)
        if ack["result"] != P.ACK_RESULTS["OK"]:
            raise RigError(f"firmware refused STOP: {_ACK_NAMES.get(ack['result'], ack['result'])}")

    def read_telemetry(self, timeout: float | None = None) -> dict:
        """The next telemetry frame's fields (waits up to ``timeout`` [s], default the
        rig's ``stall_s``: the FIL's is longer, a busy computer slows its simulation)."""
        timeout = self.stall_s if timeout is None else timeout
        n0 = self._telemetry_count

        def ready():
            if self._telemetry_count != n0:
                return dict(self.last_telemetry)
            self._check_link()
            return None
        t = self._wait_for(ready, timeout)
        if t is None:
            raise RigTimeout(f"no telemetry from {self.describe()} within {timeout:g} s")
        return t

    # -- experiments --------------------------------------------------------------------
    def run(self, controller="pidsmc", trajectory=None, duration: float = 10.0, *, gains=None,
            plant=None, filt=None, out=None, live=None, live_period_s: float = 0.2,
            meta: dict | None = None, excitation=None, rest_s: float = 1.0,
            **overrides) -> RigResult:
        """Run one experiment and return it as a simulation-like result.

        Parameters
        ----------
        controller : str
            ``"smc"``, ``"pidsmc"``, ``"pid"``, or ``"open"``: open loop, the valve driven
            by ``excitation`` (:func:`check_open_loop_run` refuses a program before
            START; after ``rest_s`` [s] of ticks at rest, vented, it starts from tick 0).
        trajectory : Trajectory, optional
            The sinusoidal reference (default 0.5 Hz, 8.255 mm about 12.7 mm).
        duration : float
            Length [s], in (0, 3600]; ``round(duration * 1000) + 1`` ticks are recorded
            (t = 0 .. duration, like :func:`pfpa_blocks.sim.simulate`).
        gains, plant, filt : optional
            Package dataclasses (:class:`~pfpa_blocks.model.params.PIDSMCGains`, ...)
            translated into SET_PARAMS fields; any field can be overridden by keyword.
            For ``"open"``, ``plant`` is the model :func:`check_open_loop_run` simulates.
        out : path-like, optional
            CSV log (with a JSON sidecar); every sample is written as it arrives.
        live : callable, optional
            ``live(result_so_far)`` called every ``live_period_s`` during the run
            (see :class:`pfpa_blocks.rig.live.LivePlot`).

        Returns
        -------
        RigResult
            Outputs ``x``, ``xd``, ``u``, ``p``; ``.stats`` counts what the link lost.

        Raises
        ------
        RunIncomplete
            The run ended early (firmware fault, link lost, stalled, Ctrl-C): the samples
            received are in ``exc.result`` and in the log, marked incomplete.
        """
        check_run_duration(duration)
        n_samples = int(round(duration * P.TICK_HZ)) + 1
        values, header = self._load_run(controller, trajectory, duration, excitation, rest_s,
                                        dict(gains=gains, plant=plant, filt=filt, **overrides))
        header.update(samples_expected=n_samples, **(meta or {}))
        log = RunLog(out, header) if out is not None else None
        rec = _Recorder(n_samples, log, values["valve_null"], values["valve_span"], self.now)
        stats0 = LinkStats(**{k: getattr(self.stats, k) for k in
                              ("seq_gaps", "crc_errors", "length_errors", "discarded_bytes",
                               "protocol_errors")})
        n_err0 = len(self.errors)
        fw0 = self._link_status_or_none()
        self._recorder = rec
        reason = None
        cause: BaseException | None = None
        try:
            self.start()
            reason = self._await_run(rec, values, header, live, live_period_s)
        except KeyboardInterrupt as exc:
            reason, cause = f"interrupted (Ctrl-C) after {rec.samples} samples", exc
        except Exception as exc:  # noqa: BLE001 - whatever it was, the samples are kept
            reason, cause = f"{type(exc).__name__}: {exc}", exc
        finally:
            self._recorder = None
            if reason is None and rec.ended != "done":
                reason = f"run ended after {rec.samples} samples"
            stats = self._stop_run(rec, stats0, n_err0, fw0)
            complete = rec.ended == "done" and reason is None
            if log is not None:
                log.finish(complete, stats, reason if not complete else None,
                           samples=rec.samples)
        result = self._partial_result(rec, values, header, complete=complete, stats=stats,
                                      log_path=str(out) if out is not None else None)
        if live is not None and complete:
            live(result)   # the final picture
        if not complete:
            where = f"; the {rec.samples} samples received are in {out} (marked incomplete)" \
                if out is not None else f"; the {rec.samples} samples received are in exc.result"
            raise RunIncomplete(f"run incomplete: {reason} ({stats.summary()}){where}",
                                reason, result, out) from cause
        return result

    def _await_run(self, rec, values, header, live, live_period_s: float) -> str | None:
        """Wait for the run's last sample, feeding ``live`` every ``live_period_s`` [s];
        the reason it ended early (a stall, a lost link, a firmware trip), None if not."""
        rec.last_arrival = self.now()
        next_live = self.now() + live_period_s
        while not self._wait_for(rec.event.is_set, 0.02):
            now = self.now()
            if self._link_error is not None:
                break
            if now - rec.last_arrival > self.stall_s:
                return (f"link stalled: no telemetry for {self.stall_s:g} s after "
                        f"{rec.samples} samples")
            if live is not None and now >= next_live:
                next_live = now + live_period_s
                live(self._partial_result(rec, values, header, complete=False))
        if self._link_error is not None and rec.ended is None:
            return f"link lost after {rec.samples} samples: {self._link_error}"
        if rec.ended not in (None, "done"):
            return rec.ended
        return None

    def _stop_run(self, rec, stats0, n_err0: int, fw0) -> LinkStats:
        """Stop the firmware (or vent it by the emergency path when the link is gone) and
        return the run's link statistics, the firmware's counters included."""
        if self._link_error is None:
            try:
                self.stop(timeout=min(self.timeout, 1.0))
            except RigError:
                self._emergency_stop()
        else:
            self._emergency_stop()
        stats = self._run_stats(rec, stats0, n_err0)
        stats.firmware = _counter_difference(
            fw0, self._link_status_or_none() if self._link_error is None else None)
        return stats

    def _load_run(self, controller, trajectory, duration: float, excitation, rest_s: float,
                  params: dict) -> tuple[dict, dict]:
        """Validate and upload what a run needs, stopped: SET_PARAMS and, open loop, the
        program (then ``rest_s`` of ticks at rest). Returns the values sent and the log
        header."""
        open_loop = _controller_id(controller) == P.CONTROLLERS["OPEN"]
        if open_loop != (excitation is not None):
            raise ValueError(f"excitation={excitation!r} with controller={controller!r}: an "
                             "excitation program runs with controller='open' only, which needs one")
        values = run_params(controller, trajectory, **params)
        extra = check_open_loop_run(excitation, values, params["plant"], duration) \
            if open_loop else {}
        self._check_link()
        try:
            self.stop()
        except RigTimeout:
            pass
        self.set_params(values)
        if open_loop:
            self.set_excitation(excitation)
            self._rest_vented(rest_s)
        header = {"rig": self.kind, "port": getattr(self._transport, "name", self.port),
                  "controller": str(controller).lower(), "duration_s": float(duration),
                  "params": values, "firmware_version": self.firmware_version,
                  "protocol_version": (self.hello or {}).get("protocol_version"),
                  "host_protocol_version": P.PROTOCOL_VERSION,
                  "package_version": _package_version(), "hello": self.hello, **extra}
        return values, header

    def _rest_vented(self, seconds: float) -> None:
        """Wait ``seconds`` of firmware ticks, stopped (the valve at its safe vent), so
        that an open-loop run starts at rest."""
        if not (isinstance(seconds, (int, float)) and 0 <= seconds <= 60):
            raise ValueError(f"rest_s={seconds!r} is outside the allowed range [0, 60] s")
        # each frame within the rig's response timeout, as any other wait on it: a loaded
        # machine can hold an emulated or FIL rig's telemetry up for longer than a second
        t0 = self.read_telemetry(self.timeout)["tick"]
        while (self.read_telemetry(self.timeout)["tick"] - t0) & 0xFFFFFFFF < seconds * P.TICK_HZ:
            pass

    def _run_stats(self, rec: _Recorder, s0: LinkStats, n_err0: int) -> LinkStats:
        s = self.stats
        return LinkStats(samples=rec.samples, seq_gaps=s.seq_gaps - s0.seq_gaps,
                         missing_ticks=rec.missing_ticks,
                         crc_errors=s.crc_errors - s0.crc_errors,
                         length_errors=s.length_errors - s0.length_errors,
                         discarded_bytes=s.discarded_bytes - s0.discarded_bytes,
                         protocol_errors=s.protocol_errors - s0.protocol_errors,
                         tx_dropped_flags=rec.tx_dropped,
                         fw_errors=list(self.errors[n_err0:]))

    def _partial_result(self, rec: _Recorder, values, header, complete, stats=None,
                        log_path=None) -> RigResult:
        c = rec.cols
        n = rec.samples   # lists only grow; slice to one length (the reader may be appending)
        return rig_result([*c["t"][:n]], c["x"][:n], c["xd"][:n], c["u"][:n], c["p"][:n],
                          flags=c["flags"][:n], seq=c["seq"][:n], tick=c["tick"][:n],
                          meta=header, stats=stats, complete=complete, log_path=log_path,
                          sysname=self.kind)


def _counter_difference(before: dict | None, after: dict | None) -> dict | None:
    """The firmware's counters over a span (wrapping u32); loop_max_ms is already per span."""
    if before is None or after is None:
        return None
    out = {k: (after[k] - before[k]) & 0xFFFFFFFF for k in after if k not in ("tick", "loop_max_ms")}
    out["loop_max_ms"] = after["loop_max_ms"]
    return out


def _package_version() -> str:
    """The host package's version, as the run logs and the version-mismatch message give it."""
    return __version__
