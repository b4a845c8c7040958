"""The plant driven open loop (pfpa_blocks.sim.openloop)."""
import numpy as np
import pytest

from pfpa_blocks.model import physics
from pfpa_blocks.sim.excitation import PRBS, Staircase
from pfpa_blocks.sim.openloop import simulate_open_loop
from pfpa_blocks.model.params import PlantParams


def test_rk4_and_lsoda_agree_on_a_prbs():
    u = PRBS(amplitude=0.6, bit_period_s=0.04).commands(600)
    a = simulate_open_loop(u, PlantParams())
    b = simulate_open_loop(u, PlantParams(), integrator="LSODA")
    assert np.max(np.abs(a.x - b.x)) < 1e-7          # m
    assert np.max(np.abs(a.p - b.p)) < 1.0           # Pa
    assert np.ptp(a.x) > 2e-3                        # it moved


def test_a_sealed_chamber_comes_to_rest_on_the_static_map():
    # fill briefly, then hold the valve closed: the rest is an equilibrium of Eq 5
    u = Staircase(levels=(1.0, 0.0), dwell_s=(0.1, 0.5)).commands(600)
    run = simulate_open_loop(u, PlantParams(), integrator="LSODA")
    x_end, p_end = run.x[-1], run.p[-1]
    assert abs(run.v[-1]) < 1e-6
    assert physics.equilibrium_position(p_end, PlantParams()) == pytest.approx(x_end, rel=1e-5)


def test_vent_plant_changes_only_venting():
    plant = PlantParams()
    slow_vent = plant.replace(discharge_coefficient=0.5 * plant.discharge_coefficient)
    fill = np.ones(200)
    a = simulate_open_loop(fill, plant, integrator="LSODA")
    b = simulate_open_loop(fill, plant, vent_plant=slow_vent, integrator="LSODA")
    assert np.array_equal(a.p, b.p)
    vent = np.r_[np.ones(200), -np.ones(200)]
    a = simulate_open_loop(vent, plant, integrator="LSODA")
    b = simulate_open_loop(vent, plant, vent_plant=slow_vent, integrator="LSODA")
    assert b.p[-1] > a.p[-1] + 10e3                  # vents more slowly


def test_unknown_integrator_is_refused():
    with pytest.raises(ValueError, match="integrator='euler'"):
        simulate_open_loop(np.zeros(3), PlantParams(), integrator="euler")
