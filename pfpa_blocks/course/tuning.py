"""Interactive tuning (labs 03 and 04): one callback that re-simulates and redraws
(layer ``course``).

:class:`Tuning` is one point of the panel -- the SMC/PIDSMC gains (lambda, eta, phi,
K_i, K_d), the command filter's cut-off, the estimator and the setting -- and
:meth:`Tuning.simulate` runs it (``"ideal"``: the continuous loop, ``"sampled"`` and
``"realistic"``: the 1 kHz loop; both compiled when numba is installed, so one update
of 4 s of realistic PIDSMC takes a few hundredths of a second). :class:`TuningPanel`
holds a figure (position, error, valve command) and :meth:`TuningPanel.update`, the
callback: change some fields, simulate, compute the tracking metrics, move the figure's
lines to the new run and render it. It is an ordinary method, called by the ipywidgets
sliders of :meth:`TuningPanel.widgets` in a notebook and directly by the tests and the
benchmark (``benchmarks/bench_simulate.py`` times slider to new figure in a kernel).

Why it keeps up: the figure is made once, off pyplot (a :class:`matplotlib.figure.Figure`
on an Agg canvas, laid out once), and an update moves its lines and title only: the axes,
ticks and labels are drawn once into a background that is reused (blitting) until an
axis range must change (ranges snap outward to round steps, so most moves keep them);
the canvas is then encoded once as a PNG, which an :class:`ipywidgets.Image` shows.
Re-displaying a figure through IPython's inline backend instead lays it out, renders it
twice (its tight bounding box) and rebuilds the output: 0.3-0.7 s a move. The image's
saved state is also the panel's static rendering on the site.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import io
import math

import ipywidgets as widgets
import numpy as np
from PIL import Image as PILImage
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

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


#: The gains each controller has: the panel shows sliders for these only.
CONTROLLER_GAINS = {"smc": ("lam", "eta", "phi"), "pidsmc": ("lam", "eta", "phi", "ki", "kd")}
#: Settings whose update takes long enough (seconds) that the panel says it is busy
#: before it starts: the "model" estimator's realistic run (~8 s for 4 s simulated).
SLOW_ESTIMATORS = ("model",)
#: Resolution of the panel's PNG [dots per inch] (8 x 6.5 in: 800 x 650 pixels).
PANEL_DPI = 100
#: zlib level of the panel's PNG: 1, the fastest (the image goes to a browser on the
#: same machine; size matters less than time).
PNG_COMPRESS_LEVEL = 1


def round_range(lo: float, hi: float) -> tuple[float, float]:
    """``[lo, hi]`` widened outward to multiples of a round step (1, 2 or 5 times a power
    of ten, a fifth of the span or less), so that a small change of the data keeps it."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -1.0, 1.0
    if hi - lo <= 0.0:
        pad = abs(hi) * 0.1 or 1e-3
        lo, hi = lo - pad, hi + pad
    raw = (hi - lo) / 5.0
    base = 10.0 ** math.floor(math.log10(raw))
    step = next(m * base for m in (1.0, 2.0, 5.0, 10.0) if m * base >= raw)
    return math.floor(lo / step) * step, math.ceil(hi / step) * step


