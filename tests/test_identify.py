"""Identification from simulated open-loop rig logs (pfpa_blocks.ident.identify)."""
import json
import math

import numpy as np
import pytest

from pfpa_blocks.model import physics, sensors
from pfpa_blocks.sim.excitation import PRBS, SquareWave, Staircase
from pfpa_blocks.ident.identify import (REST_WINDOW_S, IdentificationError,
                                        IdentifiabilityWarning, RestSegment, fit_dynamics,
                                        fit_stiffness_scale, identify_logs, normalised_fit,
                                        read_experiment, rest_segments, sensor_checks)
from pfpa_blocks.sim.sampled import TS_DEFAULT
from pfpa_blocks.model.params import PlantParams
from pfpa_blocks.rig.log import read_log
from pfpa_blocks.rig.model_file import load_rig_model
from pfpa_blocks.ident.simulated_logs import (PERTURBED_FIELDS, STANDARD_EXPERIMENTS,
                                              ExperimentSpec, perturbed_plant,
                                              realistic_sensors, simulate_experiment_log,
                                              simulate_identification_logs)
from pfpa_blocks.control.sensing import SensorSuite

#: Seeds of the fast acceptance test: the first three (scripts/identify_seed_study.py runs
#: 20 and reports per-parameter coverage).
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """(truth, logs, result) per seed: the simulated rig steps like the sampled loop
    (RK4); the fit uses LSODA."""
    out = {}
    for seed in SEEDS:
        truth, _ = perturbed_plant(seed)
        d = tmp_path_factory.mktemp(f"seed{seed}")
        paths = simulate_identification_logs(d, truth, seed=seed, integrator="rk4")
        out[seed] = (truth, paths, identify_logs(paths))
    return out


def _estimate(res, name):
    return res.estimates.get(name) or res.estimates["discharge_fill"]


@pytest.mark.parametrize("seed", SEEDS)
def test_accuracy_and_held_out_fit(identified, seed):
    truth, _, res = identified[seed]
    for name, tol in (("stiffness_scale", 0.03), ("discharge_coefficient", 0.03),
                      ("damping", 0.10)):
        est = _estimate(res, name)
        assert abs(est.value / getattr(truth, name) - 1.0) < tol, (name, est, truth)
    for v in res.validation.values():
        assert v["fit_identified"] >= 90.0
    assert res.validation, "the standard experiments hold one out"


def test_true_values_inside_three_standard_errors(identified):
    """The intervals are calibrated to first order: every true value lies within three
    of its standard errors (a 99.7 % interval for a calibrated estimate) in every seed.
    Whether the 95 % intervals cover the truth in 90 % of rigs, the issue's criterion,
    needs many seeds: ``scripts/identify_seed_study.py --seeds 20`` (docs/identify.md);
    three seeds cannot show it (all 12 covered has probability 0.54 even when calibrated)."""
    for seed, (truth, _, res) in identified.items():
        for name in PERTURBED_FIELDS:
            est = _estimate(res, name)
            assert est.se > 0, (seed, name, est)
            z = (getattr(truth, name) - est.value) / est.se
            assert abs(z) <= 3.0, (seed, name, z, est)


def test_identified_model_beats_the_papers_on_a_perturbed_rig(identified):
    for _, _, res in identified.values():
        for v in res.validation.values():
            assert v["fit_identified"] > v["fit_paper"]


def test_residual_is_at_the_sensor_noise_and_dead_time_found(identified):
    for truth, _, res in identified.values():
        assert 0.8 < res.residual_rms < 1.25
        assert res.delay_ticks == realistic_sensors().delay_ticks


def test_sensor_noise_estimate_matches_the_sensor_model(identified):
    _, paths, res = next(iter(identified.values()))
    expected = math.sqrt(realistic_sensors().position_noise_variance())
    assert res.sensors.sigma_x == pytest.approx(expected, rel=0.25)


def test_supply_standard_error_is_that_of_a_mean_of_quantised_readings(tmp_path):
    """Noise-free ADC: the rest mean is one reading, its error uniform over a code
    (lsb/sqrt(12), not lsb/sqrt(12)/sqrt(n)); with the realistic noise (sigma about half
    a code) the non-averaging part is negligible and the SE is the scatter's s/sqrt(n)."""
    spec = STANDARD_EXPERIMENTS["static"]
    quiet = SensorSuite(noise_volts=0.0, estimator=None)
    exact = sensor_checks([read_experiment(simulate_experiment_log(
        tmp_path / "quiet.csv", spec, PlantParams(), quiet, integrator="LSODA"))])
    assert exact.p_supply_se == pytest.approx(exact.lsb_p / math.sqrt(12.0), rel=1e-6)
    noisy = sensor_checks([read_experiment(simulate_experiment_log(
        tmp_path / "noisy.csv", spec, PlantParams(), realistic_sensors(4),
        integrator="LSODA"))])
    n = int(round(REST_WINDOW_S / TS_DEFAULT))
    naive = math.sqrt(np.mean([s.p_step ** 2 for s in rest_segments(read_experiment(
        tmp_path / "noisy.csv"))])) / math.sqrt(n)
    assert noisy.p_supply_se == pytest.approx(naive, rel=0.01)


