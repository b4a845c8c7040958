"""Measure how far the compiled continuous loop's tracking metrics are from the reference
path's, beside the compiled path's own spread under rounding-level changes of its initial
state (what tests/test_continuous.py asserts), and write them to
benchmarks/data/continuous_spread.json (docs/simulation.md quotes this file).

    .venv/bin/python scripts/continuous_spread.py [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import pfpa_blocks as pb
from pfpa_blocks.sim import loops
from pfpa_blocks.sim.metrics import response_metrics

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "continuous_spread.json"
METRICS = ("rms", "mean", "max", "bias")
#: As in tests/test_continuous.py: x0 and p0 moved by 1 and 2 ulps either way.
PERTURBATIONS = [(q, n) for q in ("plant_x", "plant_p") for n in (-2, -1, 1, 2)]


def moved(state, i, n):
    out = np.array(state, dtype=float)
    for _ in range(abs(n)):
        out[i] = np.nextafter(out[i], np.sign(n) * np.inf)
    return out


def measure(controller: str) -> dict:
    loop = pb.closed_loop(controller, trajectory=pb.Trajectory(freq_hz=1.0))
    x0, labels = loops.initial_state(loop), list(loop.state_labels)
    ref = response_metrics(pb.simulate(loop, duration=10.0, kernel="python")).to_dict()
    runs = [response_metrics(pb.simulate(loop, duration=10.0, kernel="compiled")).to_dict()]
    runs += [response_metrics(pb.simulate(loop, duration=10.0, kernel="compiled",
                                          initial=moved(x0, labels.index(q), n))).to_dict()
             for q, n in PERTURBATIONS]
    out = {}
    for k in METRICS:
        values = [r[k] for r in runs]
        out[k] = {"reference": ref[k], "compiled": values[0],
                  "compiled_vs_reference_rel": values[0] / ref[k] - 1.0,
                  "ensemble_min": min(values), "ensemble_max": max(values),
                  "ensemble_width_rel": (max(values) - min(values)) / abs(ref[k])}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    result = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "machine": platform.processor() or platform.machine(),
              "numba_opt": os.environ.get("NUMBA_OPT", "default"),
              "duration_s": 10.0, "t_start_s": 2.0, "trajectory_hz": 1.0,
              "perturbations": [f"{q} {n:+d} ulp" for q, n in PERTURBATIONS],
              "controllers": {c: measure(c) for c in ("smc", "pidsmc", "pid")}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    for c, m in result["controllers"].items():
        print(c, ", ".join(f"{k} {100 * v['compiled_vs_reference_rel']:+.4f} % "
                           f"(ensemble width {100 * v['ensemble_width_rel']:.4f} %)"
                           for k, v in m.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
