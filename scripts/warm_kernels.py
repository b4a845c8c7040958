"""Fill the numba disk cache of the compiled kernels once, at install time (`make venv`,
hence `make labs`, `make demo`, `make test`), so that a student's first simulation cell
loads compiled code (about a second) instead of compiling it (tens of seconds).

Runs every controller through the compiled paths a lab or the CLI reaches -- the
continuous loop, the 1 kHz loop in the sampled and realistic settings with every
registered estimator, and a sweep's batch -- for a few milliseconds of simulated time
each, and prints what it did and how long it took. Without numba (the ``fast`` extra)
it says so and does nothing. Only the public API is used: the same calls, hence the
same compiled functions and cache entries, as the labs'.
"""
from __future__ import annotations

import importlib.util
import sys
import time


def main() -> int:
    if importlib.util.find_spec("numba") is None:
        print("warm_kernels: numba is not installed; the Python paths run (nothing to compile)")
        return 0
    t_all = time.perf_counter()
    print("warm_kernels: compiling the simulation kernels once for this machine "
          "(numba's disk cache; a few minutes the first time, seconds when cached) ...",
          flush=True)
    import pfpa_blocks as pb
    from pfpa_blocks.control.estimators import ESTIMATORS
    from pfpa_blocks.sim.sampled import simulate_sampled
    from pfpa_blocks.sim.sweep import mismatch_cases, sweep

    duration = 0.02
    steps = []
    for controller in pb.CONTROLLERS:
        steps.append((f"{controller}: continuous loop",
                      lambda c=controller: pb.simulate(pb.closed_loop(c), duration=duration)))
        if controller == "smc":   # lab 03 starts without the command filter
            steps.append(("smc: continuous loop, no filter",
                          lambda: pb.simulate(pb.closed_loop("smc", filter_params=None),
                                              duration=duration)))
        steps.append((f"{controller}: 1 kHz loop, sampled",
                      lambda c=controller: simulate_sampled(c, duration=duration,
                                                            sensor_suite="sampled")))
        # the default estimator as the labs and the tuning panel call it (no estimator
        # argument): a specialisation of its own, not the same as naming it
        steps.append((f"{controller}: 1 kHz loop, realistic, default estimator",
                      lambda c=controller: simulate_sampled(c, duration=duration,
                                                            sensor_suite="realistic")))
        for name in ESTIMATORS:
            steps.append((f"{controller}: 1 kHz loop, realistic, {name}",
                          lambda c=controller, e=name: simulate_sampled(
                              c, duration=duration, sensor_suite="realistic", estimator=e)))
    steps.append(("pidsmc: sweep batch, realistic",
                  lambda: sweep(mismatch_cases(2, seed=1), controller="pidsmc",
                                setting="realistic", duration=duration, t_start=0.0,
                                progress=False)))
    for label, run in steps:
        t0 = time.perf_counter()
        run()
        print(f"  {label}: {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"warm_kernels: done in {time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
