"""Benchmark: python-control's simulator vs the package's fast path, a flat solve_ivp
right-hand side (the floor), and the 1 kHz sampled-data path.

10 s of the PIDSMC loop tracking the paper's 1.0 Hz sinusoid, 1 kHz output points,
all four timed in one run on the same machine (ratios are what matter)::

    python benchmarks/bench_simulate.py            # human-readable
    python benchmarks/bench_simulate.py --json     # one JSON object
    python benchmarks/bench_simulate.py --widget-only --record   # (h) only

``--record`` also writes the measurement file the docs read
(``benchmarks/data/bench_simulate.json``, or ``bench_widget.json`` with
``--widget-only``; :mod:`measurements`).

(a) ``ct.input_output_response`` on the ``closed_loop`` system (reference path);
(b) ``pfpa_blocks.sim.simulate(kernel="python")``, the Python fast path (blocks composed in
    signal order);
(c) ``scipy.integrate.solve_ivp`` on a flat right-hand side: the same physics functions
    (``pfpa_blocks.model.physics``/``controllers``) called directly, with the command filter and
    the PIDSMC action written inline (first-order filter), no block machinery;
(d) ``pfpa_blocks.sim.sampled.simulate_sampled``: the 1 kHz controller with zero-order hold,
    in the ``"realistic"`` setting (10-bit sensors with noise, estimator, valve spool and
    dead band; RK4, 8 steps per tick); the ``"sampled"`` setting (exact measurements) is
    timed too (``t_sampled_exact_s``). Both with the Python tick (``kernel="python"``);
(e) the same realistic run compiled (``kernel="compiled"``, :mod:`pfpa_blocks.sim.kernels`):
    ``t_sampled_compiled_s``, ``ratio_sampled_python_over_compiled`` (against (d) in the
    same run) and ``max_abs_dx_sampled_compiled_m`` (same noise seed); and
    ``t_first_call_s``: the first compiled call in a fresh process with an empty numba
    cache (compile included), ``t_first_call_cached_s`` the same with the disk cache
    filled (what every later process pays); ``t_first_call_continuous_s`` (and
    ``_cached_s``) the same for the first compiled continuous run after it;
(f) the continuous loop compiled (``pb.simulate(kernel="compiled")``,
    :mod:`pfpa_blocks.sim.continuous`: the same functions compiled, LSODA):
    ``t_continuous_compiled_s``, ``ratio_fast_over_compiled`` against (b) (the Python
    fast path, ``kernel="python"``) and ``ratio_ct_over_compiled`` against (a), with
    ``max_rel_metric_diff_continuous_compiled`` (the largest relative difference of the
    RMS / mean / max tracking errors against (b));
(g) ``sweep`` over 256 realistic PIDSMC mismatch cases of 5 s (compiled batches,
    :mod:`pfpa_blocks.sim.batch`): ``t_sweep_256_s``, and
    ``ratio_sweep_python_over_compiled``: 256 times the Python sampled path's time per
    case (measured on two of the same cases) over ``t_sweep_256_s``;
(h) the tuning panel of labs 03 and 04 (:mod:`pfpa_blocks.course.tuning`) as a student uses it:
    a real IPython kernel (jupyter_client, the repository's Jupyter configuration) shows
    lab 03's panel (SMC, realistic, 0.5 Hz) and the benchmark moves its eta slider the
    way JupyterLab does (a ``comm_msg`` setting the slider's value); timed is slider
    message sent to the panel's new figure (the PNG of the Image widget) received,
    ``widget_moves`` moves: ``t_widget_slider_to_figure_median_s`` (target <= 0.2 s),
    ``_p90_s``, ``_max_s``, all of them in ``t_widget_slider_to_figure_s``, and the load
    average before and after (``widget_load_average``). The browser's decoding of the PNG
    is not included. ``t_widget_update_s``: one ``TuningPanel.update`` in this process,
    the simulation and the figure's PNG (4 s of realistic PIDSMC), warm.

All continuous runs use the package defaults: LSODA, rtol 1e-6, per-state atol.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import matplotlib
import numpy as np
from scipy.integrate import solve_ivp

matplotlib.use("Agg")  # the tuning panel's redraw, off screen

import pfpa_blocks as pb
from pfpa_blocks.model import blocks, physics
from pfpa_blocks.control import controllers
from pfpa_blocks.sim import sampled
from pfpa_blocks.sim.metrics import response_metrics
from pfpa_blocks.sim.sweep import SweepConfig, mismatch_cases, sweep
from pfpa_blocks.course.tuning import Tuning, TuningPanel
from pfpa_blocks.sim.simulate import state_scales


def flat_rhs(loop):
    """The loop's equations as one hand-written function (the floor for (b))."""
    info = loop.pfpa
    plant, model, gains, traj = info.plant, info.model, info.gains, info.trajectory
    filt = info.blocks["command_filter"]
    if filt.nstates != 1:
        raise ValueError("the flat right-hand side is written for a first-order filter")
    a_f, b_f = float(filt.A[0, 0]), float(filt.B[0, 0])
    c_f, c_fd, d_fd = float(filt.C[0, 0]), float(filt.C[1, 0]), float(filt.D[1, 0])
    ki, kd = gains.ki, gains.kd
    acceleration, smc_law = physics.acceleration, controllers.smc_law
    valve_mass_flow, plant_derivatives = physics.valve_mass_flow, physics.plant_derivatives
    reference_signals = blocks.reference_signals

    def rhs(t, s):
        int_e, xf, J, x, v, p = s
        xd, xd1, xd2, xd3 = reference_signals(t, traj)
        a = acceleration(x, v, p, plant)
        uc, _ = smc_law(x, v, a, p, xd, xd1, xd2, xd3, int_e, model, gains)
        uf = c_f * xf
        u = uf + ki * J + kd * (c_fd * xf + d_fd * uc)
        mdot = valve_mass_flow(u, p, plant)
        dx, dv, dp = plant_derivatives(x, v, p, mdot, plant)
        return np.array([x - xd, a_f * xf + b_f * uc, uf, dx, dv, dp])
    return rhs


