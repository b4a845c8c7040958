"""`pfpa rig diagnose` and `pfpa rig run`."""
import json

import numpy as np
import pytest

from conftest import require_tools
from pfpa_blocks.cli import main
from pfpa_blocks.sim.excitation import SquareWave
from pfpa_blocks.rig import read_log


def test_rig_run_on_the_emulator_logs_every_tick(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["rig", "run", "--port", "sim", "--controller", "smc", "--duration", "0.5",
                 "--t-start", "0.2", "--out", str(out)]) == 0
    cols, meta = read_log(out)
    assert meta["complete"] and len(cols["seq"]) == 501 and meta["controller"] == "smc"
    text = capsys.readouterr().out
    assert "501 samples" in text and "RMS" in text


def test_rig_run_open_loop_runs_a_program_and_again_from_its_log(tmp_path, capsys):
    program = SquareWave(amplitude=0.5, period_s=0.2)
    first = tmp_path / "square.csv"
    assert main(["rig", "run", "--port", "sim", "--controller", "open", "--excitation",
                 json.dumps(program.to_dict()), "--rest-s", "0.1", "--duration", "0.4",
                 "--out", str(first)]) == 0
    cols, meta = read_log(first)
    assert meta["controller"] == "open" and len(cols["u"]) == 401
    # the board generated the program's commands (float32 on the wire)
    assert np.max(np.abs(cols["u"] - program.commands(401))) < 1e-6
    assert "open loop: 401 samples" in capsys.readouterr().out
    # the sidecar holds the program: the same experiment runs again from it
    again = tmp_path / "again.csv"
    assert main(["rig", "run", "--port", "sim", "--controller", "open", "--excitation",
                 str(first.with_suffix(".json")), "--rest-s", "0.1", "--duration", "0.4",
                 "--out", str(again)]) == 0
    assert np.array_equal(read_log(again)[0]["u"], cols["u"])


@pytest.mark.parametrize("argv, word", [
    (["--controller", "open"], "--excitation"),
    (["--controller", "smc", "--excitation", '{"kind": "square"}'], "--excitation"),
    (["--controller", "open", "--excitation", "{not json"], "--excitation"),
    (["--controller", "open", "--excitation", '{"kind": "sawtooth"}'], "sawtooth"),
    (["--controller", "open", "--excitation",
      '{"kind": "square", "amplitude": 1.5, "period_s": 1.0}'], "square.amplitude"),
    (["--controller", "open", "--excitation", "missing.json"], "cannot read"),
])
def test_rig_run_open_loop_refuses_a_bad_program_naming_it(tmp_path, capsys, argv, word,
                                                           monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["rig", "run", "--port", "sim", "--out", "r.csv", *argv]) == 2
    assert word in capsys.readouterr().err
    assert not (tmp_path / "r.csv").exists()          # refused before connecting


def test_rig_run_on_the_firmware_in_the_loop(tmp_path):
    require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
    out = tmp_path / "fil.csv"
    assert main(["rig", "run", "--port", "fil", "--duration", "0.3", "--out", str(out)]) == 0
    cols, meta = read_log(out)
    assert meta["rig"] == "fil" and len(cols["seq"]) == 301


def test_rig_diagnose_on_the_emulator_passes_its_self_test(capsys):
    assert main(["rig", "diagnose", "--port", "sim"]) == 0
    text = capsys.readouterr().out
    assert "serial ports:" in text and "self-test passed" in text and "NOT_FINITE" in text


@pytest.mark.parametrize("argv, word", [
    (["--out", "run.txt"], "--out"),
    (["--out", "r.csv", "--freq", "50"], "freq_hz"),
    (["--out", "r.csv", "--duration", "-1"], "duration"),
    (["--out", "r.csv", "--controller", "fuzzy"], "controller"),
])
def test_rig_run_refuses_bad_arguments_naming_them(tmp_path, capsys, argv, word, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["rig", "run", "--port", "sim", *argv]) == 2
    assert word in capsys.readouterr().err


def test_rig_diagnose_names_a_board_with_other_firmware(capsys, monkeypatch):
    # an emulated board still on firmware 1.0.0 (same protocol): diagnose says to flash
    # this package's firmware, and only then
    from pfpa_blocks.rig import cli, emulator, protocol as P
    monkeypatch.setattr(cli, "_connect",
                        lambda port, speed=None: emulator.SimulatedRig(firmware_version=(1, 0, 0)))
    assert main(["rig", "diagnose", "--port", "sim"]) == 0
    text = capsys.readouterr().out
    shipped = ".".join(map(str, P.FIRMWARE_VERSION))
    assert shipped != "1.0.0"
    assert f"board runs firmware 1.0.0, this package ships {shipped}" in text
    assert "make -C firmware upload" in text
    monkeypatch.undo()
    assert main(["rig", "diagnose", "--port", "sim"]) == 0
    assert "this package ships" not in capsys.readouterr().out


def test_firmware_upload_target_exists_and_uses_the_port():
    # the host's messages tell users to run `make -C firmware upload`: the target must exist
    # and flash the built hex through avrdude on PORT (dry run: make -n runs nothing)
    import subprocess
    from pathlib import Path
    require_tools("make")
    fw = Path(__file__).resolve().parents[1] / "firmware"
    r = subprocess.run(["make", "-n", "-C", str(fw), "upload", "PORT=/dev/ttyFAKE0"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("avrdude")]
    assert line and "-P /dev/ttyFAKE0" in line[0] and "-p atmega2560" in line[0]
    assert "flash:w:build/pfpa_rig.hex:i" in line[0]



def test_rig_diagnose_prints_both_ends_of_the_link(capsys):
    assert main(["rig", "diagnose", "--port", "sim"]) == 0
    text = capsys.readouterr().out
    assert "link, host end:" in text and "CRC errors" in text
    assert "link, firmware end (since boot):" in text and "dropped (RX buffer full)" in text
