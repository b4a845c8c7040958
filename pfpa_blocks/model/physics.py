"""The PFPA physics, written once (layer ``model``).

Pure, vectorised numpy functions in SI units. Every consumer -- the python-control
blocks, the model-based controllers (f-hat, g-hat), the linearization, the simulators --
calls these; no equation is written a second time in Python. Equation numbers are the
paper's; departures from the printed text are listed in ``docs/paper-vs-package.md``.

Conventions: ``x`` is the contraction of the free end [m] (x > 0 shortens the actuator),
``L = L0 - x`` the length, ``p`` the absolute chamber pressure [Pa], ``v = dx/dt``.

The functions read the plant's parameters from ``params``, a
:class:`pfpa_blocks.model.params.PlantParams`. This module does not import
:mod:`pfpa_blocks.model.params` at run time (only for type checking): the parameter set uses
:func:`calibrate_stiffness_scale` to fill in its default k_s, so the equations sit
below the dataclasses that validate their inputs.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from scipy.optimize import brentq

from .numeric import clip, maximum, sqrt, where

if TYPE_CHECKING:  # annotations only; params imports this module
    from .params import PlantParams

INCH = 0.0254  #: one inch [m]; Table 1's lambda polynomial reads x in inches
#: Smallest upstream pressure [Pa] a flow ratio divides by (far below any real one).
P_FLOOR = 1e-9


# --- Geometry (Eqs 1, 4, 17, 18) -------------------------------------------------------

def length(x, params: PlantParams):
    """Actuator length L = L0 - x [m] (Eq 1)."""
    return params.length0 - x


def volume(x, params: PlantParams):
    """Chamber volume V = L (b^2 - L^2) / (4 pi n^2) [m^3] (Eq 17)."""
    L = length(x, params)
    return L * (params.fiber_length ** 2 - L * L) / (4.0 * math.pi * params.turns ** 2)


def volume_per_length(x, params: PlantParams):
    """dV/dL = (b^2 - 3 L^2) / (4 pi n^2) [m^2]; negative in the valid stroke."""
    L = length(x, params)
    return (params.fiber_length ** 2 - 3.0 * (L * L)) / (4.0 * math.pi * params.turns ** 2)


def volume_rate(x, v, params: PlantParams):
    """dV/dt = dV/dL * dL/dt with dL/dt = -v [m^3/s] (Eq 18)."""
    return -volume_per_length(x, params) * v


def force_area(x, params: PlantParams):
    """Effective area A_F = -dV/dL = (3 L^2 - b^2) / (4 pi n^2) [m^2] (Eq 4)."""
    return -volume_per_length(x, params)


def force_area_per_length(x, params: PlantParams):
    """dA_F/dL = 6 L / (4 pi n^2) = 3 L / (2 pi n^2) [m] (the term of Eq 22)."""
    return 3.0 * length(x, params) / (2.0 * math.pi * params.turns ** 2)


def actuator_force(x, p, params: PlantParams):
    """Pressure force F = A_F (p - p_atm) [N] (Eq 4 on gauge pressure, paper-vs-package row 2)."""
    return force_area(x, params) * (p - params.p_atm)


# --- Stiffness (Eqs 6-7) ---------------------------------------------------------------

def _poly(x, params: PlantParams):
    """lambda polynomial of Eq 7 and its derivative in x, with x read in inches."""
    z = x / INCH
    l0, l1, l2, l3, l4 = params.stiffness_poly
    value = l0 + z * (l1 + z * (l2 + z * (l3 + z * l4)))
    dvalue_dz = l1 + z * (2 * l2 + z * (3 * l3 + z * 4 * l4))
    return value, dvalue_dz / INCH


def stiffness(x, params: PlantParams):
    """Nonlinear stiffness k(x) = k_s * poly(x / inch) [N/m] (Eq 7, calibrated)."""
    return params.stiffness_scale * _poly(x, params)[0]


def spring_force(x, params: PlantParams):
    """Elastic restoring force k(x) x [N] (Eq 5)."""
    return stiffness(x, params) * x


def spring_force_gradient(x, params: PlantParams):
    """d(k(x) x)/dx = k(x) + x k'(x) [N/m], the term Eq 23 drops (paper-vs-package row 12)."""
    value, slope = _poly(x, params)
    return params.stiffness_scale * (value + x * slope)


