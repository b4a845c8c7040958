"""Closing the loop: an identified rig model file drives SMC/PIDSMC on the emulated rig and,
compiled into the firmware's tables, on the firmware in the loop."""
import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import require_tools
from pfpa_blocks.cli import main
from pfpa_blocks.sim.excitation import SquareWave
from pfpa_blocks.ident.identify import MODEL_FILE_FIELDS, identify_logs
from pfpa_blocks.ident.identify_rig import identify_rig
from pfpa_blocks.model.params import PlantParams
from pfpa_blocks.rig.emulator import SimulatedRig
from pfpa_blocks.rig.log import read_log
from pfpa_blocks.rig.model_file import RigModel, load_rig_model, write_rig_model
from pfpa_blocks.rig.model_firmware import GENERATOR
from pfpa_blocks.rig.serial_rig import RigError
from pfpa_blocks.rig.tracking import (compare_models, fil_rig_for, simulated_rig_for,
                                      tracking_metrics)
from pfpa_blocks.rig.fil import FilRig
from pfpa_blocks.rig.valve_pwm import PWM_TOP, applied_command, has_counts
from pfpa_blocks.ident.simulated_logs import (PERTURBED_P_MAX, STANDARD_EXPERIMENTS,
                                              ExperimentSpec, perturbed_plant,
                                              realistic_sensors,
                                              simulate_identification_logs)

SEED = 3
DURATION_S, T_START_S = 4.0, 2.0


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """(truth, identified RigModel, its file) for one perturbed rig."""
    truth, _ = perturbed_plant(SEED)
    d = tmp_path_factory.mktemp("identified")
    res = identify_logs(simulate_identification_logs(d / "logs", truth, seed=SEED,
                                                     integrator="LSODA"))
    path = res.write_model(d / "my_rig.json")
    return truth, load_rig_model(path), path


def test_rig_model_writer_round_trips_through_the_reader(tmp_path):
    truth, _ = perturbed_plant(7)
    model = RigModel(plant=truth, calibration={"pos_gain": 9.9e-5, "pres_offset": 120.0})
    every = [f.name for f in dataclasses.fields(PlantParams)]
    for fields in (None, every):
        back = load_rig_model(write_rig_model(tmp_path / "m.json", model, fields=fields))
        assert back.plant == truth and back.calibration == model.calibration
    with pytest.raises(ValueError, match="fields=.*'springiness'"):
        write_rig_model(tmp_path / "bad.json", model, fields=["springiness"])


def test_the_identification_writes_its_file_through_the_writer(identified):
    _, model, path = identified
    assert set(json.loads(path.read_text())) == set(MODEL_FILE_FIELDS)
    paper = PlantParams()
    for name in MODEL_FILE_FIELDS:                # the perturbed fields, not the paper's
        assert getattr(model.plant, name) != getattr(paper, name)


@pytest.mark.parametrize("controller", ["smc", "pidsmc"])
def test_identified_model_tracks_like_the_true_plant_on_the_emulator(identified, controller):
    """The identified model is within a few percent of the truth, so the controller with
    it tracks as it would with the true plant as its model (the paper's model is run
    too, and reported, not judged: scripts/closing_the_loop.py, docs/identify.md)."""
    truth, model, _ = identified
    got = compare_models({"identified": model, "true plant": RigModel(plant=truth),
                          "paper": RigModel()}, simulated_rig_for(truth), controller,
                         duration=DURATION_S, t_start=T_START_S)
    assert abs(got["identified"].rms / got["true plant"].rms - 1.0) < 0.05, got
    assert got["paper"].rms > 0.0


def test_fil_runs_the_firmware_built_from_the_identified_file(identified, tmp_path):
    """gen_model_tables.py --model builds the firmware whose tables accept the identified
    model; the default firmware refuses it at START; on FIL the identified model tracks
    as on the emulator (same plant, same law, the firmware's float32 tables)."""
    require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
    truth, model, _ = identified
    with FilRig(plant=truth) as rig, pytest.raises(RigError, match="MODEL_NOT_COMPILED"):
        rig.run("pidsmc", duration=0.5, plant=model.plant)
    fil = compare_models({"identified": model}, fil_rig_for(truth, tmp_path), "pidsmc",
                         duration=DURATION_S, t_start=T_START_S)["identified"]
    with simulated_rig_for(truth)(model) as rig:
        emu = tracking_metrics(rig, model, "pidsmc", duration=DURATION_S, t_start=T_START_S)
    assert abs(fil.rms / emu.rms - 1.0) < 0.05, (fil, emu)


# --- identify_rig: the experiments through the open-loop mode -----------------------------

#: Seeds of the rig-path acceptance test on the emulated rig (seed 1: a supply above the
#: default trip), with seed 3 in the CLI test below; scripts/identify_seed_study.py
#: --rig sim runs 20 for the coverage of the 95 % intervals (docs/identify.md).
RIG_SEEDS = (1,)
#: The FIL acceptance seed.
FIL_SEED = 0


def _on_sim(seed, out=None):
    truth, _ = perturbed_plant(seed)
    with SimulatedRig(plant=truth, sensors=realistic_sensors(seed), x0=0.0) as rig:
        return truth, identify_rig(rig, out=out,
                                   run_kwargs={"p_max": PERTURBED_P_MAX})


def _assert_accepted(truth, res, intervals=True):
    """The issue's acceptance: stiffness scale and discharge coefficient within 3 %, damping
    within 10 %, each true value within 3 standard errors (the 95 % coverage needs many
    seeds; ``intervals=False`` leaves this out), held-out position fit >= 90 %."""
    for name, tol in (("stiffness_scale", 0.03), ("discharge_coefficient", 0.03),
                      ("damping", 0.10), ("p_tank", 0.03)):
        est = res.estimates.get(name) or res.estimates["discharge_fill"]
        true = getattr(truth, name)
        assert abs(est.value / true - 1.0) < tol, (name, est, true)
        assert not intervals or abs(est.value - true) <= 3.0 * est.se, (name, est, true)
    assert res.validation
    for v in res.validation.values():
        assert v["fit_identified"] >= 90.0, v


