"""Compiled kernels: the package's own functions, compiled with numba (layer ``sim``).

The 1 kHz sampled-data loop spends ~0.7 ms per tick in Python calls; its arithmetic is
a few hundred floating-point operations. This module compiles **the same functions**
the Python path calls -- :mod:`pfpa_blocks.model.physics`, the SMC law
(:func:`pfpa_blocks.control.controllers.smc_tick`), the PID (:func:`pfpa_blocks.control.pid.pid_update`),
the sensors' maps (:func:`pfpa_blocks.model.sensors.read_position`, ...), the estimators' steps
(:func:`pfpa_blocks.control.estimators.tracker_step`, :func:`pfpa_blocks.control.estimators.estimator_step`),
the discrete chain and the RK4 tick (:mod:`pfpa_blocks.sim.discrete`) -- never a second copy:
:func:`compiled` takes a function's own code object and compiles it with its globals
re-bound to the compiled twins of the package functions it calls (and
:data:`pfpa_blocks.model.numeric.SCALAR_CORES` for numeric's array-aware helpers).

What is written here is only the composition: :func:`side_rhs` (the valve's output into
the plant, as :func:`pfpa_blocks.sim.sampled.plant_side` wires the two blocks) and
:func:`sampled_loop` (the tick of :func:`pfpa_blocks.sim.sampled.controller_step` on plain
numbers, steps 1-7 of ``docs/sampled-data.md``). Parameter dataclasses enter as
namedtuples of floats (:func:`as_record`).

numba is optional (``pip install pfpa_blocks[fast]``); it is imported and anything is
compiled only on the first compiled run (``import pfpa_blocks`` compiles nothing), and
compiled code is cached on disk (``cache=True``), so a fresh process reuses it
(``make venv`` fills the cache once: ``scripts/warm_kernels.py``). When a first call
does compile (an empty or stale cache), :func:`first_call_notice` says so on stderr
after a few seconds, so a student's first cell does not wait in silence.
:func:`sampled_support` says whether a loop can run compiled and, if not, why.
"""
from __future__ import annotations

import collections
import dataclasses
import importlib
import importlib.util
import math
import sys
import threading
import time
import types
from contextlib import contextmanager

import numpy as np

from ..control import controllers, estimators, pid
from ..model import sensors
from .discrete import df2t_update, post_filter_action, rk4_integrator, saturate
from ..model.numeric import SCALAR_CORES
from ..model.params import PlantParams, SMCGains, Trajectory
from ..control.pid import PIDGains
from ..model.physics import acceleration, plant_derivatives, valve_mass_flow
from ..model.valve import (ValveDynamics, compensate_valve, deadband_opening, spool_rate,
                           spool_step_factor)

__all__ = ["available", "compiled", "as_record", "sampled_support", "SampledKernel",
           "KernelFallbackWarning",
           "side_rhs", "side_tick", "side_support", "valve_flow", "sampled_loop"]

_PACKAGE = __name__.split(".")[0]  # "pfpa_blocks": every module of the package

#: Estimator kinds of :func:`sampled_loop`: exact v and a from the plant (no estimator),
#: filtered differences (:func:`estimators.estimator_step`), predict-correct tracker
#: (:func:`estimators.tracker_step`, with the estimator's gains), model-aided
#: (:func:`estimators.model_aided_step`, with the estimator's own plant model).
EXACT, DIFFERENCES, TRACKER, MODEL_AIDED = 0, 1, 2, 3
#: The estimator classes whose ``step`` is exactly one of those cores.
ESTIMATOR_KINDS = {estimators.Estimator: DIFFERENCES, estimators.TrackingEstimator: TRACKER,
                   estimators.KalmanEstimator: TRACKER, estimators.GivenGainsTracker: TRACKER,
                   estimators.ModelAidedEstimator: MODEL_AIDED}
#: Length of the estimator constants the kernel carries (the model-aided one's five;
#: the others' are padded with zeros).
EST_GAINS_SIZE = 5


class KernelFallbackWarning(UserWarning):
    """A sampled-data run asked for the default kernel ran the (much slower) Python tick;
    the message says why."""
