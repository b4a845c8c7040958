"""The proportional valve's spool: first-order lag and a dead band around the null
(layer ``model``).

:class:`ValveDynamics` -- spool dynamics (first-order lag, default 5 ms: the Enfield
LS-V05s' spool is not characterised in the paper; a stated choice) and a dead band
around the null (default 5 % of the command range, chosen), as a python-control block
(:func:`valve_block`) that replaces the ideal :func:`pfpa_blocks.model.blocks.valve` in
:func:`pfpa_blocks.closed_loop` (``replace={"valve": valve_block(...)}``) and in the
sampled-data loop. The flow is :func:`pfpa_blocks.model.physics.valve_mass_flow` at the
dead-banded opening.

:class:`SecondOrderSpool` -- a spool with mass: a second-order lag (natural time
``tau``, damping ratio ``zeta``) and the same dead band. The identification's model has
the first-order spool only; this one is the dynamic it lacks, for testing that the
residual analysis notices (``docs/identify.md``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from . import physics
from .numeric import as_float as _num, clip as _clip, maximum as _maximum, sign as _sign
from .params import PlantParams, check_range as _check


@dataclass(frozen=True)
class ValveDynamics:
    """Proportional valve spool: first-order lag and a dead band around the null.

    The spool position ``y`` follows the command, ``tau dy/dt = sat(u) - y``; the
    opening is ``sign(y) max(|y| - deadband, 0) / (1 - deadband)`` (a closed centre of
    width ``deadband`` either side, full opening at ``|y| = 1``).

    Parameters
    ----------
    tau : float
        Spool time constant [s] (default 5 ms; chosen, the paper is silent), >= 0
        (0: no lag).
    deadband : float
        Half-width of the closed centre as a fraction of full command (default 0.05;
        chosen), in [0, 1).
    """

    tau: float = 5e-3
    deadband: float = 0.05

    def __post_init__(self):
        _check("tau", self.tau, 0.0, None, low_open=False)
        _check("deadband", self.deadband, 0.0, 1.0, low_open=False)


@dataclass(frozen=True)
class SecondOrderSpool:
    """A spool with mass: ``tau^2 y'' + 2 zeta tau y' + y = sat(u)``, and the dead band of
    :class:`ValveDynamics` on its position.

    Parameters
    ----------
    tau : float
        Natural time ``1 / omega_n`` [s], > 0 (default 3 ms).
    zeta : float
        Damping ratio, > 0 (default 0.3: an overshooting spool).
    deadband : float
        Half-width of the closed centre [-], in [0, 1) (default 0.05).
    """

    tau: float = 3e-3
    zeta: float = 0.3
    deadband: float = 0.05

    def __post_init__(self):
        _check("tau", self.tau, 0.0, None)
        _check("zeta", self.zeta, 0.0, None)
        _check("deadband", self.deadband, 0.0, 1.0, low_open=False)


def spool_acceleration(u, y, y_rate, tau: float, zeta: float):
    """Spool acceleration [1/s^2] of :class:`SecondOrderSpool`:
    ``(sat(u) - y - 2 zeta tau y') / tau^2``."""
    return (min(max(u, -1.0), 1.0) - y - 2.0 * zeta * tau * y_rate) / (tau * tau)


def spool_rate(u, y, tau: float):
    """Spool velocity dy/dt = (sat(u) - y) / tau [1/s] (first-order lag, tau [s] > 0)."""
    return (min(max(u, -1.0), 1.0) - y) / tau


def deadband_opening(y, deadband: float):
    """Normalised opening for spool position(s) y: ``sign(y) max(|y|-d, 0)/(1-d)``."""
    y = _clip(_num(y), -1.0, 1.0)
    return _sign(y) * _maximum(abs(y) - deadband, 0.0) / (1.0 - deadband)


def deadband_inverse(w, deadband: float, width: float):
    """Spool target for the opening ``w`` [-]: the smoothed inverse of
    :func:`deadband_opening`, ``(1 - d) w + d tanh(w / width)`` (``docs/smc-design.md``),
    ``w`` itself when ``deadband`` is 0. ``width`` [-] > 0 when ``deadband`` > 0."""
    if deadband <= 0.0:
        return w
    return (1.0 - deadband) * w + deadband * math.tanh(w / width)


def spool_step_factor(tau: float, Ts: float) -> float:
    """``alpha = 1 - exp(-Ts / tau)``: one zero-order-hold tick of ``tau y' = u - y``
    (0 for no lag, ``tau = 0``); ``tau``, ``Ts`` [s]."""
    return 1.0 - math.exp(-Ts / tau) if tau > 0.0 else 0.0


def compensate_valve(w, y_hat, deadband: float, width: float, alpha: float):
    """The valve in the law, one tick: ``(u, y_hat_next)``.

    ``w`` [-] is the opening the law wants (clipped to [-1, 1] first); its spool target
    is :func:`deadband_inverse`; with ``alpha > 0`` (spool-lag awareness, ``alpha`` from
    :func:`spool_step_factor`) the command is the one-tick prediction
    ``sat(y_hat + (target - y_hat) / alpha)`` that puts the controller's spool model
    ``y_hat`` on the target at the end of the tick, and the model steps with it.
    Pure; the sampled tick and the compiled kernel call it."""
    target = deadband_inverse(_clip(w, -1.0, 1.0), deadband, width)
    if alpha > 0.0:
        u = _clip(y_hat + (target - y_hat) / alpha, -1.0, 1.0)
        return u, y_hat + alpha * (u - y_hat)
    u = _clip(target, -1.0, 1.0)
    return u, u


def compensation_block(deadband: float, width: float, tau: float, Ts: float = 1e-3,
                       input: str = "u_w", output: str = "u",
                       name: str = "valve_compensation") -> ct.NonlinearIOSystem:
    """The valve in the law as a python-control block (``docs/smc-design.md``).

    Input ``input`` (the opening the law wants), output ``output`` (the valve command).
    With ``tau > 0`` it has the state ``spool_hat`` (the controller's spool model,
    ``tau y' = u - y``) and outputs ``sat(y + K (target - y))``, ``K = 1 / alpha``
    (:func:`spool_step_factor` at ``Ts``): the continuous counterpart of the one-tick
    prediction. Parameter ``"valve_compensation"`` = ``(deadband, width, tau, K)``.
    """
    _check("deadband", deadband, 0.0, 1.0, low_open=False)
    _check("tau", tau, 0.0, None, low_open=False)
    if deadband > 0:
        _check("width", width, 0.0, None)
    gain = 1.0 / spool_step_factor(tau, Ts) if tau > 0 else 0.0
    prm0 = {"valve_compensation": (deadband, width, tau, gain)}

    def command(y, w, prm):
        d, wd, _tau, k = prm["valve_compensation"]
        target = deadband_inverse(min(max(float(w), -1.0), 1.0), d, wd)
        return min(max(y + k * (target - y), -1.0), 1.0) if k > 0 else \
            min(max(target, -1.0), 1.0)

    if tau > 0:
        def update(t, state, inputs, prm):
            return np.array([(command(state[0], inputs[0], prm) - state[0])
                             / prm["valve_compensation"][2]])

        def out(t, state, inputs, prm):
            return np.array([command(state[0], inputs[0], prm)])

        return ct.nlsys(update, out, name=name, params=prm0, inputs=[input],
                        outputs=[output], states=["spool_hat"])

    def out_static(t, state, inputs, prm):
        return np.array([command(0.0, inputs[0], prm)])

    return ct.nlsys(None, out_static, name=name, params=prm0, inputs=[input],
                    outputs=[output])


def valve_block(dyn: ValveDynamics | None = None, params: PlantParams | None = None,
                name: str = "valve") -> ct.NonlinearIOSystem:
    """The 5/3 valve with spool lag and dead band, as a python-control block.

    Same signals as :func:`pfpa_blocks.model.blocks.valve` (inputs ``u``, ``p``; output
    ``mdot``) plus a state ``spool`` [-] when ``tau > 0``, so it replaces the ideal
    valve: ``closed_loop(..., replace={"valve": valve_block()})``. The flow is
    :func:`pfpa_blocks.model.physics.valve_mass_flow` at the dead-banded spool opening.
    Parameter keys ``"plant"`` and ``"valve_dynamics"``.
    """
    dyn = ValveDynamics() if dyn is None else dyn
    params = PlantParams() if params is None else params

    if isinstance(dyn, SecondOrderSpool):
        def update2(t, state, inputs, prm):
            d = prm["valve_dynamics"]
            return np.array([state[1], spool_acceleration(float(inputs[0]), state[0], state[1],
                                                          d.tau, d.zeta)])

        def output2(t, state, inputs, prm):
            opening = deadband_opening(state[0], prm["valve_dynamics"].deadband)
            return np.array([physics.valve_mass_flow(opening, inputs[1], prm["plant"])],
                            dtype=float)

        return ct.nlsys(update2, output2, name=name,
                        params={"plant": params, "valve_dynamics": dyn},
                        inputs=["u", "p"], outputs=["mdot"], states=["spool", "spool_rate"])

    if dyn.tau > 0:
        def update(t, state, inputs, prm):
            return np.array([spool_rate(float(inputs[0]), state[0],
                                        prm["valve_dynamics"].tau)])

        def output(t, state, inputs, prm):
            d = prm["valve_dynamics"]
            opening = deadband_opening(state[0], d.deadband)
            return np.array([physics.valve_mass_flow(opening, inputs[1], prm["plant"])],
                            dtype=float)

        return ct.nlsys(update, output, name=name,
                        params={"plant": params, "valve_dynamics": dyn},
                        inputs=["u", "p"], outputs=["mdot"], states=["spool"])

    def output_static(t, state, inputs, prm):
        opening = deadband_opening(inputs[0], prm["valve_dynamics"].deadband)
        return np.array([physics.valve_mass_flow(opening, inputs[1], prm["plant"])],
                        dtype=float).reshape(-1)

    return ct.nlsys(None, output_static, name=name,
                    params={"plant": params, "valve_dynamics": dyn},
                    inputs=["u", "p"], outputs=["mdot"])
