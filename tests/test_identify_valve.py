"""The valve identified, the residual analysis, the pre-START check's plant (issue 25)."""
import json

import numpy as np
import pytest

from pfpa_blocks.ident import notes
from pfpa_blocks.ident.identify import identify_logs
from pfpa_blocks.ident.identify_rig import run_experiments
from pfpa_blocks.ident.residuals import analyse_series, residual_analysis
from pfpa_blocks.ident.simulated_logs import (STANDARD_EXPERIMENTS, perturbed_plant,
                                              perturbed_valve, simulate_experiment_log,
                                              simulate_identification_logs)
from pfpa_blocks.model.params import PlantParams
from pfpa_blocks.model.valve import SecondOrderSpool, ValveDynamics
from pfpa_blocks.rig.model_file import RigModel, load_rig_model, write_rig_model
from pfpa_blocks.sim import kernels
from pfpa_blocks.sim.openloop import simulate_open_loop

needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")


@needs_numba
def test_the_compiled_open_loop_is_the_python_rk4_with_a_spool():
    plant, _ = perturbed_plant(3)
    vent = plant.replace(discharge_coefficient=0.9 * plant.discharge_coefficient)
    spec = STANDARD_EXPERIMENTS["prbs"]
    u = spec.program.commands(int(round(spec.duration_s / 1e-3)) + 1, 1e-3)
    for valve in (None, ValveDynamics(3e-3, 0.04), ValveDynamics(0.0, 0.04)):
        a = simulate_open_loop(u, plant, x0=0.0, p0=plant.p_atm, vent_plant=vent,
                               integrator="compiled", valve=valve, substeps=4)
        b = simulate_open_loop(u, plant, x0=0.0, p0=plant.p_atm, vent_plant=vent,
                               integrator="rk4", valve=valve, substeps=4)
        np.testing.assert_allclose(a.p, b.p, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="SecondOrderSpool needs integrator='rk4' or 'LSODA'"):
        simulate_open_loop(u, plant, integrator="compiled", valve=SecondOrderSpool())


def test_a_spool_lag_delays_the_pressure_and_a_dead_band_stops_small_commands():
    plant = PlantParams()
    u = np.r_[np.full(10, -1.0), np.full(200, 0.5)]
    ideal = simulate_open_loop(u, plant, p0=plant.p_atm, integrator="rk4")
    lag = simulate_open_loop(u, plant, p0=plant.p_atm, integrator="rk4",
                             valve=ValveDynamics(5e-3, 0.0))
    assert np.all(lag.p[11:60] < ideal.p[11:60])
    small = np.full(200, 0.04)
    closed = simulate_open_loop(small, plant, p0=plant.p_atm, integrator="rk4",
                                valve=ValveDynamics(0.0, 0.05))
    assert np.all(closed.p == plant.p_atm)


def test_the_rig_model_file_carries_the_valve(tmp_path):
    model = RigModel(plant=PlantParams(damping=300.0), valve=ValveDynamics(4e-3, 0.03))
    path = write_rig_model(tmp_path / "rig.json", model, fields=("damping",))
    data = json.loads(path.read_text())
    assert data["valve_tau"] == 4e-3 and data["valve_deadband"] == 0.03
    back = load_rig_model(path)
    assert back.valve == model.valve and back.plant.damping == 300.0
    assert load_rig_model(write_rig_model(tmp_path / "ideal.json", RigModel())).valve is None
    data.pop("valve_deadband")
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"\['valve_tau'\] without \['valve_deadband'\]"):
        load_rig_model(path)
    data.update(valve_tau=-1.0, valve_deadband=0.03)
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="valve: tau=-1.0 is outside the allowed range"):
        load_rig_model(path)


def test_the_compiled_kernel_refuses_a_second_order_spool_by_name():
    from pfpa_blocks.sim.sampled import simulate_sampled
    res = simulate_sampled("smc", valve=SecondOrderSpool(), duration=0.05)
    assert res.kernel == "python" and "SecondOrderSpool is not compiled" in res.kernel_reason


def test_the_structure_test_accepts_white_residuals_and_rejects_correlated_ones():
    rng = np.random.default_rng(7)
    n = 2000
    u = np.sign(np.sin(np.arange(n) * 2 * np.pi / 500))
    white = rng.standard_normal(n)
    ok = residual_analysis([("white", white, u)])
    assert not ok.rejected and "accepted" in ok.summary()
    ar = np.zeros(n)
    for k in range(1, n):
        ar[k] = 0.5 * ar[k - 1] + white[k]
    bad = residual_analysis([("ar", ar, u)])
    assert bad.rejected and ("ar", "autocorrelation") in [f[:2] for f in bad.failures]
    assert 2 <= bad.correlation_length() <= 20
    # a residual that follows the command two ticks late: the cross-correlation rejects
    follows = white + 0.2 * np.r_[0.0, 0.0, u[:-2]]
    cross = residual_analysis([("u", follows, u)])
    assert "cross-correlation with the command" in [f[1] for f in cross.failures]
    s = cross.series[0]
    assert abs(s.crosscorr[list(s.cross_lags).index(2)]) > s.bound
    with pytest.raises(ValueError, match="e has 10 samples and u 9"):
        analyse_series("bad", np.zeros(10), np.zeros(9))
    with pytest.raises(ValueError, match="alpha=2 is outside the allowed range"):
        residual_analysis([("white", white, u)], alpha=2)


