"""The rig: the Arduino MEGA 2560 firmware's protocol and the host's interfaces to it.

One API for three rigs, chosen by one argument (:func:`connect`)::

    from pfpa_blocks.rig import connect
    with connect("sim") as rig:          # emulator: the package's sampled-data loop
    with connect("fil") as rig:          # the real firmware in simavr, over a pty
    with connect("auto") as rig:         # a board, found by USB VID:PID
    with connect("/dev/ttyACM0") as rig: # a board on a given port
        res = rig.run("pidsmc", Trajectory(freq_hz=0.5), duration=20, out="run.csv")

* :mod:`~pfpa_blocks.rig.protocol`   -- frames and message layouts (the one source of truth)
* :mod:`~pfpa_blocks.rig.transport`  -- byte transports: serial port, in-memory, fault injection
* :mod:`~pfpa_blocks.rig.serial_rig` -- :class:`Rig`: handshake, parameters, runs, heartbeats
* :mod:`~pfpa_blocks.rig.log`        -- CSV + JSON logs that lose nothing
* :mod:`~pfpa_blocks.rig.results`    -- runs as :class:`~pfpa_blocks.sim.simulate.SimulationResult`
* :mod:`~pfpa_blocks.rig.emulator`   -- :class:`SimulatedRig`
* :mod:`~pfpa_blocks.rig.fil`        -- firmware in the loop (:class:`FilRig`)
* :mod:`~pfpa_blocks.rig.live`       -- a live plot for Jupyter
* :mod:`~pfpa_blocks.rig.model_file` -- your own actuator: the firmware's tables and the host
"""
from .serial_rig import (MEGA_USB_IDS, FirmwareVersionError, LinkLost, ParamsRejected, Rig,
                         RigError, RigNotFound, RigTimeout, RunIncomplete,
                         check_set_excitation, check_set_params, find_mega, list_ports,
                         run_params)
from .log import LinkStats, RunLog, read_log
from .results import RigResult, load_result
from .model_file import RigModel, load_rig_model
from .emulator import SimulatedRig
from .fil import FilRig

__all__ = ["connect", "Rig", "SimulatedRig", "FilRig", "RigError", "RigNotFound",
           "FirmwareVersionError", "LinkLost", "RigTimeout", "ParamsRejected", "RunIncomplete",
           "MEGA_USB_IDS", "find_mega", "list_ports", "check_set_excitation", "check_set_params",
           "run_params",
           "LinkStats", "RunLog", "read_log", "RigResult", "load_result", "RigModel",
           "load_rig_model"]


def connect(target: str = "auto", **kwargs) -> Rig:
    """A connected rig: ``"sim"`` (:class:`SimulatedRig`), ``"fil"`` (:class:`FilRig`),
    ``"auto"`` (a MEGA found by USB VID:PID) or a port name / pyserial URL.

    Keyword arguments go to the rig's constructor (e.g. ``speed=`` for "sim" and "fil",
    ``timeout=``, ``heartbeat_s=``). Use it as a context manager: on exit the controller
    is stopped and the valve left in its safe (vent) state.
    """
    if not isinstance(target, str) or not target:
        raise ValueError(f"target={target!r} is outside the allowed values: 'sim', 'fil', "
                         "'auto' or a serial port name")
    if target == "sim":
        return SimulatedRig(**kwargs)
    if target == "fil":
        return FilRig(**kwargs)
    return Rig(port=target, **kwargs)
