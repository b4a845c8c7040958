"""Standard errors that quantised readings and correlated residuals actually have
(layer ``ident``).

Two gaps of the textbook formulas, for the identification (:mod:`pfpa_blocks.ident.identify`):

**The mean of quantised readings** (:func:`quantised_mean_se`). A reading is
``y = Q(v + w)``: the true value ``v`` plus Gaussian noise ``w`` (sd ``sigma``), rounded to
a grid of step ``q`` (the LSB; the ADC reads mid-code, a rounding quantiser with an
offset). The mean of ``n`` readings of one ``v`` does not converge to ``v`` but to
``E[Q(v + w)] = v + e(v)``. Writing the rounding error as its Fourier series (a sawtooth)
and averaging over the Gaussian multiplies the k-th harmonic by the noise's
characteristic function at ``2 pi k / q`` (Widrow's quantisation theory):

    e(v) = (q / pi) sum_k (-1)^k / k exp(-2 pi^2 k^2 sigma^2 / q^2) sin(2 pi k v / q).

The grid's phase under ``v`` is unknown (uniform), so ``e`` is a zero-mean error of
variance (:func:`quantisation_bias_variance`)

    V_q(sigma) = q^2 / (2 pi^2) sum_k exp(-4 pi^2 k^2 sigma^2 / q^2) / k^2,

which ``n`` does not average away: ``V_q(0) = q^2 / 12`` (noise-free: the mean is one
reading), ``V_q`` falls like ``exp(-4 pi^2 sigma^2 / q^2)`` with dither. The mean's
variance is ``s^2 / n + V_q(sigma)``, with ``s^2`` the readings' scatter about their own
mean. The scatter one measures is that of quantised readings,
``s^2 = sigma^2 + q^2 / 12 - V_q(sigma)`` averaged over the phase (the quantisation error
of a uniformly placed value is uniform and independent of the noise), which
:func:`dither_sigma` inverts for the noise ``sigma`` before the quantiser.

**Correlated residuals** (:func:`sandwich_covariance`). ``s^2 (J^T J)^-1`` assumes white
residuals. The Newey-West estimator replaces ``s^2 J^T J`` by the long-run covariance of
the scores ``g_t = J_t r_t``, summed per time series (stream) with Bartlett weights
``1 - l / (L + 1)`` up to lag ``L`` (:func:`newey_west_bandwidth`, the rule
``floor(4 (n / 100)^(2/9))`` fixed before any fit); rows of known unit variance (prior
residuals) keep their model-based ``J^T J``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

#: Harmonics summed in :func:`quantisation_bias_variance` at the least (more at small
#: dither, up to :data:`_MAX_HARMONICS`; the tail beyond is below 1e-5 of ``q^2/12``).
_MIN_HARMONICS = 64
_MAX_HARMONICS = 100_000


def _check_lsb(lsb: float) -> None:
    if not (math.isfinite(lsb) and lsb > 0.0):
        raise ValueError(f"lsb={lsb!r} is outside the allowed range (0, inf)")


def quantisation_bias_variance(sigma: float, lsb: float) -> float:
    """Variance of the non-averaging error ``e(v)`` of a mean of quantised readings.

    Parameters
    ----------
    sigma : float
        Standard deviation of the noise before the quantiser [unit of the reading], >= 0.
    lsb : float
        Quantisation step [same unit], > 0.

    Returns
    -------
    float
        ``V_q`` [unit^2]: ``lsb^2 / 12`` at ``sigma = 0``, about
        ``lsb^2 / (2 pi^2) exp(-4 pi^2 sigma^2 / lsb^2)`` once ``sigma`` exceeds ``lsb / 4``.
    """
    _check_lsb(lsb)
    if not (math.isfinite(sigma) and sigma >= 0.0):
        raise ValueError(f"sigma={sigma!r} is outside the allowed range [0, inf)")
    rho = sigma / lsb
    if rho == 0.0:
        return lsb * lsb / 12.0
    n_k = int(min(_MAX_HARMONICS, max(_MIN_HARMONICS, math.ceil(4.0 / rho))))
    k = np.arange(1, n_k + 1, dtype=float)
    series = float(np.sum(np.exp(-4.0 * math.pi ** 2 * rho * rho * k * k) / (k * k)))
    return lsb * lsb / (2.0 * math.pi ** 2) * series


def quantised_scatter(sigma: float, lsb: float) -> float:
    """Standard deviation of quantised readings about their mean, averaged over the
    grid's phase: ``sqrt(sigma^2 + lsb^2 / 12 - V_q(sigma))`` [unit of the reading]."""
    return math.sqrt(max(sigma * sigma + lsb * lsb / 12.0
                         - quantisation_bias_variance(sigma, lsb), 0.0))