#: Law kinds: :class:`controllers.SMCLaw` and :class:`pid.SampledPIDLaw`.
SMC_LAW, PID_LAW = 0, 1
LAW_KINDS = {controllers.SMCLaw: SMC_LAW, pid.SampledPIDLaw: PID_LAW}
#: Valve kinds of :func:`side_rhs`: ideal (``blocks.valve``), dead band only, spool lag
#: and dead band (``valve_block``).
IDEAL_VALVE, DEADBAND_VALVE, SPOOL_VALVE = 0, 1, 2


def available() -> bool:
    """Whether numba is installed (the compiled kernels can run)."""
    return importlib.util.find_spec("numba") is not None


# --- compiling the package's functions -------------------------------------------------

_COMPILED: dict = {}

#: Seconds a first compiled call may take before :func:`first_call_notice` speaks (loading
#: the disk cache takes about one; compiling, tens).
NOTICE_AFTER_S = 3.0
_ANNOUNCED: set = set()


@contextmanager
def first_call_notice(what: str, after_s: float = NOTICE_AFTER_S, stream=None):
    """Around the first compiled call of ``what`` in this process: if it has not returned
    after ``after_s`` seconds (numba is compiling, not loading its disk cache), print on
    ``stream`` (default stderr) that it is compiling and, when done, how long it took.
    Later calls of ``what`` are not watched."""
    if what in _ANNOUNCED:
        yield
        return
    _ANNOUNCED.add(what)
    out = stream if stream is not None else sys.stderr
    fired = threading.Event()
    t0 = time.perf_counter()

    def speak():
        fired.set()
        print(f"pfpa_blocks: compiling the {what} with numba for this machine (first use; "
              "kept in numba's disk cache afterwards; `make venv` does it once) ...",
              file=out, flush=True)
    timer = threading.Timer(after_s, speak)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if fired.is_set():
            print(f"pfpa_blocks: compiled the {what} in {time.perf_counter() - t0:.0f} s",
                  file=out, flush=True)
_PROXIES: dict = {}


def _is_package_function(value) -> bool:
    return isinstance(value, types.FunctionType) and value.__module__.startswith(_PACKAGE)


def compiled(func):
    """The numba-compiled twin of a package function (compiled on its first call).

    The twin runs ``func``'s own code object; the package functions and modules it
    refers to are re-bound to their compiled twins (a module to a namespace of them),
    and numeric's array-aware helpers to their scalar cores. ``cache=True`` keeps the
    machine code on disk; ``error_model="numpy"`` gives IEEE results (inf, NaN) where
    Python would raise, as ``np.errstate(all="ignore")`` does for the Python path;
    ``nogil=True`` lets Python threads run twins side by side (:mod:`pfpa_blocks.sim.batch`).
    """
    if func in _COMPILED:
        return _COMPILED[func]
    numba = importlib.import_module("numba")  # optional and slow to import: on first use
    src = SCALAR_CORES.get(func, func)
    env = dict(src.__globals__)
    _COMPILED[func] = None  # recursion guard
    for name in src.__code__.co_names:
        value = env.get(name)
        if isinstance(value, types.FunctionType) and value in _STANDINS:  # numba's own
            module, attr = _STANDINS[value]
            env[name] = getattr(importlib.import_module(module), attr)
        elif _is_package_function(value):
            env[name] = compiled(value)
        elif isinstance(value, types.ModuleType) and value.__name__.startswith(_PACKAGE):
            env[name] = _compiled_module(value, src.__code__.co_names)
    cells, qualname = src.__closure__, src.__qualname__
    if cells:  # a closure over package functions (discrete.rk4_integrator): theirs too
        inner = [c.cell_contents for c in cells]
        cells = tuple(types.CellType(compiled(v) if _is_package_function(v) else v)
                      for v in inner)
        # the disk cache is keyed by the qualified name: one per captured function
        qualname += "_" + "_".join(v.__name__ for v in inner if _is_package_function(v))
    # the record layouts are compile-time constants of every twin that unpacks a record
    # (fixed_tuple(P[o:o + SMC_SIZE], SMC_SIZE)), but numba's disk cache is keyed by the
    # function's own file only: a field added to a parameter dataclass would leave the
    # cached twins of *other* files unpacking the old layout. The layout is in the name.
    qualname += "_L" + _LAYOUT_TAG
    twin = types.FunctionType(src.__code__, env, src.__name__, src.__defaults__, cells)
    twin.__qualname__, twin.__module__ = qualname, src.__module__
    try:
        jitted = numba.njit(cache=True, error_model="numpy", nogil=True)(twin)
    finally:
        _COMPILED.pop(func, None)
    _COMPILED[func] = jitted
    return jitted


