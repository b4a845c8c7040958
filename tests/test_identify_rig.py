"""Closing the loop: an identified rig model file drives SMC/PIDSMC on the emulated rig and,
compiled into the firmware's tables, on the firmware in the loop."""
import dataclasses
import json

import pytest

from conftest import require_tools
from pfpa_blocks.identify import MODEL_FILE_FIELDS, identify_logs
from pfpa_blocks.params import PlantParams
from pfpa_blocks.rig.model_file import RigModel, load_rig_model, write_rig_model
from pfpa_blocks.rig.serial_rig import RigError
from pfpa_blocks.rig.tracking import (compare_models, fil_rig_for, simulated_rig_for,
                                      tracking_metrics)
from pfpa_blocks.rig.fil import FilRig
from pfpa_blocks.simulated_logs import perturbed_plant, simulate_identification_logs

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
