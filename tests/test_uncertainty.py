"""Standard errors of quantised means and the Newey-West covariance
(pfpa_blocks.ident.uncertainty), against Monte Carlo draws."""
import math

import numpy as np
import pytest

from pfpa_blocks.ident.uncertainty import (dither_sigma, newey_west_bandwidth,
                                           quantisation_bias_variance, quantised_mean_se,
                                           quantised_scatter, sandwich_covariance)

LSB = 0.76e3          # one code of the pressure sensor [Pa], about
N_READINGS = 100      # a rest mean's readings (REST_WINDOW_S at 1 kHz)


def _quantised_means(rho, trials, rng):
    """Means of N_READINGS rounded readings of values placed uniformly on the grid, with
    Gaussian noise rho * LSB: (errors of the means, rms scatter of the readings)."""
    v = rng.uniform(0.0, LSB, trials)[:, None]
    y = np.round((v + rho * LSB * rng.standard_normal((trials, N_READINGS))) / LSB) * LSB
    scatter = math.sqrt(float(np.mean(np.var(y, axis=1, ddof=1))))
    return y.mean(axis=1) - v[:, 0], scatter


@pytest.mark.parametrize("rho", [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0])
def test_quantised_mean_se_matches_monte_carlo(rho):
    rng = np.random.default_rng(int(rho * 1000) + 7)
    err, scatter = _quantised_means(rho, 20000, rng)
    mc = math.sqrt(float(np.mean(err ** 2)))
    # 20000 trials: the Monte Carlo rms is known to ~1 % (its relative sd ~ 1/sqrt(2 T))
    assert quantised_mean_se(scatter, LSB, N_READINGS) == pytest.approx(mc, rel=0.04)


def test_the_naive_standard_error_fails_without_dither_and_holds_with_it():
    rng = np.random.default_rng(3)
    err, scatter = _quantised_means(0.1, 20000, rng)
    mc = math.sqrt(float(np.mean(err ** 2)))
    assert scatter / math.sqrt(N_READINGS) < 0.2 * mc       # s/sqrt(n): far too small
    err, scatter = _quantised_means(1.0, 20000, rng)
    mc = math.sqrt(float(np.mean(err ** 2)))
    assert scatter / math.sqrt(N_READINGS) == pytest.approx(mc, rel=0.04)


def test_noise_free_limits():
    assert quantisation_bias_variance(0.0, LSB) == pytest.approx(LSB ** 2 / 12, rel=1e-12)
    assert quantised_mean_se(0.0, LSB, 100) == pytest.approx(LSB / math.sqrt(12), rel=1e-12)
    # ample dither: the non-averaging part vanishes like exp(-4 pi^2 rho^2)
    assert quantisation_bias_variance(LSB, LSB) < 1e-16 * LSB ** 2


@pytest.mark.parametrize("rho", [0.0, 0.02, 0.1, 0.3, 0.7, 2.0])
def test_dither_sigma_inverts_the_quantised_scatter(rho):
    s = quantised_scatter(rho * LSB, LSB)
    assert dither_sigma(s, LSB) == pytest.approx(rho * LSB, abs=1e-6 * LSB)


def test_quantised_scatter_matches_monte_carlo():
    rng = np.random.default_rng(11)
    _, scatter = _quantised_means(0.2, 20000, rng)
    assert quantised_scatter(0.2 * LSB, LSB) == pytest.approx(scatter, rel=0.01)


@pytest.mark.parametrize("kw, name", [({"scatter": -1.0, "lsb": LSB, "n": 5}, "scatter"),
                                       ({"scatter": 1.0, "lsb": 0.0, "n": 5}, "lsb"),
                                       ({"scatter": 1.0, "lsb": LSB, "n": 0}, "n")])
def test_bad_input_names_the_parameter(kw, name):
    with pytest.raises(ValueError, match=rf"{name}=.*allowed range"):
        quantised_mean_se(**kw)


def test_bandwidth_rule():
    assert newey_west_bandwidth(100) == 4
    assert newey_west_bandwidth(2000) == math.floor(4 * 20 ** (2 / 9))


def _ar1_regression(phi, n, rng):
    """The mean of an AR(1) series as a one-parameter least squares: (J, residuals,
    the estimate)."""
    e = rng.standard_normal(n)
    y = np.empty(n)
    y[0] = e[0] / math.sqrt(1 - phi * phi)
    for t in range(1, n):
        y[t] = phi * y[t - 1] + e[t]
    J = np.ones((n, 1))
    return J, y - y.mean(), y.mean()


def test_sandwich_reduces_to_the_white_covariance_on_white_residuals():
    rng = np.random.default_rng(5)
    J = rng.standard_normal((4000, 2))
    r = rng.standard_normal(4000)
    white = np.linalg.inv(J.T @ J) * float(r @ r) / (len(r) - 2)
    hac = sandwich_covariance(J, r, [slice(0, 2000), slice(2000, 4000)])
    np.testing.assert_allclose(np.diag(hac), np.diag(white), rtol=0.15)


def test_sandwich_widens_for_correlated_residuals_as_monte_carlo_says():
    """The mean of AR(1) noise (phi 0.5): its true sd is sqrt((1+phi)/(1-phi)) = 1.73
    times the white formula's; Newey-West with its bandwidth gets most of the way."""
    rng = np.random.default_rng(9)
    phi, n = 0.5, 2000
    means, hac_sd, white_sd = [], [], []
    for _ in range(300):
        J, r, m = _ar1_regression(phi, n, rng)
        means.append(m)
        hac_sd.append(math.sqrt(sandwich_covariance(J, r, [slice(0, n)])[0, 0]))
        white_sd.append(math.sqrt(float(r @ r) / (n - 1) / n))
    true_sd = float(np.std(means))
    assert np.mean(white_sd) < 0.7 * true_sd
    assert 0.85 * true_sd < np.mean(hac_sd) < 1.1 * true_sd


def test_known_rows_enter_with_unit_variance():
    J = np.array([[2.0]])
    cov = sandwich_covariance(J, np.array([0.0]), [], known=slice(0, 1))
    assert cov[0, 0] == pytest.approx(0.25)