def _compiled_module(module, names):
    """A namespace holding the compiled twins of ``module``'s functions among ``names``
    (what ``module.name`` resolves to inside a compiled function)."""
    proxy = _PROXIES.setdefault(module, types.ModuleType(module.__name__ + "_compiled"))
    for name in names:
        value = getattr(module, name, None)
        if _is_package_function(value) and not hasattr(proxy, name):
            setattr(proxy, name, compiled(value))
    return proxy


def _record_type(cls, name):
    return collections.namedtuple(name, [f.name for f in dataclasses.fields(cls)])


PlantRecord = _record_type(PlantParams, "PlantRecord")
SMCGainsRecord = _record_type(SMCGains, "SMCGainsRecord")
PIDGainsRecord = _record_type(PIDGains, "PIDGainsRecord")
PlantRecord.__doc__ = "A :class:`PlantParams` as numbers (SI), for the compiled functions."
SMCGainsRecord.__doc__ = "The :class:`SMCGains` fields of a law's gains, as numbers."
TrajectoryRecord = _record_type(Trajectory, "TrajectoryRecord")
PIDGainsRecord.__doc__ = "A :class:`PIDGains` as numbers, for the compiled PID."
TrajectoryRecord.__doc__ = "A :class:`Trajectory` as numbers, for the compiled reference."

# Records laid flat in one float array: a float array passes from Python into compiled
# code in ~0.3 us, a namedtuple of records in tens of us (a continuous run calls its
# right-hand side ~85,000 times). The plant's one tuple field (the stiffness polynomial)
# sits in place: PLANT_HEAD numbers before it, PLANT_POLY in it, PLANT_TAIL after.
PLANT_HEAD = PlantRecord._fields.index("stiffness_poly")
PLANT_POLY = len(PlantParams().stiffness_poly)
PLANT_TAIL = len(PlantRecord._fields) - PLANT_HEAD - 1
PLANT_SIZE = PLANT_HEAD + PLANT_POLY + PLANT_TAIL
SMC_SIZE = len(SMCGainsRecord._fields)
PID_SIZE = len(PIDGainsRecord._fields)
TRAJECTORY_SIZE = len(TrajectoryRecord._fields)
#: The record layouts, part of every compiled twin's cache name (see :func:`compiled`).
_LAYOUT_TAG = f"{PLANT_HEAD}_{PLANT_POLY}_{PLANT_TAIL}_{SMC_SIZE}_{PID_SIZE}_{TRAJECTORY_SIZE}"


def as_record(obj, record):
    """A parameter dataclass as the namedtuple ``record`` of floats (tuples of floats for
    tuple fields), reading each of ``record``'s fields as an attribute (so a derived
    value such as the calibrated ``stiffness_scale`` is the one the Python path reads)."""
    def number(value):
        return tuple(float(v) for v in value) if isinstance(value, tuple) else float(value)
    return record(*(number(getattr(obj, name)) for name in record._fields))


def flat(record) -> list:
    """A record's numbers in field order, tuple fields expanded (see :data:`PLANT_SIZE`)."""
    out = []
    for value in record:
        out.extend(value if isinstance(value, tuple) else (value,))
    return out


def fixed_tuple(array, n):
    """The first ``n`` numbers of ``array`` as a tuple (numba's ``to_fixed_tuple`` in
    compiled code, where ``n`` is a constant)."""
    return tuple(float(v) for v in array[:n])


#: Python functions whose compiled twin is numba's own (module, name).
_STANDINS = {fixed_tuple: ("numba.np.unsafe.ndarray", "to_fixed_tuple")}


