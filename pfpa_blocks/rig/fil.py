"""Firmware in the loop: the real firmware ELF in simavr, the package's plant on its pins,
reachable through a pseudo-terminal exactly like a board (layer ``rig``).

::

    with FilProcess() as fil:             # simavr + plant running; fil.port is a pty
        with Rig(port=fil.port) as rig:   # pyserial, as with /dev/ttyACM0
            res = rig.run("pidsmc", duration=20)
    # or simply: with connect("fil") as rig: ...

Three processes: this one (the host: :class:`~pfpa_blocks.rig.Rig` over pyserial on the
pty); a *plant server* (``python -m pfpa_blocks.rig.fil serve``) owning the plant; and
the C harness ``firmware/fil/build/pfpa_fil`` (libsimavr) running the unmodified
``firmware/build/pfpa_rig.elf`` at 16 MHz. Every simulated millisecond the harness hands
the plant server the valve PWM register (OCR4A, TOP = ICR4) and waits for the two 10-bit
ADC codes of the next millisecond; the plant server decodes the PWM into the valve
command (:func:`~pfpa_blocks.rig.valve_pwm.applied_command`, ``((OCR4A + 1)/(ICR4 + 1) -
valve_null) / valve_span``, the documented RC filter and amplifier taken as ideal), advances the
package's valve + plant one tick
(:class:`~pfpa_blocks.rig._sampled_adapter.PlantTicker`, the sampled-data loop's plant),
and converts x and P to codes with a :class:`pfpa_blocks.control.sensing.SensorSuite` (string
potentiometer, MPX5700GP, the ATmega's ADC; no added noise unless ``FilRig(sensors=...)``
gives some).

Time: the harness runs simavr unpaced (as fast as simavr and the plant server go), gated
on the host in simulated milliseconds: once :data:`GATE_MS` simulated ms have passed
without a byte from the host, simulated time waits for the host's next one, so a live
host (its heartbeat thread sends every :data:`FIL_HEARTBEAT_S` of wall time) is never
more than ``GATE_MS`` silent to the firmware, however busy the computer, and the
firmware's 250 ms heartbeat timeout trips only on a host that has gone: one silent for
:data:`SILENT_MS` of wall time opens the gate and the firmware's timeout then runs out
in simulated time, as on a bench. ``speed=s`` paces simulated time at s x real time
instead (a live demonstration; still gated).

Start-up: a bench rig sits vented at x = 0; to compare with :func:`pfpa_blocks.sim.simulate`
(which starts at rest on the reference) the plant is held at rest at ``x0`` (default: the
start of the firmware's default reference, 12.7 mm) with its equilibrium pressure until
the firmware first drives the valve away from its safe (vent) state, i.e. until the first
START.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import warnings
from pathlib import Path

from . import valve_pwm
from ._sampled_adapter import DEFAULT_START, PlantTicker, default_rig_sensors
from .model_file import RigModel, load_rig_model, write_rig_model
from .serial_rig import Rig, RigError

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO / "firmware"
ELF = FIRMWARE_DIR / "build" / "pfpa_rig.elf"
HARNESS = FIRMWARE_DIR / "fil" / "build" / "pfpa_fil"

#: Simulated ms the harness runs past the host's last byte before it waits for the next
#: (below the firmware's 250 ms heartbeat timeout, with room for a host's jitter).
GATE_MS = 100
#: Wall-clock ms of host silence after which the harness takes the host for gone.
SILENT_MS = 2000
#: The host's heartbeat period on the FIL [s]: with GATE_MS, simulated time can run up
#: to GATE_MS / FIL_HEARTBEAT_S = 10 x real time before the gate holds it.
FIL_HEARTBEAT_S = 0.01
#: ... and at most one heartbeat per this many firmware ticks: a simulation slower than
#: real time (a busy computer) would otherwise get a heartbeat every few simulated ms,
#: more than the firmware's RX buffer takes between two polls (measured: RX overflows
#: and a lost START at load 13 on 2 cores).
FIL_HEARTBEAT_TICKS = 20

_REC = struct.Struct("<IHHBBH")     # harness -> plant: ms, OCR4A, ICR4, PORTA, 0, 0
_ANS = struct.Struct("<HHB3x")      # plant -> harness: adc0, adc1, command


class FilUnavailable(RigError):
    """The firmware-in-the-loop rig cannot start (missing tools, ELF, or harness)."""


def missing_tools() -> list[str]:
    """System tools the FIL rig needs that are not installed."""
    missing = [t for t in ("avr-gcc", "make", "gcc", "pkg-config") if shutil.which(t) is None]
    if shutil.which("pkg-config") and subprocess.run(
            ["pkg-config", "--exists", "simavr"]).returncode != 0:
        missing.append("pkg-config:simavr")
    return missing


def build(elf: Path | None = None) -> tuple[Path, Path]:
    """Build the firmware ELF (``make -C firmware``) if absent and the harness
    (``make -C firmware/fil``); return ``(elf, harness)``."""
    elf = ELF if elf is None else Path(elf)
    missing = missing_tools()
    if missing and not (elf.exists() and HARNESS.exists()):
        raise FilUnavailable(f"firmware in the loop needs {missing}; install them with "
                             "`sudo bash scripts/install-system-deps.sh`")
    if not elf.exists():
        _make(FIRMWARE_DIR)
    elif elf == ELF and _stale(elf, FIRMWARE_DIR / "pfpa_rig"):
        try:
            _make(FIRMWARE_DIR)
        except FilUnavailable as exc:  # keep the ELF we have; the handshake checks versions
            warnings.warn(f"firmware sources are newer than {elf} but rebuilding failed; "
                          f"using the existing ELF ({str(exc).splitlines()[0]})", stacklevel=2)
    if not HARNESS.exists() or HARNESS.stat().st_mtime < (FIRMWARE_DIR / "fil" / "pfpa_fil.c").stat().st_mtime:
        _make(FIRMWARE_DIR / "fil")
    if not elf.exists():
        raise FilUnavailable(f"no firmware ELF at {elf} after `make -C firmware`")
    return elf, HARNESS


def _stale(target: Path, source_dir: Path) -> bool:
    """True if a source file in source_dir is newer than target."""
    t = target.stat().st_mtime
    return any(f.stat().st_mtime > t for f in source_dir.iterdir() if f.is_file())


def run_build_step(cmd: list) -> None:
    """Run one build command; FilUnavailable with the tail of its output if it fails."""
    cmd = [str(c) for c in cmd]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise FilUnavailable(f"`{' '.join(cmd)}` failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")


def _make(directory: Path) -> None:
    run_build_step(["make", "-C", directory])


# --- the plant server (child process) -------------------------------------------------------

class FilPlant:
    """The plant side of the harness: PWM in, ADC codes out, one simulated ms at a time.

    Parameters
    ----------
    plant : PlantParams, optional
        The simulated plant (default the paper's).
    valve : ValveDynamics, optional
        Spool lag and dead band (default the ideal valve).
    x0 : float
        Position [m] at which the plant is held until the firmware first drives the valve.
    valve_null, valve_span : float
        The PWM calibration the plant decodes the duty with
        (:func:`~pfpa_blocks.rig.valve_pwm.applied_command`).
    substeps : int
        RK4 steps per tick.
    sensors : SensorSuite, optional
        How x and P become the two ADC codes: its potentiometer, pressure sensor, ADC,
        noise voltage and seed, through :meth:`SensorSuite.codes
        <pfpa_blocks.control.sensing.SensorSuite.codes>` (default
        :func:`~pfpa_blocks.rig._sampled_adapter.default_rig_sensors`: no added noise).
        Its ``estimator`` and ``delay_ticks`` are not used: the firmware estimates, and
        its ADC timing is the delay. Both sensors must be present (the firmware reads codes).
    """

    def __init__(self, plant=None, valve=None, x0: float = DEFAULT_START,
                 valve_null: float = 0.5, valve_span: float = 0.5, substeps: int = 4,
                 sensors=None):
        self.ticker = PlantTicker(plant, valve, substeps)
        self.ticker.reset(x0)
        self.suite = default_rig_sensors() if sensors is None else sensors
        if self.suite.potentiometer is None or self.suite.pressure is None:
            raise ValueError(f"sensors={self.suite!r}: the firmware reads ADC codes, so the "
                             "FIL needs both a potentiometer and a pressure sensor")
        self.rng = self.suite.rng()
        self.valve_null, self.valve_span = valve_null, valve_span
        self.held = True
        self.u = -1.0
        self.steps = 0

    def codes(self) -> tuple[int, int]:
        """The ADC codes (position, pressure) of the plant's state now, noise included."""
        return self.suite.codes(self.ticker.x, self.ticker.p, self.rng, self.ticker.plant.p_atm)

    def valve_command(self, ocr: int, icr: int) -> float:
        """The command [-1, 1] the valve sees from OCR4A = ``ocr`` with ICR4 = ``icr``
        (before the firmware sets Timer4 up, ICR4 = 0: the pin is low, duty 0)."""
        if not icr:
            return valve_pwm.command_of_duty(0.0, self.valve_null, self.valve_span)
        # a compare value above TOP holds the pin high all period: duty 1
        return valve_pwm.applied_command(min(ocr, icr), self.valve_null, self.valve_span, icr)

    def step(self, ocr: int, icr: int) -> tuple[int, int]:
        """Advance one millisecond with the valve PWM just read; return the ADC codes."""
        self.u = self.valve_command(ocr, icr)
        # the vent's own counts leave a one-count spike of duty (fast PWM): still vented
        vent = self.valve_command(valve_pwm.counts_of(self.valve_null - self.valve_span,
                                                      icr or valve_pwm.PWM_TOP), icr)
        if self.held and self.u > max(vent, -1.0) + 1e-6:
            self.held = False          # the firmware drives the valve: the run has started
        if not self.held:
            self.ticker.advance(self.u)
            self.steps += 1
        return self.codes()

def fil_sensors(noise_volts: float = 0.0, seed: int | None = None):
    """The FIL's sensors: the rig's default potentiometer, MPX5700GP and 10-bit ADC (the
    firmware's default calibration reads them) with ``noise_volts`` [V] of Gaussian noise
    on each voltage from the generator seeded with ``seed``."""
    return dataclasses.replace(default_rig_sensors(), noise_volts=noise_volts, seed=seed)


def _noise_of(suite) -> tuple[float, int | None]:
    """(noise_volts, seed) of a SensorSuite for the FIL, which takes only these two
    across to its plant server; ValueError for a suite whose sensors are not the rig's."""
    if suite is None:
        return 0.0, None
    base = fil_sensors(suite.noise_volts, suite.seed)
    for name in ("potentiometer", "pressure", "adc"):
        if getattr(suite, name) != getattr(base, name):
            raise ValueError(f"sensors.{name}={getattr(suite, name)!r} is not allowed: the "
                             f"FIL's sensors are the rig's ({getattr(base, name)!r}), which "
                             "the firmware's default calibration reads; only noise_volts "
                             "and seed may differ")
    return float(suite.noise_volts), suite.seed


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the child gets SIGTERM when its parent dies (no orphaned simulations)."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _read_exact(fd: int, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            raise EOFError
        buf += chunk
    return buf


def serve(elf: Path, speed: float = 0.0, x0: float = DEFAULT_START, valve_null: float = 0.5,
          valve_span: float = 0.5, substeps: int = 4, link: str | None = None,
          out=sys.stdout, plant_file: str | None = None, noise_volts: float = 0.0,
          noise_seed: int | None = None) -> int:
    """Run the harness against a :class:`FilPlant` until the harness exits. Prints
    ``PTY <path>`` on ``out`` once the pty exists. ``plant_file``: a rig model file
    (:func:`~pfpa_blocks.rig.model_file.load_rig_model`) holding the simulated plant
    (default: the paper's). ``noise_volts`` [V], ``noise_seed``: the noise of the
    rig's sensors (:func:`fil_sensors`)."""
    true_plant = None if plant_file is None else load_rig_model(plant_file).plant
    plant = FilPlant(plant=true_plant, x0=x0, valve_null=valve_null, valve_span=valve_span,
                     substeps=substeps, sensors=fil_sensors(noise_volts, noise_seed))
    cmd = [str(HARNESS), "--elf", str(elf), "--speed", repr(float(speed)),
           "--gate-ms", str(GATE_MS), "--silent-ms", str(SILENT_MS)]
    if link:
        cmd += ["--link", link]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0,
                            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def forward(signum, frame):
        proc.terminate()
    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)
    line = proc.stdout.readline().decode().strip()
    if not line.startswith("PTY "):
        proc.kill()
        print(f"ERROR harness did not start: {line!r}", file=out, flush=True)
        return 2
    print(line, file=out, flush=True)
    rfd, wfd = proc.stdout.fileno(), proc.stdin.fileno()
    try:
        os.write(wfd, _ANS.pack(*plant.codes(), 0))
        while True:
            ms, ocr, icr, _porta, _, _ = _REC.unpack(_read_exact(rfd, _REC.size))
            c0, c1 = plant.step(ocr, icr)
            os.write(wfd, _ANS.pack(c0, c1, 0))
    except (EOFError, BrokenPipeError, OSError):
        pass
    finally:
        try:
            proc.terminate()
        except OSError:
            pass
        proc.wait(timeout=5)
    return 0