@pytest.fixture(scope="module")
def valve_rig(tmp_path_factory):
    """A perturbed plant with a drawn valve, its standard logs and the identification."""
    truth, _ = perturbed_plant(11)
    valve = perturbed_valve(11)
    d = tmp_path_factory.mktemp("valve")
    integrator = "compiled" if kernels.available() else "LSODA"
    paths = simulate_identification_logs(d, truth, seed=11, integrator=integrator, valve=valve)
    return truth, valve, identify_logs(paths, valve="fit")


def test_the_valve_is_identified(valve_rig):
    truth, valve, res = valve_rig
    lag, band = res.estimates["spool_lag"], res.estimates["deadband"]
    assert abs(lag.value / valve.tau - 1.0) < 0.2 and abs(band.value - valve.deadband) < 0.01
    assert lag.identified and band.identified
    assert res.valve == ValveDynamics(lag.value, band.value)
    assert not res.residual_analysis.rejected
    for name, true in (("spool_lag", valve.tau), ("deadband", valve.deadband)):
        e = res.estimates[name]
        assert abs(e.value - true) <= 3 * e.se, (name, e, true)
    row = next(ln for ln in res.table().splitlines() if ln.startswith("| spool_lag | ms |"))
    assert f"{lag.value * 1e3:.5g}" in row
    assert res.model.valve == res.valve


def test_a_spool_the_model_lacks_is_rejected_and_marked(tmp_path):
    truth, _ = perturbed_plant(12)
    spool = SecondOrderSpool(tau=4e-3, zeta=0.3, deadband=0.04)
    paths = [simulate_experiment_log(tmp_path / f"{n}.csv", STANDARD_EXPERIMENTS[n], truth,
                                     integrator="LSODA", valve=spool)
             for n in ("static", "square", "null", "fast")]
    with pytest.warns(notes.ModelStructureWarning, match="model structure rejected"):
        res = identify_logs(paths, split="never", valve="fit")
    assert res.residual_analysis.rejected
    assert all(e.structure_rejected and not e.identified
               for n, e in res.estimates.items() if n != "dead_time")
    assert "NO: model structure rejected" in res.table()
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    fig = res.residual_analysis.plot()
    assert len(fig.axes) == 2 * len(res.residual_analysis.series)


class _FakeRig:
    """Records the plant each run's pre-START check gets; writes simulated logs; refuses
    the experiment named ``refuse`` as the pre-START check would."""

    def __init__(self, truth, refuse=None):
        self.truth, self.refuse, self.plants = truth, refuse, {}

    def run(self, controller, excitation, duration, out, rest_s, meta, plant=None, **kw):
        name = meta["experiment"]
        self.plants[name] = plant
        if name == self.refuse:
            raise ValueError("square.amplitude=0.6 would leave the stroke (x_max)")
        spec = STANDARD_EXPERIMENTS[name]
        simulate_experiment_log(out, spec, self.truth, name=name, integrator="LSODA")


def test_the_pre_start_check_runs_on_the_first_static_map(tmp_path):
    truth = PlantParams().replace(stiffness_scale=0.8 * PlantParams().stiffness_scale)
    rig = _FakeRig(truth)
    exps = {n: STANDARD_EXPERIMENTS[n] for n in ("static", "square")}
    run_experiments(rig, tmp_path, exps)
    assert rig.plants["static"] is None                     # the paper's, nothing measured
    first = rig.plants["square"]
    assert first.stiffness_scale == pytest.approx(truth.stiffness_scale, rel=0.01)
    assert first.p_tank == pytest.approx(truth.p_tank, rel=0.01)


def test_a_refused_experiment_names_the_plant_it_was_checked_on(tmp_path):
    exps = {n: STANDARD_EXPERIMENTS[n] for n in ("static", "square")}
    with pytest.raises(ValueError, match=r"'square' refused before START, simulated on this "
                                         r"rig's first static map.*run_kwargs="):
        run_experiments(_FakeRig(PlantParams(), refuse="square"), tmp_path / "a", exps)
    mine = PlantParams(damping=300.0)
    with pytest.raises(ValueError, match=r"simulated on the plant passed as "
                                         r"run_kwargs\['plant'\]"):
        run_experiments(_FakeRig(PlantParams(), refuse="square"), tmp_path / "b", exps,
                        run_kwargs={"plant": mine})


def test_the_emulated_rig_steps_a_second_order_spool_as_the_open_loop_does():
    """The emulator's option for a dynamic the model lacks (``SimulatedRig(valve=
    SecondOrderSpool(...))``): its plant ticker, after the vent before START, gives the
    open-loop simulation's states (the same RK4, 4 substeps)."""
    from pfpa_blocks.rig._sampled_adapter import PlantTicker
    plant = PlantParams()
    spool = SecondOrderSpool(4e-3, 0.3, 0.04)
    u = STANDARD_EXPERIMENTS["square"].program.commands(801, 1e-3)
    ticker = PlantTicker(plant, spool, substeps=4)
    ticker.reset(0.0)
    for _ in range(1000):
        ticker.advance(-1.0)
    xs, ps = [ticker.x], [ticker.p]
    for k in range(800):
        ticker.advance(float(u[k]))
        xs.append(ticker.x)
        ps.append(ticker.p)
    run = simulate_open_loop(u, plant, x0=0.0, p0=plant.p_atm, integrator="rk4", substeps=4,
                             valve=spool)
    assert ticker.labels[:2] == ["valve_spool", "valve_spool_rate"]
    np.testing.assert_allclose(xs, run.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ps, run.p, rtol=1e-12, atol=1e-6)
