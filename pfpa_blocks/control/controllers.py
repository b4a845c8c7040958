"""Sliding mode controllers: SMC (Eqs 20-29, re-derived) and PIDSMC (Eq 30)
(layer ``control``).

Derivation (``docs/theory.md`` has it in full). Differentiating Eq 5 gives the
third-order dynamics ``M x''' = dF/dt - c x'' - (k + x k') x'`` (paper-vs-package row 12). With
``F = A_F(L) (P - P_atm)``, ``dL/dt = -v`` and the isothermal chamber (Eq 9),

    x''' = f + g A_v,
    f = [ -A_F'(L) (P - P_atm) v - A_F^2 P v / V - c a - (k + x k') v ] / M,
    g = A_F R T Psi / (M V),

where Psi is the fill (``Psi(P_tank, P)``) or vent (``Psi(P, P_atm)``) branch. The
sliding surface ``s = e'' + 3 lam e' + 3 lam^2 e + lam^3 int(e)``, ``e = x - x_d`` (Eq 26),
and the reaching law ``s' = -eta sat(s/phi)`` give

    A_v = (x_d''' - f - 3 lam e'' - 3 lam^2 e' - lam^3 e - eta sat(s/phi)) / g

(Eq 29 as misprinted has x_d'', +f and derivative orders one too low; paper-vs-package row 14).
The controllers evaluate f and g with their *own* :class:`PlantParams` (key ``"model"``),
through the same :mod:`pfpa_blocks.model.physics` functions as the plant.
"""
from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..model import physics
from ..model.numeric import clip, sign, where
from ..model.blocks import PLANT_OUTPUTS, REFERENCE_OUTPUTS
from ..model.params import PIDSMCGains, PlantParams, SMCGains

#: Inputs of every controller block, in order: the measured plant outputs, then the reference.
CONTROLLER_INPUTS = PLANT_OUTPUTS + REFERENCE_OUTPUTS

#: Below this |g| [m/(s^3 m^2)] the valve branch has no authority (e.g. filling at tank
#: pressure); the law then asks for full opening in the needed direction.
G_MIN = 1e-12
#: Where its branch has no authority the law asks for this many times the valve's full
#: aperture in the needed direction (saturated to +/-1 afterwards; the firmware's guard).
FULL_DEMAND = 1e6


def smc_terms(x, v, a, p, model: PlantParams):
    """Model terms of ``x''' = f + g A_v``.

    Parameters
    ----------
    x, v, a : array_like
        Position [m], velocity [m/s], acceleration [m/s^2].
    p : array_like
        Absolute chamber pressure [Pa].
    model : PlantParams
        The controller's model of the plant.

    Returns
    -------
    f : ndarray
        Drift [m/s^3] (Eq 24, corrected).
    g_fill, g_vent : ndarray
        Input gains [m/(s^3 m^2)] on the fill and vent branches (Eq 25 with Eq 16).
    """
    area = physics.force_area(x, model)
    vol = physics.volume(x, model)
    f = (-physics.force_area_per_length(x, model) * (p - model.p_atm) * v
         - area * area * p * v / vol
         - model.damping * a
         - physics.spring_force_gradient(x, model) * v) / model.mass
    gain = area * model.gas_constant * model.temperature / (model.mass * vol)
    g_fill = gain * physics.mass_flux(model.p_tank, p, model)
    g_vent = gain * physics.mass_flux(p, model.p_atm, model)
    return f, g_fill, g_vent


def sliding_surface(e, e_dot, e_ddot, int_e, lam):
    """s = e'' + 3 lam e' + 3 lam^2 e + lam^3 int(e) [m/s^2] (Eq 26)."""
    return e_ddot + 3.0 * lam * e_dot + 3.0 * lam ** 2 * e + lam ** 3 * int_e


def integral_for_zero_surface(e, e_dot, e_ddot, lam):
    """Initial int(e) [m s] that puts s = 0 at start, so there is no reaching phase from
    the initial condition (the error then decays at the sliding dynamics' rate)."""
    return -(e_ddot + 3.0 * lam * e_dot + 3.0 * lam ** 2 * e) / lam ** 3


def smc_law(x, v, a, p, xd, xd1, xd2, xd3, int_e, model: PlantParams, gains: SMCGains):
    """SMC command (Eq 29, corrected), normalised to the valve aperture, saturated.

    The command is clipped to the valve's range [-1, 1] *here*, before the command
    filter: a demand beyond the valve (e.g. venting a chamber near atmospheric pressure,
    where g -> 0 and A_v = N/g grows without bound) carries no information and would
    otherwise wind the filter's state up and hold the valve at a rail long after.

    Parameters
    ----------
    x, v, a : array_like
        Measured position [m], velocity [m/s], acceleration [m/s^2].
    p : array_like
        Measured absolute pressure [Pa].
    xd, xd1, xd2, xd3 : array_like
        Desired position [m] and its derivatives [m/s], [m/s^2], [m/s^3].
    int_e : array_like
        Integral of the position error [m s].
    model : PlantParams
        The controller's plant model.
    gains : SMCGains
        lambda [rad/s], eta [m/s^3], phi [m/s^2], kp [-].

    Returns
    -------
    u : ndarray
        ``clip(kp A_v / A_max, -1, 1)`` [-]; +/-1 where the law asks for at least the
        valve's full opening (also where the needed branch has no authority, g <= G_MIN).
    s : ndarray
        Sliding surface [m/s^2].
    """
    lam = gains.lam
    e, e1, e2 = x - xd, v - xd1, a - xd2
    s = sliding_surface(e, e1, e2, int_e, lam)
    f, g_fill, g_vent = smc_terms(x, v, a, p, model)
    numerator = (xd3 - f - 3.0 * lam * e2 - 3.0 * lam ** 2 * e1 - lam ** 3 * e
                 - gains.eta * clip(s / gains.phi, -1.0, 1.0))
    g = where(numerator >= 0.0, g_fill, g_vent)   # fill to push x up, vent to pull it down
    authority = g > G_MIN
    area = where(authority, numerator / where(authority, g, 1.0),   # A_v = N / g
                 sign(numerator) * FULL_DEMAND * model.valve_area_max)
    return clip(gains.kp * area / model.valve_area_max, -1.0, 1.0), s


