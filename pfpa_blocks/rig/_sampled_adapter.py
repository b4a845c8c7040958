"""Glue between the rig's SET_PARAMS values and the package's sampled-data loop
(layer ``rig``).

Nothing physical is computed here: the controller tick is
:func:`pfpa_blocks.sim.sampled.controller_step`, the plant over one tick is the sampled-data
loop's own valve + plant side (:mod:`pfpa_blocks.model.blocks` through :mod:`pfpa_blocks.sim.fast`,
integrated by the same fixed-step RK4 as :func:`pfpa_blocks.sim.sampled.simulate_sampled`),
the sensors are :mod:`pfpa_blocks.model.sensors`. This module only translates the firmware's
parameter fields into the package's dataclasses and keeps the per-tick state.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from ..model import blocks
from ..control import estimators, pid
from ..sim import fast, kernels, sampled
from ..sim.discrete import rk4_tick
from ..model.params import (RIG_PLANT_FIELDS, FilterParams, PIDSMCGains, PlantParams,
                            SMCGains, Trajectory)
from . import protocol as P
from ..model.valve import valve_block
from ..control.sensing import SensorSuite

_NAMES = {v: k.lower() for k, v in P.CONTROLLERS.items()}


def controller_name(values: dict) -> str:
    return _NAMES[int(values["controller"])]


def trajectory_from(values: dict) -> Trajectory:
    return Trajectory(freq_hz=values["traj_freq"], amplitude=values["traj_amp"],
                      offset=values["traj_offset"], phase=values["traj_phase"])


def model_from(values: dict) -> PlantParams:
    """The controller's plant model carried by SET_PARAMS (Table 1/2 fields)."""
    return PlantParams(**{k: float(values[k]) for k in RIG_PLANT_FIELDS})


def estimator_from(values: dict):
    """The estimator a SET_PARAMS parameter set selects, as the firmware runs it: the
    filtered differences at ``est_fv``, ``est_fa``, or the predict-correct tracker with the
    gains ``est_k1..3`` it carries (:data:`protocol.FIRMWARE_ESTIMATORS`)."""
    if int(values["estimator"]) == P.FIRMWARE_ESTIMATORS["differences"]:
        return estimators.Estimator(f_v=values["est_fv"], f_a=values["est_fa"])
    return estimators.GivenGainsTracker(values["est_k1"], values["est_k2"], values["est_k3"])


def sampled_controller_from(values: dict) -> sampled.SampledController:
    """The package's discrete controller for a SET_PARAMS parameter set."""
    name = controller_name(values)
    if name == "pid":
        gains = pid.PIDGains(kp=values["pid_kp"], ki=values["pid_ki"], kd=values["pid_kd"],
                              t_f=values["pid_tf"])
        order = int(values["filter_order"])
        filt = FilterParams(cutoff_hz=values["filter_fc"], order=order) \
            if order and int(values["pid_use_filter"]) else None
        est = estimator_from(values)
        return sampled.sampled_controller("pid", model_from(values), gains,
                                          trajectory_from(values), filt, 1.0 / P.TICK_HZ, est)
    if name not in sampled.SAMPLED_CONTROLLERS:
        raise ValueError(f"controller={name!r} has no sampled-data law in this package "
                         f"version; allowed here: {sorted(sampled.SAMPLED_CONTROLLERS)}")
    smc = dict(lam=values["lam"], eta=values["eta"], phi=values["phi"], kp=values["kp"])
    gains = PIDSMCGains(**smc, ki=values["ki"], kd=values["kd"]) if name == "pidsmc" \
        else SMCGains(**smc)
    order = int(values["filter_order"])
    filt = FilterParams(cutoff_hz=values["filter_fc"], order=order) if order else None
    est = estimator_from(values)
    return sampled.sampled_controller(name, model_from(values), gains, trajectory_from(values),
                                      filt, 1.0 / P.TICK_HZ, est)


#: Where the emulated plant rests before the first START [m]: the start of the firmware's
#: default reference (its SET_PARAMS defaults).
DEFAULT_START = blocks.start_position(trajectory_from(P.set_params_defaults()))


