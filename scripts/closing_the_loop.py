"""Closing the loop: SMC and PIDSMC on a perturbed rig, with the identified model and the paper's.

    .venv/bin/python scripts/closing_the_loop.py --seed 3 [--fil] [--duration 4]

A perturbed plant (pfpa_blocks.ident.simulated_logs.perturbed_plant) is identified from the
standard simulated logs (realistic sensors); its rig model file is written and, on the
emulated rig (the perturbed plant as its true plant) and with ``--fil`` on the firmware
in the loop (the firmware compiled from the identified file's tables by
gen_model_tables.py --model), each controller runs the 0.5 Hz reference with the
identified model, the paper's model and (emulator only: the firmware has no tables for
it) the true plant as its model. Printed: rms / max error after ``--t-start``.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from pfpa_blocks.ident.identify import identify_logs
from pfpa_blocks.rig.model_file import RigModel, load_rig_model
from pfpa_blocks.rig.tracking import compare_models, fil_rig_for, simulated_rig_for
from pfpa_blocks.ident.simulated_logs import perturbed_plant, simulate_identification_logs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--t-start", type=float, default=2.0)
    ap.add_argument("--fil", action="store_true", help="also on the firmware in the loop")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    truth, mult = perturbed_plant(args.seed)
    print(f"seed {args.seed}: " + ", ".join(f"{k} x{v:.3f}" for k, v in mult.items()))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        res = identify_logs(simulate_identification_logs(d / "logs", truth, seed=args.seed,
                                                         integrator="LSODA"))
        identified = load_rig_model(res.write_model(d / "identified.json"))
        models = {"identified": identified, "paper": RigModel()}
        rigs = {"emulator": (simulated_rig_for(truth),
                             {**models, "true plant": RigModel(plant=truth)})}
        if args.fil:
            rigs["fil"] = (fil_rig_for(truth, d / "fil"), models)
        for rig_name, (open_rig, these) in rigs.items():
            for controller in ("smc", "pidsmc"):
                got = compare_models(these, open_rig, controller, duration=args.duration,
                                     t_start=args.t_start)
                for label, m in got.items():
                    rows.append({"rig": rig_name, "controller": controller, "model": label,
                                 "rms_mm": m.rms * 1e3, "max_mm": m.max * 1e3})
                    print(f"{rig_name:8s} {controller:6s} model {label:10s}: rms "
                          f"{m.rms * 1e3:.3f} mm, max {m.max * 1e3:.3f} mm", flush=True)
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
