"""Benchmark: every estimator in every controller's loop, realistic setting.

    python benchmarks/bench_estimators.py            # tracking table, claims, acceptance
    python benchmarks/bench_estimators.py --json     # one JSON list, a row per run
    python benchmarks/bench_estimators.py --scores   # estimation errors and noise gains only,
                                                     # and the default by docs/estimation.md's rule
    python benchmarks/bench_estimators.py --law-scores  # the command error each estimator
                                                     # causes in each law, per-controller default
    options: --duration 6 (s), --t-start 2 (s), --seed 0, --jobs 2, --controllers,
             --estimators, --freqs

A row per controller x estimator x trajectory frequency (0.5, 1.0 Hz), the same noise
seed for all: ``controller, estimator, freq_hz, default`` (the estimator is
``pfpa_blocks.control.estimators.DEFAULT_ESTIMATOR``), tracking error ``rms_mm, mean_mm, max_mm``
(after ``t_start``), estimation error ``v_rms_err`` [m/s], ``a_rms_err`` [m/s^2] (and
``v_max_err``, ``a_max_err``), and ``wall_s``. ``--scores`` prints no tracking error: it
is what chose the default (docs/estimation.md).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from multiprocessing import Pool

from pfpa_blocks.control import estimators
from pfpa_blocks.sim import experiments, law_scores, metrics, sampled
from pfpa_blocks.model.params import PAPER_FREQUENCIES_HZ, Trajectory

CONTROLLERS = ("smc", "pidsmc", "pid")


def run_one(task) -> dict:
    """One realistic run; returns its row."""
    controller, estimator, freq, duration, t_start, seed = task
    t0 = time.perf_counter()
    res = sampled.simulate_sampled(controller, trajectory=Trajectory(freq_hz=freq),
                                   sensor_suite="realistic", estimator=estimator,
                                   duration=duration, seed=seed)
    track = metrics.response_metrics(res, t_start).as_mm()
    return {"controller": controller, "estimator": estimator, "freq_hz": freq,
            "default": estimator == estimators.DEFAULT_ESTIMATOR,
            "rms_mm": track["rms_mm"], "mean_mm": track["mean_mm"], "max_mm": track["max_mm"],
            **estimators.estimation_errors(res, t_start),
            **law_scores.law_command_difference(res, controller, t_start=t_start),
            "wall_s": time.perf_counter() - t0}


def run_all(controllers, names, freqs, duration, t_start, seed, jobs) -> list[dict]:
    tasks = [(c, e, f, duration, t_start, seed) for c in controllers for e in names
             for f in freqs]
    if jobs > 1:
        with Pool(jobs) as pool:
            return pool.map(run_one, tasks)
    return [run_one(t) for t in tasks]


def choose_default(rows: list[dict], gains: dict) -> tuple[str, str]:
    """docs/estimation.md's rule on the estimation scores (never the tracking error).

    (1) eligible: ``a_hat`` noise gain <= that of ``"differences"`` and every run present;
    (2) smallest mean ``a_rms_err``; (3) a runner-up within 5 % of it wins on a smaller
    mean ``v_rms_err``. Returns (name, reason)."""
    runs = {}
    for r in rows:
        runs.setdefault(r["estimator"], []).append(r)
    n_runs = max(len(v) for v in runs.values())
    limit = gains["differences"][1]
    eligible = {e: v for e, v in runs.items() if gains[e][1] <= limit and len(v) == n_runs}
    mean = {e: (sum(r["a_rms_err"] for r in v) / len(v), sum(r["v_rms_err"] for r in v) / len(v))
            for e, v in eligible.items()}
    order = sorted(mean, key=lambda e: mean[e][0])
    best = order[0]
    reason = f"smallest mean a_rms_err ({mean[best][0]:.4g} m/s^2)"
    if len(order) > 1 and mean[order[1]][0] <= 1.05 * mean[best][0] \
            and mean[order[1]][1] < mean[best][1]:
        best, reason = order[1], (f"within 5 % on mean a_rms_err and smaller mean v_rms_err "
                                  f"({mean[order[1]][1]:.4g} m/s)")
    return best, reason


def choose_per_controller(rows: list[dict], rest: dict) -> dict:
    """docs/estimation.md's second rule, per controller, on the law scores only.

    (1) eligible: every run of the controller present and ``du_rest`` <= that of
    ``"differences"``; (2) smallest mean ``du_rms``; (3) a runner-up within 5 % of it
    wins on a smaller ``du_rest``. Returns ``{controller: (name, reason)}``."""
    out = {}
    for c in dict.fromkeys(r["controller"] for r in rows):
        runs = {}
        for r in rows:
            if r["controller"] == c:
                runs.setdefault(r["estimator"], []).append(r)
        n_runs = max(len(v) for v in runs.values())
        limit = rest[(c, "differences")]
        eligible = {e: v for e, v in runs.items()
                    if len(v) == n_runs and rest[(c, e)] <= limit}
        mean = {e: sum(r["du_rms"] for r in v) / len(v) for e, v in eligible.items()}
        order = sorted(mean, key=mean.get)
        best, reason = order[0], f"smallest mean du_rms ({mean[order[0]]:.4g})"
        if len(order) > 1 and mean[order[1]] <= 1.05 * mean[best] \
                and rest[(c, order[1])] < rest[(c, best)]:
            best, reason = order[1], (f"within 5 % on mean du_rms and smaller du_rest "
                                      f"({rest[(c, order[1])]:.4g})")
        out[c] = (best, reason)
    return out


def law_scores_table(rows, rest) -> str:
    lines = ["| controller | estimator | freq [Hz] | du_rms [-] | du_max [-] | du_rest [-] "
             "| old: v_rms_err [mm/s] | old: a_rms_err [m/s^2] |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in sorted(rows, key=lambda r: (CONTROLLERS.index(r["controller"])
                                         if r["controller"] in CONTROLLERS else 9,
                                         r["estimator"], r["freq_hz"])):
        lines.append(f"| {r['controller']} | {r['estimator']} | {r['freq_hz']:g} "
                     f"| {r['du_rms']:.4f} | {r['du_max']:.4f} "
                     f"| {rest[(r['controller'], r['estimator'])]:.4f} "
                     f"| {r['v_rms_err'] * 1e3:.3f} | {r['a_rms_err']:.4f} |")
    return "\n".join(lines)


def scores_table(rows, gains) -> str:
    lines = ["| estimator | controller | freq [Hz] | v_rms_err [mm/s] | v_max_err [mm/s] "
             "| a_rms_err [m/s^2] | a_max_err [m/s^2] |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['estimator']} | {r['controller']} | {r['freq_hz']:g} "
                     f"| {r['v_rms_err'] * 1e3:.3f} | {r['v_max_err'] * 1e3:.3f} "
                     f"| {r['a_rms_err']:.4f} | {r['a_max_err']:.4f} |")
    lines += ["", "| estimator | noise gain std v_hat [mm/s] | std a_hat [m/s^2] "
              "| mean v_rms_err [mm/s] | mean a_rms_err [m/s^2] |", "|---|---:|---:|---:|---:|"]
    for e, (gv, ga) in gains.items():
        sel = [r for r in rows if r["estimator"] == e]
        mv = sum(r["v_rms_err"] for r in sel) / len(sel)
        ma = sum(r["a_rms_err"] for r in sel) / len(sel)
        lines.append(f"| {e} | {gv * 1e3:.4f} | {ga:.4f} | {mv * 1e3:.3f} | {ma:.4f} |")
    return "\n".join(lines)


def tracking_table(rows) -> str:
    lines = ["| controller | estimator | 0.5 Hz RMS / mean / max [mm] | 1 Hz RMS / mean / max [mm] "
             "| a_rms_err 0.5 / 1 Hz [m/s^2] |", "|---|---|---|---|---|"]
    by = {(r["controller"], r["estimator"], r["freq_hz"]): r for r in rows}
    for c in dict.fromkeys(r["controller"] for r in rows):
        for e in dict.fromkeys(r["estimator"] for r in rows):
            cells = []
            for f in PAPER_FREQUENCIES_HZ:
                r = by.get((c, e, f))
                cells.append("" if r is None else
                             f"{r['rms_mm']:.3f} / {r['mean_mm']:.3f} / {r['max_mm']:.3f}")
            acc = " / ".join(f"{by[(c, e, f)]['a_rms_err']:.3f}" for f in PAPER_FREQUENCIES_HZ
                             if (c, e, f) in by)
            mark = " (default)" if e == estimators.DEFAULT_ESTIMATOR else ""
            lines.append(f"| {c.upper()} | {e}{mark} | {cells[0]} | {cells[1]} | {acc} |")
    return "\n".join(lines)


def acceptance(rows) -> str:
    """Issue 11: SMC max error at 0.5 Hz, default estimator vs differences, <= 0.6."""
    by = {(r["controller"], r["estimator"], r["freq_hz"]): r for r in rows}
    d, ref = by.get(("smc", estimators.DEFAULT_ESTIMATOR, 0.5)), by.get(("smc", "differences", 0.5))
    if d is None or ref is None:
        return "acceptance ratio: needs SMC at 0.5 Hz with the default and differences"
    ratio = d["max_mm"] / ref["max_mm"]
    verdict = "met" if ratio <= 0.6 else "NOT met"
    return (f"acceptance: SMC max error at 0.5 Hz, {estimators.DEFAULT_ESTIMATOR} "
            f"{d['max_mm']:.3f} mm vs differences {ref['max_mm']:.3f} mm: ratio {ratio:.3f} "
            f"(<= 0.6: {verdict})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON list of rows")
    ap.add_argument("--scores", action="store_true",
                    help="estimation errors and noise gains only, and the rule's default")
    ap.add_argument("--law-scores", action="store_true",
                    help="the command error each estimator causes in each law, the "
                         "per-controller default by docs/estimation.md's second rule")
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--t-start", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--estimators", nargs="+", default=list(estimators.ESTIMATORS))
    ap.add_argument("--freqs", nargs="+", type=float, default=list(PAPER_FREQUENCIES_HZ))
    args = ap.parse_args(argv)
    for e in args.estimators:
        estimators.make_estimator(e)
    rows = run_all(args.controllers, args.estimators, args.freqs, args.duration,
                   args.t_start, args.seed, args.jobs)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if args.law_scores:
        rest = {(c, e): law_scores.law_command_noise(c, e) for c in args.controllers
                for e in args.estimators}
        for r in rows:
            for k in ("rms_mm", "mean_mm", "max_mm"):
                del r[k]
        print(law_scores_table(rows, rest))
        if "differences" in args.estimators:
            print()
            for c, (name, why) in choose_per_controller(rows, rest).items():
                print(f"default for {c} by the rule: {name} ({why})")
        return 0
    if args.scores:
        gains = {e: estimators.noise_gain(e) for e in args.estimators}
        for r in rows:
            for k in ("rms_mm", "mean_mm", "max_mm"):
                del r[k]
        print(scores_table(rows, gains))
        if "differences" in gains:
            name, why = choose_default(rows, gains)
            print(f"\ndefault by the rule: {name} ({why})")
        return 0
    print(tracking_table(rows))
    print()
    print(acceptance(rows))
    print("\nThe paper's claims per estimator:")
    tagged = [{**r, "setting": f"realistic, {r['estimator']}"} for r in rows]
    for line in experiments.claim_lines(tagged):
        print(f"- {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
