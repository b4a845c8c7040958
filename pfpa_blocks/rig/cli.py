"""``pfpa rig diagnose`` and ``pfpa rig run``: the rig from the command line (layer ``rig``).

``pfpa rig diagnose [--port auto|sim|fil|PORT]``
    serial ports seen (and which look like a MEGA), then, on the chosen rig: firmware and
    protocol version, telemetry rate and losses over half a second, the valve's safe state
    while stopped, and a parameter upload that must be accepted and one that must be
    rejected with its reason.
``pfpa rig run --port auto|sim|fil|PORT --controller pidsmc --freq 0.5 --duration 20 --out run.csv``
    one experiment; every sample goes to ``run.csv`` (with ``run.json``) as it arrives;
    prints the tracking metrics and what the link lost. Exit status 0 when complete, 3
    when the run was cut short (the log keeps every sample received).
``pfpa rig run --controller open --excitation PROGRAM --duration 2 --out square.csv``
    open loop: the valve driven on the board by an excitation program
    (:mod:`pfpa_blocks.sim.excitation`), given as JSON, ``'{"kind": "square", "amplitude":
    0.6, "period_s": 1.0}'``, or as a JSON file holding one (a run log's sidecar
    included: its ``excitation`` entry, so a logged experiment can be run again), after
    ``--rest-s`` seconds at rest, vented.
``pfpa rig identify --port sim|fil|auto|PORT --out my_rig.json [--seed N]``
    the identification experiments in the open-loop mode (:mod:`pfpa_blocks.ident.identify_rig`),
    their logs in ``my_rig_logs/``; prints the table (value, 95 % interval, the paper's
    value), writes the rig model file, ``my_rig.report.json``, ``my_rig.report.md`` and the
    measured-vs-model figure ``my_rig.report.png``. On ``sim`` and ``fil`` the simulated
    rig is the paper's, or with ``--seed`` a perturbed one (realistic noisy sensors on
    ``sim``), whose true values are printed after the fit.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

from ..sim.excitation import excitation_from_dict
from ..sim.metrics import response_metrics
from ..model.params import Trajectory
from . import connect
from . import protocol as P
from .log import firmware_summary
from .serial_rig import (ParamsRejected, RigError, RigNotFound, RunIncomplete,
                         check_run_duration, list_ports)


def add_rig_parser(sub):
    """Add the ``rig`` command (with ``diagnose`` and ``run``) to a subparsers object;
    return its own subparsers (``pfpa rig identify`` is added there by
    :mod:`pfpa_blocks.ident.cli`, which sits above the rig package)."""
    p = sub.add_parser("rig", help="the rig: diagnose, run an experiment (board, emulator, FIL)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    rs = p.add_subparsers(dest="rig_command", required=True)

    d = rs.add_parser("diagnose", help="ports found, firmware version, a short self-test")
    d.add_argument("--port", default="auto", help="auto (default), sim, fil or a port name")
    d.set_defaults(func=cmd_diagnose)

    r = rs.add_parser("run", help="run one tracking experiment and log every sample")
    r.add_argument("--port", default="auto", help="auto (default), sim, fil or a port name")
    r.add_argument("--controller", default="pidsmc",
                   help="smc, pidsmc, pid, or open (with --excitation) (default pidsmc)")
    r.add_argument("--freq", type=float, default=0.5, help="reference frequency [Hz] (default 0.5)")
    r.add_argument("--amplitude-mm", type=float, default=8.255,
                   help="reference amplitude [mm] (default 8.255)")
    r.add_argument("--offset-mm", type=float, default=12.7, help="reference offset [mm] (default 12.7)")
    r.add_argument("--duration", type=float, default=20.0, help="length [s] (default 20)")
    r.add_argument("--t-start", type=float, default=2.0,
                   help="end of the reaching phase for the metrics [s] (default 2)")
    r.add_argument("--out", required=True, help="CSV log file (a .json sidecar is written beside it)")
    r.add_argument("--speed", type=float, default=None,
                   help="simulated time per real time (default: as fast as it goes; sim "
                        "runs on simulated time, fil is gated on the host)")
    r.add_argument("--excitation", default=None,
                   help="open loop: the program as JSON or a .json file holding one "
                        "(a run log's sidecar too)")
    r.add_argument("--rest-s", type=float, default=1.0,
                   help="open loop: seconds at rest, vented, before the program (default 1)")
    r.set_defaults(func=cmd_run)
    return rs


def _connect(port: str, speed=None, **kw):
    if port in ("sim", "fil") and speed is not None:
        kw["speed"] = speed
    return connect(port, **kw)


def cmd_diagnose(args) -> int:

    print("serial ports:")
    try:
        ports = list_ports()
    except Exception as exc:  # noqa: BLE001 - a diagnosis reports, it does not crash
        ports = []
        print(f"  (cannot list ports: {exc})")
    for p in ports:
        vid = f"{p['vid']:04x}:{p['pid']:04x}" if p["vid"] is not None else "----:----"
        print(f"  {p['device']:20s} {vid}  {p['board'] or p['description'] or ''}")
    if not ports:
        print("  none")
    try:
        rig = _connect(args.port)
    except RigNotFound as exc:
        print(f"\nno board: {exc}")
        return 1
    except (RigError, OSError) as exc:
        print(f"\ncannot connect to {args.port}: {exc}")
        return 1
    ok = True
    with rig:
        h = rig.hello
        print(f"\nrig: {rig.describe()}")
        print(f"firmware {rig.firmware_version}, protocol {h['protocol_version']} "
              f"(host speaks {P.PROTOCOL_VERSION}), reset cause 0x{h['reset_cause']:02x}, "
              f"F_CPU {h['f_cpu']} Hz, tick {h['tick_hz']} Hz, {h['baud']} Bd")
        shipped = ".".join(map(str, P.FIRMWARE_VERSION))
        if rig.firmware_version != shipped:
            # same protocol (else connecting failed), so it works; but not this package's tick
            print(f"note: the board runs firmware {rig.firmware_version}, this package ships "
                  f"{shipped}: flash it (make -C firmware upload PORT=..., or the Arduino IDE)")
        n0, s0 = rig._telemetry_count, rig.stats.seq_gaps
        t0 = time.monotonic()
        time.sleep(0.5)
        rate = (rig._telemetry_count - n0) / (time.monotonic() - t0)
        gaps = rig.stats.seq_gaps - s0
        print(f"telemetry: {rate:.0f} frames/s, {gaps} sequence gaps, "
              f"{rig.stats.crc_errors} CRC errors so far")
        print(f"link, host end: {rig.stats.host_summary()}")
        try:
            print(f"link, firmware end (since boot): {firmware_summary(rig.link_status())}")
        except RigError as exc:
            ok = False
            print(f"link, firmware end: no LINK_STATUS ({exc})")
        t = rig.read_telemetry()
        safe = bool(t["flags"] & (1 << P.FLAGS["SAFE_VALVE"])) and t["u"] == -1.0
        print(f"stopped: x = {t['x'] * 1e3:.3f} mm, P = {t['p'] * 1e-3:.1f} kPa abs, "
              f"valve u = {t['u']:+.3f} ({'safe (vent)' if safe else 'NOT SAFE'})")
        ok &= safe
        try:
            rig.set_params({})
            print("parameters: default set accepted")
        except ParamsRejected as exc:
            ok = False
            print(f"parameters: default set REJECTED: {exc}")
        try:
            rig.set_params({"lam": math.nan}, check=False)
            ok = False
            print("parameters: a NaN gain was ACCEPTED (the firmware must reject it)")
        except ParamsRejected as exc:
            print(f"parameters: a NaN gain is rejected ({exc.reason}, field {exc.field})")
    print(f"valve left safe on close: {rig.valve_safe_confirmed}")
    ok &= rig.valve_safe_confirmed
    print("\nself-test " + ("passed" if ok else "FAILED"))
    return 0 if ok else 1


def excitation_argument(text: str):
    """The program of ``--excitation``: JSON text, or a .json file holding a program or a
    run log's sidecar (its ``excitation`` entry).

    Raises
    ------
    ValueError
        Naming ``--excitation`` when the text is neither, or the file has no program.
    """
    source = text
    if text.lower().endswith(".json"):
        try:
            with open(text, encoding="utf-8") as fh:
                source = fh.read()
        except OSError as exc:
            raise ValueError(f"--excitation={text!r}: cannot read the file ({exc})") from exc
    try:
        d = json.loads(source)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--excitation={text!r} is neither a program in JSON (e.g. "
                         '\'{"kind": "square", "amplitude": 0.6, "period_s": 1.0}\') '
                         f"nor a .json file: {exc}") from exc
    if isinstance(d, dict) and "kind" not in d and isinstance(d.get("excitation"), dict):
        d = d["excitation"]                     # a run log's sidecar
    if not isinstance(d, dict):
        raise ValueError(f"--excitation={text!r}: expected a JSON object with a 'kind'")
    return excitation_from_dict(d)


def cmd_run(args) -> int:
    check_run_duration(args.duration)  # before connecting: a bad value costs no board time
    traj = Trajectory(freq_hz=args.freq, amplitude=args.amplitude_mm * 1e-3,
                      offset=args.offset_mm * 1e-3)
    if not args.out.lower().endswith(".csv"):
        raise ValueError(f"--out={args.out!r}: the log file name must end in .csv")
    open_loop = args.controller.lower() == "open"
    if open_loop != (args.excitation is not None):
        raise ValueError(f"--controller={args.controller!r} with --excitation="
                         f"{args.excitation!r}: an excitation program runs with "
                         "--controller open only, which needs one")
    program = excitation_argument(args.excitation) if open_loop else None
    try:
        rig = _connect(args.port, args.speed)
    except RigError as exc:
        print(f"pfpa rig run: cannot connect to {args.port}: {exc}", file=sys.stderr)
        return 1
    with rig:
        what = f"open loop, {program.kind}" if open_loop else f"{args.controller} at {args.freq:g} Hz"
        print(f"{rig.describe()}: firmware {rig.firmware_version}; running {what} "
              f"for {args.duration:g} s -> {args.out}")
        run_kw = {"excitation": program, "rest_s": args.rest_s} if open_loop else {}
        try:
            res = rig.run(args.controller, traj, duration=args.duration, out=args.out, **run_kw)
        except RunIncomplete as exc:
            print(f"pfpa rig run: {exc}", file=sys.stderr)
            return 3
    print(f"link: {res.stats.summary()}")
    if open_loop:
        x = res["x"]
        print(f"open loop: {len(x)} samples, position {x.min() * 1e3:.3f} .. "
              f"{x.max() * 1e3:.3f} mm")
    elif args.duration > args.t_start:
        m = response_metrics(res, t_start=args.t_start).as_mm()
        print("tracking after t = {:g} s: RMS {rms_mm:.4f} mm, mean |e| {mean_mm:.4f} mm, "
              "max |e| {max_mm:.4f} mm, bias {bias_mm:+.4f} mm".format(args.t_start, **m))
    return 0
