"""The continuous closed loop compiled: the loop's right-hand side on numbers, integrated
by ODEPACK's LSODA (layer ``sim``).

:func:`pfpa_blocks.sim.simulate` integrates a ``closed_loop`` with LSODA. Through
python-control every right-hand side evaluation walks the interconnection (block
functions, signal vectors, a fixed-point sweep): tens of microseconds, and the PIDSMC
loop is stiff (its derivative action after the filter), about 85,000 evaluations for
10 s. Here the same chain -- reference, the registry's law, the command filter, the
PIDSMC action, valve and plant -- is :func:`loop_evaluate`, which calls the package's
own functions (:func:`pfpa_blocks.model.blocks.reference_at`, :func:`controllers.smc_law`,
:func:`pid.pid_output`/:func:`pid.pid_rates`, :func:`controllers.action_output`,
:func:`pfpa_blocks.sim.kernels.valve_flow` into :func:`pfpa_blocks.model.physics.plant_derivatives`)
and is compiled with them by :func:`pfpa_blocks.sim.kernels.compiled` (no second copy of any
equation). The
command filter is the block's own ``ct.StateSpace`` matrices, ``dx = A x + B u``,
``y = C x + D u``.

The integrator is LSODA itself, ``scipy.integrate.odeint`` (the same ODEPACK solver
``solve_ivp(method="LSODA")`` steps from Python), with the same ``rtol`` and per-state
``atol`` as the reference path; only the call of the right-hand side is compiled.
Why not a numba-native integrator: ``docs/architecture.md``.

:func:`support` says whether a loop runs here and, if not, why (a replaced block, a
user-registered controller, a method other than LSODA, numba missing); then
:func:`pfpa_blocks.sim.simulate` uses the fast path or python-control's interconnection.
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
from scipy.integrate import odeint

from ..model import blocks
from ..control import controllers, pid
from . import kernels
from .kernels import (IDEAL_VALVE, PID_LAW, PID_SIZE, PLANT_SIZE, SMC_LAW, SMC_SIZE,
                      TRAJECTORY_SIZE, UNUSED_PID_GAINS, UNUSED_SMC_GAINS, PIDGainsRecord,
                      PlantRecord, SMCGainsRecord, TrajectoryRecord, as_record, compiled,
                      flat)
from ..model.params import PlantParams
from ..model.physics import acceleration, plant_derivatives
from .results import SimulationResult

__all__ = ["KINDS", "SIGNALS", "ContinuousKernel", "support", "simulate_compiled",
           "loop_evaluate", "records", "loop_rhs", "loop_outputs"]

#: The signals :func:`loop_evaluate` returns, in order (a loop's outputs are among them).
SIGNALS = ("x", "v", "a", "p", "xd", "xd_dot", "xd_ddot", "xd_dddot", "u_c", "u", "mdot", "s")

#: The registry's controllers this loop compiles: ``name -> (law kind, post action?,
#: the law's states)``; each is checked against the loop's own state labels.
KINDS = {"smc": (SMC_LAW, False, ("smc_int_e",)),
         "pidsmc": (SMC_LAW, True, ("smc_int_e",)),
         "pid": (PID_LAW, False, ("pid_I", "pid_z"))}


def loop_evaluate(t, X, dX, T, U, law, smc_gains, pid_gains, model, trajectory, post,
                  fA, fB, fC, fD, order, index, side):
    """The loop at time ``t`` [s] and state ``X``: fills ``dX`` and returns the signals
    :data:`SIGNALS`.

    ``T, U``: the load's time points [s] and values [N] (linear interpolation, as
    python-control's); ``law``: :data:`pfpa_blocks.sim.kernels.SMC_LAW` or ``PID_LAW``;
    the gain and model records; ``post = (on, ki, kd)`` (PIDSMC's Eq 30 action);
    ``fA..fD`` the command filter's state-space matrices (``C``, ``D``: rows ``y`` and
    ``dy/dt``), ``order`` its states (0: no filter); ``index = (i_law, i_filter,
    i_action)`` the first state of the law, the filter and the action integral;
    ``side`` the valve and plant constants as :func:`pfpa_blocks.sim.kernels.side_rhs` takes
    them (here with the loop's own ``u`` and load).
    """
    valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip = side
    i_law, i_filter, i_action = index
    f_load = np.interp(t, T, U)
    xd, xd1, xd2, xd3 = blocks.reference_at(t, trajectory)
    x, v, p = X[ix], X[iv], X[ip]
    a = acceleration(x, v, p, plant, f_load)
    if law == SMC_LAW:
        u_c, s = controllers.smc_law(x, v, a, p, xd, xd1, xd2, xd3, X[i_law], model,
                                     smc_gains)
        dX[i_law] = x - xd
    else:
        u_c = pid.pid_output(pid_gains, X[i_law], X[i_law + 1], x, xd)
        d_int, d_z = pid.pid_rates(pid_gains, X[i_law], X[i_law + 1], x, xd)
        dX[i_law] = d_int
        dX[i_law + 1] = d_z
        s = math.nan
    y, y_dot = u_c, 0.0
    if order > 0:
        y, y_dot = fD[0] * u_c, fD[1] * u_c
        for i in range(order):
            y += fC[0, i] * X[i_filter + i]
            y_dot += fC[1, i] * X[i_filter + i]
            rate = fB[i] * u_c
            for j in range(order):
                rate += fA[i, j] * X[i_filter + j]
            dX[i_filter + i] = rate
    u = y
    if post[0]:
        u = controllers.action_output(y, X[i_action], y_dot, post[1], post[2])
        dX[i_action] = y
    mdot = kernels.valve_flow(X, u, valve_plant, valve_kind, deadband, i_spool, ip)
    dX[ix], dX[iv], dX[ip] = plant_derivatives(x, v, p, mdot, plant, f_load)
    return (x, v, a, p, xd, xd1, xd2, xd3, u_c, u, mdot, s)


def records(P, shape):
    """The arguments of :func:`loop_evaluate` after ``T, U`` from the numbers ``P`` and
    the integers ``shape`` of :class:`ContinuousKernel`."""
    law, post_on, order, i_law, i_filter, i_action, ix, iv, ip = shape
    o_model = SMC_SIZE + PID_SIZE
    o_trajectory = o_model + PLANT_SIZE
    o_plant = o_trajectory + TRAJECTORY_SIZE
    o_filter = o_plant + PLANT_SIZE + 2
    n = max(order, 1)
    fA = P[o_filter:o_filter + n * n].reshape((n, n))
    fB = P[o_filter + n * n:o_filter + n * n + n]
    fC = P[o_filter + n * n + n:o_filter + n * n + 3 * n].reshape((2, n))
    fD = P[o_filter + n * n + 3 * n:o_filter + n * n + 3 * n + 2]
    plant = kernels.plant_from(P, o_plant)  # the valve block and the plant read the same
    post = (post_on == 1, P[o_plant + PLANT_SIZE], P[o_plant + PLANT_SIZE + 1])
    return (law, kernels.smc_gains_from(P, 0), kernels.pid_gains_from(P, SMC_SIZE),
            kernels.plant_from(P, o_model), kernels.trajectory_from(P, o_trajectory), post,
            fA, fB, fC, fD, order, (i_law, i_filter, i_action),
            (plant, plant, IDEAL_VALVE, 0.0, 0.0, 0, ix, iv, ip))


def loop_rhs(t, X, T, U, P, shape):
    """dX/dt of the loop; ``P, shape`` as :class:`ContinuousKernel`."""
    (law, smc_gains, pid_gains, model, trajectory, post, fA, fB, fC, fD, order, index,
     side) = records(P, shape)
    dX = np.empty_like(X)
    loop_evaluate(t, X, dX, T, U, law, smc_gains, pid_gains, model, trajectory, post,
                  fA, fB, fC, fD, order, index, side)
    return dX


def loop_outputs(times, states, T, U, P, shape):
    """The signals :data:`SIGNALS` (rows) at each time point (columns) of a run."""
    (law, smc_gains, pid_gains, model, trajectory, post, fA, fB, fC, fD, order, index,
     side) = records(P, shape)
    n = times.shape[0]
    out = np.empty((12, n))
    dX = np.empty(states.shape[0])
    for k in range(n):
        row = loop_evaluate(times[k], states[:, k].copy(), dX, T, U, law, smc_gains,
                            pid_gains, model, trajectory, post, fA, fB, fC, fD, order,
                            index, side)
        for i in range(12):
            out[i, k] = row[i]
    return out


class ContinuousKernel:
    """The constants of one compiled continuous run (built by :func:`support`).

    ``P``: every number of the run in one float array (the SMC gains, the PID gains, the
    model, the trajectory, the plant -- each laid flat by :func:`kernels.flat` -- the
    PIDSMC action's ``ki, kd``, and the command filter's ``A, B, C, D``); ``shape``: the
    integers (law kind, action on, filter order, first state of the law, the filter and
    the action, and of the plant's x, v, p). :func:`records` rebuilds the records in
    compiled code; a float array and a tuple of ints pass from Python in well under a
    microsecond, which matters at ~85,000 right-hand sides a run."""

    def __init__(self, loop, P: np.ndarray, shape: tuple):
        self.loop, self.P, self.shape = loop, P, shape

    def outputs(self, times, states, T, U) -> np.ndarray:
        """The loop's outputs (``loop.output_labels``) at ``times``."""
        sig = compiled(loop_outputs)(times, np.ascontiguousarray(states), T, U, self.P,
                                     self.shape)
        return sig[[SIGNALS.index(lbl) for lbl in self.loop.output_labels]]


def support(loop, params=None, method: str = "LSODA"):
    """``(ContinuousKernel, None)`` if the compiled loop simulates ``loop``, else
    ``(None, reason)``.

    Parameters
    ----------
    loop : ct.InterconnectedSystem
        A loop from :func:`pfpa_blocks.closed_loop`.
    params : dict, optional
        Parameter overrides, as for ``ct.input_output_response`` (keys ``"plant"``,
        ``"model"``, ``"gains"``, ``"action_gains"``, ``"pid_gains"``, ``"trajectory"``).
    method : str
        The ``solve_ivp`` method asked for (the compiled loop integrates with LSODA).
    """
    if not kernels.available():
        return None, "numba is not installed (pip install 'pfpa_blocks[fast]')"
    if method != "LSODA":
        return None, f"method={method!r}: the compiled loop integrates with LSODA"
    info = getattr(loop, "pfpa", None)
    if info is None or not isinstance(loop, ct.InterconnectedSystem):
        return None, "not a loop built by pfpa_blocks.closed_loop"
    if info.replaced:
        return None, f"the loop's {sorted(info.replaced)} block(s) replace the package's"
    if info.controller not in KINDS:
        return None, (f"controller {info.controller!r} is not compiled; compiled: "
                      f"{sorted(KINDS)}")
    law, post_on, law_states = KINDS[info.controller]
    labels = list(loop.state_labels)
    filt = info.blocks.get("command_filter")
    order = 0 if filt is None else filt.nstates
    expected = (list(law_states) + [lbl for lbl in labels if "command_filter" in lbl]
                + (["pid_action_int_u_f"] if post_on else [])
                + ["plant_x", "plant_v", "plant_p"])
    if labels != expected or len(expected) != len(law_states) + order + post_on + 3:
        return None, (f"the loop's states {labels} are not the registry's {info.controller!r}"
                      " chain")
    prm = {**loop.params, **(params or {})}
    plant = prm.get("plant")
    model = prm.get("model", plant)
    if not isinstance(plant, PlantParams) or not isinstance(model, PlantParams):
        return None, "params 'plant' or 'model' is not a PlantParams"
    if filt is not None:
        fA, fB = np.asarray(filt.A, float), np.asarray(filt.B, float)[:, 0]
        fC, fD = np.asarray(filt.C, float), np.asarray(filt.D, float)[:, 0]
    else:
        fA, fB, fC, fD = np.zeros((1, 1)), np.zeros(1), np.zeros((2, 1)), np.zeros(2)
    smc_gains = prm["gains"] if law == SMC_LAW else UNUSED_SMC_GAINS
    pid_gains = prm["pid_gains"] if law == PID_LAW else UNUSED_PID_GAINS
    action = prm.get("action_gains") if post_on else None
    numbers = (flat(as_record(smc_gains, SMCGainsRecord))
               + flat(as_record(pid_gains, PIDGainsRecord)) + flat(as_record(model, PlantRecord))
               + flat(as_record(prm["trajectory"], TrajectoryRecord))
               + flat(as_record(plant, PlantRecord))
               + ([float(action.ki), float(action.kd)] if post_on else [0.0, 0.0]))
    P = np.concatenate([np.asarray(numbers), fA.ravel(), fB, fC.ravel(), fD])
    nl = len(law_states)
    shape = (law, int(post_on), order, 0, nl, nl + order,
             *(labels.index(f"plant_{q}") for q in ("x", "v", "p")))
    return ContinuousKernel(loop, P, shape), None


def simulate_compiled(kernel: ContinuousKernel, T, U, X0, rtol: float, atol) -> SimulationResult:
    """Integrate the compiled loop with LSODA over the time points ``T`` [s] (the load
    ``U`` [N] at them), from ``X0``, with ``rtol`` and the per-state ``atol``.

    Returns a :class:`~pfpa_blocks.sim.results.SimulationResult` with ``path = "compiled"``,
    ``nfev`` (right-hand side evaluations) and ``message`` (None on success).
    """
    loop = kernel.loop
    T = np.ascontiguousarray(T, dtype=float)
    U = np.ascontiguousarray(np.asarray(U, dtype=float).reshape(-1))
    with np.errstate(all="ignore"), kernels.first_call_notice("continuous loop"):
        Y, info = odeint(compiled(loop_rhs), np.asarray(X0, dtype=float), T,
                         args=(T, U, kernel.P, kernel.shape), tfirst=True,
                         rtol=rtol, atol=atol, full_output=True, mxstep=100_000)
        ok = info["message"].startswith("Integration successful")
        states = np.ascontiguousarray(Y.T)
        outputs = kernel.outputs(T, states, T, U)
    message = None if ok else "LSODA failed: " + info["message"]
    resp = ct.TimeResponseData(
        T, outputs, states, U[None, :], issiso=loop.issiso(),
        output_labels=loop.output_labels, input_labels=loop.input_labels,
        state_labels=loop.state_labels, sysname=loop.name,
        title="Input/output response for " + loop.name + " (compiled)",
        return_x=True, squeeze=False)
    return SimulationResult.from_response(resp, nfev=int(info["nfe"][-1]), path="compiled",
                                          success=ok, message=message)