def plant_from(P, o):
    """The :class:`PlantRecord` laid flat in ``P`` from index ``o`` (:func:`flat`)."""
    head = fixed_tuple(P[o:o + PLANT_HEAD], PLANT_HEAD)
    poly = fixed_tuple(P[o + PLANT_HEAD:o + PLANT_HEAD + PLANT_POLY], PLANT_POLY)
    tail = fixed_tuple(P[o + PLANT_HEAD + PLANT_POLY:o + PLANT_SIZE], PLANT_TAIL)
    return PlantRecord(*(head + (poly,) + tail))


def smc_gains_from(P, o):
    """The :class:`SMCGainsRecord` in ``P`` from index ``o``."""
    return SMCGainsRecord(*fixed_tuple(P[o:o + SMC_SIZE], SMC_SIZE))


def pid_gains_from(P, o):
    """The :class:`PIDGainsRecord` in ``P`` from index ``o``."""
    return PIDGainsRecord(*fixed_tuple(P[o:o + PID_SIZE], PID_SIZE))


def trajectory_from(P, o):
    """The :class:`TrajectoryRecord` in ``P`` from index ``o``."""
    return TrajectoryRecord(*fixed_tuple(P[o:o + TRAJECTORY_SIZE], TRAJECTORY_SIZE))


# --- the composition: plant side and tick ----------------------------------------------

def valve_flow(s, u, valve_plant, valve_kind, deadband, i_spool, ip):
    """Mass flow [kg/s] of the valve block at the plant-side state ``s`` with the held
    command ``u`` (the spool's dead-banded opening for a spool valve)."""
    if valve_kind == SPOOL_VALVE:
        opening = deadband_opening(s[i_spool], deadband)
    elif valve_kind == DEADBAND_VALVE:
        opening = deadband_opening(u, deadband)
    else:
        opening = u
    return valve_mass_flow(opening, s[ip], valve_plant)


def side_rhs(t, s, ext):
    """Right-hand side of the valve and the plant with the command held (the wiring of
    :func:`pfpa_blocks.sim.sampled.plant_side`).

    ``ext = (u, f_load, valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv,
    ip)``: the held command [-], the load [N], the parameter records the valve and the
    plant use, the valve kind, its spool time constant [s] and dead band [-], and the
    indices of the spool, x, v, p in the state ``s``.
    """
    u, f_load, valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip = ext
    out = np.empty_like(s)
    if valve_kind == SPOOL_VALVE:
        out[i_spool] = spool_rate(u, s[i_spool], tau)
    mdot = valve_flow(s, u, valve_plant, valve_kind, deadband, i_spool, ip)
    dx, dv, dp = plant_derivatives(s[ix], s[iv], s[ip], mdot, plant, f_load)
    out[ix] = dx
    out[iv] = dv
    out[ip] = dp
    return out


#: One zero-order-hold RK4 tick of :func:`side_rhs`.
side_tick = rk4_integrator(side_rhs)


def side_step(t, s, u, f_load, P, kinds, Ts, substeps):
    """``side_tick`` with its constants laid flat, to be called from Python (a float
    array enters compiled code in ~0.3 us, the records of ``side`` in tens of us).

    ``P`` is :func:`side_numbers` (the valve's plant record, the plant's, tau [s], dead
    band [-]), ``kinds`` the integers ``(valve_kind, i_spool, ix, iv, ip)``.
    """
    side = (plant_from(P, 0), plant_from(P, PLANT_SIZE), int(kinds[0]), P[2 * PLANT_SIZE],
            P[2 * PLANT_SIZE + 1], int(kinds[1]), int(kinds[2]), int(kinds[3]), int(kinds[4]))
    valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip = side
    return side_tick(t, s, (u, f_load, valve_plant, plant, valve_kind, tau, deadband,
                            i_spool, ix, iv, ip), Ts, substeps)


def side_numbers(side):
    """``(P, kinds)`` of :func:`side_step` for the constants ``side`` of
    :func:`side_support`."""
    valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip = side
    P = np.array(flat(valve_plant) + flat(plant) + [tau, deadband], dtype=float)
    return P, np.array([valve_kind, i_spool, ix, iv, ip], dtype=np.int64)


