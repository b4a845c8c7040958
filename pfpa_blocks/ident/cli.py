"""``pfpa identify``: identify a rig offline from its open-loop logs (layer ``ident``).

    pfpa identify static.csv square.csv prbs.csv validation.csv --out my_rig.json
    pfpa identify --simulate logs/ --seed 3 --out my_rig.json   # a simulated rig first

Prints the table (value, 95 % interval, the paper's value), writes the rig model file
(``--out``, for :func:`pfpa_blocks.rig.model_file.load_rig_model` and
``firmware/tools/gen_model_tables.py --model``), its ``.report.json`` beside it and, with
``--plot``, the measured-vs-model figure.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import matplotlib

from .identify import identify_logs
from .identify_rig import identify_rig
from ..rig.cli import _connect
from ..rig.model_file import load_rig_model
from ..rig.serial_rig import RigError
from .simulated_logs import (PERTURBED_FIELDS, PERTURBED_P_MAX, perturbed_plant,
                             realistic_sensors, simulate_identification_logs)


def _cmd_identify(args) -> int:
    paths = list(args.logs)
    if args.simulate is not None:
        truth, mult = perturbed_plant(args.seed)
        paths += simulate_identification_logs(args.simulate, truth, seed=args.seed)
        print(f"simulated rig (seed {args.seed}): " + ", ".join(
            f"{k} x{v:.3f}" for k, v in mult.items()) + f"; logs in {args.simulate}/")
    if not paths:
        raise ValueError("logs: give at least one CSV log, or --simulate DIR")
    res = identify_logs(paths, split=args.split)
    if args.json:
        print(json.dumps({"estimates": res.rows(), "validation": res.validation,
                          "warnings": res.warnings}, indent=2))
    else:
        print(res.table())
        for w in res.warnings:
            print(f"warning: {w}")
    if args.out is not None:
        print(f"wrote {res.write_model(args.out)} (and its .report.json)")
    if args.plot is not None:
        matplotlib.use("Agg")  # a file, never a window
        res.plot().savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return 0


def add_identify_parser(sub) -> None:
    """Add the ``identify`` subcommand to the ``pfpa`` parser's subparsers."""
    p = sub.add_parser("identify", help="identify the plant from open-loop rig logs")
    p.add_argument("logs", nargs="*", help="CSV logs (sidecars beside them name their role)")
    p.add_argument("--out", default=None, help="rig model file to write (JSON)")
    p.add_argument("--plot", default=None, help="measured-vs-model figure to write (PNG)")
    p.add_argument("--split", default="auto", choices=("auto", "always", "never"),
                   help="fill and vent discharge coefficients apart (default: when they differ)")
    p.add_argument("--simulate", default=None, metavar="DIR",
                   help="first simulate the standard experiments on a perturbed plant into DIR")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig (default 0)")
    p.add_argument("--json", action="store_true", help="print the estimates as JSON")
    p.set_defaults(func=_cmd_identify)


def _simulated_plant(port: str, seed):
    """The simulated rig's options for ``pfpa rig identify`` and its true plant (or None)."""
    if port not in ("sim", "fil"):
        if seed is not None:
            raise ValueError(f"--seed={seed}: only a simulated rig (--port sim or fil) has one")
        return {}, None, None
    truth, mult = perturbed_plant(seed) if seed is not None else (None, None)
    # a bench rig at rest, vented; noisy sensors as a bench's (on FIL too: without the
    # noise the ADC's quantisation biases the rest readings, docs/identify.md)
    kw = {"x0": 0.0, "plant": truth,
          "sensors": realistic_sensors(seed=0 if seed is None else seed)}
    return kw, truth, mult


def _cmd_rig_identify(args) -> int:
    """``pfpa rig identify``: the standard experiments on a rig, the fit, the model file."""
    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise ValueError(f"--out={args.out!r}: the rig model file name must end in .json")
    kw, truth, mult = _simulated_plant(args.port, args.seed)
    logs = out.with_name(out.stem + "_logs")
    t0 = time.monotonic()
    try:
        rig = _connect(args.port, args.speed, **kw)
    except RigError as exc:
        print(f"pfpa rig identify: cannot connect to {args.port}: {exc}", file=sys.stderr)
        return 1
    with rig:
        print(f"{rig.describe()}: firmware {rig.firmware_version}; experiments -> {logs}/")
        p_max = PERTURBED_P_MAX if args.seed is not None else None
        p_max = p_max if args.p_max_kpa is None else args.p_max_kpa * 1e3
        run_kwargs = {} if p_max is None else {"p_max": p_max}
        if args.plant is not None:
            run_kwargs["plant"] = load_rig_model(args.plant).plant
        res = identify_rig(rig, out=logs, split=args.split, run_kwargs=run_kwargs)
    table = res.table()
    print(table)
    for w in res.warnings:
        print(f"warning: {w}")
    res.write_model(out)
    fig_path = out.with_name(out.stem + ".report.png")
    matplotlib.use("Agg")  # a file, never a window
    res.plot().savefig(fig_path, dpi=120)
    lines = [f"# Rig identification: {out.name}", "", f"rig: {args.port}; logs: {logs}/", "",
             table, "", *(f"- warning: {w}" for w in res.warnings), "",
             f"![measured vs model]({fig_path.name})"]
    if truth is not None:
        lines += ["", "simulated rig, true values: " + ", ".join(
            f"{k} {getattr(truth, k):.5g} (x{mult[k]:.3f})" for k in PERTURBED_FIELDS)]
        print(lines[-1])
    out.with_name(out.stem + ".report.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out}, {out.stem}.report.json, .report.md, .report.png "
          f"({time.monotonic() - t0:.0f} s)")
    return 0


def add_rig_identify_parser(rs) -> None:
    """Add ``identify`` to the ``pfpa rig`` command's subparsers ``rs``."""
    i = rs.add_parser("identify", help="identify the rig: open-loop experiments, fit, model file")
    i.add_argument("--port", default="auto", help="auto (default), sim, fil or a port name")
    i.add_argument("--out", required=True, help="rig model file to write (JSON)")
    i.add_argument("--seed", type=int, default=None,
                   help="sim/fil: a perturbed plant drawn from this seed (default: the paper's)")
    i.add_argument("--speed", type=float, default=None,
                   help="sim: time factor (default as fast as possible); fil: default 1.0")
    i.add_argument("--p-max-kpa", type=float, default=None,
                   help="pressure trip [kPa abs] (default: the firmware's; with --seed, above "
                        "every supply the seed can draw)")
    i.add_argument("--split", default="auto", choices=("auto", "always", "never"),
                   help="fill and vent discharge coefficients apart (default: when they differ)")
    i.add_argument("--plant", default=None, metavar="FILE",
                   help="a rig model file whose plant the pre-START check simulates (default: "
                        "the paper's, then the rig's first static map)")
    i.set_defaults(func=_cmd_rig_identify)
