"""Analyses that run the closed loop: the PID's linear-vs-nonlinear step, the
``pfpa linearize`` report, and the PID-vs-SMC-vs-PIDSMC tracking comparison (layer ``sim``).

These sit above :mod:`pfpa_blocks.control.linear` and :mod:`pfpa_blocks.control.pid` (which design on
the linear model only) because they also build and simulate the nonlinear loop
(:mod:`pfpa_blocks.sim.loops`, :mod:`pfpa_blocks.sim.simulate`, :mod:`pfpa_blocks.sim.experiments`).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..model import blocks
from ..control import pid as pid_mod
from .experiments import Scenario, compare
from ..control.linear import (BRANCHES, MID_STROKE, analytic_jacobian, check_branch,
                              check_position, clean_poles, closed_valve_stiffness,
                              operating_point, siso, switched_model, velocity_gain)
from .loops import closed_loop, initial_state
from ..model.params import FilterParams, PlantParams, Trajectory, resolve_filter
from .simulate import simulate


# --- Linear vs nonlinear: closed-loop step of the PID ----------------------------------

@dataclass
class StepComparison:
    """A reference step of the PID loop, on the linear model and on the nonlinear loop.

    Attributes
    ----------
    step, x0 : float
        Step size and starting position [m].
    branch : str
        Valve branch of the linear model.
    t : ndarray
        Time [s].
    x_linear, x_nonlinear : ndarray
        Position [m] from each model.
    u_nonlinear : ndarray
        Valve command of the nonlinear loop (shows saturation).
    peak_linear, peak_nonlinear : float
        Peak of the response, as a fraction of the step (1.1 = 10% overshoot).
    rise_linear, rise_nonlinear : float
        90% rise time [s]: first time the response reaches 0.9 of the step.
    peak_error, rise_error : float
        Relative differences ``|nonlinear - linear| / linear`` of the peak and rise time.
    x_switched : ndarray
        Position [m] from the piecewise-linear model (:func:`switched_model`), which
        keeps the valve's fill/vent switch and nothing else nonlinear.
    peak_switched, rise_switched : float
        Its peak and 90% rise time, as above.
    """

    step: float
    x0: float
    branch: str
    t: np.ndarray = field(repr=False)
    x_linear: np.ndarray = field(repr=False)
    x_nonlinear: np.ndarray = field(repr=False)
    u_nonlinear: np.ndarray = field(repr=False)
    peak_linear: float = float("nan")
    peak_nonlinear: float = float("nan")
    rise_linear: float = float("nan")
    rise_nonlinear: float = float("nan")
    peak_error: float = float("nan")
    rise_error: float = float("nan")
    x_switched: np.ndarray = field(default=None, repr=False)
    peak_switched: float = float("nan")
    rise_switched: float = float("nan")

    def summary(self) -> dict:
        """The scalar results (mm, s, fractions)."""
        return {"step_mm": self.step * 1e3, "x0_mm": self.x0 * 1e3, "branch": self.branch,
                "peak_linear": self.peak_linear, "peak_nonlinear": self.peak_nonlinear,
                "rise_linear_s": self.rise_linear, "rise_nonlinear_s": self.rise_nonlinear,
                "peak_error": self.peak_error, "rise_error": self.rise_error,
                "peak_switched": self.peak_switched, "rise_switched_s": self.rise_switched,
                "max_abs_u": float(np.max(np.abs(self.u_nonlinear)))}


def step_features(t, y, step) -> tuple[float, float]:
    """(peak as a fraction of the step, 90% rise time [s]) of a step response ``y``
    (deviation from the start, same sign as ``step``). Rise time is interpolated
    linearly between samples; NaN if 90% is never reached."""
    t, r = np.asarray(t, float), np.asarray(y, float) / step
    peak = float(np.max(r))
    above = np.nonzero(r >= 0.9)[0]
    if above.size == 0:
        return peak, float("nan")
    k = int(above[0])
    if k == 0:
        return peak, float(t[0])
    t90 = t[k - 1] + (0.9 - r[k - 1]) * (t[k] - t[k - 1]) / (r[k] - r[k - 1])
    return peak, float(t90)


def step_comparison(step: float, x0: float = MID_STROKE, params: PlantParams | None = None,
                    gains=None, branch: str | None = None, duration: float = 0.5,
                    dt: float = 1e-4, filter_params="default") -> StepComparison:
    """Closed-loop reference step of the PID: linear model vs the nonlinear loop.

    Both start at rest at x0 with the PID's states at zero and the reference at
    ``x0 + step`` from t = 0 (so both see the same derivative kick). The linear loop
    is ``C F G / (1 + C F G)`` with ``G`` from :func:`analytic_jacobian` at x0 (no
    saturation); the nonlinear loop is ``closed_loop("pid")`` with the valve's
    saturation and its two flow branches.

    Parameters
    ----------
    step : float
        Step size [m], nonzero; ``x0 + step`` must be inside the usable stroke.
    x0 : float
        Start (linearisation) position [m].
    params : PlantParams, optional
    gains : PIDGains, optional
        Default: the registered default design.
    branch : {"fill", "vent", "average"}, optional
        Linear model's valve branch (default: fill for a step up, vent for a step down).
    duration, dt : float
        Simulated time and output spacing [s].
    filter_params : FilterParams, None or "default"
    """
    params = PlantParams() if params is None else params
    step = float(step)
    if not (math.isfinite(step) and step != 0.0):
        raise ValueError(f"step={step!r} m must be finite and nonzero")
    x0 = check_position(x0, params)
    check_position(x0 + step, params)
    branch = ("fill" if step > 0 else "vent") if branch is None else check_branch(branch)
    gains = pid_mod.default_gains(params) if gains is None else gains
    fp = resolve_filter(filter_params)

    loop = closed_loop("pid", plant=params, gains=gains, filter_params=fp,
                       trajectory=Trajectory(amplitude=0.0, offset=x0 + step))
    res = simulate(loop, duration=duration, dt=dt, initial=initial_state(loop, x0=x0))
    t = np.asarray(res.time)
    T = ct.feedback(pid_mod.loop_transfer(gains, x0, params, branch, fp), 1)
    y_lin = np.squeeze(ct.forced_response(T, t, np.full(t.shape, step)).outputs)
    x_nl = np.asarray(res["x"])
    pl, rl = step_features(t, y_lin, step)
    pn, rn = step_features(t, x_nl - x0, step)
    y_sw = _switched_step(gains, x0, params, fp, t, step)
    ps, rs = step_features(t, y_sw, step)
    return StepComparison(step=step, x0=x0, branch=branch, t=t, x_linear=x0 + y_lin,
                          x_nonlinear=x_nl, u_nonlinear=np.asarray(res["u"]),
                          peak_linear=pl, peak_nonlinear=pn, rise_linear=rl,
                          rise_nonlinear=rn, peak_error=abs(pn - pl) / abs(pl),
                          rise_error=abs(rn - rl) / rl, x_switched=x0 + y_sw,
                          peak_switched=ps, rise_switched=rs)


def _switched_step(gains, x0, params, fp, t, step):
    """Step response (deviation) of the linear PID + filter + :func:`switched_model`."""
    parts = [ct.summing_junction(inputs=["r", "-x"], output="e_p", name="error"),
             ct.ss(gains.transfer_function(), name="pid_linear"),
             switched_model(x0, params)]
    if fp is None:
        parts[1] = ct.ss(gains.transfer_function(), name="pid_linear", outputs="u")
    else:
        parts.append(blocks.command_filter(fp, input="u_c", output="u"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sys = ct.interconnect(parts, inputs=["r"], outputs=["x"], check_unused=False)
        resp = ct.input_output_response(sys, t, np.full(t.shape, step), 0.0,
                                        solve_ivp_method="LSODA",
                                        solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-12})
    return np.squeeze(resp.outputs)


def plot_step_comparison(comparisons, path):
    """Plot one or more :class:`StepComparison` (normalised position and command)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    comparisons = [comparisons] if isinstance(comparisons, StepComparison) else list(comparisons)
    fig, axes = plt.subplots(2, len(comparisons), figsize=(5 * len(comparisons), 6),
                             sharex="col", squeeze=False)
    for k, c in enumerate(comparisons):
        ax1, ax2 = axes[0, k], axes[1, k]
        ax1.plot(c.t, (c.x_linear - c.x0) / c.step, "k--", label=f"linear ({c.branch} branch)")
        ax1.plot(c.t, (c.x_nonlinear - c.x0) / c.step, "b", label="nonlinear")
        if c.x_switched is not None:
            ax1.plot(c.t, (c.x_switched - c.x0) / c.step, "g:", label="switched linear")
        ax1.axhline(0.9, color="0.6", ls=":", lw=1)
        ax1.set_title(f"{c.step * 1e3:g} mm step at {c.x0 * 1e3:g} mm: peak "
                      f"{100 * c.peak_error:.1f}% / rise {100 * c.rise_error:.1f}% apart")
        ax1.set_ylabel("(x - x0) / step")
        ax1.legend(loc="lower right")
        ax2.plot(c.t, c.u_nonlinear, "b")
        ax2.set_ylabel("valve command u (nonlinear)")
        ax2.set_xlabel("time [s]")
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --- Report (``pfpa linearize``) ---------------------------------------------------------

