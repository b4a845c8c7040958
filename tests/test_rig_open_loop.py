"""Open-loop runs on a rig (issue 13, part 1): ``Rig.run("open", excitation=program)``.

The emulated rig generates its command from the package's program classes, the firmware
from the integers SET_EXCITATION carries (tests/test_firmware_host.py checks the firmware
against the programs); here: the emulated rig's logged command is the program's and the
firmware's (the host-built library), a program that would leave the stroke or that the
firmware cannot run is refused before START naming its field, the rig log is what
:func:`pfpa_blocks.ident.identify.read_experiment` reads, and one short square wave runs through
the real firmware in the loop (FIL).
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from conftest import require_tools
from pfpa_blocks.ident import identify
from pfpa_blocks.sim.excitation import PRBS, Chirp, SquareWave, Staircase
from pfpa_blocks.rig import protocol as P
from pfpa_blocks.rig.emulator import SimulatedRig
from pfpa_blocks.rig.fil import FilRig
from pfpa_blocks.rig.serial_rig import RigError
from test_firmware_host import FW, LIB, Exc, load_lib

PROGRAMS = {
    "square": (SquareWave(amplitude=0.4, period_s=0.1, offset=-0.1), 0.3),
    "staircase": (Staircase(levels=(-1.0, 0.5, 0.0, -0.2), dwell_s=(0.05, 0.03, 0.1, 0.02)), 0.3),
    "prbs": (PRBS(amplitude=0.5, bit_period_s=0.004, seed=3, order=7), 0.3),
    "chirp": (Chirp(amplitude=0.4, f0_hz=2.0, f1_hz=30.0, duration_s=0.25), 0.3),
}


@pytest.fixture(scope="module")
def lib():
    require_tools("make", "g++")
    subprocess.run(["make", "-C", str(FW), "host"], check=True, capture_output=True)
    return load_lib(LIB)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("open")
    with SimulatedRig() as rig:
        return {kind: (rig.run("open", excitation=prog, duration=dur, out=out / f"{kind}.csv",
                               rest_s=0.05, meta={"identify_role": "dynamic"}),
                       out / f"{kind}.csv")
                for kind, (prog, dur) in PROGRAMS.items()}


@pytest.mark.parametrize("kind", PROGRAMS)
def test_the_emulated_command_is_the_program_and_the_firmwares(runs, lib, kind):
    prog, dur = PROGRAMS[kind]
    res, _ = runs[kind]
    n = int(round(dur * 1000)) + 1
    u = np.asarray(res["u"])
    assert len(u) == n and np.all(np.diff(res.tick) == 1)
    fw = Exc(lib, P.excitation_fields(prog)).commands(n).astype(float)
    if kind == "chirp":
        # the emulator's chirp is the program with its amplitude and offset as sent
        # (float32) and its end on a tick: a float32 step from the original; the
        # firmware's differs by its sine table's error (bound: test_firmware_host)
        assert np.max(np.abs(u - prog.commands(n))) <= 2.0 ** -22
        assert np.max(np.abs(u - fw)) <= prog.amplitude * 3.1e-7 + 2.0 ** -22
    else:
        assert np.array_equal(u, prog.commands(n).astype(np.float32))   # the program's
        assert np.array_equal(u, fw)


def test_a_rig_log_is_an_identification_experiment(runs):
    for kind, (prog, dur) in PROGRAMS.items():
        exp = identify.read_experiment(runs[kind][1])
        assert exp.role == "dynamic" and exp.program == prog and exp.Ts == 1e-3
        # the CSV keeps 9 digits: each float32 command comes back to the same float32
        assert np.array_equal(exp.u.astype(np.float32), np.float32(runs[kind][0]["u"]))
    # the emulated plant is released at rest, vented, when the first program is loaded
    first = identify.read_experiment(runs[next(iter(PROGRAMS))][1])
    assert abs(first.x[0]) < 0.2e-3 and abs(first.p[0] - 101.3e3) < 2e3


@pytest.mark.parametrize("program, limits, field", [
    # the paper's actuator rests at 25.4 mm on the full supply: a 22 mm limit is left
    (Staircase(levels=(1.0,), dwell_s=1.0), {"x_max": 22e-3}, "staircase.levels"),
    (SquareWave(amplitude=0.9, period_s=2.0, offset=0.1), {"x_max": 22e-3}, "square.amplitude"),
    (PRBS(amplitude=0.4, bit_period_s=0.02, offset=0.2), {"p_max": 150e3}, "prbs.amplitude"),
    (Staircase(levels=(0.0,) * (P.EXC_MAX_LEVELS + 1), dwell_s=0.01), {}, "staircase.levels"),
    (Staircase(levels=(0.0, -1.0), dwell_s=(70.0, 0.1)), {}, "staircase.dwell_s[0]"),
])
def test_a_program_the_rig_cannot_run_is_refused_before_start(program, limits, field):
    with SimulatedRig() as rig:
        with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
            rig.run("open", excitation=program, duration=1.0, rest_s=0.0, **limits)
        assert rig.firmware.program is None and not rig.firmware.running


def test_open_needs_a_program_and_a_program_needs_open():
    with SimulatedRig() as rig:
        with pytest.raises(ValueError, match="excitation=None with controller='open'"):
            rig.run("open", duration=0.1)
        with pytest.raises(ValueError, match="controller='pidsmc'"):
            rig.run("pidsmc", excitation=SquareWave(), duration=0.1)
        rig.set_params({"controller": P.CONTROLLERS["OPEN"]})
        with pytest.raises(RigError, match="NO_EXCITATION"):
            rig.start()


def test_a_square_wave_through_the_firmware_in_the_loop(tmp_path):
    """FIL: the real ELF in simavr generates the square wave; its logged command is
    program.commands() exactly, one sample per tick."""
    require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
    prog, dur = SquareWave(amplitude=0.3, period_s=0.2, offset=-0.1), 0.6
    with FilRig(x0=0.0) as rig:
        res = rig.run("open", excitation=prog, duration=dur, out=tmp_path / "fil.csv",
                      rest_s=0.1, meta={"identify_role": "dynamic"})
    n = int(round(dur * 1000)) + 1
    assert len(res["u"]) == n and np.all(np.diff(res.tick) == 1) and res.stats.seq_gaps == 0
    assert np.array_equal(np.asarray(res["u"]), prog.commands(n).astype(np.float32))
    exp = identify.read_experiment(tmp_path / "fil.csv")
    assert exp.program == prog and np.ptp(exp.x) > 1e-3     # the actuator moved
