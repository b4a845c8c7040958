"""Tracking metrics against closed-form values, and the claims checker."""
import json
import subprocess
import sys

import numpy as np
import pytest

from pfpa_blocks.sim.experiments import claims, markdown_table
from pfpa_blocks.sim.metrics import tracking_metrics


def test_metrics_of_a_sinusoidal_error_are_the_textbook_values():
    t = np.linspace(0, 10, 100001)
    A = 2e-3
    xd = np.zeros_like(t)
    x = A * np.sin(2 * np.pi * 1.0 * t)
    m = tracking_metrics(t, x, xd, t_start=2.0)
    assert m.rms == pytest.approx(A / np.sqrt(2), rel=1e-4)
    assert m.mean == pytest.approx(2 * A / np.pi, rel=1e-4)
    assert m.max == pytest.approx(A, rel=1e-6)
    assert abs(m.bias) < 1e-7
    assert m.samples == np.count_nonzero(t >= 2.0)


def test_reaching_phase_is_excluded():
    t = np.linspace(0, 4, 4001)
    x = np.where(t < 1.0, 5e-3, 1e-4)
    m = tracking_metrics(t, x, np.zeros_like(t), t_start=1.0)
    assert m.max == pytest.approx(1e-4)
    assert m.as_mm()["max_mm"] == pytest.approx(0.1)


def test_metric_input_errors():
    t = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match=r"t_start=5 s is outside the allowed range \[0, 1\]"):
        tracking_metrics(t, t, t, t_start=5)
    with pytest.raises(ValueError, match="same shape"):
        tracking_metrics(t, t[:-1], t)
    with pytest.raises(ValueError, match="finite"):
        tracking_metrics(t, np.full(11, np.nan), t, t_start=0)


def _row(c, f, v, setting="ideal"):
    return {"controller": c, "freq_hz": f, "setting": setting,
            "rms_mm": v, "mean_mm": v, "max_mm": v}


def test_claims_checker_reports_both_ways():
    rows = [_row("smc", 0.5, 1.0), _row("smc", 1.0, 2.0),
            _row("pidsmc", 0.5, 0.5), _row("pidsmc", 1.0, 3.0)]
    verdict = {c["claim"]: c["holds"] for c in claims(rows)}
    assert verdict["PIDSMC beats SMC at 0.5 Hz"] is True
    assert verdict["PIDSMC beats SMC at 1 Hz"] is False
    assert verdict["smc: 1 Hz errors exceed 0.5 Hz"] is True
    table = markdown_table(rows)
    assert table.count("\n") == len(rows) + 1


def test_pfpa_compare_json_and_files(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pfpa_blocks.cli", "compare", "--json",
                          "--controllers", "smc", "--duration", "2.5", "--t-start", "1.0",
                          "--out", str(tmp_path)], capture_output=True, text=True, check=True)
    rows = json.loads(out.stdout)
    assert [(r["controller"], r["freq_hz"]) for r in rows] == [("smc", 0.5), ("smc", 1.0)]
    for r in rows:
        assert {"controller", "freq_hz", "rms_mm", "mean_mm", "max_mm"} <= set(r)
        assert 0 < r["mean_mm"] <= r["rms_mm"] <= r["max_mm"]
    saved = json.loads((tmp_path / "compare.json").read_text())
    assert [s["rms_mm"] for s in saved] == [r["rms_mm"] for r in rows]
    assert (tmp_path / "compare.csv").read_text().startswith("controller,freq_hz")
    assert "paper RMS" in (tmp_path / "compare.md").read_text()
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(pngs) == 2 and all(p.stat().st_size > 10_000 for p in tmp_path.glob("*.png"))


def test_pfpa_compare_rejects_unknown_controller():
    out = subprocess.run([sys.executable, "-m", "pfpa_blocks.cli", "compare",
                          "--controllers", "lqr"], capture_output=True, text=True)
    assert out.returncode == 2
    assert "controller='lqr' is not registered" in out.stderr