@pytest.fixture(scope="module")
def on_sim(tmp_path_factory):
    """seed -> (truth, result, log directory) of one identification on the emulated rig."""
    done = {}

    def run(seed):
        if seed not in done:
            out = tmp_path_factory.mktemp(f"on_sim_{seed}")
            done[seed] = (*_on_sim(seed, out=out), out)
        return done[seed]
    return run


@pytest.mark.parametrize("seed", RIG_SEEDS)
def test_identify_rig_on_the_emulated_rig_meets_the_acceptance(seed, on_sim):
    truth, res, tmp_path = on_sim(seed)
    _assert_accepted(truth, res)
    # one log per standard experiment, each a rig log with its role and program
    for name, spec in STANDARD_EXPERIMENTS.items():
        cols, meta = read_log(tmp_path / f"{name}.csv")
        assert meta["identify_role"] == spec.role and meta["controller"] == "open"
        n = len(cols["u"])
        # the command the rig generated (float32 on the wire) is the program's
        assert np.max(np.abs(cols["u"] - spec.program.commands(n))) < 1e-6


def test_two_emulated_identifications_of_one_plant_and_seed_are_identical(on_sim, tmp_path):
    # the twin runs on simulated time: the same plant, noise seed and programs give the
    # same logs, byte for byte, and so the same fit, whatever the machine's load
    seed = RIG_SEEDS[0]
    _, first, first_dir = on_sim(seed)
    _, again = _on_sim(seed, out=tmp_path)
    for name in STANDARD_EXPERIMENTS:
        assert (tmp_path / f"{name}.csv").read_bytes() == \
            (first_dir / f"{name}.csv").read_bytes(), name
    assert {k: (e.value, e.se) for k, e in again.estimates.items()} == \
        {k: (e.value, e.se) for k, e in first.estimates.items()}


def test_identify_rig_refuses_a_program_that_leaves_the_stroke_before_start():
    big = {"square": ExperimentSpec("dynamic", SquareWave(amplitude=1.0, period_s=2.0), 2.0)}
    # full supply holds the paper's actuator near 25.4 mm: beyond a 22 mm trip (the
    # reference, unused open loop, peaks at 20.96 mm)
    with SimulatedRig(x0=0.0) as rig:
        with pytest.raises(ValueError, match="square.amplitude"):
            identify_rig(rig, experiments=big, run_kwargs={"x_max": 22e-3})
        assert not rig.firmware.running and rig.firmware.run_tick == 0   # never started


def test_pfpa_rig_identify_writes_files_the_host_and_the_generator_accept(tmp_path, capsys):
    out = tmp_path / "my_rig.json"
    assert main(["rig", "identify", "--port", "sim", "--seed", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "95 % interval" in printed and "true values" in printed
    truth, _ = perturbed_plant(3)
    model = load_rig_model(out)
    for name, tol in (("stiffness_scale", 0.03), ("discharge_coefficient", 0.03),
                      ("damping", 0.10)):
        assert abs(getattr(model.plant, name) / getattr(truth, name) - 1.0) < tol, name
    report = json.loads((tmp_path / "my_rig.report.json").read_text())
    assert min(v["fit_identified"] for v in report["validation"].values()) >= 90.0
    for suffix in (".report.json", ".report.md", ".report.png"):
        assert (tmp_path / f"my_rig{suffix}").stat().st_size > 0
    header = tmp_path / "model_tables.h"
    done = subprocess.run([sys.executable, str(GENERATOR), "--model", str(out), "--out",
                           str(header)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "my_rig.json" in header.read_text()


def test_identify_rig_on_fil_through_the_real_firmware_meets_the_acceptance(tmp_path):
    """One seed on the firmware in the loop (its OPEN mode), with the emulated rig's
    realistic noisy sensors (the issue's "the same on FIL"): accuracy, each true value
    within 3 standard errors, held-out fit. The fit simulates the command the valve saw
    (the PWM counts in the logs), not the programmed one. Without the noise the ADC's
    quantisation is a bias, not white noise, and the intervals do not hold
    (docs/identify.md gives both runs)."""
    require_tools("avr-gcc", "gcc", "simavr", "make", pkg_config=("simavr",))
    truth, _ = perturbed_plant(FIL_SEED)
    with FilRig(plant=truth, x0=0.0, sensors=realistic_sensors(FIL_SEED)) as rig:
        res = identify_rig(rig, out=tmp_path, run_kwargs={"p_max": PERTURBED_P_MAX})
    _assert_accepted(truth, res, intervals=True)
    # every log holds the counts the firmware wrote, within half a count of its command,
    # but for the vent end: fast PWM's lowest duty is one count, (0 + 1)/(TOP + 1), so a
    # full-vent command is applied as that count's command (issue 26, valve_pwm.duty_of)
    for name in STANDARD_EXPERIMENTS:
        cols, meta = read_log(tmp_path / f"{name}.csv")
        null, span = meta["params"]["valve_null"], meta["params"]["valve_span"]
        half = 0.5 / (span * (PWM_TOP + 1))
        floor = applied_command(0, null, span)
        assert has_counts(cols["valve_counts"]), name
        wanted = np.maximum(np.clip(cols["u"], -1, 1), floor)
        assert np.max(np.abs(cols["u_valve"] - wanted)) <= 1.1 * half, name
