"""Interactive tuning (labs 03 and 04): one callback that re-simulates and redraws
(layer ``course``).

:class:`Tuning` is one point of the panel -- the SMC/PIDSMC gains (lambda, eta, phi,
K_i, K_d), the command filter's cut-off, the estimator and the setting -- and
:meth:`Tuning.simulate` runs it (``"ideal"``: the continuous loop, ``"sampled"`` and
``"realistic"``: the 1 kHz loop; both compiled when numba is installed, so one update
of 4 s of realistic PIDSMC takes a fraction of a second). :class:`TuningPanel` holds a
figure (position, error, valve command) and :meth:`TuningPanel.update`, the callback:
change some fields, simulate, compute the tracking metrics, redraw. It is an ordinary
method, called by the ipywidgets sliders of :meth:`TuningPanel.widgets` in a notebook
and directly by the tests and the benchmark.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import ipywidgets as widgets
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import clear_output, display

from ..control.estimators import ESTIMATORS
from ..sim.loops import closed_loop
from ..sim.metrics import TrackingMetrics, response_metrics
from ..model.params import FilterParams, PIDSMCGains, SMCGains, Trajectory, check_range
from ..sim.sampled import simulate_sampled
from ..sim.simulate import simulate

__all__ = ["Tuning", "TuningPanel", "SETTINGS", "ESTIMATOR_CHOICES"]

#: Where a tuning point is simulated: the continuous loop or the 1 kHz loop.
SETTINGS = ("ideal", "sampled", "realistic")
#: ``"default"`` (the setting's own: exact v and a when sampled, the firmware's
#: estimator when realistic) or a registered estimator.
ESTIMATOR_CHOICES = ("default",) + tuple(ESTIMATORS)
CONTROLLERS = ("smc", "pidsmc")
MM = 1e3


@dataclass(frozen=True)
class Tuning:
    """One point of the tuning panel (defaults: Tables 3 and 4, 20 Hz, realistic).

    Parameters
    ----------
    controller : {"smc", "pidsmc"}
    lam, eta, phi : float
        Surface bandwidth [rad/s], reaching gain [m/s^3], boundary layer [m/s^2].
    ki, kd : float
        PIDSMC integral [1/s] and derivative [s] gains after the filter (PIDSMC only).
    cutoff_hz : float
        Command filter cut-off [Hz] (first-order Butterworth).
    estimator : str
        One of :data:`ESTIMATOR_CHOICES` (1 kHz settings only).
    setting : str
        One of :data:`SETTINGS`.
    freq_hz : float
        Reference frequency [Hz].
    duration, t_start : float
        Simulated time [s] and the start of the metrics window [s].
    seed : int
        Sensor noise seed (realistic setting).
    """

    controller: str = "pidsmc"
    lam: float = SMCGains.lam
    eta: float = SMCGains.eta
    phi: float = SMCGains.phi
    ki: float = PIDSMCGains.ki
    kd: float = PIDSMCGains.kd
    cutoff_hz: float = FilterParams.cutoff_hz
    estimator: str = "default"
    setting: str = "realistic"
    freq_hz: float = 1.0
    duration: float = 4.0
    t_start: float = 2.0
    seed: int = 0

    def __post_init__(self):
        for name, allowed in (("controller", CONTROLLERS), ("setting", SETTINGS),
                              ("estimator", ESTIMATOR_CHOICES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is not known; allowed: "
                                 f"{list(allowed)}")
        check_range("duration", self.duration, 0.0, None)
        check_range("t_start", self.t_start, 0.0, self.duration, low_open=False)
        self.gains(), self.filter(), self.trajectory()   # their own ranges, by name

    def gains(self) -> SMCGains:
        """The controller's gains at this point."""
        if self.controller == "pidsmc":
            return PIDSMCGains(lam=self.lam, eta=self.eta, phi=self.phi, ki=self.ki, kd=self.kd)
        return SMCGains(lam=self.lam, eta=self.eta, phi=self.phi)

    def filter(self) -> FilterParams:
        return FilterParams(cutoff_hz=self.cutoff_hz)

    def trajectory(self) -> Trajectory:
        return Trajectory(freq_hz=self.freq_hz)

    def simulate(self):
        """The run at this point (:func:`pfpa_blocks.sim.simulate` or
        :func:`pfpa_blocks.sim.sampled.simulate_sampled`, compiled where they can be)."""
        if self.setting == "ideal":
            loop = closed_loop(self.controller, gains=self.gains(),
                               trajectory=self.trajectory(), filter_params=self.filter())
            return simulate(loop, duration=self.duration)
        return simulate_sampled(self.controller, gains=self.gains(),
                                trajectory=self.trajectory(), filter_params=self.filter(),
                                sensor_suite=self.setting, duration=self.duration,
                                seed=self.seed,
                                estimator="suite" if self.estimator == "default" else self.estimator)


