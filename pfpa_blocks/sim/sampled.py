"""The 1 kHz sampled-data loop: a discrete controller with zero-order hold on the valve
command, against the continuous plant (layer ``sim``).

python-control cannot mix timebases in one interconnection, so this is the package's own
simulation path. It implements ``docs/sampled-data.md`` exactly (the contract the
firmware implements too):

* :func:`controller_step` is the **pure per-tick function** (steps 2-7 of the contract):
  ``u, state, info = controller_step(ctrl, state, x_meas, p_meas)``. The firmware host
  test compares its C++ tick with this function.
* :func:`simulate_sampled` runs it at ``Ts`` against the continuous valve and plant
  blocks (the same python-control blocks as :func:`pfpa_blocks.closed_loop`), with the
  sensors and estimator of a :class:`~pfpa_blocks.control.sensing.SensorSuite`, and
  returns the same :class:`~pfpa_blocks.sim.results.SimulationResult` as ``simulate``.
  By default the whole loop runs as one compiled kernel
  (:func:`pfpa_blocks.sim.kernels.sampled_loop`); on the Python tick (``kernel="python"``
  or a loop the kernel does not run, ``res.kernel_reason`` says why) the plant side is
  composed by :mod:`pfpa_blocks.sim.fast` and stepped by RK4.

Controllers are found by name in :mod:`pfpa_blocks.control.registry`: each entry's
``sampled_chain`` builds a :class:`SampledChain` -- a *law* (step 4; any object with
``step(state, k, meas, ref, Ts) -> (u_law, new_state, s)``), the command filter (step 5,
or None) and the post-filter integral/derivative gains (step 6, or None).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace as _dc_replace
from typing import Callable, NamedTuple

import control as ct
import numpy as np
from scipy import signal
from scipy.integrate import solve_ivp

from ..model import blocks
from ..control import controllers, estimators
from ..control.design import resolve_gains
from . import fast, kernels
from .discrete import df2t_step, post_filter_action, rk4_tick, saturate  # noqa: F401 - re-exported
from ..control.controllers import SMCLaw  # noqa: F401 - step 4 for SMC/PIDSMC, re-exported
from ..model.params import (FilterParams, PlantParams, Trajectory, check_range,
                            resolve_filter)
from .loops import LoopInfo
from .results import SimulationError, SimulationResult
from ..control.registry import (CONTROLLERS, SAMPLED_CONTROLLERS, SampledChain,
                                default_estimator, register_sampled_controller)  # the registry's entries for this loop
from ..model.valve import ValveDynamics, compensate_valve, spool_step_factor, valve_block
from ..control.sensing import SensorSuite

#: The paper's control period [s] (1 kHz on the Arduino MEGA 2560).
TS_DEFAULT = 1e-3


class Measurement(NamedTuple):
    """What the law sees at one tick: position [m], velocity [m/s], acceleration
    [m/s^2] (estimated) and absolute pressure [Pa]."""

    x: float
    v: float
    a: float
    p: float


class Reference(NamedTuple):
    """Desired position [m] and its first three derivatives at one tick."""

    xd: float
    xd1: float
    xd2: float
    xd3: float


# --- the discrete controller -----------------------------------------------------------

def filter_coefficients(filter_params: FilterParams, Ts: float):
    """Digital Butterworth (b, a), ``a[0] = 1``: bilinear (Tustin) transform with
    pre-warping at the cut-off (``scipy.signal.butter(order, f_c, fs=1/Ts)``).

    First order, with ``K = tan(pi f_c Ts)``: ``b = [K, K]/(1+K)``, ``a = [1, (K-1)/(1+K)]``.
    """
    fc = filter_params.cutoff_hz
    check_range("cutoff_hz", fc, 0.0, 0.5 / Ts)
    b, a = signal.butter(filter_params.order, fc, btype="low", fs=1.0 / Ts)
    return tuple(float(v) for v in b / a[0]), tuple(float(v) for v in a / a[0])


@dataclass(frozen=True)
class SampledController:
    """Everything one tick needs (immutable). Build with :func:`sampled_controller`."""

    name: str
    chain: SampledChain
    trajectory: Trajectory
    Ts: float = TS_DEFAULT
    estimator: object = field(default_factory=estimators.Estimator)
    reference: Callable | None = None  # t -> (xd, xd1, xd2, xd3); default: trajectory
    b: tuple = ()
    a: tuple = ()
    alphas: tuple = (1.0, 1.0)   # the estimator's per-tick constants (estimator.gains(Ts))

    def ref(self, t: float) -> Reference:
        if self.reference is not None:
            return Reference(*(float(v) for v in self.reference(t)))
        return Reference(*(float(v) for v in blocks.reference_signals(t, self.trajectory)))


class TickState(NamedTuple):
    """The controller's memory between ticks (all floats; immutable)."""

    k: int                 # index of the next tick
    x_prev: float          # the estimator's memory: x_{k-1} (measured for "differences",
    v_prev: float          # else estimated), v_{k-1}, a_{k-1} (estimated)
    a_prev: float
    law: tuple | None      # the law's own state (None before the first tick)
    filt: tuple            # direct form II transposed state
    uf_prev: float         # u_f,k-1
    J: float               # integral of u_f (PIDSMC)
    u_prev: float = 0.0    # u_{k-1}, the command applied in the previous tick
    spool_hat: float = 0.0  # the law's spool model (the valve in the law), after tick k-1


