"""Where the control interrupt's cycles go: a per-function profile of the PIDSMC tick.

Runs the simavr harness with its PC-sampling profile on (``PFPA_SIM_PROFILE``: every 11
cycles, while the Timer1 interrupt of the main PIDSMC run executes outside nested
interrupts, the program counter is counted; the harness writes the counts times 11, i.e.
cycles), maps the sampled addresses to the ELF's functions (``avr-nm``) and prints each
function's share and its estimated cycles per tick (share times the measured net average
of the interrupt).

    python firmware/tools/profile_tick.py              # after make -C firmware all sim
    make -C firmware profile                           # the same, building first

Use it before and after a change to the tick: docs/firmware.md, Timing, shows how the
average was brought under 50 % of the budget this way.
"""
from __future__ import annotations

import argparse
import bisect
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1]


def text_symbols(elf: Path) -> list[tuple[int, int, str]]:
    """(address, size, demangled name) of the ELF's code symbols, sorted by address."""
    out = subprocess.run(["avr-nm", "-n", "-S", "-C", str(elf)], capture_output=True,
                         text=True, check=True).stdout
    syms = []
    for line in out.splitlines():
        parts = line.split(None, 3)
        if len(parts) == 4 and parts[2] in "tTwW":
            syms.append((int(parts[0], 16), int(parts[1], 16), parts[3].strip()))
    return sorted(syms)


def attribute(samples: dict[int, int], syms: list[tuple[int, int, str]]) -> Counter:
    """Sampled cycles per function; an address inside no symbol is named by its address."""
    starts = [s[0] for s in syms]
    per = Counter()
    for addr, n in samples.items():
        i = bisect.bisect_right(starts, addr) - 1
        if i >= 0 and addr < syms[i][0] + max(syms[i][1], 2):
            per[syms[i][2]] += n
        else:
            per[f"?0x{addr:x}"] += n
    return per


def profile(elf: Path, sim: Path, seconds: float) -> tuple[Counter, dict]:
    """Run the harness with the profile on; (samples per function, the harness report)."""
    with tempfile.TemporaryDirectory() as tmp:
        prof, report = Path(tmp) / "prof.txt", Path(tmp) / "report.json"
        env = dict(os.environ, PFPA_SIM_PROFILE=str(prof))
        # the harness exits non-zero when a check fails (a short run skips none that
        # matter here); the profile and the report are written either way
        subprocess.run([str(sim), "--elf", str(elf), "--seconds", str(seconds), "--report",
                        str(report)], env=env, capture_output=True, text=True)
        if not prof.exists() or not report.exists():
            raise RuntimeError(f"{sim} wrote no profile: is it the harness of this checkout?")
        samples = {}
        for line in prof.read_text().splitlines():
            addr, n = line.split()
            samples[int(addr, 16)] = int(n)
        return attribute(samples, text_symbols(elf)), json.loads(report.read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elf", type=Path, default=FIRMWARE / "build" / "pfpa_rig.elf")
    ap.add_argument("--sim", type=Path, default=FIRMWARE / "build" / "pfpa_sim")
    ap.add_argument("--seconds", type=float, default=4.0,
                    help="simulated seconds of the harness run (default 4)")
    ap.add_argument("--top", type=int, default=20, help="functions to list (default 20)")
    args = ap.parse_args(argv)
    if not 1.0 <= args.seconds <= 60.0:
        ap.error(f"--seconds={args.seconds} is outside the allowed range [1, 60]")
    if args.top < 1:
        ap.error(f"--top={args.top} must be at least 1")
    for p, what in ((args.elf, "make -C firmware"), (args.sim, "make -C firmware sim")):
        if not p.exists():
            ap.error(f"{p} does not exist: run `{what}` first")
    per, report = profile(args.elf, args.sim, args.seconds)
    total = sum(per.values())
    if total == 0:
        print("no samples: the PIDSMC run did not take place (see the harness's checks)",
              file=sys.stderr)
        return 1
    avg = report["isr_avg_cycles"]
    print(f"PIDSMC control interrupt: {avg:.0f} cycles per tick on average "
          f"({100 * avg / report['isr_budget_cycles']:.1f} % of the budget), "
          f"{total} cycles sampled (every 11th) over {report['ticks']} ticks")
    print(f"{'share':>7} {'cycles/tick':>11}  function")
    for name, n in per.most_common(args.top):
        print(f"{100 * n / total:6.2f}% {avg * n / total:11.0f}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
