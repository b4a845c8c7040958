"""pfpa_blocks: a prolate flexible pneumatic actuator (McKibben muscle), its valve, and
sliding mode controllers, as python-control systems.

The tree is the block diagram in layers, each subpackage importing only the ones above it
in this list (``docs/architecture.md`` has the picture; ``tests/test_architecture.py``
checks it):

* :mod:`pfpa_blocks.model`   -- the physics once, Tables 1-4, the blocks (reference,
  command filter, valve, plant), the valve's spool, the sensors
* :mod:`pfpa_blocks.control` -- SMC, PIDSMC and PID laws, linearization, the estimators,
  what the controller measures, the controller registry
* :mod:`pfpa_blocks.sim`     -- ``closed_loop`` and ``simulate`` (reference, fast and
  compiled paths), the 1 kHz sampled loop, batches and sweeps, metrics, the paper's
  experiments, the open-loop plant and its excitation programs
* :mod:`pfpa_blocks.course`  -- the labs' tuning panels
* :mod:`pfpa_blocks.rig`     -- the firmware's protocol, the serial ``Rig``, its emulated
  twin and the firmware in the loop
* :mod:`pfpa_blocks.ident`   -- identifying your own rig from its logs
* :mod:`pfpa_blocks.cli`     -- the ``pfpa`` command

The names most scripts need are here, ``import pfpa_blocks as pb``: ``pb.closed_loop``,
``pb.simulate``, ``pb.simulate_sampled``, ``pb.response_metrics``, the parameter sets and
the blocks. The modules before the layout (``pfpa_blocks.sampled``, ...) still import,
with a ``DeprecationWarning`` naming the new place (:mod:`pfpa_blocks._legacy`).
"""
from .model import physics
from .model.params import (FilterParams, PIDSMCGains, PlantParams, SMCGains, Trajectory,
                           PAPER_FREQUENCIES_HZ, PAPER_TABLE5_MM)
from .model.blocks import command_filter, plant, reference, valve
from .model.valve import ValveDynamics
from .control import controllers
from .control.controllers import pid_action, smc
from .control.registry import CONTROLLERS, register_controller
from .control.pid import PIDGains, design_pid
from .control.sensing import SensorSuite
from .sim.loops import closed_loop, initial_state
from .sim.simulate import SimulationError, SimulationResult, simulate
from .sim.sampled import simulate_sampled
from .sim.metrics import TrackingMetrics, response_metrics, tracking_metrics
from . import _legacy

__version__ = "0.1.0"

_legacy.install()


def __getattr__(name: str):
    """``pb.sampled`` and the other modules from before the layout: the module at its new
    place, with the ``DeprecationWarning`` of :mod:`pfpa_blocks._legacy`."""
    if name in _legacy.MOVED:
        import importlib
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "FilterParams", "PIDSMCGains", "PlantParams", "SMCGains", "Trajectory",
    "PAPER_FREQUENCIES_HZ", "PAPER_TABLE5_MM",
    "command_filter", "plant", "reference", "valve", "ValveDynamics", "pid_action", "smc",
    "CONTROLLERS", "closed_loop", "initial_state", "register_controller",
    "SensorSuite", "SimulationError", "SimulationResult", "simulate", "simulate_sampled",
    "TrackingMetrics", "response_metrics", "tracking_metrics",
    "PIDGains", "design_pid", "physics", "controllers",
]
