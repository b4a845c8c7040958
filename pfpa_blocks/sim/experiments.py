"""The paper's tracking experiment as named scenarios, and the comparison table
(layer ``sim``).

Sinusoidal tracking at 0.5 and 1.0 Hz, amplitude 8.255 mm about 12.7 mm, for every
registered controller, with the error table in the paper's layout (Table 5) beside the
paper's printed values, and tracking/error plots in the style of Figures 6-13.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.estimators import make_estimator
from .loops import closed_loop
from .metrics import response_metrics
from ..model.params import PAPER_FREQUENCIES_HZ, PAPER_TABLE5_MM, PlantParams, Trajectory
from ..control.registry import CONTROLLERS, default_estimator
from . import sampled
from .sampled import simulate_sampled
from .simulate import simulate

#: Length of each simulated test [s] and end of the reaching phase [s] for the metrics.
DURATION_S = 10.0
T_START_S = 2.0
#: The paper's sinusoid: amplitude [m] and offset [m] (Trajectory's defaults).
PAPER_AMPLITUDE = Trajectory().amplitude
PAPER_OFFSET = Trajectory().offset
#: Simulation settings: ``"ideal"`` (continuous), then the 1 kHz sampled-data loop's
#: (:data:`pfpa_blocks.sim.sampled.SETTINGS`).
SETTINGS = ("ideal",) + sampled.SETTINGS


@dataclass(frozen=True)
class Scenario:
    """One tracking test: a controller on a sinusoid.

    Parameters
    ----------
    controller : str
        A registered controller name (``pfpa_blocks.CONTROLLERS``).
    freq_hz : float
        Frequency of the sinusoid [Hz].
    duration : float
        Simulated time [s].
    t_start : float
        Start of the metrics [s] (end of the reaching phase).
    options : dict
        Keyword arguments passed on to :func:`pfpa_blocks.closed_loop`, e.g.
        ``{"plant": PlantParams(damping=500.0)}``, ``{"model": ...}``, ``{"gains": ...}``,
        ``{"filter_params": FilterParams(cutoff_hz=10.0)}`` or ``{"replace": {...}}``
        (not ``trajectory``: the scenario builds it from its own fields).
    setting : str
        ``"ideal"`` (continuous), ``"sampled"`` (1 kHz, exact measurements) or
        ``"realistic"`` (1 kHz with sensors, estimator and valve dynamics).
    amplitude, offset : float
        Amplitude [m] and mean position [m] of the sinusoid (default: the paper's
        8.255 mm about 12.7 mm).
    """

    controller: str
    freq_hz: float
    duration: float = DURATION_S
    t_start: float = T_START_S
    options: dict = field(default_factory=dict)  # passed on to closed_loop
    setting: str = "ideal"  # "ideal" (continuous), or "sampled"/"realistic" (1 kHz, sampled.py)
    estimator: str = "default"  # the realistic setting's estimator (pfpa_blocks.control.estimators)
    amplitude: float = PAPER_AMPLITUDE
    offset: float = PAPER_OFFSET

    @property
    def name(self) -> str:
        suffix = "" if self.setting == "ideal" else f"_{self.setting}"
        return f"{self.controller}_{self.freq_hz:g}hz{suffix}"

    @property
    def estimator_used(self) -> str | None:
        """Registry name of the estimator the run uses (None: exact or continuous)."""
        if self.setting != "realistic":
            return None
        return (default_estimator(self.controller) if self.estimator == "default"
                else self.estimator)

    @property
    def is_paper_test(self) -> bool:
        """True for the paper's sinusoid (its Table 5 values then apply)."""
        return self.amplitude == PAPER_AMPLITUDE and self.offset == PAPER_OFFSET

    def trajectory(self) -> Trajectory:
        """The scenario's reference."""
        return Trajectory(freq_hz=self.freq_hz, amplitude=self.amplitude, offset=self.offset)

    def run(self):
        """Simulate the scenario; returns the :class:`~pfpa_blocks.sim.results.SimulationResult`."""
        loop = closed_loop(self.controller, trajectory=self.trajectory(), **self.options)
        if self.setting != "ideal":
            est = self.estimator if self.setting == "realistic" else None
            return simulate_sampled(loop, sensor_suite=self.setting, duration=self.duration,
                                    estimator=est)
        return simulate(loop, duration=self.duration)