def dither_sigma(scatter: float, lsb: float) -> float:
    """The noise before the quantiser [unit] whose quantised readings scatter by
    ``scatter`` (the inverse of :func:`quantised_scatter`; 0 for readings that do not
    move)."""
    _check_lsb(lsb)
    if not (math.isfinite(scatter) and scatter >= 0.0):
        raise ValueError(f"scatter={scatter!r} is outside the allowed range [0, inf)")
    if scatter == 0.0:
        return 0.0
    return float(brentq(lambda s: quantised_scatter(s, lsb) - scatter, 0.0,
                        scatter + lsb, xtol=1e-9 * lsb))


def quantised_mean_se(scatter: float, lsb: float, n: int) -> float:
    """Standard error of the mean of ``n`` quantised readings of one value.

    Parameters
    ----------
    scatter : float
        The readings' measured scatter (white-noise sd of the quantised readings) [unit].
    lsb : float
        Quantisation step [unit], > 0.
    n : int
        Number of readings, >= 1.

    Returns
    -------
    float
        ``sqrt(scatter^2 / n + V_q(dither_sigma(scatter, lsb)))`` [unit]: at least
        ``lsb / sqrt(12)`` for readings that do not move, ``scatter / sqrt(n)`` with
        ample dither.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n={n!r} is outside the allowed range 1..inf")
    sigma = dither_sigma(scatter, lsb)
    return math.sqrt(scatter * scatter / n + quantisation_bias_variance(sigma, lsb))


def newey_west_bandwidth(n: int) -> int:
    """Bartlett-kernel bandwidth [samples] for a series of ``n``: the Newey-West rule
    of thumb ``floor(4 (n / 100)^(2/9))``."""
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n={n!r} is outside the allowed range 1..inf")
    return int(math.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))


def sandwich_covariance(J: np.ndarray, r: np.ndarray, streams: list,
                        known: slice | None = None,
                        bandwidth: int | None = None) -> np.ndarray:
    """Newey-West (HAC) covariance of a least-squares solution.

    Parameters
    ----------
    J : ndarray, shape (m, k)
        Jacobian of the residuals at the solution [residual unit per parameter unit].
    r : ndarray, shape (m,)
        Residuals at the solution (weighted, dimensionless).
    streams : list of slice
        The rows of each time series (one sensor of one experiment); lags are taken
        within a stream only.
    known : slice, optional
        Rows whose residuals have unit variance by construction (prior residuals): their
        contribution is ``J^T J``, not estimated from their one realisation.
    bandwidth : int, optional
        The least bandwidth of every stream [samples] (None: the rule of thumb
        :func:`newey_west_bandwidth` alone); for residuals correlated longer than the
        rule assumes (a model that lacks a dynamic).

    Returns
    -------
    ndarray, shape (k, k)
        ``(J^T J)^-1 S (J^T J)^-1`` [parameter unit^2]; infinite if ``J^T J`` is singular.
    """
    J, r = np.asarray(J, float), np.asarray(r, float)
    k = J.shape[1]
    try:
        bread = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((k, k), np.inf)
    meat = np.zeros((k, k))
    for sl in streams:
        g = J[sl] * r[sl, None]
        meat += g.T @ g
        bw = max(newey_west_bandwidth(len(g)), 0 if bandwidth is None else int(bandwidth))
        for lag in range(1, min(bw, len(g) - 1) + 1):
            c = g[lag:].T @ g[:-lag]
            meat += (1.0 - lag / (bw + 1.0)) * (c + c.T)
    if known is not None:
        meat += J[known].T @ J[known]
    return bread @ meat @ bread
