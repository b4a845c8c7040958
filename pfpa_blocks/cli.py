"""The ``pfpa`` command line.

``pfpa compare``    run the paper's tracking tests for every registered controller.
``pfpa linearize``  operating point, poles, zeros and PID margins at a position.
``pfpa tune``       tune PID, SMC or PIDSMC on a training set (the same optimizer and
                    budget for each), optionally judged on a held-out set.
``pfpa rig``        the rig: ``diagnose``, ``run`` (board, emulator or firmware in the loop).
``pfpa identify``   the plant from open-loop rig logs: table, rig model file, plot.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from .sim.analysis import linearize_report
from .sim.experiments import (JSON_KEYS, SETTINGS, claim_lines, compare, markdown_table,
                              paper_scenarios, write_outputs)
from .ident.cli import add_identify_parser, add_rig_identify_parser
from .model.params import PAPER_FREQUENCIES_HZ, Trajectory
from .control.pid import design_pid
from .sim import tune as tune_mod
from .rig.cli import add_rig_parser


def _cmd_compare(args) -> int:
    settings = SETTINGS if args.realistic else ("ideal",)
    scenarios = paper_scenarios(args.controllers, frequencies=args.freq,
                                duration=args.duration, t_start=args.t_start,
                                settings=settings, estimator=args.estimator,
                                amplitude=args.amplitude_mm * 1e-3,
                                offset=args.offset_mm * 1e-3)
    rows = compare(scenarios, keep_results=args.out is not None)
    if args.out is not None:
        write_outputs(rows, args.out)
    if args.json:
        print(json.dumps([{k: r[k] for k in JSON_KEYS} for r in rows], indent=2))
    else:
        print(markdown_table(rows))
        print()
        for line in claim_lines(rows):
            print(line)
        if args.out is not None:
            print(f"\nwrote table, CSV, JSON and plots to {args.out}/")
    return 0


def _cmd_linearize(args) -> int:
    design = None
    if args.crossover_hz is not None or args.phase_margin_deg is not None:
        kw = {k: v for k, v in (("crossover_hz", args.crossover_hz),
                                ("phase_margin_deg", args.phase_margin_deg)) if v is not None}
        design = design_pid(**kw)
    rep = linearize_report(args.x_mm * 1e-3, branch=args.branch, design=design)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        g = rep["pid_gains"]
        print(f"x = {rep['x_mm']:g} mm, p_eq = {rep['p_eq_kpa']:.2f} kPa abs, "
              f"{rep['branch']} branch, K_v = {rep['kv_mm_s']:.2f} mm/s per unit u")
        print(f"poles [rad/s]: {rep['poles']}   zeros: {rep['zeros']}")
        print(f"PID (designed at {rep['design']['x_mm']:g} mm): Kp={g['kp']:.4g} 1/m, "
              f"Ki={g['ki']:.4g} 1/(m s), Kd={g['kd']:.4g} s/m, Tf={g['t_f']:.4g} s")
        for br, m in rep["branch_margins"].items():
            print(f"  {br:8s} GM {m['gain_margin_db']:.1f} dB, PM {m['phase_margin_deg']:.1f} deg "
                  f"at {m['gain_crossover_hz']:.2f} Hz")
    return 0


def _cmd_tune(args) -> int:
    train = tune_mod.draw_cases(args.train_trajectories, 3, seed=args.seed, seed_offset=0)
    res = tune_mod.tune(args.controller, args.budget, cases=train, duration=args.duration,
                        t_start=args.t_start, seed=args.seed)
    out = {"controller": args.controller, "evaluations": res.evaluations,
           "gains": {n: getattr(res.gains, n) for n in tune_mod.PARAMETERS[args.controller]},
           "train_median_rms_mm": {"default": res.history[0] * 1e3,
                                   "tuned": min(res.history) * 1e3},
           "wall_s": res.wall_s}
    if args.held_out:
        held = tune_mod.draw_cases(args.held_out, 3, seed=args.seed + 1,
                                   seed_offset=100000)
        for which, g in (("default", res.default), ("tuned", res.gains)):
            sc = tune_mod.evaluate(args.controller, g, held, args.duration, args.t_start)
            out[f"held_out_median_rms_mm_{which}"] = float(np.median(sc[:, 0])) * 1e3
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``pfpa`` argument parser with its subcommands (compare, linearize, rig)."""
    parser = argparse.ArgumentParser(prog="pfpa", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("compare", help="PID/SMC/PIDSMC on the paper's trajectories")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--out", default=None, help="directory for compare.md/.csv/.json and plots")
    p.add_argument("--controllers", nargs="+", default=None,
                   help="controllers to run (default: all registered)")
    p.add_argument("--freq", type=float, nargs="+", default=list(PAPER_FREQUENCIES_HZ),
                   metavar="HZ", help="sinusoid frequencies [Hz] (default: 0.5 1.0)")
    p.add_argument("--amplitude-mm", type=float, default=Trajectory().amplitude * 1e3,
                   help="sinusoid amplitude [mm] (default 8.255)")
    p.add_argument("--offset-mm", type=float, default=Trajectory().offset * 1e3,
                   help="sinusoid mean position [mm] (default 12.7)")
    p.add_argument("--duration", type=float, default=10.0, help="length of each test [s]")
    p.add_argument("--t-start", type=float, default=2.0,
                   help="end of the reaching phase for the metrics [s]")
    p.add_argument("--realistic", action="store_true",
                   help="also run each test as the 1 kHz sampled-data loop, with exact "
                        "measurements ('sampled') and with 10-bit sensors, noise, the "
                        "estimator and valve dynamics ('realistic'), beside 'ideal'")
    p.add_argument("--estimator", default="default",
                   help="the realistic setting's estimator: differences, tracking, kalman, "
                        "model or default (docs/estimation.md)")
    p.set_defaults(func=_cmd_compare)
    p = sub.add_parser("linearize", help="operating point, poles, zeros and PID margins at x")
    p.add_argument("--x-mm", type=float, default=12.7, help="position [mm] (default 12.7)")
    p.add_argument("--branch", default="average", choices=("fill", "vent", "average"),
                   help="valve branch of the linear model (default average)")
    p.add_argument("--crossover-hz", type=float, default=None,
                   help="PID design crossover [Hz] (default 5)")
    p.add_argument("--phase-margin-deg", type=float, default=None,
                   help="PID design phase margin [deg] (default 60)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_linearize)
    p = sub.add_parser("tune", help="tune a controller's gains on a training set "
                                    "(realistic 1 kHz loop, compiled batches)")
    p.add_argument("controller", choices=sorted(tune_mod.PARAMETERS))
    p.add_argument("--budget", type=int, default=30,
                   help="closed-loop evaluations (candidates on the whole training set), "
                        "at least one per tuned parameter (default 30)")
    p.add_argument("--train-trajectories", type=int, default=4,
                   help="training trajectories, 3 plants each (default 4)")
    p.add_argument("--held-out", type=int, default=0, metavar="N",
                   help="also judge on N held-out trajectories x 3 plants (disjoint seeds)")
    p.add_argument("--duration", type=float, default=6.0, help="run length [s]")
    p.add_argument("--t-start", type=float, default=2.0, help="start of the metrics [s]")
    p.add_argument("--seed", type=int, default=1, help="seed of the cases and the search")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_tune)
    add_rig_identify_parser(add_rig_parser(sub))
    add_identify_parser(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``pfpa`` command; returns the exit code (2 for bad input, 1 if
    the reader of its output closed the pipe early).

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        return code
    except ValueError as exc:
        print(f"pfpa: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader (e.g. `pfpa linearize --json | head`) stopped reading: end quietly,
        # with stdout pointed at /dev/null so the interpreter's final flush cannot fail
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
