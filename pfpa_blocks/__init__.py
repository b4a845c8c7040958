"""pfpa_blocks: a prolate flexible pneumatic actuator (McKibben muscle), its valve, and
sliding mode controllers, as python-control systems.

Where things are (the block diagram, left to right; ``docs/architecture.md`` has the layers):

* :mod:`pfpa_blocks.params`      -- Tables 1-4 and the trajectory, in SI, validated
* :mod:`pfpa_blocks.physics`     -- every equation, once (geometry, force, stiffness, flow)
* :mod:`pfpa_blocks.blocks`      -- reference, command filter, valve, plant (python-control)
* :mod:`pfpa_blocks.controllers` -- SMC and PIDSMC laws and blocks
* :mod:`pfpa_blocks.registry`    -- the controllers by name (chains, gains, firmware ids)
* :mod:`pfpa_blocks.loops`       -- ``closed_loop``: the blocks wired by signal name
* :mod:`pfpa_blocks.simulate`    -- ``simulate``: stiff-solver defaults, clear failures
* :mod:`pfpa_blocks.linear`, :mod:`pfpa_blocks.pid` -- operating points, linear models, classical PID
* :mod:`pfpa_blocks.analysis`    -- linear vs nonlinear, the ``pfpa linearize`` report
* :mod:`pfpa_blocks.metrics`, :mod:`pfpa_blocks.experiments` -- Table 5 and Figures 6-13
"""
from .params import (FilterParams, PIDSMCGains, PlantParams, SMCGains, Trajectory,
                     PAPER_FREQUENCIES_HZ, PAPER_TABLE5_MM)
from .blocks import command_filter, plant, reference, valve
from .controllers import pid_action, smc
from .registry import CONTROLLERS, register_controller
from .loops import closed_loop, initial_state
from .simulate import SimulationError, SimulationResult, simulate
from .metrics import TrackingMetrics, response_metrics, tracking_metrics
from .pid import PIDGains, design_pid

__version__ = "0.1.0"

__all__ = [
    "FilterParams", "PIDSMCGains", "PlantParams", "SMCGains", "Trajectory",
    "PAPER_FREQUENCIES_HZ", "PAPER_TABLE5_MM",
    "command_filter", "plant", "reference", "valve", "pid_action", "smc",
    "CONTROLLERS", "closed_loop", "initial_state", "register_controller",
    "SimulationError", "SimulationResult", "simulate",
    "TrackingMetrics", "response_metrics", "tracking_metrics",
    "PIDGains", "design_pid",
]