def sampled_loop(S, log, s, x0, T, fl, R, W, Ts, substeps, delay, sensing, estimator,
                 est_gains, est_model, law, model, smc_gains, pid_gains, b, a, order, post,
                 side, comp):
    """The sampled-data loop of :func:`pfpa_blocks.sim.sampled.simulate_sampled`, on numbers.

    Fills the states ``S[:, k]`` and the log rows ``(xd, xd1, xd2, xd3, u_law, u_f, u, s,
    x_meas, p_meas, x_hat, v_hat, a_hat, a, mdot)`` of every tick (the last two: the
    plant's acceleration and the valve's flow at the tick, under the new command);
    returns the tick after which the state became non-finite, or -1. ``R`` is the
    reference (4 rows), ``W`` the noise voltages
    (:meth:`pfpa_blocks.control.sensing.SensorSuite.noise`), ``sensing`` the sensors' constants,
    ``post = (on, ki, kd)``, ``side`` the constants of :func:`side_rhs` after the
    command and the load; ``comp = (on, deadband, width, alpha)`` the valve in the law
    (:func:`pfpa_blocks.model.valve.compensate_valve`); ``est_model`` the model-aided estimator's plant record (the
    law's model otherwise; unused).
    """
    n = T.shape[0]
    has_pot, pot_supply, pot_x0, pot_stroke, has_press, pr_supply, pr_atm, p_atm_true, \
        levels, vref = sensing
    valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip = side
    x_prev, v_prev, a_prev = x0, 0.0, 0.0
    integral, pid_i, pid_d, e_prev = 0.0, 0.0, 0.0, 0.0
    z = np.zeros(max(order, 1))
    z_new = np.zeros(max(order, 1))
    uf_prev, J, u_prev, spool_hat = 0.0, 0.0, 0.0, 0.0
    for k in range(n):
        S[:, k] = s
        j = max(k - delay, 0)
        # step 1: sample (with the sensors' delay)
        xm, pm = S[ix, j], S[ip, j]
        if has_pot:
            xm = sensors.read_position(xm, W[k, 0], pot_supply, pot_x0, pot_stroke, levels,
                                       vref)
        if has_press:
            pm = sensors.read_pressure(pm, W[k, 1], p_atm_true, pr_supply, pr_atm, levels,
                                       vref)
        # step 2: estimator; its memory starts at the first measurement, as in the
        # firmware (a controller cannot know the true x_0)
        if k == 0:
            x_prev = xm
        if estimator == EXACT:
            x, v = xm, S[iv, j]
            a_hat = acceleration(S[ix, j], S[iv, j], S[ip, j], plant, fl[j])
        elif estimator == DIFFERENCES:
            x = xm
            v, a_hat = estimators.estimator_step(xm, x_prev, v_prev, a_prev, est_gains[0],
                                              est_gains[1], Ts)
        elif estimator == TRACKER:
            x, v, a_hat = estimators.tracker_step((x_prev, v_prev, a_prev), xm, est_gains, Ts)
        else:
            x, v, a_hat = estimators.model_aided_step((x_prev, v_prev, a_prev), xm, pm,
                                                      u_prev, est_gains, Ts, est_model)
        x_prev, v_prev, a_prev = x, v, a_hat
        # steps 3-4: reference and law
        xd, xd1, xd2, xd3 = R[0, k], R[1, k], R[2, k], R[3, k]
        if law == SMC_LAW:
            u_law, integral, s_val = controllers.smc_tick(k == 0, integral, x, v, a_hat, pm,
                                                          xd, xd1, xd2, xd3, Ts, model,
                                                          smc_gains)
        else:
            u_law, pid_i, pid_d, e_prev = pid.pid_update(pid_gains, Ts, k == 0, pid_i, pid_d,
                                                         e_prev, x, xd)
            s_val = math.nan
        # step 5: command filter
        if order > 0:
            uf = df2t_update(b, a, z, u_law, z_new)
            z, z_new = z_new, z
        else:
            uf = u_law
        # steps 6-7: PIDSMC action, saturation
        if post[0]:
            u, J = post_filter_action(uf, uf_prev, J, post[1], post[2], Ts)
        else:
            u = uf
        if comp[0]:
            u, spool_hat = compensate_valve(u, spool_hat, comp[1], comp[2], comp[3])
        u = saturate(u)
        uf_prev = uf
        u_prev = u
        a_true = acceleration(s[ix], s[iv], s[ip], plant, fl[k])
        mdot = valve_flow(s, u, valve_plant, valve_kind, deadband, i_spool, ip)
        row = (xd, xd1, xd2, xd3, u_law, uf, u, s_val, xm, pm, x, v, a_hat, a_true, mdot)
        for i in range(15):
            log[i, k] = row[i]
        if k == n - 1:
            break
        s = side_tick(T[k], s, (u, fl[k], valve_plant, plant, valve_kind, tau, deadband,
                                i_spool, ix, iv, ip), Ts, substeps)
        if not np.all(np.isfinite(s)):
            return k
    return -1