class TickInfo(NamedTuple):
    """Signals of one tick, for logging."""

    t: float
    x: float
    v: float
    a: float
    p: float
    ref: Reference
    u_law: float
    u_f: float
    s: float
    u: float


def sampled_controller(controller: str = "pidsmc", model: PlantParams | None = None,
                       gains=None, trajectory: Trajectory | None = None,
                       filter_params: FilterParams | None | str = "default",
                       Ts: float = TS_DEFAULT,
                       estimator: object = "default",
                       reference: Callable | None = None) -> SampledController:
    """Build the discrete controller for a registered controller name.

    Parameters
    ----------
    controller : str
        ``"smc"``, ``"pidsmc"`` or any name registered with
        :func:`register_sampled_controller` (and in ``pfpa_blocks.CONTROLLERS``).
    model : PlantParams, optional
        The controller's model of the plant (default: the paper's).
    gains : optional
        Default: the controller's registered default gains; ``"paper"`` (Table 3/4) or
        ``"designed"`` (:func:`pfpa_blocks.control.design.resolve_gains`: the design
        rule for this ``Ts``, the realistic valve and the controller's default estimator).
    trajectory : Trajectory, optional
    filter_params : FilterParams, None or "default"
        The command filter (default 20 Hz, first order), discretized by Tustin with
        pre-warping.
    Ts : float
        Control period [s] (default 1 ms), in (0, 0.1].
    estimator : object, str or None
        Velocity/acceleration estimator (step 2), read by
        :func:`pfpa_blocks.control.estimators.resolve_estimator`: an instance or a
        registered name of :data:`pfpa_blocks.control.estimators.ESTIMATORS`;
        ``"default"`` (default): :data:`pfpa_blocks.control.estimators.FIRMWARE_ESTIMATOR`,
        what the firmware runs by default; ``None``: no estimator, the caller passes the
        exact v and a. A model-aided estimator without a model gets ``model``.
    reference : callable, optional
        ``t -> (xd, xd1, xd2, xd3)``, default from ``trajectory``.
    """
    check_range("Ts", Ts, 0.0, 0.1, high_open=False)
    if controller not in SAMPLED_CONTROLLERS:
        if controller in CONTROLLERS:
            raise ValueError(f"controller={controller!r} has no sampled-data law; register "
                             "one with pfpa_blocks.sim.sampled.register_sampled_controller"
                             f"({controller!r}, builder)")
        raise ValueError(f"controller={controller!r} is not registered; allowed: "
                         f"{sorted(SAMPLED_CONTROLLERS)}")
    model = PlantParams() if model is None else model
    if gains is None and controller not in CONTROLLERS:
        raise ValueError(f"controller={controller!r} has no default gains; pass gains=")
    gains = resolve_gains(controller, gains, model, Ts)
    trajectory = Trajectory() if trajectory is None else trajectory
    filter_params = resolve_filter(filter_params)
    estimator = estimators.resolve_estimator(estimator, model,
                                             default=estimators.FIRMWARE_ESTIMATOR)
    chain = SAMPLED_CONTROLLERS[controller](model, gains, filter_params)
    b, a = filter_coefficients(chain.filter, Ts) if chain.filter is not None else ((), ())
    alphas = estimator.gains(Ts) if estimator is not None else (1.0, 1.0)
    return SampledController(controller, chain, trajectory, Ts, estimator, reference,
                             b, a, alphas)


