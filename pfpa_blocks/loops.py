"""The closed loop: blocks wired by signal name with ``ct.interconnect``.

A controller is found by name in :mod:`pfpa_blocks.registry`, whose *chain* returns
the blocks between the measurements and the valve command ``u``; :func:`closed_loop`
puts the reference before the chain and the valve and plant after it. Every chain sees
the same inputs (:data:`pfpa_blocks.controllers.CONTROLLER_INPUTS`) and ends in ``u``;
the chains and their signal names are in ``docs/architecture.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from . import blocks, controllers
from .blocks import reference_signals
from .params import FilterParams, PlantParams, Trajectory
from .physics import equilibrium_pressure
from .registry import CONTROLLERS, ControllerSpec, register_controller  # noqa: F401

#: Signals every package-built loop exposes as outputs (when its blocks provide them).
LOOP_OUTPUTS = ("x", "v", "a", "p", "xd", "xd_dot", "xd_ddot", "xd_dddot",
                "u_c", "u", "mdot", "s")
#: External inputs of every package-built loop.
LOOP_INPUTS = ("f_load",)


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