# --- which loops the kernel runs ---------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SampledKernel:
    """The constants of one compiled sampled-data run (built by :func:`sampled_support`)."""

    sensing: tuple
    estimator: int
    est_gains: tuple
    est_model: tuple
    law: int
    model: tuple
    smc_gains: tuple
    pid_gains: tuple
    b: np.ndarray
    a: np.ndarray
    order: int
    post: tuple
    side: tuple
    comp: tuple = (False, 0.0, 0.0, 0.0)

    def run(self, S, log, s, x0, T, fl, R, W, Ts, substeps, delay) -> int:
        """Run :func:`sampled_loop` compiled (arguments as there); returns its result."""
        return compiled(sampled_loop)(S, log, s, float(x0), T, fl, R, W, float(Ts),
                                      int(substeps), int(delay), self.sensing,
                                      self.estimator, self.est_gains, self.est_model,
                                      self.law, self.model,
                                      self.smc_gains, self.pid_gains, self.b, self.a,
                                      self.order, self.post, self.side, self.comp)


#: Placeholders for the law a run does not use (the compiled loops take both records).
UNUSED_SMC_GAINS = as_record(SMCGains(), SMCGainsRecord)
UNUSED_PID_GAINS = as_record(PIDGains(1.0, 0.0, 0.0, 1.0), PIDGainsRecord)


def _sensing(suite, p_atm_true):
    pot, sensor = suite.potentiometer, suite.pressure
    if pot is not None and type(pot) is not sensors.Potentiometer:
        return f"the potentiometer is a {type(pot).__name__}, not the package's"
    if sensor is not None and type(sensor) is not sensors.PressureSensor:
        return f"the pressure sensor is a {type(sensor).__name__}, not the package's"
    if type(suite.adc) is not sensors.ADC:
        return f"the ADC is a {type(suite.adc).__name__}, not the package's"
    pot = pot if pot is not None else sensors.Potentiometer()
    sensor_c = sensor if sensor is not None else sensors.PressureSensor()
    return (suite.potentiometer is not None, float(pot.supply), float(pot.x_zero),
            float(pot.stroke), sensor is not None, float(sensor_c.supply),
            float(sensor_c.p_atm), float(p_atm_true), float(suite.adc.levels),
            float(suite.adc.vref))


