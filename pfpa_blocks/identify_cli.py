"""``pfpa identify``: identify a rig offline from its open-loop logs.

    pfpa identify static.csv square.csv prbs.csv validation.csv --out my_rig.json
    pfpa identify --simulate logs/ --seed 3 --out my_rig.json   # a simulated rig first

Prints the table (value, 95 % interval, the paper's value), writes the rig model file
(``--out``, for :func:`pfpa_blocks.rig.model_file.load_rig_model` and
``firmware/tools/gen_model_tables.py --model``), its ``.report.json`` beside it and, with
``--plot``, the measured-vs-model figure.
"""
from __future__ import annotations

import json

from .identify import identify_logs
from .simulated_logs import perturbed_plant, simulate_identification_logs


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
        import matplotlib

        matplotlib.use("Agg")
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