def _json_number(z):
    z = complex(z)
    if abs(z.imag) <= 1e-9 * max(1.0, abs(z.real)):
        return float(z.real)
    return [float(z.real), float(z.imag)]


def _finite_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def linearize_report(x: float, params: PlantParams | None = None, branch: str = "average",
                     design=None) -> dict:
    """Operating point, poles, zeros and PID margins at x, as JSON-ready values.

    The PID is the one designed at mid-stroke (``design``, default
    :func:`pfpa_blocks.control.pid.default_design`); its margins are measured on the linear
    model *at x*, so the report shows how the fixed design fares across the stroke.

    Returns
    -------
    dict
        ``x_mm``, ``p_eq_kpa`` (absolute), ``branch``, ``poles`` and ``zeros`` of
        ``u -> x`` [rad/s] (a real value as a number, a complex one as ``[re, im]``),
        ``kv_mm_s``, ``closed_valve_stiffness`` [N/m], ``pid_gains`` (``kp`` [1/m], ``ki`` [1/(m s)], ``kd`` [s/m], ``tf``
        [s]), ``gain_margin`` (ratio; null if infinite), ``gain_margin_db``,
        ``phase_margin_deg``, ``gain_crossover_hz``, ``branch_margins`` and the design
        targets under ``design``.
    """
    params = PlantParams() if params is None else params
    check_branch(branch)
    op = operating_point(x, params)
    design = pid_mod.default_design(params) if design is None else design
    sys = analytic_jacobian(op.x, params, branch)
    g = siso(sys)
    out = {"x_mm": op.x * 1e3, "p_eq_kpa": op.p_eq / 1e3, "branch": branch,
           "poles": [_json_number(p) for p in clean_poles(sys.A)],
           "zeros": [_json_number(z) for z in np.atleast_1d(ct.zeros(g))],
           "kv_mm_s": velocity_gain(sys) * 1e3,
           "closed_valve_stiffness": closed_valve_stiffness(sys),
           "pid_gains": design.gains.to_dict()}
    by_branch = {}
    for br in BRANCHES:
        gm, pm, wgc, _ = pid_mod.margins(pid_mod.loop_transfer(design.gains, op.x, params, br))
        by_branch[br] = {"gain_margin": _finite_or_none(gm),
                         "gain_margin_db": _finite_or_none(20 * math.log10(gm)),
                         "phase_margin_deg": _finite_or_none(pm),
                         "gain_crossover_hz": _finite_or_none(wgc)}
    out.update(by_branch[branch])
    out["branch_margins"] = by_branch
    out["design"] = {"x_mm": design.x * 1e3, "branch": design.branch,
                     "crossover_hz": design.crossover_hz,
                     "phase_margin_deg": design.phase_margin_deg}
    return out