#: Values of ``PlantTicker(kernel=...)``: the compiled side tick when numba is there
#: ("auto"), insisted on ("compiled"), or the Python one ("python").
TICK_KERNELS = ("auto", "compiled", "python")


class PlantTicker:
    """The continuous valve + plant, advanced one control tick at a time with the valve
    command held (zero-order hold), as in :func:`pfpa_blocks.sim.sampled.simulate_sampled`.

    The tick is the sampled-data loop's own: compiled,
    :func:`~pfpa_blocks.sim.kernels.side_step` (RK4 of
    :func:`~pfpa_blocks.sim.kernels.side_rhs`, what the compiled sampled kernel steps
    with) when numba is installed; otherwise the Python path's RK4
    (:func:`pfpa_blocks.sim.discrete.rk4_tick`) of the plant side through
    :mod:`pfpa_blocks.sim.fast`. The two agree to rounding (tests/test_rig_time.py).

    Parameters
    ----------
    plant : PlantParams, optional
    valve : ValveDynamics, optional
        Spool lag and dead band; None: the ideal valve.
    substeps : int
        RK4 steps per tick (1..1000; 4 is inside RK4's stability limit for this plant,
        8 is the sampled-data simulation's default).
    kernel : str
        One of :data:`TICK_KERNELS`; ``kernel_reason`` says why the tick is Python.
    """

    def __init__(self, plant: PlantParams | None = None, valve=None, substeps: int = 8,
                 Ts: float = 1e-3, kernel: str = "auto"):
        if kernel not in TICK_KERNELS:
            raise ValueError(f"kernel={kernel!r} is outside the allowed values {TICK_KERNELS}")
        if not isinstance(substeps, int) or not 1 <= substeps <= 1000:
            raise ValueError(f"substeps={substeps!r} is outside the allowed range 1..1000")
        self.plant = PlantParams() if plant is None else plant
        valve_sys = valve_block(valve, self.plant) if valve is not None \
            else blocks.valve(self.plant)
        plant_sys = blocks.plant(self.plant)
        side = sampled.plant_side(valve_sys, plant_sys)
        side._update_params(None)
        self._ev = fast.Evaluator(fast.plan(side))
        self.labels = list(side.state_labels)
        self._side, self.kernel_reason = None, "kernel='python' was asked for"
        if kernel != "python":
            self._side, self.kernel_reason = kernels.side_support(valve_sys, plant_sys,
                                                                  self.labels) \
                if kernels.available() else (None, "numba is not installed "
                                                   "(pip install 'pfpa_blocks[fast]')")
        if kernel == "compiled" and self._side is None:
            raise ValueError(f"kernel='compiled' cannot run this plant: {self.kernel_reason}")
        self.kernel = "python" if self._side is None else "compiled"
        self._tick = kernels.compiled(kernels.side_step) if self._side is not None else None
        self._numbers = kernels.side_numbers(self._side) if self._side is not None else None
        self._ix, self._ip = self.labels.index("plant_x"), self.labels.index("plant_p")
        self.substeps, self.Ts = substeps, Ts
        self.t = 0.0
        self.reset(0.0)

    def reset(self, x0: float, p0: float | None = None) -> None:
        """At rest at x0 [m], chamber at p0 (default: the equilibrium pressure at x0)."""
        init = blocks.rest_state(x0, self.plant)
        if p0 is not None:
            init["plant_p"] = float(p0)
        self.s = np.array([init.get(lbl, 0.0) for lbl in self.labels])

    @property
    def x(self) -> float:
        return float(self.s[self._ix])

    @property
    def p(self) -> float:
        return float(self.s[self._ip])

    def advance(self, u: float, f_load: float = 0.0) -> None:
        if self._tick is not None:
            self.s = self._tick(self.t, self.s, float(u), float(f_load), *self._numbers,
                                self.Ts, self.substeps)
        else:
            with np.errstate(all="ignore"):
                self.s = rk4_tick(self._ev.rhs, self.t, self.s, np.array([u, f_load]),
                                  self.Ts, self.substeps)
        self.t += self.Ts
        if not np.isfinite(self.s).all():
            raise FloatingPointError(f"plant state became non-finite at t={self.t:.4f} s")