def test_model_file_is_accepted_by_the_rig(identified, tmp_path):
    truth, _, res = identified[SEEDS[0]]
    path = res.write_model(tmp_path / "my_rig.json")
    model = load_rig_model(path)
    for name in ("stiffness_scale", "damping", "discharge_coefficient", "p_tank"):
        assert getattr(model.plant, name) == pytest.approx(getattr(res.plant, name))
    report = json.loads((tmp_path / "my_rig.report.json").read_text())
    assert {r["name"] for r in report["estimates"]} >= {"damping", "stiffness_scale"}


def test_table_and_plot(identified):
    _, _, res = identified[SEEDS[0]]
    table = res.table()
    for name in ("stiffness_scale", "damping", "p_tank", "95 % interval", "paper"):
        assert name in table
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    fig = res.plot()
    assert len(fig.axes) == 3 and len(fig.axes[1].lines) == 3


def test_a_vent_branch_that_differs_is_reported(tmp_path):
    truth, _ = perturbed_plant(5)
    vent = truth.replace(discharge_coefficient=0.8 * truth.discharge_coefficient)
    paths = simulate_identification_logs(tmp_path, truth, seed=5, integrator="LSODA",
                                         vent_plant=vent)
    res = identify_logs(paths)
    assert res.branches_differ and abs(res.branch_z) > 3
    for name, plant in (("discharge_fill", truth), ("discharge_vent", vent)):
        assert res.estimates[name].value == pytest.approx(plant.discharge_coefficient, rel=0.03)
    assert any("differ" in w for w in res.warnings)
    lo, hi = sorted((vent.discharge_coefficient, truth.discharge_coefficient))
    assert lo < res.plant.discharge_coefficient < hi       # the file's one coefficient
    for v in res.validation.values():
        assert v["fit_identified"] >= 90.0


def test_stiffness_scale_from_exact_rest_points():
    plant = PlantParams(stiffness_scale=700.0)
    rest = []
    for p in np.linspace(150e3, 430e3, 6):
        x = physics.equilibrium_position(p, plant)
        rest.append(RestSegment(0.0, x, p, 0.0, 0.0, 1))
    ks, se = fit_stiffness_scale(rest, PlantParams())
    assert ks == pytest.approx(700.0, rel=1e-9) and se < 1e-6


def test_normalised_fit_definition():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert normalised_fit(y, y) == 100.0
    assert normalised_fit(y, np.full(4, y.mean())) == pytest.approx(0.0)


@pytest.fixture(scope="module")
def static_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("static")
    return simulate_experiment_log(d / "static.csv", STANDARD_EXPERIMENTS["static"],
                                   PlantParams(), integrator="LSODA")


def test_no_vent_branch_data_is_named(static_log, tmp_path):
    fill_only = ExperimentSpec("dynamic", SquareWave(amplitude=0.3, period_s=1.0, offset=0.5),
                               1.0)
    dyn = simulate_experiment_log(tmp_path / "dyn.csv", fill_only, PlantParams(),
                                  integrator="LSODA")
    with pytest.raises(ValueError, match="no vent-branch data"):
        identify_logs([static_log, dyn])


def test_missing_experiments_are_named(static_log, tmp_path):
    with pytest.raises(ValueError, match="no dynamic experiment"):
        identify_logs([static_log])
    no_fill = ExperimentSpec("static", Staircase(levels=(-1.0, 0.3, 0.0), dwell_s=(0.3, 0.05, 0.3)),
                             0.65)
    path = simulate_experiment_log(tmp_path / "s.csv", no_fill, PlantParams(), integrator="LSODA")
    with pytest.raises(ValueError, match="no supply-pressure data"):
        sensor_checks([read_experiment(path)])


def test_a_fit_that_does_not_converge_says_so(static_log, tmp_path):
    spec = ExperimentSpec("dynamic", PRBS(amplitude=0.6, bit_period_s=0.04), 0.6)
    dyn = read_experiment(simulate_experiment_log(tmp_path / "d.csv", spec, PlantParams(),
                                                  integrator="LSODA"))
    sc = sensor_checks([read_experiment(static_log)])
    start = PlantParams(damping=300.0, discharge_coefficient=0.2)
    with pytest.raises(IdentificationError, match=r"did not converge.*residual rms"):
        fit_dynamics([dyn], start, sc.sigma_x, sc.sigma_p, 1e-4, delay=1, max_nfev=2)