def initial_tick_state(ctrl: SampledController, x0: float) -> TickState:
    """State before the first tick: ``x_{-1} = x_0``, ``v_{-1} = a_{-1} = 0``, filter and
    integrals at zero, ``u_f,-1 = 0``.

    ``x0`` [m] is the first *measured* position (what the firmware starts its estimator
    on), not the true one."""
    order = max(len(ctrl.a) - 1, 0)
    return TickState(0, float(x0), 0.0, 0.0, None, (0.0,) * order, 0.0, 0.0)


def controller_step(ctrl: SampledController, state: TickState, x_meas: float,
                    p_meas: float, v_meas: float | None = None,
                    a_meas: float | None = None):
    """One tick of the controller (``docs/sampled-data.md`` steps 2-7). Pure.

    Parameters
    ----------
    ctrl : SampledController
    state : TickState
        From :func:`initial_tick_state` or the previous call.
    x_meas, p_meas : float
        Measured position [m] and absolute pressure [Pa] (step 1).
    v_meas, a_meas : float, optional
        Measured velocity and acceleration, used only when ``ctrl.estimator`` is None.

    Returns
    -------
    u : float
        Saturated valve command in [-1, 1], held until the next tick.
    state : TickState
    info : TickInfo
    """
    Ts = ctrl.Ts
    k = state.k
    x = float(x_meas)
    # step 2: estimator
    if ctrl.estimator is not None:
        mem, x, v, a = ctrl.estimator.step((state.x_prev, state.v_prev, state.a_prev), x,
                                           float(p_meas), state.u_prev, ctrl.alphas, Ts)
    else:
        if v_meas is None or a_meas is None:
            raise ValueError("v_meas and a_meas are required when the controller has no "
                             "estimator (estimator=None)")
        v, a = float(v_meas), float(a_meas)
        mem = (x, v, a)
    # step 3: reference
    t = k * Ts
    ref = ctrl.ref(t)
    # step 4: law
    u_law, law_state, s = ctrl.chain.law.step(state.law, k, Measurement(x, v, a, float(p_meas)),
                                              ref, Ts)
    # step 5: command filter, direct form II transposed
    if ctrl.b:
        uf, zf = df2t_step(ctrl.b, ctrl.a, state.filt, u_law)
    else:
        uf, zf = u_law, state.filt
    # step 6: PIDSMC integral and derivative after the filter
    J = state.J
    if ctrl.chain.post is not None:
        u, J = post_filter_action(uf, state.uf_prev, J, *ctrl.chain.post, Ts)
    else:
        u = uf
    # step 7: the valve in the law (docs/smc-design.md), saturate
    spool_hat = state.spool_hat
    if ctrl.chain.valve is not None:
        d, width, tau = ctrl.chain.valve
        u, spool_hat = compensate_valve(u, spool_hat, d, width,
                                        spool_step_factor(tau, Ts))
    u = saturate(u)
    new = TickState(k + 1, *mem, law_state, zf, uf, J, u, spool_hat)
    return u, new, TickInfo(t, x, v, a, float(p_meas), ref, u_law, uf, s, u)


# --- the plant side --------------------------------------------------------------------

def plant_side(valve_sys, plant_sys):
    """Valve and plant as one continuous system with inputs ``u`` (held command) and
    ``f_load`` [N]: what the controller's zero-order hold drives between ticks."""
    side = ct.interconnect([valve_sys, plant_sys], inputs=["u", "f_load"],
                           outputs=["x", "v", "a", "p", "mdot"], name="plant_side",
                           check_unused=False)
    return side


SETTINGS = ("sampled", "realistic")
#: Values of ``simulate_sampled(kernel=...)``.
KERNELS = ("auto", "compiled", "python")


