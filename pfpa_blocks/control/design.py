"""SMC and PIDSMC gains by a stated design rule for the sampled loop (layer ``control``).

``docs/smc-design.md`` states and derives the rule (written before any run of it):

1. ``lam = min(nu_min / 3, (2 pi / Ts) / 5)`` (Slotine and Li, section 7.2), ``nu_min`` the
   lowest bandwidth [rad/s] among what the law does not model: the command filter, the
   estimator's slowest error pole, the spool when the law does not predict it, the
   measurement delay and hold;
2. ``phi = 3 std(s_noise)``, the noise the estimate leaves in ``s`` at rest;
3. ``eta = lam phi`` (the balance condition);
4. PIDSMC: ``K_d = 0.1 / nu_min``, ``K_i = 0.01 lam``;
5. the valve in the law on exactly when the valve has the element it inverts.

:func:`design_smc` and :func:`design_pidsmc` return the gains; :func:`design_report`
every number the rule used. Table 4 stays available as ``gains="paper"``
(:func:`paper_gains`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.params import (FilterParams, PIDSMCGains, PlantParams, SMCGains, Trajectory,
                            check_range, resolve_filter)
from ..model.valve import ValveDynamics
from . import estimators
from .registry import CONTROLLERS, default_estimator

__all__ = ["resolve_gains", "GAINS_CHOICES", "DesignReport", "design_report", "design_smc", "design_pidsmc", "paper_gains",
           "unmodelled_bandwidths", "surface_noise_std", "PHI_SIGMAS"]

#: phi is this many standard deviations of the estimate's noise in s (99.7 %).
PHI_SIGMAS = 3.0
#: lam is at most nu_min / LAMBDA_MARGIN and (2 pi / Ts) / SAMPLING_MARGIN (Slotine & Li).
LAMBDA_MARGIN = 3.0
SAMPLING_MARGIN = 5.0
#: The PIDSMC action may change the loop gain by at most this fraction in the loop band.
ACTION_SHARE = 0.1


@dataclass(frozen=True)
class DesignReport:
    """What :func:`design_report` computed: ``bandwidths`` (name -> rad/s), ``nu_min``,
    ``lam`` [rad/s], ``s_noise_std`` and ``phi`` [m/s^2], ``eta`` [m/s^3], ``ki`` [1/s],
    ``kd`` [s], the valve options and the estimator's name."""

    bandwidths: dict
    nu_min: float
    lam: float
    s_noise_std: float
    phi: float
    eta: float
    ki: float
    kd: float
    deadband_comp: float
    deadband_width: float
    spool_tau: float
    estimator: str


def _check_inputs(model, ts, valve, estimator, filter_params):
    if not isinstance(model, PlantParams):
        raise ValueError(f"model={model!r}: give a PlantParams (the controller's model)")
    Trajectory().check_stroke(model)   # ValueError: the model cannot hold the trajectory
    check_range("ts", ts, 0.0, 0.1, high_open=False)
    if valve is not None and not isinstance(valve, ValveDynamics):
        raise ValueError(f"valve={valve!r}: give a ValveDynamics or None (ideal valve)")
    est = estimators.make_estimator(estimator) if isinstance(estimator, str) else estimator
    if est is None:
        raise ValueError("estimator=None: the design needs the estimator's bandwidth and "
                         f"noise; allowed: {sorted(estimators.ESTIMATORS)}")
    estimators.estimator_name(est)   # ValueError naming an unregistered estimator
    filt = resolve_filter(filter_params)
    if filt is not None:
        check_range("cutoff_hz", filt.cutoff_hz, 0.0, 0.5 / ts)
    return estimators.bind_model(est, model), filt


def unmodelled_bandwidths(ts: float, valve: ValveDynamics | None, est,
                          filter_params: FilterParams | None) -> dict:
    """The bandwidths [rad/s] of the loop elements the law does not model (rule 1):
    ``filter`` (2 pi f_c, when there is one), ``estimator`` (its slowest error pole,
    :func:`estimators.error_bandwidth`), ``spool`` (1 / tau, only when the law does
    not predict it -- it always does when the valve has a lag, rule 5 -- so never
    here), ``delay`` (1 / (1.5 Ts): one tick of measurement delay and half a tick of
    hold)."""
    out = {}
    if filter_params is not None:
        out["filter"] = 2.0 * math.pi * filter_params.cutoff_hz
    out["estimator"] = estimators.error_bandwidth(est, ts)
    out["delay"] = 1.0 / (1.5 * ts)
    return out


