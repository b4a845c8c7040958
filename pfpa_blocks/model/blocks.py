"""The physical blocks of the loop, as python-control systems with named signals
(layer ``model``).

::

    reference --(xd, xd_dot, xd_ddot, xd_dddot)--> controller --(u_c)--> command filter
    command filter --(u)--> valve --(mdot)--> plant --(x, v, a, p)--> controller

Each factory returns a ``ct.NonlinearIOSystem`` (or ``ct.StateSpace`` where the block is
linear) whose update and output functions call :mod:`pfpa_blocks.model.physics`. The blocks
take their physical parameters from the ``params`` dict key ``"plant"`` (the physical
plant) so that ``ct.input_output_response(loop, params={"plant": other})`` changes the
plant and valve without touching the controller's own model (key ``"model"``).
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
from scipy import signal

from . import physics
from .params import FilterParams, PlantParams, Trajectory

#: Signal names of the plant's measured outputs, in order.
PLANT_OUTPUTS = ("x", "v", "a", "p")
#: Signal names of the reference and its first three derivatives, in order.
REFERENCE_OUTPUTS = ("xd", "xd_dot", "xd_ddot", "xd_dddot")


def plant(params: PlantParams | None = None, name: str = "plant") -> ct.NonlinearIOSystem:
    """Actuator mechanics and chamber pressure (Eqs 5, 8, 9, 17, 18).

    Parameters
    ----------
    params : PlantParams, optional
        Physical parameters (default: the paper's).
    name : str
        System name.

    Returns
    -------
    ct.NonlinearIOSystem
        States ``x`` [m], ``v`` [m/s], ``p`` [Pa abs]; inputs ``mdot`` [kg/s] (mass flow
        into the chamber) and ``f_load`` [N] (external force pulling the free end toward
        larger x; 0 for the paper's rig); outputs ``x``, ``v``, ``a`` [m/s^2], ``p``.
    """
    params = PlantParams() if params is None else params

    def update(t, state, inputs, prm):
        pp = prm["plant"]
        x, v, p = state
        mdot, f_load = inputs
        return np.array(physics.plant_derivatives(x, v, p, mdot, pp, f_load), dtype=float)

    def output(t, state, inputs, prm):
        x, v, p = state
        a = physics.acceleration(x, v, p, prm["plant"], inputs[1])
        return np.array([x, v, a, p], dtype=float)

    return ct.nlsys(update, output, name=name, params={"plant": params},
                    states=["x", "v", "p"], inputs=["mdot", "f_load"],
                    outputs=list(PLANT_OUTPUTS))


def valve(params: PlantParams | None = None, name: str = "valve") -> ct.NonlinearIOSystem:
    """Proportional 5/3 flow-control valve (Eqs 10, 16), ideal and memoryless.

    Inputs ``u`` (command, saturated to [-1, 1]; +1 opens fully to the tank, -1 fully to
    atmosphere) and ``p`` [Pa abs] (chamber pressure); output ``mdot`` [kg/s].
    """
    params = PlantParams() if params is None else params

    def output(t, state, inputs, prm):
        u, p = inputs
        return np.array([physics.valve_mass_flow(u, p, prm["plant"])], dtype=float)

    return ct.nlsys(None, output, name=name, params={"plant": params},
                    inputs=["u", "p"], outputs=["mdot"])


def command_filter(params: FilterParams | None = None, input: str = "u_c",
                   output: str = "u", name: str = "command_filter") -> ct.StateSpace:
    """Butterworth low-pass on the controller command (20 Hz, order 1 by default).

    The filter removes SMC chattering before the valve (paper, Control Experiments).

    Returns
    -------
    ct.StateSpace
        Input ``input``; outputs ``output`` (filtered command) and ``output + "_dot"``
        (its time derivative, needed by the PIDSMC's derivative action, exact because it
        comes from the filter state). States ``<output>_f0``, ...
    """
    params = FilterParams() if params is None else params
    wc = 2.0 * math.pi * params.cutoff_hz
    A, B, C, D = signal.tf2ss(*signal.butter(params.order, wc, analog=True))
    # dy/dt = C dx/dt + D du/dt; with D = 0 (Butterworth is strictly proper) it is C A x + C B u.
    C2 = np.vstack([C, C @ A])
    D2 = np.vstack([D, C @ B])
    return ct.ss(A, B, C2, D2, name=name, inputs=[input],
                 outputs=[output, output + "_dot"],
                 states=[f"{output}_f{i}" for i in range(params.order)])


def reference(trajectory: Trajectory | None = None, name: str = "reference") -> ct.NonlinearIOSystem:
    """Sinusoidal desired position and its first three derivatives.

    Outputs ``xd`` [m], ``xd_dot`` [m/s], ``xd_ddot`` [m/s^2], ``xd_dddot`` [m/s^3];
    no inputs, no states. Parameter key ``"trajectory"``.
    """
    trajectory = Trajectory() if trajectory is None else trajectory

    def output(t, state, inputs, prm):
        return np.asarray(reference_signals(t, prm["trajectory"]), dtype=float)

    return ct.nlsys(None, output, name=name, params={"trajectory": trajectory},
                    inputs=[], outputs=list(REFERENCE_OUTPUTS))


def reference_signals(t, trajectory: Trajectory):
    """The reference and its derivatives at time(s) t [s], as a tuple of four arrays."""
    return reference_at(np.asarray(t, dtype=float), trajectory)


def reference_at(t, trajectory):
    """:func:`reference_signals` for a float or a float array ``t`` [s] (the compiled
    continuous loop calls it on one float): ``(xd [m], xd_dot [m/s], xd_ddot [m/s^2],
    xd_dddot [m/s^3])``."""
    w = 2.0 * math.pi * trajectory.freq_hz
    arg = w * t + trajectory.phase
    s, c = np.sin(arg), np.cos(arg)
    amp = trajectory.amplitude
    return (trajectory.offset + amp * s, amp * w * c, -amp * w ** 2 * s, -amp * w ** 3 * c)


def start_position(trajectory: Trajectory) -> float:
    """Where a run starts unless told otherwise: the reference at t = 0 [m],
    ``offset + amplitude sin(phase)``."""
    return float(reference_signals(0.0, trajectory)[0])


def rest_state(x0: float, params: PlantParams) -> dict:
    """The :func:`plant` block's states at rest at ``x0`` [m], keyed ``plant_<state>`` as
    in a loop's state labels: ``v = 0`` and the chamber at the pressure that holds ``x0``
    (:func:`pfpa_blocks.model.physics.equilibrium_pressure`) [Pa]."""
    return {"plant_x": float(x0), "plant_v": 0.0,
            "plant_p": float(physics.equilibrium_pressure(x0, params))}