def setting(name: str):
    """(SensorSuite, ValveDynamics or None) of a named setting: ``"sampled"`` (exact
    measurements at the tick, ideal valve) or ``"realistic"`` (10-bit sensors with noise,
    the default estimator :data:`pfpa_blocks.control.estimators.DEFAULT_ESTIMATOR`, one tick of
    delay, valve spool lag and dead band)."""
    if name == "sampled":
        return SensorSuite.exact(), None
    if name == "realistic":
        return SensorSuite(), ValveDynamics()
    raise ValueError(f"setting={name!r} is not known; allowed: {list(SETTINGS)}")


def simulate_sampled(controller="pidsmc", plant: PlantParams | None = None,
                     model: PlantParams | None = None, gains=None,
                     trajectory: Trajectory | None = None,
                     filter_params: FilterParams | None | str = "default",
                     sensor_suite: SensorSuite | str | None = "sampled",
                     valve: ValveDynamics | None = None,
                     duration: float = 10.0, Ts: float = TS_DEFAULT, x0: float | None = None,
                     f_load=0.0, integrator: str = "rk4", substeps: int = 8,
                     seed: int | None = None, estimator="suite", kernel: str = "auto"):
    """Simulate the sampled-data loop: discrete controller at ``Ts``, zero-order hold,
    continuous valve and plant.

    Parameters
    ----------
    controller : str or ct.InterconnectedSystem
        A registered controller name, or a loop from :func:`pfpa_blocks.closed_loop`:
        then its controller, plant, model, gains, trajectory and filter are used, and its
        ``reference``, ``valve`` and ``plant`` blocks (replaced ones included).
    plant, model, gains, trajectory, filter_params
        As for :func:`pfpa_blocks.closed_loop` (ignored when a loop is given).
    sensor_suite : SensorSuite, "sampled" or "realistic"
        What the controller measures (:mod:`pfpa_blocks.model.sensors`). ``"sampled"``
        (default): exact x, v, a, P at the tick. ``"realistic"``: :class:`SensorSuite`
        defaults, and the realistic valve unless ``valve`` is given.
    valve : ValveDynamics, optional
        Spool lag and dead band (replaces the ideal valve block).
    duration : float
        End time [s], > 0.
    Ts : float
        Control period [s] (default 1 ms).
    x0 : float, optional
        Initial position [m] (default: the reference's start); at rest, chamber at the
        equilibrium pressure.
    f_load : float or array_like
        External load [N], scalar or one value per tick.
    integrator : str
        ``"rk4"`` (default: fixed-step RK4, ``substeps`` per tick) or any
        ``solve_ivp`` method (e.g. ``"LSODA"``, restarted every tick; slower, for checks).
    substeps : int
        RK4 steps per tick (default 8: 0.125 ms, inside RK4's stability limit for the
        plant's fast mode, -c/M = -8800 1/s), 1..1000.
    seed : int, optional
        Overrides the sensor suite's noise seed.
    estimator : object, str or None
        ``"suite"`` (default): the sensor suite's own estimator. Anything else replaces
        it, read by :func:`pfpa_blocks.control.estimators.resolve_estimator` as
        everywhere: an instance or a registered name of
        :data:`pfpa_blocks.control.estimators.ESTIMATORS`, ``"default"`` (the realistic
        setting's, :data:`pfpa_blocks.control.estimators.DEFAULT_ESTIMATOR`) or ``None``
        (the exact v and a). The named ``"realistic"`` setting with ``"suite"``, and
        ``"default"``, run the controller's registered default estimator
        (:func:`pfpa_blocks.control.registry.default_estimator`, chosen by the law score
        of ``docs/estimation.md``).
    kernel : {"auto", "compiled", "python"}
        Which implementation runs the loop. ``"auto"`` (default): the compiled kernel
        (:mod:`pfpa_blocks.sim.kernels`, the same functions compiled with numba) when it
        supports the loop, else the Python tick with a
        :class:`~pfpa_blocks.sim.kernels.KernelFallbackWarning` naming the reason;
        ``"compiled"`` refuses (ValueError
        with the reason) a loop the kernel does not support; ``"python"``: always the
        Python tick (:func:`controller_step`).

    Returns
    -------
    SimulationResult
        At the ticks ``t_k``: outputs ``x, v, a, p`` (true plant), ``xd..xd_dddot``,
        ``u_c`` (law output), ``u_f`` (filtered), ``u`` (held command), ``s``, ``mdot``,
        ``x_meas``, ``p_meas``, ``x_est``, ``v_est``, ``a_est`` (what the law used); the
        plant-side states; attributes ``setting``, ``path`` (``"sampled"``), ``kernel``
        (``"compiled"`` or ``"python"``: which tick ran) and ``kernel_reason`` (why the
        Python tick ran, or None).
    """
    _check_run_options(duration, Ts, integrator, substeps, kernel)
    info, loop_params = _loop_info(controller, plant, model, gains, trajectory, filter_params)
    setting_name, suite, valve = _sensing(sensor_suite, valve, seed, estimator,
                                          info.controller)
    ref_block = info.blocks["reference"]
    ref_params = {**ref_block.params, **loop_params}

    def reference_fn(t):
        return ref_block.outfcn(t, np.zeros(0), np.zeros(0), ref_params)

    ctrl = sampled_controller(info.controller, info.model, info.gains, info.trajectory,
                              info.filter, Ts, suite.estimator, reference_fn)
    valve_sys = (valve_block(valve, info.plant) if valve is not None
                 else info.blocks["valve"])
    user_blocks = [b for b in ("valve", "plant") if b in info.replaced
                   and not (b == "valve" and valve is not None)]
    side = plant_side(valve_sys, info.blocks["plant"])
    side._update_params(None)

    n = int(math.floor(duration / Ts + 1e-9)) + 1
    T = np.arange(n) * Ts
    fl = np.broadcast_to(np.asarray(f_load, dtype=float), (n,)).copy()
    xs0 = blocks.start_position(info.trajectory) if x0 is None else float(x0)
    state0 = blocks.rest_state(xs0, info.plant)
    side_state = np.array([state0.get(lbl.replace(".", "_"), 0.0)
                           for lbl in side.state_labels])
    noise = suite.noise(suite.rng(), n)
    S = np.empty((len(side_state), n))
    log = np.empty((15, n))  # the compiled kernel also logs the plant's a and mdot
    kern, reason = (kernels.sampled_support(ctrl, suite, valve_sys, info.blocks["plant"],
                                            side.state_labels, integrator, user_blocks)
                    if kernel != "python" else (None, "kernel='python' was asked for"))
    if kernel == "compiled" and kern is None:
        raise ValueError(f"kernel='compiled' cannot run this loop: {reason}")
    if kernel == "auto" and kern is None:  # 50-100x slower: say so, not only in the result
        warnings.warn(f"simulate_sampled runs the Python tick: {reason}",
                      kernels.KernelFallbackWarning, stacklevel=2)
    with np.errstate(all="ignore"):
        if kern is not None:
            if "reference" in info.replaced:  # a user's block: evaluate it tick by tick
                R = np.array([reference_fn(t) for t in T], dtype=float).reshape(n, 4).T
            else:
                R = np.vstack(blocks.reference_signals(T, ref_params["trajectory"]))
            plant_out = _run_compiled(kern, side, S, log, side_state, xs0, T, fl, R, noise,
                                      Ts, substeps, suite.delay_ticks)
        else:
            plant_out = _run_python(ctrl, suite, side, S, log, side_state, T, fl, noise, Ts,
                                    integrator, substeps, info.plant.p_atm)
    resp = _response(ctrl, side, T, S, fl, log, plant_out, Ts, setting_name)
    return SimulationResult.from_response(resp, setting=setting_name, Ts=Ts,
                                          controller=ctrl.name, path="sampled",
                                          kernel="python" if kern is None else "compiled",
                                          kernel_reason=reason)


