"""What the identification tells its user (issue 25): every warning is a Python warning
of a named class, and bad input is refused with a message that names what is missing
(never a NaN) and hints only at parameters that exist."""
import inspect
import json
import re
import warnings

import pytest

from pfpa_blocks.ident import notes
from pfpa_blocks.ident.identify import identify_logs, read_experiment
from pfpa_blocks.ident.notes import IdentificationWarning, Notes
from pfpa_blocks.ident.simulated_logs import (STANDARD_EXPERIMENTS, ExperimentSpec,
                                              perturbed_plant, simulate_experiment_log)
from pfpa_blocks.model.params import PlantParams
from pfpa_blocks.rig import log as rig_log
from pfpa_blocks.sim.excitation import Staircase


@pytest.fixture(scope="module")
def static_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("static")
    return simulate_experiment_log(d / "static.csv", STANDARD_EXPERIMENTS["static"],
                                   PlantParams(), integrator="LSODA")


def _hinted_parameters(message: str) -> list:
    """The ``name=`` hints of a message."""
    return re.findall(r"([A-Za-z_]\w*)=", message)


def test_constant_commands_name_what_is_missing_never_nan(static_log, tmp_path):
    """A constant +0.3 log and a constant -0.6 log (the vent from an already vented
    chamber moves nothing) once gave 'discharge_coefficient=nan is outside ...'."""
    logs = [static_log]
    for name, level in (("up", 0.3), ("down", -0.6)):
        spec = ExperimentSpec("dynamic", Staircase(levels=(level,), dwell_s=(1.0,)), 1.0)
        logs.append(simulate_experiment_log(tmp_path / f"{name}.csv", spec, PlantParams(),
                                            integrator="LSODA"))
    with pytest.raises(ValueError) as info:
        identify_logs(logs)
    msg = str(info.value)
    assert "nan" not in msg.lower()
    assert "discharge_vent" in msg and "vent (u < 0)" in msg


def test_an_incomplete_log_hints_at_a_parameter_that_exists(static_log, tmp_path):
    cols_text = static_log.read_text()
    path = tmp_path / "cut.csv"
    path.write_text(cols_text)
    meta = json.loads(static_log.with_suffix(".json").read_text())
    meta.update(complete=False, reason="POS_RANGE")
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError) as info:
        read_experiment(path)
    msg = str(info.value)
    assert "incomplete (POS_RANGE)" in msg and "run it again" in msg
    hinted = _hinted_parameters(msg)
    assert hinted == ["allow_incomplete"]
    # the hint is read_log's parameter, and the message says so; identify_logs has none
    assert "allow_incomplete" in inspect.signature(rig_log.read_log).parameters
    assert "allow_incomplete" not in inspect.signature(identify_logs).parameters
    assert "read_log(" in msg


def test_every_result_warning_is_a_python_warning_of_a_named_class(tmp_path):
    """A rig whose vent branch differs, identified without a held-out log: the split
    note and the missing validation are in res.warnings and each is issued once as an
    IdentificationWarning subclass."""
    truth, _ = perturbed_plant(5)
    vent = truth.replace(discharge_coefficient=0.8 * truth.discharge_coefficient)
    paths = [simulate_experiment_log(tmp_path / f"{n}.csv", STANDARD_EXPERIMENTS[n], truth,
                                     integrator="LSODA", vent_plant=vent)
             for n in ("static", "square", "prbs")]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = identify_logs(paths)
    issued = [w for w in caught if issubclass(w.category, IdentificationWarning)]
    assert sorted(str(w.message) for w in issued) == sorted(res.warnings)
    classes = {w.category for w in issued}
    assert notes.BranchSplitWarning in classes and notes.ValidationWarning in classes
    assert all(c is not IdentificationWarning for c in classes)   # a named subclass each


def test_notes_refuse_a_category_that_is_not_an_identification_warning():
    with pytest.raises(ValueError, match="category=.*IdentificationWarning"):
        Notes().add("x", UserWarning)


def test_a_supply_that_differs_from_its_measurement_is_flagged(tmp_path):
    """The regulator drifted between the static experiment and the dynamic ones (3 %):
    the fitted supply sits far from the measured one, which the table shows beside it
    and a ConsistencyWarning names."""
    truth, _ = perturbed_plant(2)
    drifted = truth.replace(p_tank=0.97 * truth.p_tank)
    paths = [simulate_experiment_log(tmp_path / "static.csv", STANDARD_EXPERIMENTS["static"],
                                     truth, integrator="LSODA")]
    paths += [simulate_experiment_log(tmp_path / f"{n}.csv", STANDARD_EXPERIMENTS[n], drifted,
                                      integrator="LSODA") for n in ("square", "prbs", "validation")]
    with pytest.warns(notes.ConsistencyWarning, match=r"p_tank: the fit .* standard errors "
                                                      r"from the measured"):
        res = identify_logs(paths, split="never")
    est = res.estimates["p_tank"]
    assert not est.consistent and abs(est.measured_z) > 3
    assert est.measured == pytest.approx(truth.p_tank, rel=1e-3)
    row = next(ln for ln in res.table().splitlines() if ln.startswith("| p_tank | kPa |"))
    assert "**inconsistent**" in row and f"{est.measured * 1e-3:.5g}" in row
    assert all("nan" not in w.lower() for w in res.warnings)


def test_a_dead_time_at_the_search_limit_is_flagged(tmp_path):
    """Sensors 7 ticks late: the search stops at its largest candidate and says so."""
    from pfpa_blocks.control.sensing import SensorSuite
    late = SensorSuite(seed=4, estimator=None, delay_ticks=7)
    paths = [simulate_experiment_log(tmp_path / f"{n}.csv", STANDARD_EXPERIMENTS[n],
                                     PlantParams(), late, integrator="LSODA")
             for n in ("static", "square", "validation")]
    with pytest.warns(notes.DeadTimeLimitWarning, match=r"largest the search tries .*delay="):
        res = identify_logs(paths, split="never")
    assert res.delay_ticks == 5 and not res.estimates["dead_time"].identified
    assert "delay" in inspect.signature(identify_logs).parameters
