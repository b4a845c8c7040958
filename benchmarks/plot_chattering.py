"""Figure for docs/simulation.md: command chattering in the 1 kHz realistic loop, and what
the 20 Hz command filter does to it.

    python benchmarks/plot_chattering.py [--out docs/assets/simulation-chattering.png]

Measure of chattering (the one tests/test_sampled.py uses): the RMS of the tick-to-tick
change of the valve command, ``sqrt(mean(diff(u)^2))``, after the first 0.1 s.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

import pfpa_blocks as pb
from pfpa_blocks.sim import sampled


def chattering(res, t0: float = 0.1) -> float:
    keep = res.time >= t0
    return float(np.sqrt(np.mean(np.diff(res["u"][keep]) ** 2)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/assets/simulation-chattering.png")
    ap.add_argument("--duration", type=float, default=1.5)
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = pb.Trajectory(freq_hz=1.0)
    runs = {
        "SMC, 20 Hz filter": sampled.simulate_sampled("smc", trajectory=tr, duration=args.duration,
                                                      sensor_suite="realistic"),
        "SMC, no filter": sampled.simulate_sampled("smc", trajectory=tr, duration=args.duration,
                                                   sensor_suite="realistic", filter_params=None),
        "PIDSMC, 20 Hz filter": sampled.simulate_sampled("pidsmc", trajectory=tr,
                                                         duration=args.duration,
                                                         sensor_suite="realistic"),
    }
    measures = {k: chattering(r) for k, r in runs.items()}
    fig, axes = plt.subplots(4, 1, figsize=(9, 10))
    w = (1.0, 1.25)
    for ax, (label, res) in zip(axes[:3], runs.items()):
        t = res.time
        k = (t >= w[0]) & (t <= w[1])
        ax.step(t[k], np.clip(res["u_c"][k], -1.5, 1.5), where="post", color="0.7", lw=0.8,
                label="law output $u_c$ (clipped to ±1.5)")
        if "PIDSMC" in label:
            ax.step(t[k], res["u_f"][k], where="post", color="tab:green", lw=1.0,
                    label="filtered $u_f$")
        ax.step(t[k], res["u"][k], where="post", color="tab:blue", lw=1.0,
                label="valve command $u$")
        ax.set_ylim(-1.6, 1.6)
        ax.set_xlim(*w)
        ax.set_ylabel("command [-]")
        ax.set_title(f"{label}: chattering RMS(Δu) = {measures[label]:.3f} per tick")
        ax.legend(loc="upper right", fontsize=8)
    for label, res in runs.items():
        t = res.time
        k = t >= 0.2
        axes[3].plot(t[k], (res["x"][k] - res["xd"][k]) * 1e3, lw=0.8, label=label)
    axes[3].set_ylabel("error $x - x_d$ [mm]")
    axes[3].set_xlabel("time [s]")
    axes[2].set_xlabel("time [s]")
    axes[3].legend(loc="upper right", fontsize=8)
    axes[3].set_title("tracking error, realistic 1 kHz loop, 1.0 Hz sinusoid")
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(json.dumps({"chattering_rms_du": measures, "figure": args.out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