class TuningPanel:
    """A figure of one tuning point and the callback that moves the point.

    Parameters
    ----------
    tuning : Tuning, optional
        The first point (default :class:`Tuning`).
    """

    def __init__(self, tuning: Tuning | None = None):
        self.tuning = Tuning() if tuning is None else tuning
        # off pyplot: nothing is shown at the cell's end, and the Agg canvas really draws
        self.fig = Figure(figsize=(8, 6.5), dpi=PANEL_DPI)
        FigureCanvasAgg(self.fig)
        axes = self.fig.subplots(3, 1, sharex=True)
        self.fig.subplots_adjust(left=0.1, right=0.97, bottom=0.08, top=0.94, hspace=0.12)
        self.axes = axes
        (self._xd,) = axes[0].plot([], [], "k--", lw=1, label="$x_d$")
        (self._x,) = axes[0].plot([], [], lw=1, label="$x$")
        (self._e,) = axes[1].plot([], [], lw=0.8)
        (self._u,) = axes[2].plot([], [], lw=0.6)
        axes[0].set(ylabel="position [mm]")
        axes[0].legend(loc="upper right", fontsize=8)
        axes[1].set(ylabel="error [mm]")
        axes[2].set(ylabel="valve command u [-]", xlabel="time [s]", ylim=(-1.05, 1.05))
        self._window = axes[1].axvspan(0.0, 0.0, color="0.9")
        # what moves on every update is drawn over a reused background (blitting)
        self._moving = (self._xd, self._x, self._e, self._u, axes[0].title)
        for artist in self._moving:
            artist.set_animated(True)
        self._background, self._frame = None, None
        self.result, self.metrics, self.png = None, None, b""
        self.image: widgets.Image | None = None
        self.status: widgets.Label | None = None
        self.controls: dict[str, widgets.Widget] = {}
        self.update()

    def update(self, **changes) -> TrackingMetrics:
        """The callback: move the point by ``changes`` (fields of :class:`Tuning`; a bad
        value raises ValueError naming it), simulate, compute the metrics after
        ``t_start``, move the figure's lines and render it (:attr:`png`, and the panel's
        image when :meth:`widgets` made one). Returns the metrics."""
        tuning = replace(self.tuning, **changes)
        if self.status is not None and tuning.setting != "ideal" \
                and tuning.estimator in SLOW_ESTIMATORS:
            self.status.value = (f"simulating with the {tuning.estimator!r} estimator "
                                 "(several seconds) ...")
        res = tuning.simulate()
        self.tuning = tuning
        metrics = response_metrics(res, t_start=tuning.t_start)
        t = np.asarray(res.time)
        x, xd, e = res["x"] * MM, res["xd"] * MM, (res["x"] - res["xd"]) * MM
        self._xd.set_data(t, xd)
        self._x.set_data(t, x)
        self._e.set_data(t, e)
        self._u.set_data(t, res["u"])
        frame = (float(t[0]), float(t[-1]), tuning.t_start,
                 round_range(min(np.nanmin(x), np.nanmin(xd)), max(np.nanmax(x), np.nanmax(xd))),
                 round_range(float(np.nanmin(e)), float(np.nanmax(e))))
        if frame != self._frame:   # new ranges: the background is drawn again
            self._frame, self._background = frame, None
            self._window.set_x(tuning.t_start)
            self._window.set_width(t[-1] - tuning.t_start)
            self.axes[0].set_ylim(*frame[3])
            self.axes[1].set_ylim(*frame[4])
            self.axes[2].set_xlim(t[0], t[-1])
        mm = metrics.as_mm()
        self.axes[0].set_title(
            f"{tuning.controller.upper()}, {tuning.setting}, "
            f"{tuning.freq_hz:g} Hz: RMS {mm['rms_mm']:.3f} mm, mean "
            f"{mm['mean_mm']:.3f} mm, max {mm['max_mm']:.3f} mm (after "
            f"{tuning.t_start:g} s)", fontsize=9)
        self.result, self.metrics = res, metrics
        self.png = self.render()
        if self.image is not None:
            self.image.value = self.png
        return metrics

    def render(self) -> bytes:
        """The figure as PNG bytes: the background (axes, ticks, labels; drawn again only
        when a range changed), the moving lines and title over it, encoded once."""
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()   # everything but the moving artists
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        else:
            canvas.restore_region(self._background)
        for artist in self._moving:
            self.fig.draw_artist(artist)
        width, height = canvas.get_width_height()
        buf = io.BytesIO()
        PILImage.frombuffer("RGBA", (width, height), canvas.buffer_rgba(), "raw", "RGBA", 0, 1
                            ).save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL)
        return buf.getvalue()

    def _repr_png_(self) -> bytes:
        return self.png

    def widgets(self) -> widgets.Widget:
        """Sliders for the gains the controller has (:data:`CONTROLLER_GAINS`: SMC has no
        K_i, K_d), the cut-off, the estimator and the setting, a status line (busy on
        slow settings, or what was wrong with a value) and the figure; each change calls
        :meth:`update`."""
        t = self.tuning
        log = dict(continuous_update=False, readout_format=".3g")
        sliders = {
            "lam": lambda: widgets.FloatLogSlider(t.lam, base=10, min=1, max=3.5,
                                                  description="lambda", **log),
            "eta": lambda: widgets.FloatLogSlider(t.eta, base=10, min=-1, max=3.5,
                                                  description="eta", **log),
            "phi": lambda: widgets.FloatLogSlider(t.phi, base=10, min=-5, max=0,
                                                  description="phi", **log),
            "ki": lambda: widgets.FloatSlider(t.ki, min=0.0, max=0.2, step=0.005,
                                              description="K_i", **log),
            "kd": lambda: widgets.FloatSlider(t.kd, min=0.0, max=0.05, step=0.001,
                                              description="K_d", **log),
        }
        controls = {name: sliders[name]() for name in CONTROLLER_GAINS[t.controller]}
        controls.update({
            "cutoff_hz": widgets.FloatLogSlider(t.cutoff_hz, base=10, min=0, max=2.5,
                                                description="cut-off Hz", **log),
            "estimator": widgets.Dropdown(options=ESTIMATOR_CHOICES, value=t.estimator,
                                          description="estimator"),
            "setting": widgets.Dropdown(options=SETTINGS, value=t.setting,
                                        description="setting"),
        })
        self.controls = controls
        self.image = widgets.Image(value=self.png, format="png",
                                   layout=widgets.Layout(max_width="100%", height="auto"))
        self.status = widgets.Label()

        def on_change(change, name):
            try:
                self.update(**{name: change["new"]})
                self.status.value = ""
            except ValueError as exc:
                self.status.value = str(exc)
        for name, control in controls.items():
            control.observe(lambda change, name=name: on_change(change, name), names="value")
        row = list(controls.values())
        return widgets.VBox([widgets.HBox(row[:4]), widgets.HBox(row[4:]), self.status,
                             self.image])
