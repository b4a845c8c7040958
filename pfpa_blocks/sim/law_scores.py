"""The estimate as the law sees it: the command error an estimator causes (layer ``sim``).

``docs/estimation.md`` ("The estimate as the law sees it") states the score; this module
computes it. Along a closed-loop run of :func:`pfpa_blocks.sim.sampled.simulate_sampled`,
the law's output ``u_hat`` (``u_c``, computed from the estimates) is compared at every
tick with ``u_true``: one tick of the *same* law from the *same* law state before the tick
(the SMC's integral, the PID's ``I, D, e_prev``), fed the plant's true ``x, v, a`` at the
tick instead of the estimates, with the same measured pressure and reference. The law
state is the run's, so only the estimate differs between the two.
"""
from __future__ import annotations

import numpy as np

from ..control import estimators
from ..model.params import PlantParams, Trajectory
from .sampled import Measurement, Reference, TS_DEFAULT, sampled_controller

__all__ = ["law_command_difference", "law_command_noise", "LAW_SCORE_X0"]

#: Rest position of the noise part [m] (as :func:`estimators.noise_gain`).
LAW_SCORE_X0 = 12.7e-3


def _replay(law, Ts, xs_hat, xs_true, ps, refs):
    """(u_hat, u_true) per tick: the law run on the estimates, and one tick of it from
    the same state on the true values."""
    n = len(ps)
    u_hat, u_true = np.empty(n), np.empty(n)
    state = None
    for k in range(n):
        r = Reference(*refs[k])
        m_hat = Measurement(*xs_hat[k], ps[k])
        m_true = Measurement(*xs_true[k], ps[k])
        u_hat[k], new, _ = law.step(state, k, m_hat, r, Ts)
        u_true[k], _, _ = law.step(state, k, m_true, r, Ts)
        state = new
    return u_hat, u_true


def law_command_difference(result, controller: str, gains=None,
                           model: PlantParams | None = None, t_start: float = 2.0) -> dict:
    """RMS and max of ``u_hat - u_true`` [-] over ``t >= t_start`` [s] of a sampled run.

    Parameters
    ----------
    result : SimulationResult
        A :func:`simulate_sampled` run of ``controller`` with an estimator.
    controller : str
        The registered controller the run used (its law is rebuilt, with ``gains`` and
        ``model`` as in the run: defaults the registry's and the paper's).
    t_start : float
        Start of the scored part [s], within the run.

    Returns
    -------
    dict
        ``du_rms``, ``du_max`` [-] and ``replay_err``: the largest difference between the
        replayed ``u_hat`` and the run's logged ``u_c`` (0 up to rounding when the
        replay is the law that ran).
    """
    t = np.asarray(result.time)
    keep = t >= t_start
    if not np.any(keep):
        raise ValueError(f"t_start={t_start!r} s is outside the allowed range "
                         f"[0, {t[-1]:g}] s of the result")
    Ts = float(t[1] - t[0]) if len(t) > 1 else TS_DEFAULT
    ctrl = sampled_controller(controller, model, gains, Trajectory(), "default", Ts, None)
    col = {q: np.asarray(result[q], dtype=float) for q in
           ("x", "v", "a", "x_est", "v_est", "a_est", "p_meas", "xd", "xd_dot", "xd_ddot",
            "xd_dddot", "u_c")}
    xs_hat = np.column_stack([col["x_est"], col["v_est"], col["a_est"]])
    xs_true = np.column_stack([col["x"], col["v"], col["a"]])
    refs = np.column_stack([col["xd"], col["xd_dot"], col["xd_ddot"], col["xd_dddot"]])
    u_hat, u_true = _replay(ctrl.chain.law, Ts, xs_hat, xs_true, col["p_meas"], refs)
    du = (u_hat - u_true)[keep]
    return {"du_rms": float(np.sqrt(np.mean(du * du))), "du_max": float(np.max(np.abs(du))),
            "replay_err": float(np.max(np.abs(u_hat - col["u_c"])))}


def law_command_noise(controller: str, est, gains=None, Ts: float = TS_DEFAULT,
                      x_noise_std: float | None = None, n: int = 20000, seed: int = 0,
                      x0: float = LAW_SCORE_X0) -> float:
    """RMS of ``u_hat - u_true`` [-] at rest: the noise part of the law score.

    The plant rests at ``x0`` [m] with the pressure at its equilibrium, the reference is
    constant at ``x0``, the previous command is 0 (the command is not applied); the
    measured position is ``x0`` plus white noise of std ``x_noise_std`` [m] (default:
    the realistic sensors'). ``n`` ticks, the first 10 % dropped.
    """
    ctrl = sampled_controller(controller, PlantParams(), gains, Trajectory(), "default", Ts,
                              None)
    xs_hat, p0 = estimators.rest_estimates(est, Ts, x_noise_std, n, seed, x0)
    xs_true = np.tile([x0, 0.0, 0.0], (n, 1))
    refs = np.tile([x0, 0.0, 0.0, 0.0], (n, 1))
    u_hat, u_true = _replay(ctrl.chain.law, Ts, xs_hat, xs_true, np.full(n, p0), refs)
    du = (u_hat - u_true)[n // 10:]
    return float(np.sqrt(np.mean(du * du)))
