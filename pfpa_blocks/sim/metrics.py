"""Tracking-error metrics, by their standard definitions (layer ``sim``).

The paper reports RMS, mean and maximum tracking error "past the finite time reaching
phase" (Table 5). We compute them on ``e = x - x_d`` over ``t >= t_start``:

* ``rms  = sqrt(mean(e^2))``
* ``mean = mean(|e|)`` (mean absolute error; the signed mean is reported as ``bias``)
* ``max  = max(|e|)``

Table 5 is not self-consistent (an RMS 400x below the maximum, paper-vs-package row 20), so its
numbers are shown beside ours, never used as expectations.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class TrackingMetrics:
    """Tracking error statistics [m] after the reaching phase."""

    rms: float
    mean: float
    max: float
    bias: float
    t_start: float
    samples: int

    def as_mm(self) -> dict:
        """The metrics in millimetres, with keys ``rms_mm``, ``mean_mm``, ``max_mm``, ``bias_mm``."""
        return {"rms_mm": self.rms * 1e3, "mean_mm": self.mean * 1e3,
                "max_mm": self.max * 1e3, "bias_mm": self.bias * 1e3}

    def to_dict(self) -> dict:
        return asdict(self)


def tracking_metrics(t, x, xd, t_start: float = 2.0) -> TrackingMetrics:
    """RMS, mean absolute, max absolute and signed mean of ``x - xd`` for ``t >= t_start``.

    Parameters
    ----------
    t : array_like
        Time [s].
    x, xd : array_like
        Measured and desired position [m].
    t_start : float
        End of the reaching phase [s]: samples before it are excluded.

    Raises
    ------
    ValueError
        If the arrays differ in length, contain non-finite values, or no sample is left
        after ``t_start``.
    """
    t, x, xd = (np.asarray(a, dtype=float) for a in (t, x, xd))
    if not (t.shape == x.shape == xd.shape):
        raise ValueError(f"t, x, xd must have the same shape, got {t.shape}, {x.shape}, {xd.shape}")
    keep = t >= t_start
    if not keep.any():
        raise ValueError(f"t_start={t_start!r} s is outside the allowed range "
                         f"[{t.min() if t.size else 0:g}, {t.max() if t.size else 0:g}] s of the data")
    e = x[keep] - xd[keep]
    if not np.all(np.isfinite(e)):
        raise ValueError("x and xd must be finite after t_start")
    return TrackingMetrics(rms=float(np.sqrt(np.mean(e ** 2))), mean=float(np.mean(np.abs(e))),
                           max=float(np.max(np.abs(e))), bias=float(np.mean(e)),
                           t_start=float(t_start), samples=int(e.size))


def response_metrics(res, t_start: float = 2.0) -> TrackingMetrics:
    """:func:`tracking_metrics` of a simulation or rig result with signals ``x`` and ``xd``."""
    return tracking_metrics(res.time, res["x"], res["xd"], t_start=t_start)
