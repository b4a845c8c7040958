"""Benchmark: the fair three-way comparison (issue 24 step 5), run once.

    python benchmarks/bench_tune.py > benchmarks/data/tune_heldout.md

PID, SMC and PIDSMC are each tuned by :func:`pfpa_blocks.sim.tune.tune` with the same
optimizer and the same budget of closed-loop evaluations on the same training set
(4 trajectories x 3 plants, noise seeds 0..11), then run on a held-out set drawn from
another seed (8 trajectories x 3 plants, noise seeds from 100000), tuned and default
gains alike. Realistic 1 kHz loop, each controller's registered default estimator,
6 s runs, metrics after 2 s. Prints the table of held-out median and 90th-percentile RMS
and max error with 95 % bootstrap intervals, the paper's claims tested on it, the tuned
gains and the wall time. The budget and sets are fixed here before the run.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from pfpa_blocks.sim import tune as T

BUDGET = 30
TRAIN = dict(n_trajectories=4, plants_per_trajectory=3, seed=1, seed_offset=0)
HELD_OUT = dict(n_trajectories=8, plants_per_trajectory=3, seed=2, seed_offset=100000)
CONTROLLERS = ("pid", "smc", "pidsmc")


def cell(values, q):
    stat = (lambda v: np.median(v)) if q == 50 else (lambda v: np.quantile(v, q / 100))
    est, lo, hi = T.interval(np.asarray(values) * 1e3, stat)
    return f"{est:.3f} [{lo:.3f}, {hi:.3f}]", (est, lo, hi)


def main() -> int:
    t0 = time.perf_counter()
    train = T.draw_cases(**TRAIN)
    held = T.draw_cases(**HELD_OUT)
    assert not {c.seed for c in train} & {c.seed for c in held}
    rows, stats, tuned = [], {}, {}
    for c in CONTROLLERS:
        r = T.tune(c, BUDGET, cases=train)
        tuned[c] = r
        for which, g in (("default", r.default), ("tuned", r.gains)):
            sc = T.evaluate(c, g, held)
            fin = np.isfinite(sc[:, 0])
            cells = {}
            for k, col in (("rms", 0), ("max", 1)):
                for q in (50, 90):
                    text, nums = cell(np.where(fin, sc[:, col], np.inf), q)
                    cells[f"{k}{q}"] = text
                    stats[(c, which, k, q)] = nums
            stats[(c, which, "freq")] = [(case.freq_hz, s) for case, s in zip(held, sc[:, 0])]
            rows.append(f"| {c.upper()} | {which} | {cells['rms50']} | {cells['rms90']} "
                        f"| {cells['max50']} | {cells['max90']} | {int(np.sum(~fin))} |")
    print(f"Budget {BUDGET} evaluations per controller, training {len(train)} cases, "
          f"held-out {len(held)} cases (errors in mm; [95 % bootstrap interval]):\n")
    print("| controller | gains | median RMS | p90 RMS | median max | p90 max | failed |")
    print("|---|---|---|---|---|---|---:|")
    print("\n".join(rows))
    print()

    def claim(text, a, b):
        ea, la, ha = stats[a]
        eb, lb, hb = stats[b]
        holds = ea < eb
        resolved = ha < lb if holds else hb < la
        print(f"- [{'holds' if holds else 'does not hold'}"
              f"{'' if resolved else ', intervals overlap'}] {text}: {ea:.3f} vs {eb:.3f} mm")
    for k, q, what in (("rms", 50, "median RMS"), ("max", 50, "median max")):
        claim(f"PIDSMC beats SMC (tuned, held-out {what})", ("pidsmc", "tuned", k, q),
              ("smc", "tuned", k, q))
        claim(f"SMC beats PID (tuned, held-out {what})", ("smc", "tuned", k, q),
              ("pid", "tuned", k, q))
    for c in CONTROLLERS:
        pairs = stats[(c, "tuned", "freq")]
        hi = [s for f, s in pairs if f > 0.75 and np.isfinite(s)]
        lo = [s for f, s in pairs if f <= 0.75 and np.isfinite(s)]
        if hi and lo:
            a, b = np.median(hi) * 1e3, np.median(lo) * 1e3
            print(f"- [{'holds' if a > b else 'does not hold'}] {c}: errors grow with "
                  f"frequency (tuned, held-out median RMS above 0.75 Hz vs at or below): "
                  f"{a:.3f} vs {b:.3f} mm ({len(hi)} / {len(lo)} cases)")
    print()
    for c, r in tuned.items():
        g = {n: round(getattr(r.gains, n), 6) for n in T.PARAMETERS[c]}
        print(f"- {c}: tuned {json.dumps(g)}; training median RMS default "
              f"{r.history[0] * 1e3:.3f} mm, tuned {min(r.history) * 1e3:.3f} mm; "
              f"{r.evaluations} evaluations in {r.wall_s:.0f} s")
    print(f"\nwall time {time.perf_counter() - t0:.0f} s (2 shared cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
