"""The benchmark scripts still run against the current package (they are not timed here:
performance is what the scripts themselves report, as ratios; this only keeps them from
rotting when an API or a message layout changes)."""
import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _run(script, *args):
    proc = subprocess.run([sys.executable, str(BENCH / script), *args, "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_bench_rig_runs_and_reports_every_quantity():
    out = _run("bench_rig.py", "--no-fil", "--duration", "0.3")
    for key in ("encode_us_per_frame", "decode_us_per_frame", "tick_measure_us",
                "tick_control_us", "tick_plant_us", "emulator_realtime_factor"):
        assert out[key] > 0, key


def test_bench_simulate_runs_and_reports_the_ratios():
    out = _run("bench_simulate.py", "--duration", "0.5", "--repeat", "1")
    for key in ("ratio_ct_over_fast", "ratio_fast_over_flat", "ratio_sampled_over_fast"):
        assert out[key] > 0, key
    # the fast path and the flat solve_ivp are the same computation as ct's
    assert out["max_abs_dx_m"] < 1e-9 and out["max_abs_dx_flat_m"] < 1e-9
    assert out["nfev_fast"] == out["nfev_flat"] > 0
    # the compiled sampled loop is the Python one compiled: same run for the same seed
    assert out["max_abs_dx_sampled_compiled_m"] <= 1e-9
    for key in ("t_sampled_compiled_s", "ratio_sampled_python_over_compiled",
                "t_first_call_s", "t_first_call_cached_s", "t_continuous_compiled_s",
                "ratio_fast_over_compiled", "ratio_ct_over_compiled",
                "t_first_call_continuous_s", "t_first_call_continuous_cached_s",
                "t_sweep_256_s", "ratio_sweep_python_over_compiled", "t_widget_update_s",
                "t_widget_slider_to_figure_median_s", "t_widget_slider_to_figure_p90_s"):
        assert out[key] > 0, key
    # lab 03's panel in a real kernel: every slider move brought a new figure
    assert len(out["t_widget_slider_to_figure_s"]) == out["widget_moves"] > 0
    # the compiled continuous loop is the same LSODA run on compiled functions; over this
    # 0.25 s window PIDSMC's chattering moves the metrics by ~1 % under rounding-level
    # differences (the 0.1 % agreement on 10 s is tests/test_continuous.py's)
    assert out["max_rel_metric_diff_continuous_compiled"] < 0.05
    assert out["sweep_cases"] == 256 and out["sweep_failed_cases"] == 0


def test_bench_estimators_runs_and_reports_every_key():
    rows = _run("bench_estimators.py", "--duration", "0.2", "--t-start", "0.05",
                "--controllers", "smc", "--estimators", "differences", "tracking",
                "--freqs", "0.5", "--jobs", "1")
    keys = {"controller", "estimator", "freq_hz", "default", "rms_mm", "mean_mm", "max_mm",
            "v_rms_err", "a_rms_err"}
    assert len(rows) == 2
    for r in rows:
        assert keys <= set(r), keys - set(r)
        assert r["controller"] == "smc" and r["freq_hz"] == 0.5
        assert r["v_rms_err"] > 0 and r["a_rms_err"] > 0 and r["max_mm"] >= r["rms_mm"] > 0
    from pfpa_blocks.control.estimators import DEFAULT_ESTIMATOR
    assert [r["default"] for r in rows] == [r["estimator"] == DEFAULT_ESTIMATOR for r in rows]
    # same seed, different estimators: really different runs
    assert rows[0]["a_rms_err"] != rows[1]["a_rms_err"]