def test_a_parameter_the_data_do_not_determine_is_flagged(tmp_path):
    # sensors 200 times noisier than the rig's and 0.4 s of excitation: the damping's
    # effect (the position lagging the pressure by ~c/k) drowns
    noisy = SensorSuite(noise_volts=0.5, estimator=None)
    st = simulate_experiment_log(tmp_path / "static.csv", STANDARD_EXPERIMENTS["static"],
                                 PlantParams(), noisy, integrator="LSODA")
    dyn = simulate_experiment_log(tmp_path / "dyn.csv",
                                  ExperimentSpec("dynamic", SquareWave(0.3, 0.4), 0.4),
                                  PlantParams(), noisy, integrator="LSODA")
    with pytest.warns(IdentifiabilityWarning, match="damping is not identified"):
        res = identify_logs([st, dyn], split="never")
    assert not res.estimates["damping"].identified
    assert "| damping | N s/m |" in res.table() and "NO |" in res.table()


def test_logs_with_missing_ticks_or_no_role_are_refused(static_log, tmp_path):
    cols, meta = read_log(static_log)
    lines = static_log.read_text().splitlines()
    gap = tmp_path / "gap.csv"
    gap.write_text("\n".join(lines[:100] + lines[101:]) + "\n")
    (tmp_path / "gap.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="not consecutive"):
        read_experiment(gap)
    # frames lost right after START: consecutive rows that start at run tick 3
    late = tmp_path / "late.csv"
    late.write_text("\n".join(lines[:1] + lines[4:]) + "\n")
    (tmp_path / "late.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="first 3 ticks are missing"):
        read_experiment(late)
    meta.pop("identify_role")
    (tmp_path / "gap.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="identify_role"):
        read_experiment(gap)


def test_simulated_log_refuses_an_excitation_leaving_the_stroke(tmp_path):
    spec = ExperimentSpec("dynamic", SquareWave(amplitude=1.0, period_s=2.0), 1.0)
    with pytest.raises(ValueError, match="square.amplitude"):
        simulate_experiment_log(tmp_path / "x.csv", spec, PlantParams(), x_limit=20e-3)
    assert not (tmp_path / "x.csv").exists()


def test_perturbed_plant_stays_within_its_spread():
    base = PlantParams()
    for seed in range(5):
        plant, mult = perturbed_plant(seed)
        for name in PERTURBED_FIELDS:
            assert 0.75 <= mult[name] <= 1.25
            assert getattr(plant, name) == pytest.approx(getattr(base, name) * mult[name])
    with pytest.raises(ValueError, match="spread"):
        perturbed_plant(0, spread=0.9)


def test_cli_identify_writes_a_model_file_the_firmware_generator_accepts(identified, tmp_path,
                                                                        capsys):
    import subprocess
    import sys
    from pathlib import Path

    from pfpa_blocks.cli import main

    _, paths, _ = identified[SEEDS[0]]
    out = tmp_path / "my_rig.json"
    assert main(["identify", *map(str, paths), "--out", str(out)]) == 0
    assert "95 % interval" in capsys.readouterr().out
    assert load_rig_model(out).plant.damping > 0
    gen = Path(__file__).resolve().parents[1] / "firmware" / "tools" / "gen_model_tables.py"
    header = tmp_path / "model_tables.h"
    done = subprocess.run([sys.executable, str(gen), "--model", str(out), "--out", str(header)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "my_rig.json" in header.read_text()


def test_cli_identify_without_logs_is_bad_input(capsys):
    from pfpa_blocks.cli import main

    assert main(["identify"]) == 2
    assert "logs" in capsys.readouterr().err


def test_the_shared_refit_keeps_its_priors_on_the_measured_values(identified):
    """When the branches agree, the default fit (split first, then one shared coefficient
    from there) must land where a shared fit from the start does: the same objective,
    whose priors are centred on the rest mean and the static map, not on the split fit's
    estimates (that would count the dynamic data twice)."""
    worst = 0.0
    for seed in SEEDS:
        _, paths, res = identified[seed]
        assert not res.branches_differ, seed
        shared = identify_logs(paths, split="never")
        for name in PERTURBED_FIELDS:
            a, b = res.estimates[name], shared.estimates[name]
            worst = max(worst, abs(a.value - b.value) / b.se)
            assert a.se == pytest.approx(b.se, rel=0.02), (seed, name)
    assert worst < 0.2
