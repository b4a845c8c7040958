"""Benchmark: how fast the rig's host side, the emulator and the firmware in the loop run.

    python benchmarks/bench_rig.py            # table
    python benchmarks/bench_rig.py --json     # one JSON object
    options: --duration 5 (simulated s per run), --no-fil

Timed in one run on the same machine (a shared machine makes only ratios meaningful):

* ``decode_us_per_frame``, ``encode_us_per_frame``: the protocol's frame codec
  (pure-Python CRC) on TELEMETRY frames;
* ``emulator_realtime_factor``: simulated seconds per wall second of a PIDSMC run on
  ``SimulatedRig(speed=None)`` (faster than real time when > 1), with the per-tick cost
  of its parts (``tick_measure_us``, ``tick_control_us``, ``tick_plant_us``);
* ``fil_realtime_factor``: the same run through the firmware in the loop (unpaced,
  gated on the host: at most 10 x real time, see ``pfpa_blocks.rig.fil``).
"""
from __future__ import annotations

import argparse
import json
import time


def _codec(n: int = 3000) -> dict:
    from pfpa_blocks.rig import protocol as P

    tel = {"tick": 1, "run_tick": 0, "x": 0.0127, "p": 2e5, "xd": 0.0127, "u": 0.1,
           "valve_counts": 879, "flags": 5, "isr_cycles": 9000}
    t0 = time.perf_counter()
    frames = [P.encode("TELEMETRY", i, tel) for i in range(n)]
    t1 = time.perf_counter()
    got = P.StreamDecoder().feed(b"".join(frames))
    t2 = time.perf_counter()
    assert len(got) == n
    return {"encode_us_per_frame": (t1 - t0) / n * 1e6, "decode_us_per_frame": (t2 - t1) / n * 1e6}


def _tick_parts(n: int = 1000) -> dict:
    from pfpa_blocks.rig import _sampled_adapter as A
    from pfpa_blocks.rig import protocol as P

    ad = A.SampledTickModel()
    ad.start(P.set_params_defaults())
    t0 = time.perf_counter()
    for _ in range(n):
        x, p = ad.measure()
    t1 = time.perf_counter()
    for _ in range(n):
        ad.control(x, p)
    t2 = time.perf_counter()
    for _ in range(n):
        ad.advance(0.0)
    t3 = time.perf_counter()
    return {"tick_measure_us": (t1 - t0) / n * 1e6, "tick_control_us": (t2 - t1) / n * 1e6,
            "tick_plant_us": (t3 - t2) / n * 1e6}


def _run(target: str, duration: float) -> float:
    from pfpa_blocks.rig import connect

    with connect(target) as rig:
        t0 = time.perf_counter()
        res = rig.run("pidsmc", duration=duration)
        wall = time.perf_counter() - t0
    assert res.stats.lossless
    return duration / wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-fil", action="store_true")
    args = ap.parse_args(argv)
    out = {**_codec(), **_tick_parts(), "emulator_realtime_factor": _run("sim", args.duration)}
    if not args.no_fil:
        from pfpa_blocks.rig.fil import FilUnavailable
        try:
            out["fil_realtime_factor"] = _run("fil", args.duration)
        except FilUnavailable as exc:
            out["fil_realtime_factor"] = None
            out["fil_unavailable"] = str(exc)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:28s} {v:.3f}" if isinstance(v, float) else f"{k:28s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
