"""The ``pfpa`` command line.

``pfpa compare``    run the paper's tracking tests for every registered controller.
"""
from __future__ import annotations

import argparse
import json
import sys


def _cmd_compare(args) -> int:
    from .experiments import compare, markdown_table, paper_scenarios, write_outputs, claims

    scenarios = paper_scenarios(args.controllers, duration=args.duration,
                                t_start=args.t_start)
    rows = compare(scenarios, keep_results=args.out is not None)
    if args.out is not None:
        write_outputs(rows, args.out)
    if args.json:
        keys = ("controller", "freq_hz", "setting", "rms_mm", "mean_mm", "max_mm", "bias_mm")
        print(json.dumps([{k: r[k] for k in keys} for r in rows], indent=2))
    else:
        print(markdown_table(rows))
        print()
        for c in claims(rows):
            print(f"[{'holds' if c['holds'] else 'does not hold'}] {c['claim']} "
                  f"({c['setting']}): {c['detail']}")
        if args.out is not None:
            print(f"\nwrote table, CSV, JSON and plots to {args.out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pfpa", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("compare", help="PID/SMC/PIDSMC on the paper's trajectories")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--out", default=None, help="directory for compare.md/.csv/.json and plots")
    p.add_argument("--controllers", nargs="+", default=None,
                   help="controllers to run (default: all registered)")
    p.add_argument("--duration", type=float, default=10.0, help="length of each test [s]")
    p.add_argument("--t-start", type=float, default=2.0,
                   help="end of the reaching phase for the metrics [s]")
    p.set_defaults(func=_cmd_compare)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"pfpa: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
