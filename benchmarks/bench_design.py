"""Benchmark: the outcome of docs/smc-design.md's rules (issue 24, steps 3-4), run once.

    python benchmarks/bench_design.py > benchmarks/data/design_outcome.md

For SMC and PIDSMC, each gain set -- Table 3/4 (``paper``), Table 3/4 with each valve
option and both, the design rule (``designed``, its valve options on by the rule) and the
design's gains with the valve options off -- in the realistic setting (each
controller's registered default estimator, noise seed 0) and the exact-measurement
sampled setting, on the paper's trajectories, 10 s, metrics after 2 s: RMS / max
tracking error [mm], the fraction of ticks with the command on a rail, and the
strongest frequency of the error over the reference's. Then the design rule's numbers
(``design_report``) and, for the designed SMC gains without the valve options, the same
exact-measurement loop without the filter at shorter control periods and in continuous
time. The printed wall time is the whole run's.
"""
from __future__ import annotations

import dataclasses as dc
import sys
import time

import numpy as np

import pfpa_blocks as pb
from pfpa_blocks.control import design
from pfpa_blocks.model.params import PAPER_FREQUENCIES_HZ, Trajectory
from pfpa_blocks.sim import metrics, sampled

T_START = 2.0
DURATION = 10.0


def rail_fraction(res, t_start=T_START) -> float:
    """Fraction of ticks after ``t_start`` with the valve command at +/-1."""
    t = np.asarray(res.time)
    return float(np.mean(np.abs(np.asarray(res["u"])[t >= t_start]) >= 1.0 - 1e-9))


def error_peak_ratio(res, freq_hz, t_start=T_START) -> float:
    """The error's strongest frequency (DC left out) over the reference's."""
    t = np.asarray(res.time)
    keep = t >= t_start
    e = np.asarray(res["x"])[keep] - np.asarray(res["xd"])[keep]
    spec = np.abs(np.fft.rfft(e - e.mean()))
    f = np.fft.rfftfreq(len(e), t[1] - t[0])
    return float(f[1:][np.argmax(spec[1:])] / freq_hz)


def gain_sets(controller):
    paper = design.paper_gains(controller)
    opts = dict(deadband_comp=0.05, deadband_width=0.05, spool_tau=5e-3)
    designed = design.resolve_gains(controller, "designed")
    return {"paper": paper,
            "paper + dead-band comp": dc.replace(paper, deadband_comp=0.05, deadband_width=0.05),
            "paper + spool prediction": dc.replace(paper, spool_tau=5e-3),
            "paper + both": dc.replace(paper, **opts),
            "designed": designed,
            "designed, valve options off": dc.replace(designed, deadband_comp=0.0,
                                                      deadband_width=0.0, spool_tau=0.0)}


def main() -> int:
    t0 = time.perf_counter()
    print("| controller | gains | setting | 0.5 Hz RMS / max [mm] | rail | peak/ref "
          "| 1 Hz RMS / max [mm] | rail | peak/ref |")
    print("|---|---|---|---|---:|---:|---|---:|---:|")
    for c in ("smc", "pidsmc"):
        for name, g in gain_sets(c).items():
            for st in ("realistic", "sampled"):
                cells = []
                for f in PAPER_FREQUENCIES_HZ:
                    res = sampled.simulate_sampled(c, gains=g, trajectory=Trajectory(freq_hz=f),
                                                   sensor_suite=st, duration=DURATION, seed=0)
                    m = metrics.response_metrics(res, T_START).as_mm()
                    cells += [f"{m['rms_mm']:.3f} / {m['max_mm']:.3f}",
                              f"{rail_fraction(res):.3f}", f"{error_peak_ratio(res, f):.2f}"]
                print(f"| {c} | {name} | {st} | " + " | ".join(cells) + " |", flush=True)
    print()
    for c, est in (("smc", "model"), ("pidsmc", "kalman")):
        r = design.design_report(estimator=est)
        bands = ", ".join(f"{k} {v:.1f}" for k, v in r.bandwidths.items())
        print(f"- design for {c} ({est}): bandwidths [rad/s] {bands}; lam {r.lam:.3f} rad/s, "
              f"std s_noise {r.s_noise_std:.4g} m/s^2, phi {r.phi:.4g} m/s^2, eta "
              f"{r.eta:.4g} m/s^3, K_i {r.ki:.4g} 1/s, K_d {r.kd:.4g} s")
    print()
    g = gain_sets("smc")["designed, valve options off"]
    tr = Trajectory(freq_hz=0.5)
    print("Designed SMC gains, valve options off, exact measurements, no filter, 0.5 Hz, "
          "3 s, metrics after 1 s:")
    for Ts in (1e-3, 2e-4, 1e-4):
        res = sampled.simulate_sampled("smc", gains=g, trajectory=tr, sensor_suite="sampled",
                                       filter_params=None, Ts=Ts, duration=3.0)
        m = metrics.response_metrics(res, 1.0).as_mm()
        print(f"- sampled, Ts = {Ts * 1e3:g} ms: RMS {m['rms_mm']:.4f} mm, max {m['max_mm']:.4f} mm")
    res = pb.simulate(pb.closed_loop("smc", gains=g, filter_params=None, trajectory=tr),
                      duration=3.0)
    m = metrics.response_metrics(res, 1.0).as_mm()
    t = np.asarray(res.time)
    s_max = float(np.max(np.abs(np.asarray(res["s"])[t >= 1.0])))
    print(f"- continuous: RMS {m['rms_mm']:.4f} mm, max {m['max_mm']:.4f} mm, max |s| "
          f"{s_max:.4g} m/s^2 (phi {g.phi:.4g})")
    print(f"\nwall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
