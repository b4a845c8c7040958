"""Identification on simulated rigs over many seeds: errors, interval coverage, fits.

    .venv/bin/python scripts/identify_seed_study.py --seeds 20 [--integrator rk4] [--json]
    .venv/bin/python scripts/identify_seed_study.py --seeds 20 --rig sim   # the rig path
    .venv/bin/python scripts/identify_seed_study.py --seeds 1 --rig fil [--fil-noise]

Each seed draws a perturbed plant (pfpa_blocks.ident.simulated_logs.perturbed_plant, +/-25 %
on stiffness scale, discharge coefficient, damping and supply pressure) and identifies
it: by default from the standard open-loop experiments simulated with realistic sensors
(offline, pfpa_blocks.ident.simulated_logs); with ``--rig sim`` by running them through the
open-loop mode of the emulated rig (SimulatedRig with that plant and realistic noisy
sensors) and with ``--rig fil`` of the real firmware in the loop (its ADC, no added
noise; with ``--fil-noise`` the same realistic noisy sensors), both through
pfpa_blocks.ident.identify_rig.
With ``--valve`` each rig also has a valve spool drawn per seed
(pfpa_blocks.ident.simulated_logs.perturbed_valve: lag 2-8 ms, dead band 2-8 %), identified
with the rest; with ``--missing second-order`` that spool is a second-order one
(SecondOrderSpool, natural time the drawn lag, damping ratio 0.3): a dynamic the model
lacks, for the structure test.
Printed per parameter: the largest relative error, and the share of seeds whose true
value lies in the reported 95 % interval; and the smallest held-out position fit.
``--json`` also prints each seed's row: per parameter the relative error, ``z`` (value -
truth in standard errors) and whether the interval covers the truth.
"""
from __future__ import annotations

import argparse
import json
import tempfile

from pfpa_blocks.ident.identify import IdentificationError, identify_logs
from pfpa_blocks.ident.identify_rig import identify_rig
from pfpa_blocks.rig import RigError, connect
from pfpa_blocks.ident.simulated_logs import (PERTURBED_FIELDS, PERTURBED_P_MAX,
                                              perturbed_plant, perturbed_valve,
                                              realistic_sensors,
                                              simulate_identification_logs)
from pfpa_blocks.model.valve import SecondOrderSpool

#: The valve's fitted quantities and the fields of the truth they estimate.
VALVE_ESTIMATES = {"spool_lag": "tau", "deadband": "deadband"}
#: The acceptance's accuracy per parameter: (kind, tolerance): relative, or absolute [-].
ACCURACY = {"stiffness_scale": ("rel", 0.03), "discharge_coefficient": ("rel", 0.03),
            "damping": ("rel", 0.10), "spool_lag": ("rel", 0.20), "deadband": ("abs", 0.01)}
#: The missing dynamic's damping ratio (an overshooting spool).
MISSING_ZETA = 0.3


def identify_seed(seed: int, truth, rig: str | None, integrator: str = "rk4",
                  fil_noise: bool = False, noise_offset: int = 0, valve=None):
    """The identification of one perturbed rig: offline (``rig`` None) or on a rig
    (``fil_noise``: the FIL's sensors noisy as the emulated rig's); the sensor noise is
    drawn from seed ``seed + noise_offset``; ``valve``: the rig's spool (None: ideal)."""
    noise_seed = seed + noise_offset
    if rig is None:
        with tempfile.TemporaryDirectory() as d:
            return identify_logs(simulate_identification_logs(d, truth, seed=noise_seed,
                                                              integrator=integrator,
                                                              valve=valve), valve="fit")
    kw = {"sensors": realistic_sensors(noise_seed)} if rig == "sim" or fil_noise else {}
    if valve is not None:
        kw["valve"] = valve
    with connect(rig, plant=truth, x0=0.0, **kw) as r:
        return identify_rig(r, run_kwargs={"p_max": PERTURBED_P_MAX})