# --- the host side ---------------------------------------------------------------------------

class FilProcess:
    """Start the firmware in the loop (plant server + simavr harness); ``port`` is the pty.

    Parameters
    ----------
    speed : float or None
        None (default): unpaced, gated on the host (see the module docstring); a number
        in (0, 10]: simulated time paced at ``speed`` x real time (still gated).
    x0 : float
        Position [m] at which the plant waits for the first START.
    valve_null, valve_span : float
        The PWM -> valve command calibration (must match the SET_PARAMS fields of the
        same names; defaults equal the firmware's).
    elf : path-like, optional
        The firmware ELF (default ``firmware/build/pfpa_rig.elf``, built if absent; for
        another rig model's tables see :func:`pfpa_blocks.rig.model_firmware.build_model_firmware`).
    plant : PlantParams, optional
        The simulated plant on the firmware's pins (default: the paper's).
    sensors : SensorSuite, optional
        The sensors' noise (``noise_volts``, ``seed``; e.g.
        :func:`pfpa_blocks.ident.simulated_logs.realistic_sensors`); its potentiometer, pressure
        sensor and ADC must be the rig's (:func:`fil_sensors`). Default: no added noise,
        the codes the ADC gives of the exact x and P.
    """

    def __init__(self, speed: float | None = None, x0: float = DEFAULT_START,
                 valve_null: float = 0.5, valve_span: float = 0.5, elf=None,
                 start: bool = True, plant=None, sensors=None):
        if speed is not None and not (isinstance(speed, (int, float)) and 0 < speed <= 10):
            raise ValueError(f"speed={speed!r} is outside the allowed range: None "
                             "(unpaced) or (0, 10]")
        self.speed, self.x0 = (0.0 if speed is None else float(speed)), float(x0)
        self.valve_null, self.valve_span = float(valve_null), float(valve_span)
        self.elf = elf
        self.plant = plant
        self.noise_volts, self.noise_seed = _noise_of(sensors)
        self._plant_dir: tempfile.TemporaryDirectory | None = None
        self.port: str | None = None
        self.proc: subprocess.Popen | None = None
        self.stderr_lines: list[str] = []
        if start:
            self.start()

    def start(self) -> "FilProcess":
        elf, _ = build(self.elf)
        cmd = [sys.executable, "-m", "pfpa_blocks.rig.fil", "serve", "--elf", str(elf),
               "--speed", repr(self.speed), "--x0", repr(self.x0),
               "--valve-null", repr(self.valve_null), "--valve-span", repr(self.valve_span),
               "--noise-volts", repr(self.noise_volts)]
        if self.noise_seed is not None:
            cmd += ["--noise-seed", str(int(self.noise_seed))]
        if self.plant is not None:
            # the plant server is another process: it reads the plant from a rig model file
            self._plant_dir = tempfile.TemporaryDirectory(prefix="pfpa-fil-plant-")
            plant_file = Path(self._plant_dir.name) / "plant.json"
            write_rig_model(plant_file, RigModel(plant=self.plant),
                            fields=[f.name for f in dataclasses.fields(self.plant)])
            cmd += ["--plant-file", str(plant_file)]
        env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        ready, _, _ = select.select([self.proc.stdout], [], [], 60.0)
        line = self.proc.stdout.readline().strip() if ready else "(no answer within 60 s)"
        if not line.startswith("PTY "):
            self.close()
            raise FilUnavailable(f"the FIL plant server did not start ({line!r}); stderr: "
                                 + " | ".join(self.stderr_lines[-10:]))
        self.port = line.split(None, 1)[1]
        return self

    def _drain_stderr(self):
        for ln in self.proc.stderr:
            self.stderr_lines.append(ln.rstrip())

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._plant_dir is not None:
            self._plant_dir.cleanup()
            self._plant_dir = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class FilRig(Rig):
    """A :class:`~pfpa_blocks.rig.Rig` on the firmware in the loop (pyserial on the pty).

    Parameters are those of :class:`FilProcess` (``speed``, ``x0``, ``valve_null``,
    ``valve_span``, ``elf``, ``plant``, ``sensors``) and of :class:`~pfpa_blocks.rig.Rig`.
    """

    kind = "fil"

    def __init__(self, speed: float | None = None, x0: float = DEFAULT_START,
                 valve_null: float = 0.5, valve_span: float = 0.5, elf=None, plant=None,
                 sensors=None, **rig_kwargs):
        # a loaded machine slows the simulation down (never up): that is not a stalled link
        rig_kwargs.setdefault("stall_s", 3.0)
        rig_kwargs.setdefault("heartbeat_s", FIL_HEARTBEAT_S)   # the gate's pace (GATE_MS)
        self.heartbeat_min_ticks = FIL_HEARTBEAT_TICKS
        self.fil = FilProcess(speed=speed, x0=x0, valve_null=valve_null,
                              valve_span=valve_span, elf=elf, plant=plant, sensors=sensors)
        try:
            super().__init__(port=self.fil.port, **rig_kwargs)
        except BaseException:
            self.fil.close()
            raise

    def run(self, *args, **kwargs):
        # the plant decodes the PWM with the FIL's calibration: send the same to the firmware
        kwargs.setdefault("valve_null", self.fil.valve_null)
        kwargs.setdefault("valve_span", self.fil.valve_span)
        return super().run(*args, **kwargs)

    def close(self, stop_first: bool = True) -> None:
        try:
            super().close(stop_first=stop_first)
        finally:
            self.fil.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pfpa_blocks.rig.fil",
                                 description="firmware in the loop: plant server")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="run the harness with the package's plant; prints PTY <path>")
    s.add_argument("--elf", default=str(ELF))
    s.add_argument("--speed", type=float, default=0.0,
                   help="simulated time per wall time (default 0: unpaced, gated on the host)")
    s.add_argument("--x0", type=float, default=DEFAULT_START)
    s.add_argument("--valve-null", type=float, default=0.5)
    s.add_argument("--valve-span", type=float, default=0.5)
    s.add_argument("--substeps", type=int, default=4)
    s.add_argument("--link", default=None, help="also make this symlink to the pty")
    s.add_argument("--plant-file", default=None,
                   help="rig model file (JSON) of the simulated plant (default: the paper's)")
    s.add_argument("--noise-volts", type=float, default=0.0,
                   help="Gaussian noise [V] on each sensor voltage (default 0)")
    s.add_argument("--noise-seed", type=int, default=None, help="seed of the sensor noise")
    args = ap.parse_args(argv)
    if args.cmd == "serve":
        elf, _ = build(Path(args.elf))
        return serve(elf, args.speed, args.x0, args.valve_null, args.valve_span,
                     args.substeps, args.link, plant_file=args.plant_file,
                     noise_volts=args.noise_volts, noise_seed=args.noise_seed)
    return 2


if __name__ == "__main__":
    sys.exit(main())