def smc(model: PlantParams | None = None, gains: SMCGains | None = None,
        name: str = "smc", output: str = "u_c") -> ct.NonlinearIOSystem:
    """Sliding mode position controller as a python-control system.

    Parameters
    ----------
    model : PlantParams, optional
        The controller's own model of the plant (default: the paper's values). Pass a
        different set from the plant's to study mismatch.
    gains : SMCGains, optional
        Table 3 gains (default).
    name, output : str
        System name and the name of the command output.

    Returns
    -------
    ct.NonlinearIOSystem
        Inputs ``x, v, a, p, xd, xd_dot, xd_ddot, xd_dddot``; state ``int_e`` [m s];
        outputs ``output`` (normalised valve command) and ``s`` [m/s^2].
        Parameters ``"model"`` and ``"gains"``.
    """
    model = PlantParams() if model is None else model
    gains = SMCGains() if gains is None else gains

    def update(t, state, inputs, prm):
        return np.array([inputs[0] - inputs[4]])  # d/dt int(e) = x - x_d

    def command(t, state, inputs, prm):
        x, v, a, p, xd, xd1, xd2, xd3 = inputs
        u, s = smc_law(x, v, a, p, xd, xd1, xd2, xd3, state[0], prm["model"], prm["gains"])
        return np.array([u, s], dtype=float)

    return ct.nlsys(update, command, name=name, params={"model": model, "gains": gains},
                    inputs=list(CONTROLLER_INPUTS), states=["int_e"], outputs=[output, "s"])


def pid_action(gains: PIDSMCGains | None = None, name: str = "pid_action",
               input: str = "u_f", output: str = "u") -> ct.NonlinearIOSystem:
    """Integral and derivative action after the command filter (Eq 30, paper-vs-package row 17):

        u = u_f + K_i int(u_f) dt + K_d du_f/dt.

    Inputs ``input`` and ``input + "_dot"`` (the filter's two outputs); state
    ``int_u_f`` [s]; output ``output``. Parameter ``"action_gains"`` (a :class:`PIDSMCGains`;
    its own key, because an interconnection merges the blocks' parameter dicts).
    """
    gains = PIDSMCGains() if gains is None else gains

    def update(t, state, inputs, prm):
        return np.array([inputs[0]])

    def output_fn(t, state, inputs, prm):
        g = prm["action_gains"]
        return np.array([action_output(inputs[0], state[0], inputs[1], g.ki, g.kd)])

    return ct.nlsys(update, output_fn, name=name, params={"action_gains": gains},
                    inputs=[input, input + "_dot"], states=["int_u_f"], outputs=[output])


def action_output(u_f, integral, u_f_dot, ki, kd):
    """Eq 30 in continuous time: ``u = u_f + K_i int(u_f) + K_d du_f/dt`` (``integral``
    [s], ``u_f_dot`` [1/s]). Pure; the compiled continuous loop calls it too."""
    return u_f + ki * integral + kd * u_f_dot


@dataclass(frozen=True)
class SMCLaw:
    """Step 4 of the sampled-data loop (``docs/sampled-data.md``) for SMC and the PIDSMC
    core: the integral of the error is updated first, ``I_k = I_{k-1} + Ts e_k``, except
    at the first tick (``state is None``) where ``I_0`` is set so that ``s_0 = 0``; then
    :func:`smc_law`. State: ``(I,)`` [m s].

    Parameters
    ----------
    model : PlantParams
        The controller's plant model.
    gains : SMCGains
        The SMC (or PIDSMC) gains.
    """

    model: PlantParams
    gains: SMCGains

    def step(self, state, k: int, m, r, Ts: float):
        """``(u_law, (I,), s)`` for one tick from the measurement ``m`` (``x, v, a, p``)
        and the reference ``r`` (``xd, xd1, xd2, xd3``), with period ``Ts`` [s]."""
        first = state is None
        u, integral, s = smc_tick(first, 0.0 if first else state[0], m.x, m.v, m.a, m.p,
                                  r.xd, r.xd1, r.xd2, r.xd3, Ts, self.model, self.gains)
        return float(u), (float(integral),), float(s)


def smc_tick(first, integral, x, v, a, p, xd, xd1, xd2, xd3, Ts, model, gains):
    """One tick of :class:`SMCLaw` on numbers (the compiled kernel calls it too). Pure.

    ``first``: the first tick (the integral [m s] is then set so that ``s_0 = 0``),
    else ``integral`` is the previous tick's. Returns ``(u_law, integral, s)``.
    """
    e = x - xd
    if first:
        integral = integral_for_zero_surface(e, v - xd1, a - xd2, gains.lam)
    else:
        integral = integral + Ts * e
    u, s = smc_law(x, v, a, p, xd, xd1, xd2, xd3, integral, model, gains)
    return u, integral, s