def surface_noise_std(lam: float, est, ts: float, model: PlantParams, n: int = 20000,
                      seed: int = 0) -> float:
    """Std [m/s^2] of ``a_hat + 3 lam v_hat + 3 lam^2 (x_hat - x0)`` with the estimator
    at rest fed the realistic sensors' position noise (rule 2;
    :func:`estimators.rest_estimates`, first 10 % dropped)."""
    check_range("lam", lam, 0.0, None)
    x0 = 12.7e-3
    est_x, _ = estimators.rest_estimates(est, ts, None, n, seed, x0, model)
    tail = est_x[n // 10:]
    s = tail[:, 2] + 3.0 * lam * tail[:, 1] + 3.0 * lam ** 2 * (tail[:, 0] - x0)
    return float(np.std(s))


def design_report(model: PlantParams | None = None, ts: float = 1e-3,
                  valve: ValveDynamics | None = ValveDynamics(), estimator="model",
                  filter_params: FilterParams | None | str = "default") -> DesignReport:
    """Every number of the design rule (``docs/smc-design.md``) for this loop.

    Parameters
    ----------
    model : PlantParams, optional
        The controller's model (default the paper's); it must hold the paper's
        trajectory inside its reachable stroke.
    ts : float
        Control period [s], in (0, 0.1].
    valve : ValveDynamics or None
        The valve the law is designed for (default the realistic setting's); None: ideal.
    estimator : str or estimator
        The estimator the loop runs (a registered name or instance).
    filter_params : FilterParams, None or "default"
        The command filter (default 20 Hz).
    """
    model = PlantParams() if model is None else model
    est, filt = _check_inputs(model, ts, valve, estimator, filter_params)
    bands = unmodelled_bandwidths(ts, valve, est, filt)
    nu_min = min(bands.values())
    lam = min(nu_min / LAMBDA_MARGIN, (2.0 * math.pi / ts) / SAMPLING_MARGIN)
    s_std = surface_noise_std(lam, est, ts, model)
    phi = PHI_SIGMAS * s_std
    check_range("phi", phi, 0.0, None)   # an estimator with no noise at rest: no layer
    d = valve.deadband if valve is not None else 0.0
    tau = valve.tau if valve is not None else 0.0
    return DesignReport(bands, nu_min, lam, s_std, phi, lam * phi,
                        ACTION_SHARE * lam / 10.0, ACTION_SHARE / nu_min,
                        d, d, tau, estimators.estimator_name(est))


def design_smc(model: PlantParams | None = None, ts: float = 1e-3,
               valve: ValveDynamics | None = ValveDynamics(), estimator="model",
               filter_params: FilterParams | None | str = "default") -> SMCGains:
    """SMC gains by the design rule (parameters as :func:`design_report`)."""
    r = design_report(model, ts, valve, estimator, filter_params)
    return SMCGains(lam=r.lam, eta=r.eta, phi=r.phi, kp=1.0, deadband_comp=r.deadband_comp,
                    deadband_width=r.deadband_width, spool_tau=r.spool_tau)


def design_pidsmc(model: PlantParams | None = None, ts: float = 1e-3,
                  valve: ValveDynamics | None = ValveDynamics(), estimator="kalman",
                  filter_params: FilterParams | None | str = "default") -> PIDSMCGains:
    """PIDSMC gains by the design rule: the SMC part as :func:`design_smc`, the action's
    ``K_d = 0.1 / nu_min``, ``K_i = 0.01 lam`` (rule 4). PIDSMC needs the filter."""
    if resolve_filter(filter_params) is None:
        raise ValueError("filter_params=None is not allowed for 'pidsmc': its integral and "
                         "derivative act on the filtered command (Eq 30)")
    r = design_report(model, ts, valve, estimator, filter_params)
    return PIDSMCGains(lam=r.lam, eta=r.eta, phi=r.phi, kp=1.0,
                       deadband_comp=r.deadband_comp, deadband_width=r.deadband_width,
                       spool_tau=r.spool_tau, ki=r.ki, kd=r.kd)


def paper_gains(controller: str) -> SMCGains:
    """Table 3 (``"smc"``) or Table 4 (``"pidsmc"``): the paper's gains, ideal valve."""
    if controller == "smc":
        return SMCGains()
    if controller == "pidsmc":
        return PIDSMCGains()
    raise ValueError(f"controller={controller!r}: the paper's gains exist for "
                     "['pidsmc', 'smc']")


#: The gains vocabulary: ``"paper"`` (Tables 3/4), ``"designed"`` (the design rule).
GAINS_CHOICES = ("paper", "designed")


def resolve_gains(controller: str, gains, model: PlantParams | None = None,
                  ts: float = 1e-3, valve: ValveDynamics | None = ValveDynamics(),
                  estimator=None):
    """The gains a ``gains`` argument means: a gains object itself, None (the
    registry's default), ``"paper"`` (Table 3/4) or ``"designed"`` (:func:`design_smc` /
    :func:`design_pidsmc` for this loop: ``ts``, ``valve``, and ``estimator``, default
    the controller's registered default estimator). The one reader of the vocabulary."""
    if not isinstance(gains, str):
        if gains is None and controller in CONTROLLERS:
            return CONTROLLERS[controller].default_gains(
                PlantParams() if model is None else model)
        return gains
    if gains not in GAINS_CHOICES:
        raise ValueError(f"gains={gains!r} is not known; allowed: a gains object, None or "
                         f"{list(GAINS_CHOICES)}")
    if gains == "paper":
        return paper_gains(controller)
    est = default_estimator(controller) if estimator is None else estimator
    if controller == "smc":
        return design_smc(model, ts, valve, est)
    if controller == "pidsmc":
        return design_pidsmc(model, ts, valve, est)
    raise ValueError(f"controller={controller!r}: gains='designed' exists for "
                     "['pidsmc', 'smc']")