def run(duration: float = 10.0, freq_hz: float = 1.0, repeat: int = 3) -> dict:
    import control as ct

    traj = pb.Trajectory(freq_hz=freq_hz)
    loop = pb.closed_loop("pidsmc", trajectory=traj)
    n = int(round(duration / 1e-3)) + 1
    T = np.linspace(0.0, duration, n)
    X0 = pb.initial_state(loop)
    atol = 1e-6 * state_scales(loop.state_labels)
    expected = ['smc_int_e', 'command_filter_u_f_f0', 'pid_action_int_u_f',
                'plant_x', 'plant_v', 'plant_p']
    if list(loop.state_labels) != expected:
        raise RuntimeError(f"unexpected state order {loop.state_labels}")

    def run_ct():
        with np.errstate(all="ignore"):
            return ct.input_output_response(
                loop, T, np.zeros(n), X0, return_states=True, solve_ivp_method="LSODA",
                solve_ivp_kwargs={"rtol": 1e-6, "atol": atol})

    def run_fast():
        return pb.simulate(loop, duration=duration, dt=1e-3, kernel="python")

    def run_continuous_compiled():
        return pb.simulate(loop, duration=duration, dt=1e-3, kernel="compiled")

    rhs = flat_rhs(loop)

    def run_flat():
        with np.errstate(all="ignore"):
            return solve_ivp(rhs, (0.0, duration), X0, t_eval=T, method="LSODA",
                             rtol=1e-6, atol=atol)

    def run_sampled():
        return sampled.simulate_sampled("pidsmc", trajectory=traj, duration=duration,
                                        sensor_suite="realistic", kernel="python")

    def run_sampled_exact():
        return sampled.simulate_sampled("pidsmc", trajectory=traj, duration=duration,
                                        sensor_suite="sampled", kernel="python")

    def run_sampled_compiled():
        return sampled.simulate_sampled("pidsmc", trajectory=traj, duration=duration,
                                        sensor_suite="realistic", kernel="compiled")

    run_sampled_compiled()  # compile (or load from the disk cache) outside the timing
    run_continuous_compiled()

    # rounds: each round runs all five side by side; the best time of each is kept, so a
    # burst of load from other processes does not bias one path
    runs = {"fast": run_fast, "flat": run_flat, "sampled": run_sampled,
            "sampled_exact": run_sampled_exact, "sampled_compiled": run_sampled_compiled,
            "continuous_compiled": run_continuous_compiled, "ct": run_ct}
    times = {k: [] for k in runs}
    out = {}
    for _ in range(repeat):
        for key, fn in runs.items():
            t0 = time.perf_counter()
            out[key] = fn()
            times[key].append(time.perf_counter() - t0)
    t_fast, t_flat, t_sampled, t_sampled_exact, t_ct = (
        min(times[k]) for k in ("fast", "flat", "sampled", "sampled_exact", "ct"))
    r_fast, r_flat, r_ct = out["fast"], out["flat"], out["ct"]
    t_compiled = min(times["sampled_compiled"])
    t_continuous = min(times["continuous_compiled"])
    sweep_times = sweep_timing(min(5.0, duration))
    x_ct = np.asarray(r_ct.outputs)[list(r_ct.output_labels).index("x")]
    m_fast = response_metrics(r_fast, t_start=min(2.0, duration / 2)).to_dict()
    m_compiled = response_metrics(out["continuous_compiled"],
                                  t_start=min(2.0, duration / 2)).to_dict()
    with tempfile.TemporaryDirectory() as cache:
        t_first, t_first_continuous = first_call_time(duration, cache)
        t_first_cached, t_first_continuous_cached = first_call_time(duration, cache)
    return {
        "t_ct_s": t_ct, "t_fast_s": t_fast, "t_flat_s": t_flat, "t_sampled_s": t_sampled,
        "ratio_ct_over_fast": t_ct / t_fast, "ratio_fast_over_flat": t_fast / t_flat,
        "ratio_sampled_over_fast": t_sampled / t_fast,
        "max_abs_dx_m": float(np.max(np.abs(x_ct - r_fast["x"]))),
        "max_abs_dx_flat_m": float(np.max(np.abs(r_flat.y[3] - r_fast["x"]))),
        "t_sampled_exact_s": t_sampled_exact,
        "t_sampled_compiled_s": t_compiled,
        "ratio_sampled_python_over_compiled": t_sampled / t_compiled,
        "max_abs_dx_sampled_compiled_m": float(np.max(np.abs(
            out["sampled_compiled"]["x"] - out["sampled"]["x"]))),
        "t_continuous_compiled_s": t_continuous,
        "ratio_fast_over_compiled": t_fast / t_continuous,
        "ratio_ct_over_compiled": t_ct / t_continuous,
        "max_abs_dx_continuous_compiled_m": float(np.max(np.abs(
            out["continuous_compiled"]["x"] - r_fast["x"]))),
        "max_rel_metric_diff_continuous_compiled": max(
            abs(m_compiled[k] / m_fast[k] - 1.0) for k in m_fast),
        **sweep_times,
        "t_widget_update_s": widget_update_time(min(4.0, duration), repeat),
        **widget_latency(),
        "t_first_call_s": t_first, "t_first_call_cached_s": t_first_cached,
        "t_first_call_continuous_s": t_first_continuous,
        "t_first_call_continuous_cached_s": t_first_continuous_cached,
        "nfev_fast": int(getattr(r_fast, "nfev", -1)), "nfev_flat": int(r_flat.nfev),
        "duration_s": duration, "freq_hz": freq_hz, "output_points": n, "rounds": repeat,
        "all_times_s": times,
    }