def _check_run_options(duration, Ts, integrator, substeps, kernel) -> None:
    """ValueError naming the first of :func:`simulate_sampled`'s run options out of range."""
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration={duration!r} s is outside the allowed range (0, inf)")
    check_range("Ts", Ts, 0.0, min(0.1, duration), high_open=False)
    integrators = ("rk4", "LSODA", "Radau", "BDF", "RK45", "RK23", "DOP853")
    if integrator not in integrators:
        raise ValueError(f"integrator={integrator!r} is not known; allowed: {list(integrators)}")
    if not isinstance(substeps, (int, np.integer)) or not 1 <= substeps <= 1000:
        raise ValueError(f"substeps={substeps!r} is outside the allowed range 1..1000")
    if kernel not in KERNELS:
        raise ValueError(f"kernel={kernel!r} is not known; allowed: {list(KERNELS)}")


def _sensing(sensor_suite, valve, seed, estimator, controller=None):
    """``(setting name, SensorSuite, valve dynamics)`` from :func:`simulate_sampled`'s
    sensing arguments (a named setting brings its own valve unless one is given).

    The named ``"realistic"`` setting with the suite's estimator, and ``"default"``,
    run the controller's default estimator (:func:`pfpa_blocks.control.registry.default_estimator`).
    """
    if controller is not None and (estimator == "default" or (
            estimator == "suite" and sensor_suite == "realistic")):
        estimator = default_estimator(controller)
    setting_name = "custom"
    if isinstance(sensor_suite, str):
        setting_name = sensor_suite
        suite, default_valve = setting(sensor_suite)
        valve = default_valve if valve is None else valve
    elif sensor_suite is None:
        suite = SensorSuite.exact()
    else:
        suite = sensor_suite
    if seed is not None:
        suite = _dc_replace(suite, seed=seed)
    if not (isinstance(estimator, str) and estimator == "suite"):
        suite = _dc_replace(suite, estimator=estimators.resolve_estimator(estimator))
    return setting_name, suite, valve