class SampledTickModel:
    """The emulated firmware's plant and controller (its
    :class:`~pfpa_blocks.rig.emulator.TickModel`): the plant side of the sampled-data loop
    (:class:`PlantTicker`), read through :mod:`pfpa_blocks.model.sensors`, and the package's
    controller tick (:func:`pfpa_blocks.sim.sampled.controller_step`).

    Parameters
    ----------
    plant : PlantParams, optional
        The emulated plant (default the paper's).
    sensor_suite : SensorSuite, optional
        What the emulated sensors read (default: the rig's 10-bit ADC on both sensors,
        one tick of conversion delay, no added noise).
    x0 : float, optional
        Initial position [m]; default: the reference's start at the first START (the
        plant is held at rest there, at its equilibrium pressure, until the first
        START, as :func:`pfpa_blocks.sim.simulate` starts).
    valve : ValveDynamics, optional
        Spool lag and dead band (default: the ideal valve).
    substeps : int
        RK4 steps per tick (default 4, inside RK4's stability limit for this plant).
    """

    def __init__(self, plant=None, sensor_suite=None, x0=None, valve=None, substeps=4):
        self.suite = default_rig_sensors() if sensor_suite is None else sensor_suite
        self.ticker = PlantTicker(plant, valve, substeps)
        self.rng = self.suite.rng()
        self.x0 = x0
        self.held = True                 # at rest at the start position until the first START
        self.history: deque = deque(maxlen=16)
        self.ctrl = None
        self.state = None
        self._codes = (None, None)
        self.ticker.reset(DEFAULT_START if x0 is None else float(x0))
        self._push()

    def _push(self):
        self.history.append((self.ticker.x, self.ticker.p))

    def measure(self):
        d = min(self.suite.delay_ticks, len(self.history) - 1)
        x, p = self.history[-1 - d]
        self._codes = self.suite.codes(x, p, self.rng, self.ticker.plant.p_atm)
        return self.suite.read(self._codes, x, p)

    def position_code(self):
        """The raw position ADC code behind the last :meth:`measure` (None: exact)."""
        cx = self._codes[0]
        return None if cx is None else int(cx)

    def pressure_code(self):
        """The raw pressure ADC code behind the last :meth:`measure` (None: exact)."""
        cp = self._codes[1]
        return None if cp is None else int(cp)

    def start(self, values: dict) -> None:
        self.ctrl = sampled_controller_from(values)
        if self.held:
            x_start = blocks.start_position(self.ctrl.trajectory) if self.x0 is None \
                else self.x0
            self.ticker.reset(float(x_start))
            self.history.clear()
            self._push()
            self.held = False
        x, _ = self.measure()
        self.state = sampled.initial_tick_state(self.ctrl, x)

    def rest_vented(self) -> None:
        """Held at its start position until now, the plant is released at rest at ``x0``
        (default 0: vented, as a rig rests while stopped); otherwise it stays where the
        vented valve took it."""
        if self.held:
            self.ticker.reset(0.0 if self.x0 is None else float(self.x0))
            self.history.clear()
            self._push()
            self.held = False

    def control(self, x: float, p: float):
        u, self.state, info = sampled.controller_step(self.ctrl, self.state, x, p)
        flags = (1 << P.FLAGS["U_SATURATED"]) if abs(u) >= 1.0 else 0
        return u, info.ref.xd, flags

    def advance(self, u: float) -> None:
        if not self.held:
            self.ticker.advance(u)
        self._push()


def default_rig_sensors():
    """The emulated rig's and the FIL's default sensors: the rig's 10-bit ADC on both
    sensors, one tick of conversion delay, no added noise (the firmware's estimator does
    the rest)."""
    return SensorSuite(noise_volts=0.0, estimator=None)