def paper_scenarios(controllers=None, frequencies=PAPER_FREQUENCIES_HZ,
                    duration: float = DURATION_S, t_start: float = T_START_S,
                    settings=("ideal",), estimator: str = "default",
                    amplitude: float = PAPER_AMPLITUDE,
                    offset: float = PAPER_OFFSET) -> list[Scenario]:
    """The paper's tests for each controller (default: every registered one), in each
    simulation setting: ``"ideal"`` (continuous), ``"sampled"`` (1 kHz zero-order hold,
    exact measurements) and ``"realistic"`` (1 kHz with 10-bit sensors, noise, the
    estimator, valve spool lag and dead band; :mod:`pfpa_blocks.sim.sampled`). ``estimator``
    names the realistic setting's estimator (:data:`pfpa_blocks.control.estimators.ESTIMATORS`,
    default: each controller's registered default estimator).

    ``frequencies`` [Hz], ``amplitude`` [m] and ``offset`` [m] change the sinusoid
    (default: the paper's 0.5 and 1.0 Hz, 8.255 mm about 12.7 mm); each trajectory is
    checked against the reachable stroke before anything runs."""
    make_estimator(estimator)  # ValueError naming an unknown estimator
    for st in settings:
        if st not in SETTINGS:
            raise ValueError(f"setting={st!r} is not known; allowed: {list(SETTINGS)}")
    names = list(CONTROLLERS) if controllers is None else list(controllers)
    for c in names:
        if c not in CONTROLLERS:
            raise ValueError(f"controller={c!r} is not registered; allowed: {sorted(CONTROLLERS)}")
    scenarios = [Scenario(c, f, duration, t_start, setting=st, estimator=estimator,
                          amplitude=amplitude, offset=offset)
                 for st in settings for c in names for f in frequencies]
    for sc in scenarios:
        sc.trajectory().check_stroke(sc.options.get("plant") or PlantParams())
    return scenarios


def compare(scenarios=None, keep_results: bool = False) -> list[dict]:
    """Run the scenarios and return one row per test.

    Each row has ``controller``, ``freq_hz``, ``amplitude_mm``, ``offset_mm``,
    ``rms_mm``, ``mean_mm``, ``max_mm``, ``bias_mm``, ``setting``, ``estimator`` (the
    realistic setting's, else None) and, where the paper has the test (its sinusoid and
    frequency), ``paper_rms_mm``,
    ``paper_mean_mm``, ``paper_max_mm``. With ``keep_results`` the simulation result is
    under ``"result"``.
    """
    rows = []
    for sc in paper_scenarios() if scenarios is None else scenarios:
        t0 = time.perf_counter()
        res = sc.run()
        row = {"controller": sc.controller, "freq_hz": sc.freq_hz, "setting": sc.setting,
               "estimator": sc.estimator_used,
               "amplitude_mm": sc.amplitude * 1e3, "offset_mm": sc.offset * 1e3,
               **response_metrics(res, sc.t_start).as_mm(),
               "wall_s": time.perf_counter() - t0}
        paper = PAPER_TABLE5_MM.get((sc.controller, sc.freq_hz), {}) if sc.is_paper_test else {}
        for key, value in paper.items():
            row["paper_" + key] = value
        if keep_results:
            row["result"] = res
        rows.append(row)
    return rows


def claims(rows: list[dict]) -> list[dict]:
    """Test the paper's two claims on a set of rows, per setting.

    Returns one dict per claim and setting with ``claim``, ``setting``, ``holds`` and
    ``detail``: "PIDSMC beats SMC (max, mean and RMS) at f" and "errors at 1 Hz exceed
    those at 0.5 Hz for controller c" (all three metrics).
    """
    out = []
    table = {(r["setting"], r["controller"], r["freq_hz"]): r for r in rows}
    settings = sorted({r["setting"] for r in rows})
    keys = ("rms_mm", "mean_mm", "max_mm")
    for st in settings:
        for f in sorted({r["freq_hz"] for r in rows}):
            a, b = table.get((st, "pidsmc", f)), table.get((st, "smc", f))
            if a and b:
                better = [a[k] < b[k] for k in keys]
                out.append({"claim": f"PIDSMC beats SMC at {f:g} Hz", "setting": st,
                            "holds": all(better),
                            "detail": ", ".join(f"{k[:-3]} {a[k]:.4g} vs {b[k]:.4g}" for k in keys)})
        for c in sorted({r["controller"] for r in rows}):
            lo, hi = table.get((st, c, 0.5)), table.get((st, c, 1.0))
            if lo and hi:
                out.append({"claim": f"{c}: 1 Hz errors exceed 0.5 Hz", "setting": st,
                            "holds": all(hi[k] > lo[k] for k in keys),
                            "detail": ", ".join(f"{k[:-3]} {hi[k]:.4g} vs {lo[k]:.4g}" for k in keys)})
    return out