def _loop_info(controller, plant, model, gains, trajectory, filter_params):
    """``(LoopInfo, loop parameters)``: a :func:`pfpa_blocks.closed_loop` system's own, or
    one built from a controller name and the dataclasses (defaults the paper's)."""
    if isinstance(controller, ct.InterconnectedSystem):
        info: LoopInfo = getattr(controller, "pfpa", None)
        if info is None:
            raise ValueError("controller: give a controller name or a loop built by "
                             "pfpa_blocks.closed_loop (it has no .pfpa information)")
        chain_replaced = sorted(set(info.replaced) - {"reference", "valve", "plant"})
        if chain_replaced:  # the discrete chain is the registry's, not the loop's blocks
            raise ValueError(f"controller: the loop's {chain_replaced} were replaced; the "
                             "sampled-data loop runs the registered discrete chain only")
        return info, controller.params
    if not isinstance(controller, str):
        raise ValueError(f"controller={controller!r}: give a registered name "
                         f"{sorted(SAMPLED_CONTROLLERS)} or a closed_loop system")
    plant = PlantParams() if plant is None else plant
    model = plant if model is None else model
    trajectory = Trajectory() if trajectory is None else trajectory
    trajectory.check_stroke(plant)
    filter_params = resolve_filter(filter_params)
    info = LoopInfo(controller, plant, model, gains, trajectory, filter_params,
                    {"reference": blocks.reference(trajectory), "valve": blocks.valve(plant),
                     "plant": blocks.plant(plant)})
    return info, {}


def _plant_indices(side) -> tuple:
    """Indices of the plant side's x, v, p states."""
    return tuple(list(side.state_labels).index(f"plant_{q}") for q in ("x", "v", "p"))


def _run_compiled(kern, side, S, log, side_state, xs0, T, fl, R, noise, Ts, substeps,
                  delay) -> dict:
    """The compiled tick over the run; the true plant outputs it logged, by name."""
    with kernels.first_call_notice("1 kHz loop"):
        failed = kern.run(S, log, side_state, xs0, T, fl, np.ascontiguousarray(R), noise, Ts,
                          substeps, delay)
    if failed >= 0:
        _raise_non_finite(side, T[failed], S[:, failed])
    ix, iv, ip = _plant_indices(side)
    return {"x": S[ix], "v": S[iv], "a": log[13], "p": S[ip], "mdot": log[14]}


