"""The emulated rig on simulated time (rig/emulator.py, rig/transport.py): repeatable to
the byte, and one plant tick for every path.

The host and the twin advance in lock-step through the transport (tick k+1 once the host
has read tick k), with the host's heartbeat and deadlines on the link's clock: the same
plant, noise seed and commands give the same log, tick numbers included. The emulator's
plant advances on the compiled side tick (sim/kernels.side_step) when numba is there and
on the Python path's RK4 otherwise; the two are one computation.
"""
import json

import numpy as np
import pytest

from pfpa_blocks.control.sensing import SensorSuite
from pfpa_blocks.model.params import Trajectory
from pfpa_blocks.model.valve import ValveDynamics
from pfpa_blocks.rig._sampled_adapter import PlantTicker
from pfpa_blocks.rig.emulator import SimulatedRig
from pfpa_blocks.ident.simulated_logs import perturbed_plant
from pfpa_blocks.sim.excitation import SquareWave

#: The sidecar's wall-clock dates: the only bytes of a run that are not simulated.
WALL_DATES = ("start_time", "end_time")


def _run(out, seed=7, **run):
    plant, _ = perturbed_plant(2)
    sensors = SensorSuite(noise_volts=0.004, seed=seed, estimator=None)
    with SimulatedRig(plant=plant, sensors=sensors) as rig:
        rig.run("pidsmc", Trajectory(freq_hz=1.0), duration=1.0, out=out / "a.csv", **run)
        rig.run("smc", Trajectory(freq_hz=0.5), duration=0.5, out=out / "b.csv", **run)
        return rig.link.ticks


def _sidecar(path):
    meta = json.loads(path.with_suffix(".json").read_text())
    return {k: v for k, v in meta.items() if k not in WALL_DATES}


def test_the_same_plant_seed_and_commands_give_the_same_log_to_the_byte(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b, c):
        d.mkdir()
    ticks = _run(a)
    assert _run(b) == ticks
    for name in ("a.csv", "b.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
        assert _sidecar(a / name) == _sidecar(b / name), name
    # the log carries the firmware's tick numbers, which move with any host frame's tick
    assert "tick" in (a / "a.csv").read_text().splitlines()[0].split(",")
    # another noise seed is another log: the comparison above can fail
    _run(c, seed=8)
    assert (a / "a.csv").read_bytes() != (c / "a.csv").read_bytes()


def test_a_paced_run_is_the_same_run(tmp_path):
    # speed=50: ticks paced at 50 x real time; only the pace differs, not one byte
    (tmp_path / "fast").mkdir()
    (tmp_path / "paced").mkdir()
    plant, _ = perturbed_plant(2)
    for sub, speed in (("fast", None), ("paced", 50.0)):
        with SimulatedRig(speed, plant=plant) as rig:
            rig.run("pidsmc", duration=0.3, out=tmp_path / sub / "r.csv")
    assert (tmp_path / "fast" / "r.csv").read_bytes() == \
        (tmp_path / "paced" / "r.csv").read_bytes()


def test_the_host_heartbeat_runs_on_simulated_time(tmp_path):
    # a HEARTBEAT every heartbeat_s of the link's clock: 20 ms -> 50 in one second
    with SimulatedRig(heartbeat_s=0.02) as rig:
        n0 = rig.firmware.link["rx_frames"]
        t0 = rig.now()
        while rig.now() - t0 < 1.0:
            rig.read_telemetry()
        assert rig.firmware.link["rx_frames"] - n0 == pytest.approx(50, abs=1)


COMMANDS = np.concatenate([SquareWave(amplitude=0.6, period_s=0.4).commands(1500),
                           np.linspace(-1.0, 1.0, 500)])


@pytest.mark.parametrize("valve", [None, ValveDynamics()], ids=["ideal", "spool"])
def test_the_compiled_and_the_python_plant_tick_agree_to_a_picometre(numba_present, valve):
    # one computation on two paths (open loop: no feedback to amplify rounding)
    compiled = PlantTicker(substeps=4, valve=valve)
    python = PlantTicker(substeps=4, valve=valve, kernel="python")
    assert compiled.kernel == "compiled" and python.kernel == "python"
    for ticker in (compiled, python):
        ticker.reset(0.0127)
    worst = 0.0
    for u in COMMANDS:
        compiled.advance(float(u))
        python.advance(float(u))
        worst = max(worst, abs(compiled.x - python.x))
    assert worst <= 1e-12, worst
    assert abs(compiled.x - 0.0127) > 1e-3        # the plant moved


def test_the_emulator_steps_on_the_compiled_tick_when_numba_is_there(numba_present):
    with SimulatedRig() as rig:
        assert rig.firmware.model.ticker.kernel == "compiled"


def test_a_tick_kernel_that_cannot_be_has_its_reason():
    with pytest.raises(ValueError, match="kernel"):
        PlantTicker(kernel="fortran")
