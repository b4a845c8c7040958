"""The numbers the docs print are the numbers the code gives.

docs/benchmarks.md carries the `pfpa compare --realistic` table. Two of its ideal rows
are re-run here (the cheap ones); if the model, a default or a metric changes, this
fails until the table is regenerated -- the docs cannot drift from the code.
"""
import re
from pathlib import Path

import pytest

from pfpa_blocks.sim.experiments import Scenario, compare

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
ROW = re.compile(r"^\| (SMC|PIDSMC|PID) ([\d.]+) Hz \| (\w+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|",
                 re.M)


def doc_rows():
    rows = {}
    for name, f, setting, rms, mean, mx in ROW.findall(DOC.read_text()):
        rows[(name.lower(), float(f), setting)] = (float(rms), float(mean), float(mx))
    return rows


def test_the_docs_table_has_every_controller_and_setting():
    rows = doc_rows()
    for c in ("smc", "pidsmc", "pid"):
        for f in (0.5, 1.0):
            for st in ("ideal", "sampled", "realistic"):
                assert (c, f, st) in rows, f"docs/benchmarks.md lacks {c} {f} Hz {st}"


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_ideal_rows_match_a_fresh_run(controller):
    rms, mean, mx = doc_rows()[(controller, 0.5, "ideal")]
    row = compare([Scenario(controller, 0.5)])[0]
    # the table prints 4 decimals in mm: agree to that rounding (plus solver noise)
    for got, printed in ((row["rms_mm"], rms), (row["mean_mm"], mean), (row["max_mm"], mx)):
        assert got == pytest.approx(printed, abs=6e-4, rel=2e-3)