def markdown_table(rows: list[dict]) -> str:
    """The comparison in the paper's layout, ours beside Table 5 (mm)."""
    lines = ["| Controller | Setting | RMS e [mm] | mean abs e [mm] | max e [mm] "
             "| paper RMS | paper mean | paper max |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]

    def fmt(v):
        return "" if v is None else f"{v:.4g}"
    for r in rows:
        label = f"{r['controller'].upper()} {r['freq_hz']:g} Hz"
        sinusoid = (r.get("amplitude_mm", PAPER_AMPLITUDE * 1e3),
                    r.get("offset_mm", PAPER_OFFSET * 1e3))
        if sinusoid != (PAPER_AMPLITUDE * 1e3, PAPER_OFFSET * 1e3):
            label += " ({:g} mm about {:g} mm)".format(*sinusoid)
        lines.append(f"| {label} | {r['setting']} "
                     f"| {r['rms_mm']:.4f} | {r['mean_mm']:.4f} | {r['max_mm']:.4f} "
                     f"| {fmt(r.get('paper_rms_mm'))} | {fmt(r.get('paper_mean_mm'))} "
                     f"| {fmt(r.get('paper_max_mm'))} |")
    return "\n".join(lines)


def claim_lines(rows: list[dict]) -> list[str]:
    """One line per tested claim: ``[holds|does not hold] claim (setting): detail``."""
    return [f"[{'holds' if c['holds'] else 'does not hold'}] {c['claim']} ({c['setting']}): "
            f"{c['detail']}" for c in claims(rows)]


#: Keys of each row printed by ``pfpa compare --json``.
JSON_KEYS = ("controller", "freq_hz", "amplitude_mm", "offset_mm", "setting", "estimator",
             "rms_mm", "mean_mm", "max_mm", "bias_mm")

#: Keys of each row in compare.csv / compare.json: ours, then the paper's Table 5.
PUBLIC_KEYS = JSON_KEYS + ("paper_rms_mm", "paper_mean_mm", "paper_max_mm")


def write_outputs(rows: list[dict], out_dir) -> dict:
    """Write ``compare.md``, ``compare.csv``, ``compare.json`` and the figures to out_dir.

    Returns a dict of the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    clean = [{k: r.get(k) for k in PUBLIC_KEYS} for r in rows]
    paths = {"markdown": out / "compare.md", "csv": out / "compare.csv",
             "json": out / "compare.json"}
    md = [markdown_table(rows), "", "Claims of the paper, tested here:", ""]
    md += [f"- {line}" for line in claim_lines(rows)]
    paths["markdown"].write_text("\n".join(md) + "\n")
    with open(paths["csv"], "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=PUBLIC_KEYS)
        writer.writeheader()
        writer.writerows(clean)
    paths["json"].write_text(json.dumps(clean, indent=2) + "\n")
    for r in rows:
        if "result" in r:
            paths[f"fig_{r['setting']}_{r['controller']}_{r['freq_hz']:g}"] = plot_tracking(
                r["result"], r, out / f"tracking_{r['setting']}_{r['controller']}_{r['freq_hz']:g}hz.png")
    return paths


def plot_tracking(res, row: dict, path):
    """Tracking (top) and error (bottom) plot in the style of the paper's Figures 6-13."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    t = np.asarray(res.time)
    x, xd = res["x"] * 1e3, res["xd"] * 1e3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(t, xd, "k--", lw=1, label="desired $x_d$")
    ax1.plot(t, x, "b", lw=1, label="actual $x$")
    ax1.set_ylabel("position [mm]")
    ax1.set_title(f"{row['controller'].upper()} tracking ({row['freq_hz']:g} Hz, {row['setting']})")
    ax1.legend(loc="upper right")
    ax2.plot(t, x - xd, "r", lw=1)
    ax2.axvline(T_START_S, color="0.5", ls=":", label="end of reaching phase")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("error $x - x_d$ [mm]")
    ax2.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
