"""The plant driven open loop by a logged (or programmed) valve command (layer ``sim``).

The valve command is held over each control period (zero-order hold, as in the
sampled-data loop) and the plant is the package's physics
(:func:`pfpa_blocks.model.physics.valve_mass_flow` into
:func:`pfpa_blocks.model.physics.plant_derivatives`): nothing here is an equation. Two
integrators:

* ``"rk4"`` (default): the sampled-data loop's own fixed-step RK4
  (:func:`pfpa_blocks.sim.sampled.rk4_tick`, ``substeps`` per tick) -- what the simulated rig
  uses.
* ``"compiled"``: the same RK4 ticks through the sampled loop's compiled plant side
  (:data:`pfpa_blocks.sim.kernels.side_tick`, numba), for the ideal valve and the
  first-order spool; 100-1000 times faster than ``"rk4"``, the same numbers to rounding;
  the identification fits with it when numba is installed.
* ``"LSODA"``: scipy's stiff/non-stiff switching solver over each run of ticks with the
  same command (the command is constant there, so nothing is lost), sampled at the
  ticks. About 5-25 times faster on excitation programs, within 1e-5 mm of ``"rk4"``
  at ``rtol=1e-8``; the identification fits with it.

The valve is ideal (the command is the opening) unless ``valve`` gives its spool
(:class:`pfpa_blocks.model.valve.ValveDynamics`: first-order lag and dead band, or
:class:`pfpa_blocks.model.valve.SecondOrderSpool`): then the spool is a state, moved by
:func:`pfpa_blocks.model.valve.spool_rate` (or ``spool_acceleration``), and the opening is
:func:`pfpa_blocks.model.valve.deadband_opening` of its position, as the valve block's.

The identification also needs the fill and vent branches apart: ``vent_plant``
(optional) gives the flow when the command vents (``u < 0``); it may differ from
``plant`` in its discharge coefficient (the physics has one coefficient per parameter
set, so each branch is a parameter set); the branch is the sign of the command (with a
spool, the few milliseconds its opening takes to change sign after the command's flow
with the new branch's coefficient; the compiled path's rule too).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from ..model import physics
from ..model.params import PlantParams
from ..model.valve import SecondOrderSpool, deadband_opening, spool_acceleration, spool_rate
from . import kernels
from .sampled import TS_DEFAULT, rk4_tick

#: Integrators of :func:`simulate_open_loop`.
INTEGRATORS = ("rk4", "LSODA", "compiled")


class OpenLoopRun(NamedTuple):
    """True plant states at the ticks, each of shape ``(n,)``: position ``x`` [m],
    velocity ``v`` [m/s], absolute pressure ``p`` [Pa]."""

    x: np.ndarray
    v: np.ndarray
    p: np.ndarray


class OpenLoopError(RuntimeError):
    """The open-loop simulation failed (non-finite state, solver failure)."""


def simulate_open_loop(u, plant: PlantParams, x0: float = 0.0, p0: float | None = None,
                       vent_plant: PlantParams | None = None, Ts: float = TS_DEFAULT,
                       integrator: str = "rk4", substeps: int = 8,
                       rtol: float = 1e-8, valve=None, spool0: float = -1.0) -> OpenLoopRun:
    """Drive the plant with a command sequence, from rest.

    Parameters
    ----------
    u : array_like, shape (n,)
        Valve command at each tick [-] (clipped to [-1, 1] by the physics), held for one
        period after the tick.
    plant : PlantParams
    x0 : float
        Initial position [m], at rest.
    p0 : float, optional
        Initial absolute pressure [Pa] (default: the equilibrium pressure at ``x0``).
    vent_plant : PlantParams, optional
        Parameters of the flow when venting (``u < 0``); default ``plant``.
    Ts : float
        Control period [s] (default 1 ms).
    integrator : {"rk4", "LSODA"}
    substeps : int
        RK4 steps per tick (default 8, as :func:`pfpa_blocks.sim.sampled.simulate_sampled`).
    rtol : float
        LSODA's relative tolerance (absolute: 1e-9 m, 1e-6 m/s, 1e-2 Pa, 1e-7 for the
        spool).
    valve : ValveDynamics or SecondOrderSpool, optional
        The spool (default None: the ideal valve, opening = command).
    spool0 : float
        The spool's position at the start [-], at rest (default -1: a rig rests with its
        valve at the safe vent).

    Returns
    -------
    OpenLoopRun
        States at ticks 0..n-1 (state k is before command k is applied).
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator={integrator!r} is not known; allowed: {list(INTEGRATORS)}")
    u = np.asarray(u, dtype=float).reshape(-1)
    vent = plant if vent_plant is None else vent_plant
    p_start = float(physics.equilibrium_pressure(x0, plant)) if p0 is None else float(p0)
    second = isinstance(valve, SecondOrderSpool)
    lagged = valve is not None and (second or valve.tau > 0.0)
    deadband = 0.0 if valve is None else float(valve.deadband)
    spool = [float(spool0), 0.0] if second else [float(spool0)] if lagged else []
    s = np.array([float(x0), 0.0, p_start] + spool)

    def rhs(t, state, u_k):
        opening = deadband_opening(state[3] if lagged else u_k, deadband) if valve is not None \
            else u_k
        mdot = physics.valve_mass_flow(opening, state[2], plant if u_k >= 0.0 else vent)
        out = list(physics.plant_derivatives(state[0], state[1], state[2], mdot, plant))
        if second:
            out += [state[4], spool_acceleration(u_k, state[3], state[4], valve.tau, valve.zeta)]
        elif lagged:
            out.append(spool_rate(u_k, state[3], valve.tau))
        return np.array(out, dtype=float)

    atol = [1e-9, 1e-6, 1e-2] + [1e-7, 1e-4][:len(spool)]
    n = len(u)
    S = np.empty((n, len(s)))
    S[0] = s
    with np.errstate(all="ignore"):
        if integrator == "compiled":
            if second:
                raise ValueError("integrator='compiled' runs the ideal valve and the "
                                 "first-order spool (ValveDynamics); a SecondOrderSpool "
                                 "needs integrator='rk4' or 'LSODA'")
            kind = kernels.SPOOL_VALVE if lagged else kernels.DEADBAND_VALVE \
                if valve is not None else kernels.IDEAL_VALVE
            S = kernels.compiled(open_loop_ticks)(
                u, s, kernels.as_record(plant, kernels.PlantRecord),
                kernels.as_record(vent, kernels.PlantRecord), float(Ts), int(substeps), kind,
                float(valve.tau) if lagged else 0.0, deadband)
        elif integrator == "rk4":
            for k in range(n - 1):
                s = rk4_tick(rhs, k * Ts, s, float(u[k]), Ts, substeps)
                S[k + 1] = s
        else:
            changes = np.flatnonzero(np.diff(u[:-1]) != 0.0) + 1
            for a, b in zip(np.r_[0, changes], np.r_[changes, n - 1]):
                te = np.arange(a, b + 1) * Ts
                sol = solve_ivp(rhs, (te[0], te[-1]), s, method="LSODA", t_eval=te,
                                args=(float(u[a]),), rtol=rtol, atol=atol)
                if not sol.success:
                    raise OpenLoopError(f"LSODA failed at t={te[0]:.4f} s: {sol.message}")
                S[a + 1:b + 1] = sol.y.T[1:]
                s = sol.y[:, -1]
    if not np.all(np.isfinite(S)):
        k = int(np.argmax(~np.all(np.isfinite(S), axis=1)))
        raise OpenLoopError(f"the open-loop state became non-finite at t={k * Ts:.4f} s")
    return OpenLoopRun(S[:, 0], S[:, 1], S[:, 2])


def open_loop_ticks(u, s0, fill, vent, Ts, substeps, valve_kind, tau, deadband):
    """The zero-order-hold open loop on numbers (compiled by
    :func:`pfpa_blocks.sim.kernels.compiled`): ``substeps`` RK4 steps per tick of the
    sampled loop's plant side (:data:`pfpa_blocks.sim.kernels.side_tick`), the state laid
    out ``x, v, p[, spool]``, the flow's parameter set ``fill`` or ``vent`` by the sign of
    the command. Returns the states at the ticks, shape ``(n, len(s0))``."""
    n = u.shape[0]
    S = np.empty((n, s0.shape[0]))
    S[0, :] = s0
    s = s0.copy()
    for k in range(n - 1):
        side = (u[k], 0.0, fill if u[k] >= 0.0 else vent, fill, valve_kind, tau, deadband,
                3, 0, 1, 2)
        s = kernels.side_tick(k * Ts, s, side, Ts, substeps)
        S[k + 1, :] = s
    return S
