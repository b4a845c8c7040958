"""The firmware in the loop without simavr: the host-built firmware tick against the FIL's
own plant server, exchanging pins in the harness's order.

What runs: ``firmware/build/host/libpfpa_fw.so`` (``make -C firmware host``, the same
``pfpa_control.cpp`` the ELF runs: ``pfpa_ctl_tick_codes`` and ``pfpa_valve_counts``) and
:class:`pfpa_blocks.rig.fil.FilPlant` (the class ``python -m pfpa_blocks.rig.fil serve``
runs). The order is the harness's (``firmware/fil/pfpa_fil.c``): tick k uses the ADC
conversion started in tick k-1, which read the codes the plant returned at the last
millisecond exchange; the command written in tick k reaches the plant at the next
exchange as PWM counts (TOP = 1599), and the plant advances one millisecond with it.

``tests/test_rig_fil.py`` holds the real FIL to this replica tick by tick, so a study
over many cases can run it instead of simavr (``scripts/fil_vs_sampled.py``).
"""
from __future__ import annotations

import ctypes
import subprocess

import numpy as np

from pfpa_blocks.sim import sampled
from pfpa_blocks.model import sensors
from pfpa_blocks.rig._sampled_adapter import sampled_controller_from
from pfpa_blocks.rig.fil import FilPlant
from pfpa_blocks.control.sensing import SensorSuite
from test_firmware_host import LIB, PWM_TOP, Cfg, load_lib

TICKS = ("firmware", "python")


def load():
    """The host-built firmware library, built if stale (``make -C firmware host``)."""
    subprocess.run(["make", "-C", str(LIB.parents[2]), "host"], check=True,
                   capture_output=True)
    return load_lib(LIB)


def replay(lib, values: dict, x0: float, n_ticks: int, pwm: bool = True,
           tick: str = "firmware"):
    """Run the firmware tick and the FIL plant for ``n_ticks`` from the first START.

    Parameters
    ----------
    lib : ctypes.CDLL
        From :func:`load`.
    values : dict
        The SET_PARAMS values (e.g. a FIL log's ``meta["params"]``).
    x0 : float
        Where the plant waits for START [m] (``FilProcess(x0=...)``).
    n_ticks : int
        Ticks to run (a 20 s run logs 20,001).
    pwm : bool
        True: the plant gets the command as the firmware's PWM counts (what the FIL
        does); False: the command itself, unquantised.
    tick : {"firmware", "python"}
        Whose controller tick runs: the host-built firmware's, or the package's
        :func:`pfpa_blocks.sim.sampled.controller_step` on the values those codes stand for
        (the emulator's controller, ``rig._sampled_adapter``).

    Returns
    -------
    x_mm, u : ndarray
        Per tick, the position the firmware logged [mm] and its command [-].
    """
    if tick not in TICKS:
        raise ValueError(f"tick={tick!r} is not known; allowed: {list(TICKS)}")
    cfg = Cfg(lib, values)
    if cfg.result != 0:
        raise ValueError(f"values: SET_PARAMS refused them (ACK {cfg.result}, field {cfg.field})")
    st = ctypes.create_string_buffer(lib.pfpa_state_size())
    lib.pfpa_ctl_start(st, cfg.ptr)
    plant = FilPlant(x0=x0)
    codes_now = plant.codes()
    converted = codes_now                  # tick 0: the start-up conversion
    ctrl, suite, state = sampled_controller_from(values), SensorSuite(), None
    x_mm, u_log = np.empty(n_ticks), np.empty(n_ticks)
    for k in range(n_ticks):
        if tick == "firmware":
            u = lib.pfpa_ctl_tick_codes(st, cfg.ptr, *converted)
            x_mm[k] = lib.pfpa_table_value(0, converted[0]) * 1e3
        else:
            xm, pm = (float(v) for v in suite.read(converted, 0.0, 0.0))
            if state is None:              # the estimator starts on the first reading
                state = sampled.initial_tick_state(ctrl, xm)
            u, state, _ = sampled.controller_step(ctrl, state, xm, pm)
            x_mm[k] = xm * 1e3
        u_log[k] = u
        converted = codes_now              # this tick's conversion reads the present pins
        if pwm:
            codes_now = plant.step(lib.pfpa_valve_counts(cfg.ptr, u), PWM_TOP)
        else:
            plant.held = False
            plant.ticker.advance(u)
            codes_now = plant.codes()
    return x_mm, u_log
