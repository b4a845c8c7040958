"""Residual analysis of an identified model, as MATLAB's ``resid`` (layer ``ident``).

For each time series of the fit's weighted residuals (one sensor of one dynamic
experiment), :func:`residual_analysis` computes

* the residuals' **autocorrelation** ``r_ee(k) = sum_t e_t e_{t+k} / sum_t e_t^2`` at lags
  ``1..max_lag``, and their **cross-correlation with the command** ``r_ue(k)`` (the command
  ``k`` ticks before the residual) at lags ``-max_lag..max_lag``, each with the 99 % bound
  ``2.576 / sqrt(N)`` of a white residual (:data:`BOUND_Z`);
* the **structure test**: a model that explains the data leaves residuals that are white
  and unrelated to past commands. Per series two statistics, each chi-square under that
  hypothesis: the Ljung-Box ``Q = N (N + 2) sum_k r_ee(k)^2 / (N - k)`` (``max_lag``
  degrees of freedom), and ``N R^2`` of the residual regressed on the command at lags
  ``0..max_lag`` (as many degrees of freedom as the regressors' rank; the regression,
  not the sum of squared cross-correlations, because a square wave's lags are nearly
  collinear). The structure is *rejected* when any statistic's p-value is below
  ``alpha / (number of statistics)`` (Bonferroni: a family-wise false alarm of at most
  :data:`ALPHA`, 1 %, when the model is right).

:func:`correlation_length` is the lag after which every series' autocorrelation stays
inside its bound: the bandwidth of the Newey-West covariance the identification uses when
the structure is rejected (``docs/identify.md``, the rule fixed before the coverage study): per series the first lag
at which its autocorrelation is inside the 99 % bound, the longest over the series.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2, norm

#: Family-wise false-alarm rate of the structure test when the model is right.
ALPHA = 0.01
#: z of the two-sided 99 % bound drawn on the correlations.
BOUND_Z = float(norm.ppf(0.995))
#: Lags of the correlations and the tests (25 ms at 1 kHz: longer than the valve's and
#: the sensors' delays, shorter than the chamber's time constant).
MAX_LAG = 25


@dataclass(frozen=True)
class SeriesAnalysis:
    """One residual series: its name, length, correlations and test statistics."""

    name: str
    n: int
    lags: np.ndarray
    autocorr: np.ndarray
    cross_lags: np.ndarray
    crosscorr: np.ndarray
    q_auto: float
    p_auto: float
    q_cross: float
    df_cross: int
    p_cross: float
    correlation_length: int = 1

    @property
    def bound(self) -> float:
        """The 99 % bound of a white residual's correlation [-]."""
        return BOUND_Z / np.sqrt(self.n)


@dataclass
class ResidualAnalysis:
    """The residual analysis of a fit (:func:`residual_analysis`)."""

    series: list = field(default_factory=list)
    alpha: float = ALPHA

    @property
    def threshold(self) -> float:
        """The p-value below which one statistic rejects (Bonferroni)."""
        return self.alpha / max(2 * len(self.series), 1)

    @property
    def rejected(self) -> bool:
        """Whether the model structure is rejected."""
        return bool(self.failures)

    @property
    def failures(self) -> list:
        """``(series, 'autocorrelation' or 'cross-correlation with the command', p)``
        of each statistic that rejects."""
        out = []
        for s in self.series:
            if s.p_auto < self.threshold:
                out.append((s.name, "autocorrelation", s.p_auto))
            if s.p_cross < self.threshold:
                out.append((s.name, "cross-correlation with the command", s.p_cross))
        return out

    def correlation_length(self) -> int:
        """The longest of the series' correlation lengths [samples]: per series the first
        lag at which the autocorrelation falls inside its 99 % bound (at least 1, at most
        a quarter of the series)."""
        return max([s.correlation_length for s in self.series], default=1)

    def summary(self) -> str:
        """One line: accepted or rejected, and by which statistics."""
        if not self.rejected:
            return (f"residual analysis: model structure accepted ({len(self.series)} series, "
                    f"{self.alpha:.0%} family-wise test)")
        worst = sorted(self.failures, key=lambda f: f[2])[:3]
        return ("residual analysis: model structure rejected: "
                + "; ".join(f"{n} {what} (p = {p:.1e})" for n, what, p in worst)
                + f"{' ...' if len(self.failures) > 3 else ''}")

    def plot(self, fig=None):
        """MATLAB ``resid``'s figure: per series the autocorrelation (top row) and the
        cross-correlation with the command (bottom row), with the 99 % bounds."""
        import matplotlib.pyplot as plt  # plotting is optional for the package

        k = len(self.series)
        if fig is None:
            fig = plt.figure(figsize=(max(3.0 * k, 6.0), 5.0))
        axes = fig.subplots(2, k, squeeze=False)
        for j, s in enumerate(self.series):
            for ax, lags, r, title in ((axes[0, j], s.lags, s.autocorr, "autocorrelation"),
                                       (axes[1, j], s.cross_lags, s.crosscorr,
                                        "cross-corr. with u")):
                ax.axhspan(-s.bound, s.bound, color="0.85")
                ax.vlines(lags, 0.0, r, color="C3" if np.any(np.abs(r) > s.bound) else "C0")
                ax.axhline(0.0, color="k", lw=0.5)
                ax.set_title(f"{s.name}: {title}", fontsize=8)
                ax.set_xlabel("lag [ticks]", fontsize=8)
        fig.suptitle(self.summary(), fontsize=9)
        fig.tight_layout()
        return fig


