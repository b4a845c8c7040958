"""The closed loop: blocks wired by signal name with ``ct.interconnect`` (layer ``sim``).

A controller is found by name in :mod:`pfpa_blocks.control.registry`, whose *chain* returns
the blocks between the measurements and the valve command ``u``; :func:`closed_loop`
puts the reference before the chain and the valve and plant after it. Every chain sees
the same inputs (:data:`pfpa_blocks.control.controllers.CONTROLLER_INPUTS`) and ends in ``u``;
the chains and their signal names are in ``docs/architecture.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..model import blocks
from ..control import controllers
from ..control.design import resolve_gains
from ..model.blocks import reference_signals, rest_state, start_position
from ..model.params import FilterParams, PlantParams, Trajectory, resolve_filter
from ..control.registry import CONTROLLERS, ControllerSpec, register_controller  # noqa: F401

#: Signals every package-built loop exposes as outputs (when its blocks provide them).
LOOP_OUTPUTS = ("x", "v", "a", "p", "xd", "xd_dot", "xd_ddot", "xd_dddot",
                "u_c", "u", "mdot", "s")
#: External inputs of every package-built loop.
LOOP_INPUTS = ("f_load",)


@dataclass
class LoopInfo:
    """What :func:`closed_loop` built, kept on the loop as ``loop.pfpa``.

    Attributes
    ----------
    controller : str
        The registered controller's name.
    plant, model : PlantParams
        The physical plant and the controller's model of it.
    gains : object
        The controller's gains.
    trajectory : Trajectory
        The reference.
    filter : FilterParams or None
        The package-built command filter's parameters; None when the loop has no
        filter or its ``"command_filter"`` was replaced (see ``replaced``).
    blocks : dict
        ``{block name: system}`` as wired, replacements included.
    replaced : tuple of str
        The block names given in ``replace=``.
    """

    controller: str
    plant: PlantParams
    model: PlantParams
    gains: object
    trajectory: Trajectory
    filter: FilterParams | None
    blocks: dict = field(default_factory=dict)
    replaced: tuple = ()


def _labels(sys) -> list[str]:
    return list(sys.input_labels), list(sys.output_labels)


def check_wiring(by_name: dict, defaults: dict, replaced) -> None:
    """Raise ValueError unless the blocks connect by name, completely and unambiguously.

    Every block input must be some block's output or a loop input (:data:`LOOP_INPUTS`);
    no signal may be the output of two blocks; a replaced block must keep every output
    of the block it replaces that another block reads. The messages name the block, the
    signals at fault and, for a replaced block, the names the package's block uses.

    Parameters
    ----------
    by_name : dict
        ``{block name: system}`` as it will be wired.
    defaults : dict
        ``{block name: system}`` as the package builds it (before ``replace``).
    replaced : iterable of str
        The names of the replaced blocks.
    """
    replaced = set(replaced)

    def expected(key):
        ins, outs = _labels(defaults[key])
        return f"the package's {key!r} has inputs {ins} and outputs {outs}"

    readers = {}
    for key, sys in by_name.items():
        for sig in sys.input_labels:
            readers.setdefault(sig, []).append(key)
    for key in sorted(replaced):
        lost = [sig for sig in defaults[key].output_labels
                if sig not in by_name[key].output_labels
                and any(r != key for r in readers.get(sig, ()))]
        if lost:
            who = sorted({r for sig in lost for r in readers[sig] if r != key})
            raise ValueError(f"replace[{key!r}] has outputs {_labels(by_name[key])[1]}: it lacks "
                             f"{lost}, which {who} read; {expected(key)}")
    source = {sig: None for sig in LOOP_INPUTS}
    for key, sys in by_name.items():
        for sig in sys.output_labels:
            if sig in source:
                other = "a loop input" if source[sig] is None else repr(source[sig])
                hint = "; " + expected(key) if key in replaced else ""
                raise ValueError(f"signal {sig!r} is an output of both {key!r} and {other}: "
                                 f"each signal needs one source{hint}")
            source[sig] = key
    for key, sys in by_name.items():
        loose = [sig for sig in sys.input_labels if sig not in source]
        if loose:
            hint = "; " + expected(key) if key in replaced else ""
            raise ValueError(f"block {key!r} has inputs {loose} that no block provides "
                             f"(outputs here: {sorted(s for s in source if s not in LOOP_INPUTS)}, "
                             f"loop inputs: {list(LOOP_INPUTS)}){hint}")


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
        ``"pidsmc"``, ``"pid"`` or one added with
        :func:`pfpa_blocks.register_controller`.
    plant : PlantParams, optional
        The physical plant and valve (default: the paper's).
    model : PlantParams, optional
        The controller's model of the plant (default: the same as ``plant``).
    gains : optional
        The controller's gains (default: the registered defaults, Tables 3 and 4);
        ``"paper"`` or ``"designed"`` (:func:`pfpa_blocks.control.design.resolve_gains`).
    trajectory : Trajectory, optional
        Reference (default 0.5 Hz, 8.255 mm about 12.7 mm). Checked against the stroke.
    filter_params : FilterParams or None
        Command filter (default 20 Hz, first order); ``None`` removes it.
    replace : dict, optional
        ``{block_name: system}`` replaces a block (``"reference"``, ``"valve"``,
        ``"plant"``, or a chain block such as ``"smc"``, ``"command_filter"``) with any
        python-control system carrying the same signal names (each controller's chain
        and its signal names: ``docs/architecture.md``). A replacement that leaves an
        input unconnected, drops an output another block reads, or duplicates an output
        is refused (:func:`check_wiring`).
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
    gains = resolve_gains(controller, gains, model)
    trajectory = Trajectory() if trajectory is None else trajectory
    trajectory.check_stroke(plant)
    filter_params = resolve_filter(filter_params)

    syslist = ([blocks.reference(trajectory)] + spec.chain(model, gains, filter_params)
               + [blocks.valve(plant), blocks.plant(plant)])
    defaults = {sys.name: sys for sys in syslist}
    by_name = dict(defaults)
    replace = replace or {}
    for key, sys in replace.items():
        if key not in by_name:
            raise ValueError(f"replace key {key!r} is not a block of this loop; "
                             f"allowed: {sorted(by_name)}")
        by_name[key] = sys
    check_wiring(by_name, defaults, replace)
    syslist = list(by_name.values())

    provided = {lbl for sys in syslist for lbl in sys.output_labels}
    outputs = [sig for sig in LOOP_OUTPUTS if sig in provided]
    loop = ct.interconnect(syslist, inputs=list(LOOP_INPUTS), outputs=outputs,
                           name=name or f"{controller}_loop", check_unused=False)
    if "command_filter" in replace:
        filter_params = None
    loop.pfpa = LoopInfo(controller, plant, model, gains, trajectory, filter_params, by_name,
                         tuple(replace))
    return loop


def initial_state(loop: ct.InterconnectedSystem, x0: float | None = None) -> np.ndarray:
    """Initial state of a package-built loop: at rest at ``x0`` [m] (default: the
    reference's start), chamber at the equilibrium pressure, filters at zero, and the
    SMC integral set so the sliding surface starts at zero.
    """
    info: LoopInfo = loop.pfpa
    xd, xd1, xd2, _ = (float(z) for z in reference_signals(0.0, info.trajectory))
    x0 = start_position(info.trajectory) if x0 is None else float(x0)
    state = np.zeros(loop.nstates)
    values = rest_state(x0, info.plant)
    lam = getattr(info.gains, "lam", None)
    if lam is not None:
        values["smc_int_e"] = controllers.integral_for_zero_surface(x0 - xd, -xd1, -xd2, lam)
    for i, label in enumerate(loop.state_labels):
        key = label.replace(".", "_")
        if key in values:
            state[i] = values[key]
    return state
