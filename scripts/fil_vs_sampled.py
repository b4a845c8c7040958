"""Firmware in the loop vs the sampled-data simulation over reference offsets spanning one
position code (docs/rig.md, "FIL vs the simulation").

    .venv/bin/python scripts/fil_vs_sampled.py [--estimator tracking] [--offsets 10]
        [--no-pwm] [--tick firmware|python] [--json]

PIDSMC, 0.5 Hz, 20 s, metrics after 2 s on the measured position, noise-free 10-bit
sensors, shipped calibration. The reference offset is 12.7 mm + j LSB / N, j = 0..N-1
(LSB = 50.8 mm / 1024; the plant waits at rest on the reference's start on both sides),
so the quantisation grid sits at N positions across one code relative to the reference.
Each case runs twice: the firmware side is the FIL's replica (``tests/fil_replica.py``:
the host-built firmware tick against the FIL plant in the harness's order, which
``tests/test_rig_fil.py`` holds to the real FIL tick by tick), the other side
:func:`pfpa_blocks.sim.sampled.simulate_sampled`. Printed per metric: both sides' means
over the offsets and the mean, standard deviation and standard error of the per-offset
difference 100 (FIL - sim) / sim.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the replica's home

import fil_replica  # noqa: E402
from pfpa_blocks.model import sensors  # noqa: E402
from pfpa_blocks.control.estimators import make_estimator  # noqa: E402
from pfpa_blocks.sim.metrics import tracking_metrics  # noqa: E402
from pfpa_blocks.model.params import Trajectory  # noqa: E402
from pfpa_blocks.rig import protocol as P  # noqa: E402
from pfpa_blocks.rig.serial_rig import run_params  # noqa: E402
from pfpa_blocks.sim.sampled import simulate_sampled  # noqa: E402
from pfpa_blocks.control.sensing import SensorSuite

DURATION_S = 20.0
T_START_S = 2.0
METRICS = ("rms", "mean", "max")
LSB_M = sensors.Potentiometer().code_calibration(sensors.ADC())[1]


def one_case(lib, offset: float, estimator: str, pwm: bool = True,
             tick: str = "firmware") -> dict:
    """Metrics [mm] of both sides for one reference offset [m]."""
    traj = Trajectory(freq_hz=0.5, offset=offset)
    values = run_params("pidsmc", traj, **P.estimator_fields(estimator))
    n = int(round(DURATION_S * 1000)) + 1
    x_mm, _ = fil_replica.replay(lib, values, offset, n, pwm=pwm, tick=tick)
    sim = simulate_sampled("pidsmc", trajectory=traj, duration=DURATION_S,
                           sensor_suite=SensorSuite(
                               noise_volts=0.0, estimator=make_estimator(estimator)))
    m_fil = tracking_metrics(sim.time, x_mm * 1e-3, sim["xd"], T_START_S)
    m_sim = tracking_metrics(sim.time, sim["x_meas"], sim["xd"], T_START_S)
    return {"offset_mm": offset * 1e3,
            "fil": [getattr(m_fil, k) * 1e3 for k in METRICS],
            "sim": [getattr(m_sim, k) * 1e3 for k in METRICS]}


def summary(rows: list[dict]) -> dict:
    """Per metric: both sides' means, and the per-offset percent difference's mean,
    sample standard deviation and standard error."""
    fil, sim = np.array([r["fil"] for r in rows]), np.array([r["sim"] for r in rows])
    d = 100.0 * (fil - sim) / sim
    out = {}
    for i, k in enumerate(METRICS):
        sd = float(d[:, i].std(ddof=1)) if len(rows) > 1 else float("nan")
        out[k] = {"fil_mm": float(fil[:, i].mean()), "sim_mm": float(sim[:, i].mean()),
                  "diff_pct_mean": float(d[:, i].mean()), "diff_pct_sd": sd,
                  "diff_pct_se": sd / np.sqrt(len(rows)),
                  "within_1pct": int((np.abs(d[:, i]) <= 1.0).sum()), "cases": len(rows)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default="tracking", choices=sorted(P.FIRMWARE_ESTIMATORS))
    ap.add_argument("--offsets", type=int, default=10, help="N, offsets across one code")
    ap.add_argument("--no-pwm", action="store_true",
                    help="the firmware side's plant gets the unquantised command")
    ap.add_argument("--tick", default="firmware", choices=fil_replica.TICKS,
                    help="the firmware side's controller: the host-built firmware tick "
                         "(the FIL) or the package's controller_step")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.offsets < 1:
        raise ValueError(f"offsets={args.offsets!r} is outside the allowed range 1..")
    lib = fil_replica.load()
    rows = []
    for j in range(args.offsets):
        rows.append(one_case(lib, 12.7e-3 + j * LSB_M / args.offsets, args.estimator,
                             pwm=not args.no_pwm, tick=args.tick))
        if not args.json:
            r = rows[-1]
            print(f"offset {r['offset_mm']:.5f} mm  FIL " + " ".join(f"{v:.4f}" for v in r["fil"])
                  + "  sim " + " ".join(f"{v:.4f}" for v in r["sim"]), flush=True)
    s = summary(rows)
    if args.json:
        print(json.dumps({"estimator": args.estimator, "pwm": not args.no_pwm, "tick": args.tick,
                          "rows": rows, "summary": s}, indent=1))
    else:
        for k, v in s.items():
            print(f"{k}: FIL {v['fil_mm']:.4f} mm, sim {v['sim_mm']:.4f} mm; difference "
                  f"{v['diff_pct_mean']:+.2f} % (sd {v['diff_pct_sd']:.2f}, se "
                  f"{v['diff_pct_se']:.2f}), within 1 %: {v['within_1pct']}/{v['cases']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