def _unscaled_force_balance(x, p_gauge, params: PlantParams):
    """Pressure force per unit of k_s * k-poly * x at position x (for calibration)."""
    return force_area(x, params) * p_gauge / (_poly(x, params)[0] * x)


def calibrate_stiffness_scale(params: PlantParams) -> float:
    """Stiffness scale k_s [N/m] that puts the rest position at full supply pressure at
    ``params.stiffness_calibration_x`` (``docs/paper-vs-package.md``, row 1).

    :class:`~pfpa_blocks.model.params.PlantParams` calls this once per parameter set when no
    ``stiffness_scale`` is given; it reads only the geometry, the polynomial, the
    calibration position and the pressures (never ``stiffness_scale`` itself).

    At rest with the valve closed, ``A_F(x) (p - p_atm) = k_s poly(x) x``; solving it at
    ``x = stiffness_calibration_x`` and ``p = p_tank`` gives k_s.
    """
    return float(_unscaled_force_balance(params.stiffness_calibration_x,
                                         params.p_tank - params.p_atm, params))


def eq6_prefactor(params: PlantParams) -> float:
    """Eq 6's material prefactor ``t E / (r L0) (2 - 1/nu)`` [Pa/m], as printed.

    Negative for every nu < 0.5 (with the paper's nu = 0.49, 2 - 1/nu is -0.04), so
    it cannot scale a restoring stiffness; the model uses the calibrated k_s of
    :func:`calibrate_stiffness_scale` instead (``docs/paper-vs-package.md``, row 1).
    """
    return (params.thickness * params.youngs_modulus / (params.radius * params.length0)
            * (2.0 - 1.0 / params.poisson_ratio))


# --- Mass flow (Eqs 10-16) -------------------------------------------------------------

def flow_constants(params: PlantParams):
    """C1 [sqrt(kg K/J)], C2 [sqrt(kg K/J)] and the critical ratio C_r [-] from gamma, R.

    Eq 14 with its missing exponent restored, Eq 15 as printed (0.1562; Table 2's 1.156
    is a slip), and ``C_r = (2/(gamma+1))^(gamma/(gamma-1))`` (0.5283; the text rounds
    it to 0.528). Computing all three from gamma makes Psi continuous at C_r.
    """
    g, R = params.gamma, params.gas_constant
    c1 = math.sqrt(g / R * (2.0 / (g + 1.0)) ** ((g + 1.0) / (g - 1.0)))
    c2 = math.sqrt(2.0 * g / (R * (g - 1.0)))
    cr = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
    return c1, c2, cr


def mass_flux(p_up, p_down, params: PlantParams):
    """Area-normalised mass flow Psi through the valve orifice [kg/(s m^2)] (Eqs 11-13).

    Parameters
    ----------
    p_up, p_down : array_like
        Upstream and downstream absolute pressures [Pa].
    params : PlantParams
        Uses gamma, R, T and the discharge coefficient C_f.

    Returns
    -------
    ndarray
        Psi >= 0; zero where ``p_down >= p_up`` (no reverse flow through this branch).
    """
    c1, c2, cr = flow_constants(params)
    g = params.gamma
    scale = params.discharge_coefficient * p_up / math.sqrt(params.temperature)
    # p_up > 0 wherever flow is possible (the tank, or the chamber above atmosphere);
    # the floor only keeps the division finite where the flow is zero anyway
    ratio = clip(p_down / maximum(p_up, P_FLOOR), 0.0, 1.0)
    choked = c1 * scale                                                     # Eq 11
    unchoked = c2 * scale * ratio ** (1.0 / g) * sqrt(
        maximum(1.0 - ratio ** ((g - 1.0) / g), 0.0))                      # Eq 12
    psi = where(ratio <= cr, choked, unchoked)
    return where(p_down < p_up, psi, 0.0)                                  # Eq 13