def one_seed(seed: int, integrator: str, rig: str | None = None,
             fil_noise: bool = False, noise_offset: int = 0, valve: bool = False,
             missing: str | None = None) -> dict:
    truth, mult = perturbed_plant(seed)
    spool = perturbed_valve(seed) if valve or missing else None
    rig_valve = spool if missing is None else SecondOrderSpool(spool.tau, MISSING_ZETA,
                                                                spool.deadband)
    res = identify_seed(seed, truth, rig, integrator, fil_noise, noise_offset, rig_valve)
    analysis = res.residual_analysis
    row = {"seed": seed, "noise_seed": seed + noise_offset, "multipliers": mult,
           "valve": None if spool is None else {"tau": spool.tau, "deadband": spool.deadband},
           "missing": missing,
           "structure_rejected": bool(analysis is not None and analysis.rejected),
           "correlation_length": None if analysis is None else analysis.correlation_length(),
           "branches_differ": res.branches_differ,
           "dead_time_ticks": res.delay_ticks, "residual_rms": res.residual_rms,
           "fit": min(v["fit_identified"] for v in res.validation.values()),
           "fit_paper": min(v["fit_paper"] for v in res.validation.values()),
           "warnings": res.warnings}
    truths = {name: getattr(truth, name) for name in PERTURBED_FIELDS}
    if spool is not None:
        truths.update({k: getattr(spool, f) for k, f in VALVE_ESTIMATES.items()})
    for name, true in truths.items():
        est = res.estimates.get(name)
        if est is None:                       # the branches were split
            est = res.estimates["discharge_fill"]
        lo, hi = est.interval
        kind, tol = ACCURACY.get(name, ("rel", float("inf")))
        err = est.value / true - 1.0 if kind == "rel" else est.value - true
        row[name] = {"true": true, "value": est.value, "rel_err": est.value / true - 1.0,
                     "abs_err": est.value - true,
                     "accurate": bool(abs(err) <= tol),
                     "z": (est.value - true) / est.se if est.se > 0 else float("inf"),
                     "covered": bool(lo <= true <= hi), "identified": bool(est.identified)}
    # an "identified" interval that excludes the truth with no warning at all
    row["silent_miss"] = bool(not res.warnings and any(
        r["identified"] and not r["covered"] for r in (row[n] for n in truths)))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--integrator", default="rk4", choices=["rk4", "LSODA", "compiled"],
                    help="the simulated rig's integrator (the fit always uses LSODA)")
    ap.add_argument("--rig", default=None, choices=["sim", "fil"],
                    help="run the experiments on a rig (default: offline simulated logs)")
    ap.add_argument("--fil-noise", action="store_true",
                    help="with --rig fil: realistic noisy sensors (default: the ADC alone)")
    ap.add_argument("--noise-seed-offset", type=int, default=0,
                    help="draw each seed's sensor noise from seed + this (default 0: the "
                         "plant's seed; an offset gives noise independent of earlier runs)")
    ap.add_argument("--valve", action="store_true",
                    help="each rig has a valve spool drawn per seed (lag 2-8 ms, dead band 2-8 %%)")
    ap.add_argument("--missing", default=None, choices=["second-order"],
                    help="the rig's spool is second-order: a dynamic the model lacks")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.fil_noise and args.rig != "fil":
        ap.error("--fil-noise needs --rig fil")
    rows = []
    for seed in range(args.first, args.first + args.seeds):
        try:
            rows.append(one_seed(seed, args.integrator, args.rig, args.fil_noise,
                                 args.noise_seed_offset, args.valve, args.missing))
        except (RigError, IdentificationError, ValueError) as exc:
            # kept, and counted as covering nothing: a study that drops its failures
            # overstates the coverage
            rows.append({"seed": seed, "noise_seed": seed + args.noise_seed_offset,
                         "failed": f"{type(exc).__name__}: {exc}",
                         **{name: {"covered": False} for name in PERTURBED_FIELDS}})
        if args.json:
            print(json.dumps(rows[-1]), flush=True)
    n = len(rows)
    ok = [r for r in rows if "failed" not in r]
    noise = " with realistic noisy sensors" if args.fil_noise else ""
    print(f"{n} seeds, " + (f"on the rig {args.rig!r}{noise}" if args.rig else
                              f"offline logs, simulated rig integrator {args.integrator}")
          + f"; {n - len(ok)} failed (counted as not covered)")
    if not ok:
        return 1
    names = list(PERTURBED_FIELDS) + (list(VALVE_ESTIMATES) if args.valve or args.missing
                                      else [])
    for name in names:
        worst = max(abs(r[name]["rel_err"]) for r in ok)
        worst_abs = max(abs(r[name]["abs_err"]) for r in ok)
        cov = sum(r[name]["covered"] for r in rows) / n
        acc = sum(r[name].get("accurate", False) for r in rows)
        print(f"  {name:22s} max |rel err| {100 * worst:.3f} % (abs {worst_abs:.4g})   "
              f"accurate in {acc} of {n}   95 % interval covers {100 * cov:.0f} % of seeds "
              f"({sum(r[name]['covered'] for r in rows)} of {n})")
    print(f"  held-out position fit: min {min(r['fit'] for r in ok):.2f} % "
          f"(paper's model: min {min(r['fit_paper'] for r in ok):.1f} %)")
    print(f"  branches split in {sum(r['branches_differ'] for r in ok)} of {len(ok)} seeds; "
          f"dead time {sorted({r['dead_time_ticks'] for r in ok})} ticks; residual rms "
          f"{min(r['residual_rms'] for r in ok):.3f}..{max(r['residual_rms'] for r in ok):.3f}")
    print(f"  structure test rejected in {sum(r['structure_rejected'] for r in ok)} of "
          f"{n} seeds; 'identified' intervals excluding the truth with no warning: "
          f"{sum(r['silent_miss'] for r in ok)} seeds")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