def sweep_timing(duration: float, n_cases: int = 256, n_python: int = 2) -> dict:
    """Wall time of ``sweep`` over ``n_cases`` realistic PIDSMC mismatch cases of
    ``duration`` s (compiled batches on all cores), and the Python sampled path's time
    per case measured on the first ``n_python`` of the same cases, one by one."""
    cases = mismatch_cases(n_cases, seed=2026)
    kw = dict(controller="pidsmc", setting="realistic", freq_hz=1.0, duration=duration,
              t_start=min(1.0, duration / 2), progress=False)
    sweep(cases[:2], **kw)  # load the compiled batch outside the timing
    t0 = time.perf_counter()
    table = sweep(cases, **kw)
    t_sweep = time.perf_counter() - t0
    config = SweepConfig("pidsmc", "realistic", 1.0, duration, kw["t_start"])
    per_case = []
    for case in cases[:n_python]:
        t0 = time.perf_counter()
        sampled.simulate_sampled("pidsmc", plant=case.plant(config.nominal),
                                 model=config.nominal, trajectory=pb.Trajectory(freq_hz=1.0),
                                 sensor_suite="realistic", duration=duration,
                                 seed=case.seed, kernel="python")
        per_case.append(time.perf_counter() - t0)
    t_python = float(np.mean(per_case))
    return {"t_sweep_256_s": t_sweep, "sweep_cases": n_cases, "sweep_duration_s": duration,
            "sweep_failed_cases": sum(1 for r in table if not r["ok"]),
            "t_sweep_python_per_case_s": t_python,
            "ratio_sweep_python_over_compiled": t_python * n_cases / t_sweep}


def widget_update_time(duration: float = 4.0, repeat: int = 3) -> float:
    """Best time of one tuning-panel update (:meth:`pfpa_blocks.course.tuning.TuningPanel.update`:
    ``duration`` s of realistic PIDSMC at 1 Hz, its metrics and the figure's PNG), warm."""
    panel = TuningPanel(Tuning(controller="pidsmc", setting="realistic", duration=duration,
                               t_start=min(2.0, duration / 2)))
    times = []
    for k in range(repeat):
        t0 = time.perf_counter()
        panel.update(lam=120.0 + k)
        times.append(time.perf_counter() - t0)
    return min(times)


