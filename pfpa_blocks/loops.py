"""The closed loop: blocks wired by signal name with ``ct.interconnect``.

A controller is registered by name with a *chain factory*: a function that returns the
blocks between the measurements and the valve command ``u``. The package registers

* ``"smc"``:    smc (``u_c``) -> command filter (``u``)
* ``"pidsmc"``: smc (``u_c``) -> command filter (``u_f``) -> pid_action (``u``)

and the classical PID joins through :func:`register_controller`. Every chain sees the
same inputs (:data:`pfpa_blocks.controllers.CONTROLLER_INPUTS`) and ends in ``u``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import control as ct
import numpy as np

from . import blocks, controllers
from .params import FilterParams, PIDSMCGains, PlantParams, SMCGains, Trajectory

#: Signals every package-built loop exposes as outputs (when its blocks provide them).
LOOP_OUTPUTS = ("x", "v", "a", "p", "xd", "xd_dot", "xd_ddot", "xd_dddot",
                "u_c", "u", "mdot", "s")


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: how to build its chain and its default gains."""

    name: str
    chain: Callable  # chain(model, gains, filter_params) -> list of ct systems ending in "u"
    default_gains: Callable
    description: str = ""


CONTROLLERS: dict[str, ControllerSpec] = {}


def register_controller(name: str, chain: Callable, default_gains: Callable,
                        description: str = "") -> None:
    """Register a controller so :func:`closed_loop` and ``pfpa compare`` know it.

    Parameters
    ----------
    name : str
        Key, e.g. ``"pid"``.
    chain : callable
        ``chain(model, gains, filter_params)`` -> list of python-control systems whose
        inputs are among the measurements and reference signals and whose last output is
        the valve command ``u``. ``filter_params`` may be None (no command filter).
    default_gains : callable
        ``default_gains(model)`` -> the gains object used when none is given.
    description : str
        One line for tables and help text.
    """
    CONTROLLERS[name] = ControllerSpec(name, chain, default_gains, description)


def _smc_chain(model, gains, filter_params):
    if filter_params is None:
        return [controllers.smc(model, gains, output="u")]
    return [controllers.smc(model, gains, output="u_c"),
            blocks.command_filter(filter_params, input="u_c", output="u")]


def _pidsmc_chain(model, gains, filter_params):
    if filter_params is None:
        raise ValueError("filter_params=None is not allowed for 'pidsmc': its integral and "
                         "derivative act on the filtered command (Eq 30); give a FilterParams")
    return [controllers.smc(model, gains, output="u_c"),
            blocks.command_filter(filter_params, input="u_c", output="u_f"),
            controllers.pid_action(gains, input="u_f", output="u")]


register_controller("smc", _smc_chain, lambda model: SMCGains(),
                    "sliding mode control (Eq 29, corrected), Table 3 gains")
register_controller("pidsmc", _pidsmc_chain, lambda model: PIDSMCGains(),
                    "SMC + integral/derivative after the 20 Hz filter (Eq 30), Table 4 gains")


@dataclass
class LoopInfo:
    """What :func:`closed_loop` built, kept on the loop as ``loop.pfpa``."""

    controller: str
    plant: PlantParams
    model: PlantParams
    gains: object
    trajectory: Trajectory
    filter: FilterParams | None
    blocks: dict = field(default_factory=dict)


def closed_loop(controller: str = "pidsmc", plant: PlantParams | None = None,
                model: PlantParams | None = None, gains=None,
                trajectory: Trajectory | None = None,
                filter_params: FilterParams | None | str = "default",
                replace: dict | None = None, name: str | None = None) -> ct.InterconnectedSystem:
    """Build the closed loop reference -> controller -> filter -> valve -> plant.

    Parameters
    ----------
    controller : str
        A registered controller name (``pfpa_blocks.CONTROLLERS``): ``"smc"``,
        ``"pidsmc"`` (and ``"pid"`` once registered).
    plant : PlantParams, optional
        The physical plant and valve (default: the paper's).
    model : PlantParams, optional
        The controller's model of the plant (default: the same as ``plant``).
    gains : optional
        The controller's gains (default: the registered defaults, Tables 3 and 4).
    trajectory : Trajectory, optional
        Reference (default 0.5 Hz, 8.255 mm about 12.7 mm). Checked against the stroke.
    filter_params : FilterParams or None
        Command filter (default 20 Hz, first order); ``None`` removes it.
    replace : dict, optional
        ``{block_name: system}`` replaces a block (``"reference"``, ``"valve"``,
        ``"plant"``, or a chain block such as ``"smc"``, ``"command_filter"``) with any
        python-control system carrying the same signal names.
    name : str, optional
        Name of the interconnected system (default ``"<controller>_loop"``).

    Returns
    -------
    ct.InterconnectedSystem
        Input ``f_load`` [N]; outputs among :data:`LOOP_OUTPUTS`. ``loop.pfpa`` holds a
        :class:`LoopInfo` with what was built.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller={controller!r} is not registered; "
                         f"allowed: {sorted(CONTROLLERS)}")
    spec = CONTROLLERS[controller]
    plant = PlantParams() if plant is None else plant
    model = plant if model is None else model
    gains = spec.default_gains(model) if gains is None else gains
    trajectory = Trajectory() if trajectory is None else trajectory
    trajectory.check_stroke(plant)
    if isinstance(filter_params, str):
        if filter_params != "default":
            raise ValueError(f"filter_params={filter_params!r}: give a FilterParams, None or 'default'")
        filter_params = FilterParams()

    syslist = ([blocks.reference(trajectory)] + spec.chain(model, gains, filter_params)
               + [blocks.valve(plant), blocks.plant(plant)])
    by_name = {sys.name: sys for sys in syslist}
    for key, sys in (replace or {}).items():
        if key not in by_name:
            raise ValueError(f"replace key {key!r} is not a block of this loop; "
                             f"allowed: {sorted(by_name)}")
        by_name[key] = sys
    syslist = list(by_name.values())

    provided = {lbl for sys in syslist for lbl in sys.output_labels}
    outputs = [sig for sig in LOOP_OUTPUTS if sig in provided]
    loop = ct.interconnect(syslist, inputs=["f_load"], outputs=outputs,
                           name=name or f"{controller}_loop", check_unused=False)
    loop.pfpa = LoopInfo(controller, plant, model, gains, trajectory, filter_params, by_name)
    return loop


def initial_state(loop: ct.InterconnectedSystem, x0: float | None = None) -> np.ndarray:
    """Initial state of a package-built loop: at rest at ``x0`` [m] (default: the
    reference's start), chamber at the equilibrium pressure, filters at zero, and the
    SMC integral set so the sliding surface starts at zero.
    """
    from .physics import equilibrium_pressure
    from .blocks import reference_signals

    info: LoopInfo = loop.pfpa
    xd, xd1, xd2, _ = (float(z) for z in reference_signals(0.0, info.trajectory))
    x0 = xd if x0 is None else float(x0)
    state = np.zeros(loop.nstates)
    values = {"plant_x": x0, "plant_v": 0.0,
              "plant_p": float(equilibrium_pressure(x0, info.plant))}
    lam = getattr(info.gains, "lam", None)
    if lam is not None:
        values["smc_int_e"] = controllers.integral_for_zero_surface(x0 - xd, -xd1, -xd2, lam)
    for i, label in enumerate(loop.state_labels):
        key = label.replace(".", "_")
        if key in values:
            state[i] = values[key]
    return state