def valve_aperture(u, params: PlantParams):
    """Signed aperture A_v = sat(u) * A_max [m^2] for a command u (clipped to [-1, 1])."""
    return clip(u, -1.0, 1.0) * params.valve_area_max


def valve_mass_flow(u, p, params: PlantParams):
    """Mass flow into the chamber through the 5/3 valve [kg/s] (Eqs 10 and 16).

    ``u > 0`` connects the chamber to the tank (Psi(P_tank, P)); ``u < 0`` vents it to
    atmosphere (Psi(P, P_atm)), giving a negative flow. The command is clipped to [-1, 1].
    """
    area = valve_aperture(u, params)
    fill = mass_flux(params.p_tank, p, params)
    vent = mass_flux(p, params.p_atm, params)
    return area * where(area >= 0.0, fill, vent)


# --- Chamber and mechanics (Eqs 5, 9) --------------------------------------------------

def chamber_pressure_rate(x, v, p, mdot, params: PlantParams):
    """Isothermal pressure rate dP/dt = (R T mdot - P dV/dt) / V [Pa/s] (Eq 9)."""
    V = volume(x, params)
    return (params.gas_constant * params.temperature * mdot
            - p * volume_rate(x, v, params)) / V


def acceleration(x, v, p, params: PlantParams, f_load=0.0):
    """Acceleration of the free end, (F - c v - k(x) x + f_load) / M [m/s^2] (Eq 5)."""
    return (actuator_force(x, p, params) - params.damping * v
            - spring_force(x, params) + f_load) / params.mass


def plant_derivatives(x, v, p, mdot, params: PlantParams, f_load=0.0):
    """Time derivatives (dx/dt, dv/dt, dP/dt) of the plant state."""
    return (v, acceleration(x, v, p, params, f_load),
            chamber_pressure_rate(x, v, p, mdot, params))


# --- Static map ------------------------------------------------------------------------

def equilibrium_pressure(x, params: PlantParams, f_load=0.0):
    """Absolute pressure [Pa] that holds the actuator at rest at x (valve closed)."""
    return params.p_atm + (spring_force(x, params) - f_load) / force_area(x, params)


def equilibrium_position(p, params: PlantParams, f_load=0.0) -> float:
    """Rest position x [m] for an absolute chamber pressure p (valve closed).

    Solves ``A_F(x) (p - p_atm) + f_load = k(x) x`` on the valid stroke.
    """
    if not math.isfinite(p) or p < params.p_atm:
        raise ValueError(f"p={p!r} Pa is outside the allowed range [p_atm={params.p_atm:g}, inf)")

    def residual(x):
        return float(actuator_force(x, p, params) + f_load - spring_force(x, params))

    hi = params.x_max * (1.0 - 1e-9)
    if residual(0.0) <= 0.0:
        return 0.0
    if residual(hi) > 0.0:
        raise ValueError(f"p={p!r} Pa pushes the actuator beyond the valid stroke "
                         f"(x_max={params.x_max * 1e3:.2f} mm)")
    return brentq(residual, 0.0, hi, xtol=1e-14)


def reachable_stroke(params: PlantParams) -> tuple[float, float]:
    """Positions [m] the supply can hold the actuator at rest: ``(x_lo, x_hi)``.

    ``x_lo`` is the rest position at atmospheric pressure (``params.x_min`` = 0: the
    unpressurised length); ``x_hi`` the rest position at full supply pressure
    (:func:`equilibrium_position` at ``p_tank``; 25.4 mm for the paper's values), or the
    geometric limit ``params.x_max`` (39.3 mm) if the tank would push beyond it. A
    trajectory above ``x_hi`` needs more pressure than the tank has.
    """
    try:
        x_hi = equilibrium_position(params.p_tank, params)
    except ValueError:  # the tank pushes beyond the geometric stroke
        x_hi = params.x_max
    return params.x_min, min(x_hi, params.x_max)