#: Run in the kernel: lab 03's panel, shown (its widgets' comms open), and the ids of the
#: eta slider and of the figure's Image widget.
PANEL_SETUP = """
import json
from IPython.display import display
from pfpa_blocks.course.tuning import Tuning, TuningPanel
panel = TuningPanel(Tuning(controller="smc", setting="realistic", freq_hz=0.5))
ui = panel.widgets()
display(ui)
print(json.dumps({"slider": panel.controls["eta"].model_id, "figure": panel.image.model_id}))
"""


def widget_latency(moves: int = 15, timeout_s: float = 120.0) -> dict:
    """Slider to new figure in a real kernel (see (h) of the module's docstring).

    The kernel is started by jupyter_client with the configuration ``make labs`` uses
    (jupyter/jupyter_server_config.py) and the inline backend; the panel is lab 03's.
    Each move sets the eta slider to the next of ``moves`` values between 10 and 300 as
    JupyterLab's slider does (``comm_msg`` with ``method: update``), and waits for the
    Image widget's state update carrying the new PNG."""
    from jupyter_client import KernelManager
    from traitlets.config.loader import PyFileConfigLoader

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    config = PyFileConfigLoader("jupyter_server_config.py",
                                path=os.path.join(root, "jupyter")).load_config()
    km = KernelManager(kernel_name="python3", config=config)
    km.start_kernel(env={**os.environ, "MPLBACKEND": "module://matplotlib_inline.backend_inline"},
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kc = km.client()
    kc.start_channels()
    try:
        kc.wait_for_ready(timeout=timeout_s)
        printed = []
        reply = kc.execute_interactive(
            PANEL_SETUP, timeout=timeout_s,
            output_hook=lambda m: printed.append(m["content"].get("text", ""))
            if m["msg_type"] == "stream" else None)
        if reply["content"]["status"] != "ok":
            raise RuntimeError(f"the panel did not start: {reply['content']}")
        ids = json.loads("".join(printed).strip().splitlines()[-1])
        load_before = os.getloadavg()
        times = []
        for value in np.geomspace(10.0, 300.0, moves):
            msg = kc.session.msg("comm_msg", {"comm_id": ids["slider"], "data": {
                "method": "update", "state": {"value": float(value)}, "buffer_paths": []}})
            t0 = time.perf_counter()
            kc.shell_channel.send(msg)
            while True:
                m = kc.get_iopub_msg(timeout=timeout_s)
                data = m["content"].get("data", {}) if m["msg_type"] == "comm_msg" else {}
                if (m["content"].get("comm_id") == ids["figure"] and data.get("method") == "update"
                        and ["value"] in data.get("buffer_paths", [])):   # the new PNG
                    times.append(time.perf_counter() - t0)
                    break
            # let the callback finish (status label cleared, kernel idle) before the next move
            while True:
                m = kc.get_iopub_msg(timeout=timeout_s)
                if m["msg_type"] == "status" and m["content"]["execution_state"] == "idle":
                    break
        load_after = os.getloadavg()
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    t = np.sort(times)
    return {"t_widget_slider_to_figure_s": [round(x, 4) for x in times],
            "t_widget_slider_to_figure_median_s": float(np.median(t)),
            "t_widget_slider_to_figure_p90_s": float(np.quantile(t, 0.9)),
            "t_widget_slider_to_figure_max_s": float(t[-1]), "widget_moves": moves,
            "widget_panel": "lab 03: SMC, realistic, 0.5 Hz, 4 s, eta slider 10..300",
            "widget_load_average": [round(load_before[0], 2), round(load_after[0], 2)]}


FIRST_CALL = """
import time
import pfpa_blocks as pb
from pfpa_blocks.sim import sampled
t0 = time.perf_counter()
sampled.simulate_sampled("pidsmc", duration={duration!r}, sensor_suite="realistic",
                         kernel="compiled")
t1 = time.perf_counter()
pb.simulate(pb.closed_loop("pidsmc"), duration={duration!r}, kernel="compiled")
print(t1 - t0, time.perf_counter() - t1)
"""


def first_call_time(duration: float, cache_dir: str) -> tuple:
    """Seconds of the first compiled realistic PIDSMC sampled-data run, then of the first
    compiled continuous PIDSMC run, in a fresh process whose numba cache is
    ``cache_dir`` (empty: compile included; filled: loaded from disk)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    proc = subprocess.run([sys.executable, "-c", FIRST_CALL.format(duration=duration)],
                          capture_output=True, text=True, env=env, check=True)
    sampled_s, continuous_s = proc.stdout.split()[-2:]
    return float(sampled_s), float(continuous_s)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    ap.add_argument("--repeat", type=int, default=3,
                    help="rounds; the best time of each path is kept (default 3)")
    ap.add_argument("--widget-only", action="store_true",
                    help="only (h): the tuning panel in a real kernel, and one update here")
    ap.add_argument("--record", action="store_true",
                    help="write the measurement file benchmarks/data/bench_simulate.json "
                         "(bench_widget.json with --widget-only)")
    args = ap.parse_args(argv)
    if args.widget_only:
        r = {"t_widget_update_s": widget_update_time(4.0, args.repeat), **widget_latency()}
    else:
        r = run(args.duration, repeat=args.repeat)
    if args.record:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        import measurements
        name = "bench_widget" if args.widget_only else "bench_simulate"
        flags = " --widget-only" if args.widget_only else ""
        path = measurements.write(name, r, f"python benchmarks/bench_simulate.py{flags} --record")
        print(f"written: {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(r))
        return 0
    if args.widget_only:
        print(f"(h) tuning panel, lab 03 (SMC, realistic, 0.5 Hz) in a real kernel: slider to "
              f"new figure median {r['t_widget_slider_to_figure_median_s']:.3f} s, p90 "
              f"{r['t_widget_slider_to_figure_p90_s']:.3f} s, max "
              f"{r['t_widget_slider_to_figure_max_s']:.3f} s over {r['widget_moves']} moves "
              f"(load {r['widget_load_average'][0]:.1f} -> {r['widget_load_average'][1]:.1f}); "
              f"one update here {r['t_widget_update_s']:.3f} s")
        return 0
    print(f"PIDSMC, {r['freq_hz']:g} Hz, {r['duration_s']:g} s, {r['output_points']} output points")
    print(f"(a) ct.input_output_response : {r['t_ct_s']:8.3f} s")
    print(f"(b) fast path                : {r['t_fast_s']:8.3f} s  ({r['nfev_fast']} RHS evaluations)")
    print(f"(c) flat solve_ivp (floor)   : {r['t_flat_s']:8.3f} s  ({r['nfev_flat']} RHS evaluations)")
    print(f"(d) sampled-data, 1 kHz      : {r['t_sampled_s']:8.3f} s  (realistic; "
          f"exact measurements: {r['t_sampled_exact_s']:.3f} s)")
    print(f"(e) sampled-data, compiled   : {r['t_sampled_compiled_s']:8.3f} s  "
          f"(python/compiled = {r['ratio_sampled_python_over_compiled']:.0f}, max |dx| = "
          f"{r['max_abs_dx_sampled_compiled_m']:.1e} m; first call in a fresh process "
          f"{r['t_first_call_s']:.1f} s, {r['t_first_call_cached_s']:.1f} s cached)")
    print(f"(f) continuous, compiled     : {r['t_continuous_compiled_s']:8.3f} s  "
          f"(fast/compiled = {r['ratio_fast_over_compiled']:.1f}, ct/compiled = "
          f"{r['ratio_ct_over_compiled']:.1f}, metrics within "
          f"{100 * r['max_rel_metric_diff_continuous_compiled']:.3f} %; first call "
          f"{r['t_first_call_continuous_s']:.1f} s, "
          f"{r['t_first_call_continuous_cached_s']:.1f} s cached)")
    print(f"(g) sweep, {r['sweep_cases']} realistic cases of {r['sweep_duration_s']:g} s: "
          f"{r['t_sweep_256_s']:.2f} s (Python {r['t_sweep_python_per_case_s']:.2f} s per "
          f"case: python/compiled = {r['ratio_sweep_python_over_compiled']:.0f})")
    print(f"(h) tuning panel, one update : {r['t_widget_update_s']:8.3f} s  (4 s realistic "
          "PIDSMC, metrics, PNG); lab 03's panel in a real kernel, slider to new figure: "
          f"median {r['t_widget_slider_to_figure_median_s']:.3f} s, p90 "
          f"{r['t_widget_slider_to_figure_p90_s']:.3f} s")
    print(f"a/b = {r['ratio_ct_over_fast']:.2f}   b/c = {r['ratio_fast_over_flat']:.2f}   "
          f"d/b = {r['ratio_sampled_over_fast']:.2f}")
    print(f"max |x_ct - x_fast| = {r['max_abs_dx_m']:.3e} m   "
          f"(max |x_flat - x_fast| = {r['max_abs_dx_flat_m']:.3e} m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