def tracking_comparison(controllers=("pid", "smc", "pidsmc"), frequencies=(0.5, 1.0),
                        duration: float = 10.0, t_start: float = 2.0) -> list[dict]:
    """PID vs SMC vs PIDSMC on the paper's trajectories, in the same nonlinear loop.

    Runs :func:`pfpa_blocks.sim.experiments.compare` (continuous time, 20 Hz command filter
    for every controller) and keeps the results for :func:`plot_tracking_comparison`.

    Parameters
    ----------
    controllers : sequence of str
        Registered controller names.
    frequencies : sequence of float
        Trajectory frequencies [Hz].
    duration : float
        Length of each run [s].
    t_start : float
        Metrics start [s] (end of the reaching phase).

    Returns
    -------
    list of dict
        The rows of ``compare`` (``rms_mm``, ``mean_mm``, ``max_mm``, ...) with
        ``"result"`` holding each simulation.
    """
    return compare([Scenario(c, f, duration, t_start) for f in frequencies for c in controllers],
                   keep_results=True)


def plot_tracking_comparison(rows: list[dict], path, t_start: float = 2.0):
    """Tracking errors of several controllers, one panel per frequency, saved to path
    (``t_start`` [s] marks where the metrics in the legend start)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    freqs = sorted({r["freq_hz"] for r in rows})
    fig, axes = plt.subplots(len(freqs), 1, figsize=(9, 3.2 * len(freqs)), squeeze=False)
    for ax, f in zip(axes[:, 0], freqs):
        for r in (r for r in rows if r["freq_hz"] == f):
            res = r["result"]
            ax.plot(res.time, (res["x"] - res["xd"]) * 1e3, lw=1,
                    label=f"{r['controller'].upper()} (RMS {r['rms_mm']:.3f} mm)")
        ax.axvline(t_start, color="0.5", ls=":", lw=1)
        ax.set_title(f"tracking error x - x_d at {f:g} Hz (8.255 mm about 12.7 mm)", fontsize=10)
        ax.set_ylabel("error [mm]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