class TuningPanel:
    """A figure of one tuning point and the callback that moves the point.

    Parameters
    ----------
    tuning : Tuning, optional
        The first point (default :class:`Tuning`).
    """

    def __init__(self, tuning: Tuning | None = None):
        self.tuning = Tuning() if tuning is None else tuning
        self.fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
        plt.close(self.fig)   # shown by the panel's output widget, not at the cell's end
        self.axes = axes
        (self._xd,) = axes[0].plot([], [], "k--", lw=1, label="$x_d$")
        (self._x,) = axes[0].plot([], [], lw=1, label="$x$")
        (self._e,) = axes[1].plot([], [], lw=0.8)
        (self._u,) = axes[2].plot([], [], lw=0.6)
        axes[0].set(ylabel="position [mm]")
        axes[0].legend(loc="upper right", fontsize=8)
        axes[1].set(ylabel="error [mm]")
        axes[2].set(ylabel="valve command u", xlabel="time [s]", ylim=(-1.05, 1.05))
        self._window = axes[1].axvspan(0.0, 0.0, color="0.9")
        self.result, self.metrics = None, None
        self._output = None
        self.update()

    def update(self, **changes) -> TrackingMetrics:
        """The callback: move the point by ``changes`` (fields of :class:`Tuning`; a bad
        value raises ValueError naming it), simulate, compute the metrics after
        ``t_start`` and redraw. Returns the metrics."""
        self.tuning = replace(self.tuning, **changes)
        res = self.tuning.simulate()
        metrics = response_metrics(res, t_start=self.tuning.t_start)
        t = np.asarray(res.time)
        self._xd.set_data(t, res["xd"] * MM)
        self._x.set_data(t, res["x"] * MM)
        self._e.set_data(t, (res["x"] - res["xd"]) * MM)
        self._u.set_data(t, res["u"])
        self._window.set_x(self.tuning.t_start)
        self._window.set_width(t[-1] - self.tuning.t_start)
        for ax in self.axes[:2]:
            ax.relim()
            ax.autoscale_view()
        self.axes[2].set_xlim(t[0], t[-1])
        mm = metrics.as_mm()
        self.axes[0].set_title(
            f"{self.tuning.controller.upper()}, {self.tuning.setting}, "
            f"{self.tuning.freq_hz:g} Hz: RMS {mm['rms_mm']:.3f} mm, mean "
            f"{mm['mean_mm']:.3f} mm, max {mm['max_mm']:.3f} mm (after "
            f"{self.tuning.t_start:g} s)", fontsize=9)
        self.fig.canvas.draw()
        self.result, self.metrics = res, metrics
        if self._output is not None:
            with self._output:
                clear_output(wait=True)
                display(self.fig)
        return metrics

    def widgets(self) -> widgets.Widget:
        """Sliders and menus for lambda, eta, phi, K_i, K_d, the cut-off, the estimator
        and the setting, above the figure; each change calls :meth:`update`."""
        t = self.tuning
        log = dict(continuous_update=False, readout_format=".3g")
        controls = {
            "lam": widgets.FloatLogSlider(t.lam, base=10, min=1, max=3.5, description="lambda",
                                          **log),
            "eta": widgets.FloatLogSlider(t.eta, base=10, min=-1, max=3.5, description="eta",
                                          **log),
            "phi": widgets.FloatLogSlider(t.phi, base=10, min=-5, max=0, description="phi",
                                          **log),
            "ki": widgets.FloatSlider(t.ki, min=0.0, max=0.2, step=0.005, description="K_i",
                                      **log),
            "kd": widgets.FloatSlider(t.kd, min=0.0, max=0.05, step=0.001, description="K_d",
                                      **log),
            "cutoff_hz": widgets.FloatLogSlider(t.cutoff_hz, base=10, min=0, max=2.5,
                                                description="cut-off Hz", **log),
            "estimator": widgets.Dropdown(options=ESTIMATOR_CHOICES, value=t.estimator,
                                          description="estimator"),
            "setting": widgets.Dropdown(options=SETTINGS, value=t.setting,
                                        description="setting"),
        }
        self._output = widgets.Output()
        status = widgets.Label()

        def on_change(change, name):
            try:
                self.update(**{name: change["new"]})
                status.value = ""
            except ValueError as exc:
                status.value = str(exc)
        for name, control in controls.items():
            control.observe(lambda change, name=name: on_change(change, name), names="value")
        with self._output:
            display(self.fig)
        return widgets.VBox([widgets.HBox(list(controls.values())[:4]),
                             widgets.HBox(list(controls.values())[4:]), status, self._output])

