"""A live plot of a run, for Jupyter (and any matplotlib backend) (layer ``rig``).

::

    from pfpa_blocks.rig import connect
    from pfpa_blocks.rig.live import LivePlot
    with connect("sim", speed=1.0) as rig:
        res = rig.run("pidsmc", duration=20, out="run.csv", live=LivePlot())

:meth:`Rig.run <pfpa_blocks.rig.Rig.run>` calls the plot with the samples received so far
every ``live_period_s`` (0.2 s by default) from the caller's thread; the samples reach the
disk from the reader thread regardless, so a slow plot never costs a sample. In Jupyter
the figure is shown once and updated in place (``IPython.display`` with a display id);
elsewhere it is redrawn on its own canvas.
"""
from __future__ import annotations

import numpy as np


class LivePlot:
    """Position and reference (top), tracking error (bottom), updated during a run.

    Parameters
    ----------
    window_s : float or None
        Show only the last ``window_s`` seconds (default 10); None shows everything.
    figsize : tuple
        Matplotlib figure size in inches.
    """

    def __init__(self, window_s: float | None = 10.0, figsize=(8, 5)):
        if window_s is not None and not (window_s > 0):
            raise ValueError(f"window_s={window_s!r} is outside the allowed range: None or > 0 s")
        import matplotlib.pyplot as plt

        self.window_s = window_s
        self.fig, (self.ax_x, self.ax_e) = plt.subplots(2, 1, figsize=figsize, sharex=True)
        (self.line_xd,) = self.ax_x.plot([], [], "k--", lw=1, label="reference $x_d$")
        (self.line_x,) = self.ax_x.plot([], [], "b", lw=1, label="measured $x$")
        (self.line_e,) = self.ax_e.plot([], [], "r", lw=1)
        self.ax_x.set_ylabel("position [mm]")
        self.ax_x.legend(loc="upper right")
        self.ax_e.set_ylabel("error $x - x_d$ [mm]")
        self.ax_e.set_xlabel("time [s]")
        self.title = self.ax_x.set_title("waiting for samples")
        self.updates = 0
        self._handle = None
        plt.close(self.fig)  # we display it ourselves (no duplicate inline output)

    def __call__(self, result) -> None:
        t = np.asarray(result.time)
        if t.size == 0:
            return
        x, xd = np.asarray(result["x"]) * 1e3, np.asarray(result["xd"]) * 1e3
        keep = slice(None)
        if self.window_s is not None:
            keep = t >= t[-1] - self.window_s
        self.line_x.set_data(t[keep], x[keep])
        self.line_xd.set_data(t[keep], xd[keep])
        self.line_e.set_data(t[keep], (x - xd)[keep])
        for ax in (self.ax_x, self.ax_e):
            ax.relim()
            ax.autoscale_view()
        stats = getattr(result, "stats", None)
        state = "complete" if getattr(result, "complete", False) and stats is not None else "running"
        self.title.set_text(f"{len(t)} samples, t = {t[-1]:.2f} s ({state})")
        self.updates += 1
        self._show()

    def _show(self) -> None:
        try:
            from IPython import get_ipython
            from IPython.display import display
            in_notebook = get_ipython() is not None and hasattr(get_ipython(), "kernel")
        except ImportError:
            in_notebook = False
        if in_notebook:
            if self._handle is None:
                self._handle = display(self.fig, display_id=True)
            else:
                self._handle.update(self.fig)
        else:
            self.fig.canvas.draw_idle()
