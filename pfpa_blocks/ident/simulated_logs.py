"""Open-loop rig logs from a simulated plant, so identification is testable without a rig
(layer ``ident``).

:func:`simulate_experiment_log` drives a plant (typically a perturbed one) with an
excitation program from :mod:`pfpa_blocks.sim.excitation`, open loop, through realistic
sensors (:class:`pfpa_blocks.control.sensing.SensorSuite`: potentiometer and pressure sensor on
the 10-bit ADC with noise, and its conversion delay), and writes what a rig would log:
the CSV + JSON sidecar of :class:`pfpa_blocks.rig.log.RunLog`, with the *logged*
command and the *measured* position and pressure. :func:`simulate_identification_logs`
writes the standard set of :data:`STANDARD_EXPERIMENTS`.

Every experiment starts at rest, vented (x = 0, p = p_atm): the identification assumes it
and checks it. The sidecar records the true plant under ``"simulation"`` for the reader's
comparison; :mod:`pfpa_blocks.ident.identify` never reads that key.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..sim.excitation import PRBS, SquareWave, Staircase, check_excitation, ticks
from ..sim.openloop import simulate_open_loop
from ..model.params import PlantParams
from ..model.valve import ValveDynamics
from ..rig.log import RunLog
from ..rig.valve_pwm import VALVE_COUNTS_NONE
from ..sim.sampled import TS_DEFAULT
from ..control.sensing import SensorSuite

#: What the identification does with a log (its sidecar's ``"identify_role"``).
ROLES = ("static", "dynamic", "validation")


class ExperimentSpec(NamedTuple):
    """One open-loop experiment: its role in :data:`ROLES`, the program and how long it
    runs [s]."""

    role: str
    program: object
    duration_s: float


def _static_staircase() -> Staircase:
    """Vent, fill to the supply, then vent pulses and fill pulses, each followed by a
    hold with the valve closed: the chamber is sealed and the actuator comes to rest at a
    new (pressure, position) pair of the static map."""
    levels, dwell = [-1.0, 1.0], [0.3, 1.2]
    for _ in range(8):
        levels += [-1.0, 0.0]
        dwell += [0.06, 0.3]
    for _ in range(4):
        levels += [0.3, 0.0]
        dwell += [0.03, 0.3]
    return Staircase(levels=tuple(levels), dwell_s=tuple(dwell))


def _null_staircase() -> Staircase:
    """Small steps around the valve's null, for its dead band: fill steps of 2..16 % from
    the vented rest (no flow until the command leaves the dead band, then a rise whose
    rate grows with the opening beyond it), a fill pulse to lift the chamber, then vent
    steps of 2..16 % (the same on the vent side)."""
    steps = tuple(0.02 * k for k in range(1, 9))
    levels = steps + (0.0, 1.0, 0.0) + tuple(-v for v in steps)
    dwell = (0.1,) * len(steps) + (0.1, 0.05, 0.1) + (0.1,) * len(steps)
    return Staircase(levels=levels, dwell_s=dwell)


#: The standard experiments (chosen to be short: ~15 s in all): a staircase for the
#: sensor checks and the static map, a square wave and a PRBS for the dynamics, small
#: steps around the valve's null for its dead band, a fast PRBS (5 ms bits, about the
#: spool's lag) for the lag, and a different square wave held out for validation.
STANDARD_EXPERIMENTS = {
    "static": ExperimentSpec("static", _static_staircase(), _static_staircase().duration_s()),
    "square": ExperimentSpec("dynamic", SquareWave(amplitude=0.6, period_s=1.0), 2.0),
    "prbs": ExperimentSpec("dynamic", PRBS(amplitude=0.6, bit_period_s=0.04, seed=1), 2.0),
    "null": ExperimentSpec("dynamic", _null_staircase(), _null_staircase().duration_s()),
    "fast": ExperimentSpec("dynamic", PRBS(amplitude=0.6, bit_period_s=0.005, seed=3), 1.0),
    "validation": ExperimentSpec("validation",
                                 SquareWave(amplitude=0.45, period_s=1.2, offset=0.05), 2.4),
}


def realistic_sensors(seed: int = 0) -> SensorSuite:
    """The rig's sensors without an estimator: 10-bit ADC on the potentiometer and the
    MPX5700GP, 2.5 mV noise (the package's realistic setting), one tick of delay."""
    return SensorSuite(seed=seed, estimator=None)


def simulate_experiment_log(path, spec: ExperimentSpec, plant: PlantParams,
                            suite: SensorSuite | None = None, name: str = "",
                            integrator: str = "rk4", x_limit: float | None = None,
                            p_limit: float | None = None, vent_plant: PlantParams | None = None,
                            Ts: float = TS_DEFAULT, valve=None) -> Path:
    """Simulate one open-loop experiment and write its rig log (CSV + sidecar).

    Parameters
    ----------
    path : path-like
        The CSV file to write (``.csv``).
    spec : ExperimentSpec
    plant : PlantParams
        The simulated rig's plant (the "truth").
    suite : SensorSuite, optional
        Sensors (default :func:`realistic_sensors`); its seed sets the noise.
    name : str
        Experiment name for the sidecar.
    integrator : {"rk4", "LSODA"}
        As :func:`pfpa_blocks.sim.openloop.simulate_open_loop` (default: the sampled loop's).
    x_limit, p_limit : float, optional
        The rig's position [m] and pressure [Pa abs] trips, as
        :func:`pfpa_blocks.sim.excitation.check_excitation`.
    vent_plant : PlantParams, optional
        A vent branch that differs from the fill branch (its discharge coefficient), as
        :func:`pfpa_blocks.sim.openloop.simulate_open_loop`.
    valve : ValveDynamics or SecondOrderSpool, optional
        The rig's valve spool (default None: the ideal valve), at the safe vent before
        the run.

    Returns
    -------
    Path
        The CSV written.

    Raises
    ------
    ValueError
        If the program would leave the stroke (:func:`check_excitation`).
    """
    if spec.role not in ROLES:
        raise ValueError(f"role={spec.role!r} is not known; allowed: {list(ROLES)}")
    suite = realistic_sensors() if suite is None else suite
    n = ticks(spec.duration_s, Ts, "duration_s") + 1
    u = spec.program.commands(n, Ts)
    check_excitation(spec.program, plant, spec.duration_s, x_limit=x_limit, p_limit=p_limit,
                     Ts=Ts)  # refused before anything runs
    run = simulate_open_loop(u, plant, x0=0.0, vent_plant=vent_plant, Ts=Ts,
                             integrator=integrator, valve=valve)
    d = suite.delay_ticks
    seen = np.r_[np.zeros(d, dtype=int), np.arange(n - d)]      # state sampled d ticks ago
    x_m, p_m = suite.measure(run.x[seen], run.p[seen], suite.rng(), plant.p_atm)
    meta = {"controller": "open", "identify_role": spec.role, "experiment": name,
            "excitation": spec.program.to_dict(), "Ts": Ts,
            "simulation": {"plant": dataclasses.asdict(plant), "seed": suite.seed,
                           "vent_discharge_coefficient": (vent_plant or plant).discharge_coefficient,
                           "noise_volts": suite.noise_volts, "delay_ticks": d,
                           "valve": None if valve is None else {"kind": type(valve).__name__,
                                                                **dataclasses.asdict(valve)}}}
    log = RunLog(path, meta)
    for k in range(n):      # the simulated valve takes u as is: no PWM counts
        log.append(k & 0xFFFF, k, k * Ts, float(x_m[k]), float(p_m[k]), float("nan"),
                   float(u[k]), VALVE_COUNTS_NONE, float("nan"), 0, 0)
    log.finish(True)
    return log.path


def simulate_identification_logs(directory, plant: PlantParams, seed: int = 0,
                                 experiments: dict | None = None, integrator: str = "rk4",
                                 vent_plant: PlantParams | None = None,
                                 valve=None) -> list[Path]:
    """Write one log per experiment (default :data:`STANDARD_EXPERIMENTS`) into
    ``directory``, each with its own noise seed derived from ``seed`` (``vent_plant``,
    ``valve``: as :func:`simulate_experiment_log`)."""
    experiments = STANDARD_EXPERIMENTS if experiments is None else experiments
    paths = []
    for i, (name, spec) in enumerate(experiments.items()):
        suite = realistic_sensors(seed=int(seed) * 1000 + i)
        paths.append(simulate_experiment_log(Path(directory) / f"{name}.csv", spec, plant,
                                             suite, name=name, integrator=integrator,
                                             vent_plant=vent_plant, valve=valve))
    return paths


#: A pressure trip [Pa abs] above every supply :func:`perturbed_plant` draws with its
#: default spread (the paper's 441.3 kPa x 1.25 = 551.6 kPa; the rig's default trip,
#: 500 kPa, is below it), so that the static experiment's full fill runs on those rigs.
PERTURBED_P_MAX = 600e3
#: The fields :func:`perturbed_plant` multiplies.
PERTURBED_FIELDS = ("stiffness_scale", "discharge_coefficient", "damping", "p_tank")


def perturbed_plant(seed: int, spread: float = 0.25, base: PlantParams | None = None):
    """A plant whose :data:`PERTURBED_FIELDS` are ``base``'s times multipliers drawn
    uniformly in ``[1 - spread, 1 + spread]`` from ``seed`` (a rig that is not the
    paper's, for a student to identify).

    Returns
    -------
    plant : PlantParams
    multipliers : dict
        field -> multiplier.
    """
    if not 0.0 <= spread < 0.75:
        raise ValueError(f"spread={spread!r} is outside the allowed range [0, 0.75)")
    base = PlantParams() if base is None else base
    m = np.random.default_rng(seed).uniform(1.0 - spread, 1.0 + spread, len(PERTURBED_FIELDS))
    mult = dict(zip(PERTURBED_FIELDS, (float(v) for v in m)))
    return base.replace(**{k: getattr(base, k) * v for k, v in mult.items()}), mult


#: The spool lag [s] and dead band [-] ranges :func:`perturbed_valve` draws from.
PERTURBED_VALVE = {"tau": (2e-3, 8e-3), "deadband": (0.02, 0.08)}


def perturbed_valve(seed: int) -> ValveDynamics:
    """A valve whose spool lag and dead band are drawn uniformly in
    :data:`PERTURBED_VALVE` from ``seed`` (a stream of its own: :func:`perturbed_plant`'s
    draw for the same seed is unchanged)."""
    rng = np.random.default_rng([int(seed), 25])
    return ValveDynamics(**{k: float(rng.uniform(*r)) for k, r in PERTURBED_VALVE.items()})
