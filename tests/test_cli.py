"""The ``pfpa`` command line: compare's trajectory options, a closed pipe, argument checks
before a board is touched."""
import json
import subprocess
import sys

import pytest

from pfpa_blocks import cli
from pfpa_blocks.sim.experiments import PAPER_AMPLITUDE, PAPER_OFFSET, Scenario, compare


def test_compare_runs_the_given_sinusoid(capsys):
    argv = ["compare", "--controllers", "smc", "--freq", "2", "--amplitude-mm", "3",
            "--offset-mm", "15", "--duration", "0.6", "--t-start", "0.3", "--json"]
    assert cli.main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["controller"], r["freq_hz"]) for r in rows] == [("smc", 2.0)]
    assert rows[0]["amplitude_mm"] == pytest.approx(3.0)
    assert rows[0]["offset_mm"] == pytest.approx(15.0)
    # the same scenario through the API gives the same numbers
    api = compare([Scenario("smc", 2.0, 0.6, 0.3, amplitude=3e-3, offset=15e-3)])[0]
    assert api["rms_mm"] == pytest.approx(rows[0]["rms_mm"], rel=1e-12)


def test_compare_shows_the_papers_values_only_for_the_papers_sinusoid():
    paper = Scenario("smc", 0.5, 0.3, 0.1)
    other = Scenario("smc", 0.5, 0.3, 0.1, amplitude=PAPER_AMPLITUDE / 2)
    assert paper.is_paper_test and not other.is_paper_test
    rows = compare([paper, other])
    assert "paper_rms_mm" in rows[0] and "paper_rms_mm" not in rows[1]
    assert rows[1]["amplitude_mm"] == pytest.approx(PAPER_AMPLITUDE / 2 * 1e3)
    assert Scenario("smc", 0.5).offset == PAPER_OFFSET


def test_compare_refuses_a_sinusoid_beyond_the_reachable_stroke_before_running(capsys):
    argv = ["compare", "--freq", "1", "--amplitude-mm", "12", "--offset-mm", "22"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "10.000 mm to 34.000 mm" in err and "reachable stroke" in err


def test_a_closed_pipe_ends_quietly():
    # the reader closes its end before pfpa writes (as `| head` does after its lines)
    proc = subprocess.Popen([sys.executable, "-m", "pfpa_blocks.cli", "linearize", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert "BrokenPipeError" not in err and "Traceback" not in err, err
    assert code == 1


def test_rig_run_checks_the_duration_before_connecting(monkeypatch, capsys, tmp_path):
    from pfpa_blocks.rig import cli as rig_cli

    def no_board(*args, **kwargs):
        raise AssertionError("connected before checking --duration")
    monkeypatch.setattr(rig_cli, "_connect", no_board)
    out = str(tmp_path / "r.csv")
    assert cli.main(["rig", "run", "--port", "sim", "--duration", "-1", "--out", out]) == 2
    assert "duration=-1.0 is outside the allowed range (0, 3600] s" in capsys.readouterr().err
