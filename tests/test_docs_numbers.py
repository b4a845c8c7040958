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


# -- measured numbers: the site's marks read measurement files (mkdocs_hooks.py) ----------
def _hooks_and_measurements():
    import importlib.util
    import sys

    import labs_support
    hooks = labs_support.site_hooks()
    sys.path.insert(0, str(labs_support.ROOT / "benchmarks"))
    import measurements
    return hooks, measurements


def test_a_measured_mark_prints_the_file_value_and_a_missing_one_fails_the_build(tmp_path):
    from mkdocs.exceptions import PluginError

    hooks, measurements = _hooks_and_measurements()
    measurements.write("demo", {"wall_s": 12.345, "runs": {"a": [1.5, 2.25]}}, "demo --run",
                       data_dir=tmp_path)
    text = ("took {{ measured demo wall_s .1f }} s, second run {{ measured demo runs.a.1 }}; "
            "{{ measured-at demo }}")
    out = hooks.measured_numbers(text, "page.md", data_dir=tmp_path)
    record = measurements.read("demo", tmp_path)
    assert out.startswith("took 12.3 s, second run 2.25; " + record["measured"][:10] + " on ")
    assert "`demo --run`" in out and record["machine"] in out
    for bad in ("{{ measured demo nosuch .1f }}", "{{ measured nofile wall_s }}"):
        with pytest.raises(PluginError, match="page.md"):
            hooks.measured_numbers(bad, "page.md", data_dir=tmp_path)


def test_every_measurement_file_the_docs_quote_exists_and_has_its_key():
    import labs_support
    hooks, _ = _hooks_and_measurements()
    docs = labs_support.ROOT / "docs"
    for page in sorted(docs.glob("*.md")):
        hooks.measured_numbers(page.read_text(encoding="utf-8"), page.name)   # raises if not