def _run_python(ctrl, suite, side, S, log, side_state, T, fl, noise, Ts, integrator,
                substeps, p_atm_true) -> dict:
    """The Python tick over the run; the true plant outputs, evaluated on its states."""
    labels = list(side.output_labels)
    idx = {name: labels.index(name) for name in ("x", "v", "a", "p", "mdot")}
    ix, _iv, ip = _plant_indices(side)
    plan = fast.plan(side, x0=side_state)
    side._update_params(None)
    ev = fast.Evaluator(plan)
    # z indices of the plant side's v and a outputs (for exact measurements)
    zi = {q: int(np.flatnonzero(plan.output_map[idx[q]])[0]) for q in ("v", "a")}
    _python_loop(ctrl, suite, side, ev, S, log, side_state, T, fl, noise, Ts,
                 integrator, substeps, (ix, ip, zi), p_atm_true)
    Y, ulist = fast._vector_outputs(plan, ev, T, S, np.vstack([log[6], fl]))
    out = plan.output_map @ np.vstack([Y, ulist])
    return {q: out[i] for q, i in idx.items()}


#: :func:`simulate_sampled`'s output signals, in order.
SAMPLED_OUTPUTS = ("x", "v", "a", "p", "xd", "xd_dot", "xd_ddot", "xd_dddot", "u_c", "u_f",
                   "u", "s", "mdot", "x_meas", "p_meas", "x_est", "v_est", "a_est")


def _response(ctrl, side, T, S, fl, log, plant_out, Ts, setting_name) -> ct.TimeResponseData:
    """The run as python-control time response: true plant outputs, then the tick's log."""
    rows = ([plant_out[q] for q in ("x", "v", "a", "p")] + [log[i] for i in range(8)]
            + [plant_out["mdot"]] + [log[i] for i in range(8, 13)])
    return ct.TimeResponseData(
        T, np.vstack(rows), S, fl, output_labels=list(SAMPLED_OUTPUTS),
        input_labels=["f_load"], state_labels=list(side.state_labels),
        sysname=f"{ctrl.name}_sampled",
        title=f"Sampled-data response ({ctrl.name}, Ts={Ts:g} s, {setting_name})",
        return_x=True, squeeze=False)


def _raise_non_finite(side, t, state):
    where = ", ".join(f"{lbl}={v:.6g}" for lbl, v in zip(side.state_labels, state))
    raise SimulationError(f"sampled-data simulation failed after t={t:.6g} s "
                          f"(non-finite state); last good state: {where}")


def _python_loop(ctrl, suite, side, ev, S, log, side_state, T, fl, noise, Ts, integrator,
                 substeps, indices, p_atm_true):
    """The sampled-data loop in Python: :func:`controller_step` every tick, the plant
    side between ticks (RK4 or ``solve_ivp``). Fills ``S`` and ``log`` in place."""
    ix, ip, zi = indices
    rhs, z = ev.rhs, ev.z
    n = len(T)
    delay = suite.delay_ticks
    need_exact = ctrl.estimator is None
    u_prev = 0.0
    for k in range(n):
        S[:, k] = side_state
        j = max(k - delay, 0)
        xm, pm = suite.measure_with_noise(S[ix, j], S[ip, j], noise[k, 0], noise[k, 1],
                                          p_atm_true)
        xm, pm = float(xm), float(pm)
        if k == 0:  # the estimator starts at the first measurement, as the firmware's
            tick = initial_tick_state(ctrl, xm)
        if need_exact:
            rhs(T[j], S[:, j], np.array([u_prev, fl[j]]))  # fills the plant outputs
            u, tick, ti = controller_step(ctrl, tick, xm, pm, z[zi["v"]], z[zi["a"]])
        else:
            u, tick, ti = controller_step(ctrl, tick, xm, pm)
        log[:13, k] = (ti.ref.xd, ti.ref.xd1, ti.ref.xd2, ti.ref.xd3, ti.u_law, ti.u_f,
                     u, ti.s, xm, pm, ti.x, ti.v, ti.a)
        u_prev = u
        if k == n - 1:
            break
        u_ext = np.array([u, fl[k]])
        if integrator == "rk4":
            side_state = rk4_tick(rhs, T[k], side_state, u_ext, Ts, substeps)
        else:
            sol = solve_ivp(lambda t, y: rhs(t, y, u_ext), (T[k], T[k] + Ts), side_state,
                            method=integrator, rtol=1e-10,
                            atol=1e-10 * np.maximum(np.abs(side_state), 1e-3))
            if not sol.success:
                raise SimulationError(f"solve_ivp failed at t={T[k]:.6g} s: {sol.message}")
            side_state = sol.y[:, -1]
        if not np.all(np.isfinite(side_state)):
            _raise_non_finite(side, T[k], S[:, k])
