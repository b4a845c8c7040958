"""Run a command and keep what it measured as a measurement file (benchmarks/measurements.py).

    python benchmarks/record.py NAME -- COMMAND ...          # COMMAND prints JSON
    python benchmarks/record.py NAME --wall-only -- COMMAND  # only its wall time

writes ``benchmarks/data/NAME.json``: the JSON the command printed (under ``rows`` when
it is a list) and ``wall_s``, the command's wall time, with the date, the machine and
the command. The command's exit status is passed on; nothing is written if it fails.
Examples (the files the docs read)::

    python benchmarks/record.py compare_realistic -- .venv/bin/pfpa compare --realistic --json
    python benchmarks/record.py docs_build --wall-only -- .venv/bin/mkdocs build --strict
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import measurements  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", help="measurement file name (benchmarks/data/NAME.json)")
    ap.add_argument("--wall-only", action="store_true",
                    help="keep only the wall time (the command's output is shown, not parsed)")
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" not in argv:
        ap.error("give the command after --")
    cut = argv.index("--")
    args, cmd = ap.parse_args(argv[:cut]), argv[cut + 1:]
    if not cmd:
        ap.error("give the command after --")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=None if args.wall_only else subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return proc.returncode
    values: dict = {}
    if not args.wall_only:
        printed = json.loads(proc.stdout)
        values = {"rows": printed} if isinstance(printed, list) else dict(printed)
    values["wall_s"] = round(wall, 1)
    path = measurements.write(args.name, values, " ".join(Path(cmd[0]).name if i == 0 else c
                                                          for i, c in enumerate(cmd)))
    print(f"{path}: {wall:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