def _autocorr(e: np.ndarray, max_lag: int) -> np.ndarray:
    d = float(np.dot(e, e))
    return np.array([float(np.dot(e[:-k], e[k:])) / d for k in range(1, max_lag + 1)])


def _lagged(u: np.ndarray, lags) -> np.ndarray:
    """Columns ``u_{t-k}`` for ``k`` in ``lags`` (zero before the start)."""
    cols = []
    for k in lags:
        c = np.zeros_like(u)
        if k >= 0:
            c[k:] = u[:len(u) - k]
        else:
            c[:k] = u[-k:]
        cols.append(c)
    return np.column_stack(cols)


def analyse_series(name: str, e, u, max_lag: int = MAX_LAG) -> SeriesAnalysis:
    """Correlations and test statistics of one residual series ``e`` (weighted,
    dimensionless) against the command ``u`` [-] at the same samples.

    Raises
    ------
    ValueError
        If ``e`` and ``u`` differ in length, or the series has fewer than
        ``4 max_lag`` samples.
    """
    e = np.asarray(e, float)
    u = np.asarray(u, float)
    if e.shape != u.shape:
        raise ValueError(f"{name}: e has {e.size} samples and u {u.size}; give the same")
    n = e.size
    if n < 4 * max_lag:
        raise ValueError(f"{name}: {n} residuals; the analysis needs at least "
                         f"4 max_lag = {4 * max_lag}")
    e = e - e.mean()
    uc = u - u.mean()
    lags = np.arange(1, max_lag + 1)
    r = _autocorr(e, max_lag)
    q_auto = float(n * (n + 2) * np.sum(r ** 2 / (n - lags)))
    cross_lags = np.arange(-max_lag, max_lag + 1)
    su = float(np.sqrt(np.dot(uc, uc) * np.dot(e, e)))
    X = _lagged(uc, cross_lags)
    cross = (X.T @ e) / su if su > 0 else np.zeros(cross_lags.size)
    # the test: the residual regressed on the command's past (lags 0..max_lag)
    Xp = X[:, max_lag:]
    beta, _, rank, _ = np.linalg.lstsq(Xp, e, rcond=None)
    fitted = Xp @ beta
    r2 = float(np.dot(fitted, fitted) / np.dot(e, e)) if rank else 0.0
    df = max(int(rank), 1)
    return SeriesAnalysis(name, n, lags, r, cross_lags, cross, q_auto,
                          float(chi2.sf(q_auto, max_lag)), n * r2, df,
                          float(chi2.sf(n * r2, df)), _correlation_length(e))


def _correlation_length(e: np.ndarray) -> int:
    """The first lag at which the autocorrelation of ``e`` (zero mean) is inside the
    99 % bound, searched up to a quarter of its length (FFT)."""
    n = e.size
    f = np.fft.rfft(e, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n // 4 + 1]
    acf = acf / acf[0]
    inside = np.flatnonzero(np.abs(acf[1:]) <= BOUND_Z / np.sqrt(n))
    return int(inside[0]) + 1 if inside.size else n // 4


def residual_analysis(series: list, max_lag: int = MAX_LAG,
                      alpha: float = ALPHA) -> ResidualAnalysis:
    """The residual analysis of ``series``: a list of ``(name, e, u)``.

    Raises
    ------
    ValueError
        If ``alpha`` is outside (0, 1), or a series is bad (:func:`analyse_series`).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha={alpha!r} is outside the allowed range (0, 1)")
    return ResidualAnalysis([analyse_series(n, e, u, max_lag) for n, e, u in series], alpha)