def sampled_support(ctrl, suite, valve_sys, plant_sys, state_labels, integrator: str,
                    user_blocks=()):
    """``(SampledKernel, None)`` if the compiled kernel runs this sampled-data loop, else
    ``(None, reason)``.

    Parameters
    ----------
    ctrl : pfpa_blocks.sim.sampled.SampledController
    suite : pfpa_blocks.control.sensing.SensorSuite
    valve_sys, plant_sys : ct.NonlinearIOSystem
        The plant side's valve and plant blocks.
    state_labels : sequence of str
        The plant side's states, in order.
    integrator : str
        The sampled loop's integrator (the kernel integrates with ``"rk4"`` only).
    user_blocks : sequence of str
        Names of the plant-side blocks the user replaced (the kernel has only the
        package's valve and plant).
    """
    if not available():
        return None, "numba is not installed (pip install 'pfpa_blocks[fast]')"
    if integrator != "rk4":
        return None, f"integrator={integrator!r}: the compiled kernel integrates with 'rk4'"
    if user_blocks:
        return None, f"the loop's own {sorted(user_blocks)} block(s) replace the package's"
    law = ctrl.chain.law
    if type(law) not in LAW_KINDS:
        return None, (f"controller {ctrl.name!r} has the law {type(law).__name__}; the "
                      f"kernel compiles {sorted(c.__name__ for c in LAW_KINDS)}")
    est = ctrl.estimator
    if est is not None and type(est) not in ESTIMATOR_KINDS:
        return None, (f"the estimator {type(est).__name__} is not compiled; compiled: "
                      f"{sorted(c.__name__ for c in ESTIMATOR_KINDS)} or none")
    side, why = side_support(valve_sys, plant_sys, state_labels)
    if side is None:
        return None, why
    plant = plant_sys.params["plant"]
    sensing = _sensing(suite, plant.p_atm)
    if isinstance(sensing, str):
        return None, sensing
    gains = ctrl.chain.law.gains
    kind = LAW_KINDS[type(law)]
    est_gains = tuple(float(g) for g in ctrl.alphas)[:EST_GAINS_SIZE] if est is not None \
        else ()
    est_gains = est_gains + (0.0,) * (EST_GAINS_SIZE - len(est_gains))
    law_model = law.model if LAW_KINDS[type(law)] == SMC_LAW else plant
    est_model = (est.plant_model() if type(est) is estimators.ModelAidedEstimator
                 else law_model)
    post = ctrl.chain.post
    order = max(len(ctrl.a) - 1, 0)
    kernel = SampledKernel(
        sensing=sensing,
        estimator=EXACT if est is None else ESTIMATOR_KINDS[type(est)],
        est_gains=est_gains, est_model=as_record(est_model, PlantRecord), law=kind,
        model=as_record(law_model, PlantRecord),
        smc_gains=as_record(gains, SMCGainsRecord) if kind == SMC_LAW else UNUSED_SMC_GAINS,
        pid_gains=as_record(gains, PIDGainsRecord) if kind == PID_LAW else UNUSED_PID_GAINS,
        b=np.asarray(ctrl.b if order else (0.0, 0.0), dtype=float),
        a=np.asarray(ctrl.a if order else (1.0, 0.0), dtype=float),
        order=order,
        post=(post is not None,) + (tuple(float(g) for g in post) if post else (0.0, 0.0)),
        side=side,
        comp=_compensation(ctrl))
    return kernel, None


def _compensation(ctrl):
    """The kernel's ``comp`` constants for the chain's valve in the law."""
    opts = ctrl.chain.valve
    if opts is None:
        return (False, 0.0, 0.0, 0.0)
    d, width, tau = opts
    return (True, float(d), float(width), float(spool_step_factor(tau, ctrl.Ts)))


def side_support(valve_sys, plant_sys, state_labels):
    """``(side, None)``: the constants of :func:`side_rhs` after the command and the load
    (``(valve_plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip)``) for the
    package's valve and plant blocks with the plant side's ``state_labels``; or
    ``(None, reason)`` when a block is not one the compiled side tick has."""
    plant = plant_sys.params.get("plant")
    valve_plant = valve_sys.params.get("plant")
    dyn = valve_sys.params.get("valve_dynamics")
    if not isinstance(plant, PlantParams) or not isinstance(valve_plant, PlantParams):
        return None, "the valve or plant block carries no PlantParams under 'plant'"
    labels = [lbl.replace(".", "_") for lbl in state_labels]
    ix, iv, ip = (labels.index(f"plant_{q}") for q in ("x", "v", "p"))
    if dyn is not None and not isinstance(dyn, ValveDynamics):
        return None, f"the valve's {type(dyn).__name__} is not compiled (ValveDynamics is)"
    if dyn is None:
        valve_kind, tau, deadband, i_spool = IDEAL_VALVE, 0.0, 0.0, 0
    elif dyn.tau > 0:
        valve_kind, tau, deadband = SPOOL_VALVE, float(dyn.tau), float(dyn.deadband)
        i_spool = labels.index("valve_spool")
    else:
        valve_kind, tau, deadband, i_spool = DEADBAND_VALVE, 0.0, float(dyn.deadband), 0
    return (as_record(valve_plant, PlantRecord), as_record(plant, PlantRecord), valve_kind,
            tau, deadband, i_spool, ix, iv, ip), None
