"""Every validation rule of the parameter objects, with its message."""
import math

import pytest

from pfpa_blocks.model import physics
from pfpa_blocks.model.params import (FilterParams, PIDSMCGains, PlantParams, SMCGains,
                                      Trajectory)

POSITIVE_PLANT_FIELDS = ["mass", "damping", "length0", "fiber_length", "turns", "radius",
                         "thickness", "youngs_modulus", "p_atm", "gas_constant",
                         "temperature", "valve_area_max"]


@pytest.mark.parametrize("name", POSITIVE_PLANT_FIELDS)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_or_non_finite_plant_value_is_rejected(name, bad):
    with pytest.raises(ValueError, match=rf"{name}=.*allowed range"):
        PlantParams(**{name: bad})


@pytest.mark.parametrize("nu", [0.0, 0.5, -0.1, 0.7])
def test_poisson_ratio_outside_open_interval(nu):
    with pytest.raises(ValueError, match=r"poisson_ratio=.*\(0, 0\.5\)"):
        PlantParams(poisson_ratio=nu)


@pytest.mark.parametrize("L0", [0.1519 / math.sqrt(3) - 1e-4, 0.1519, 0.2])
def test_length0_outside_geometry(L0):
    with pytest.raises(ValueError, match=r"length0=.*allowed range \(0\.087"):
        PlantParams(length0=L0)


@pytest.mark.parametrize("p_tank", [101.3e3, 50e3])
def test_tank_pressure_not_above_atmosphere(p_tank):
    with pytest.raises(ValueError, match=r"p_tank=.*allowed range \(101300"):
        PlantParams(p_tank=p_tank)


def test_discharge_coefficient_and_gamma_ranges():
    with pytest.raises(ValueError, match=r"discharge_coefficient=1\.5.*\(0, 1\]"):
        PlantParams(discharge_coefficient=1.5)
    with pytest.raises(ValueError, match=r"gamma=1\.0.*\(1, inf\)"):
        PlantParams(gamma=1.0)


def test_stiffness_scale_must_be_positive_and_poly_has_five_terms():
    with pytest.raises(ValueError, match=r"stiffness_scale=-5"):
        PlantParams(stiffness_scale=-5.0)
    with pytest.raises(ValueError, match=r"stiffness_poly=.*5 finite"):
        PlantParams(stiffness_poly=(1.0, 2.0))


def test_calibration_position_inside_stroke():
    with pytest.raises(ValueError, match=r"stiffness_calibration_x=0\.05"):
        PlantParams(stiffness_calibration_x=0.05)


@pytest.mark.parametrize("field,bad,pattern", [
    ("lam", 0.0, r"lam=0\.0.*\(0, inf\)"),
    ("eta", -1.0, r"eta=-1\.0.*\[0, inf\)"),
    ("phi", 0.0, r"phi=0\.0"),
    ("kp", math.nan, r"kp=nan"),
])
def test_smc_gains(field, bad, pattern):
    with pytest.raises(ValueError, match=pattern):
        SMCGains(**{field: bad})


@pytest.mark.parametrize("field", ["ki", "kd"])
def test_pidsmc_gains_non_negative(field):
    with pytest.raises(ValueError, match=rf"{field}=-0\.1.*\[0, inf\)"):
        PIDSMCGains(**{field: -0.1})


def test_filter_params():
    with pytest.raises(ValueError, match=r"cutoff_hz=0"):
        FilterParams(cutoff_hz=0)
    with pytest.raises(ValueError, match=r"order=5.*1\.\.4"):
        FilterParams(order=5)


@pytest.mark.parametrize("field,bad", [("freq_hz", 0.0), ("freq_hz", 25.0),
                                       ("amplitude", -1e-3), ("offset", math.inf)])
def test_trajectory_fields(field, bad):
    with pytest.raises(ValueError, match=rf"{field}="):
        Trajectory(**{field: bad})


def test_trajectory_leaving_stroke_is_rejected_with_the_range():
    plant = PlantParams()
    reach = physics.equilibrium_position(plant.p_tank, plant)  # rest at full supply
    assert reach < plant.x_max
    with pytest.raises(ValueError, match=rf"leaves the reachable stroke \[0\.000, "
                                         rf"{reach * 1e3:.3f}\] mm"):
        Trajectory(offset=0.035, amplitude=0.01).check_stroke(plant)
    with pytest.raises(ValueError, match=r"from -2\.000 mm"):
        Trajectory(offset=0.003, amplitude=0.005).check_stroke(plant)
    Trajectory().check_stroke(plant)  # the paper's trajectory fits: must not raise


def test_a_trajectory_inside_the_geometry_but_beyond_the_supply_is_refused():
    plant = PlantParams()
    lo, hi = physics.reachable_stroke(plant)
    ten_to_34 = Trajectory(offset=0.022, amplitude=0.012)
    assert ten_to_34.x_high < plant.x_max  # inside the geometric stroke ...
    with pytest.raises(ValueError, match=r"from 10\.000 mm to 34\.000 mm .*reachable stroke "
                                         rf"\[0\.000, {hi * 1e3:.3f}\]"):
        ten_to_34.check_stroke(plant)  # ... but above what the tank can hold
    # a softer spring (calibrated to rest at 36 mm at full supply) reaches it
    Trajectory(offset=0.022, amplitude=0.012).check_stroke(
        plant.replace(stiffness_calibration_x=0.036))


def test_defaults_are_the_papers_tables_in_si():
    p = PlantParams()
    # Table 1/2 values converted by hand: 0.44 N-s/mm, 127 mm, 151.9 mm, 441.3 kPa, 5.161 mm^2
    assert p.damping == pytest.approx(0.44 * 1000)
    assert p.length0 == pytest.approx(127e-3)
    assert p.fiber_length == pytest.approx(151.9e-3)
    assert p.p_tank == pytest.approx(441.3e3)
    assert p.valve_area_max == pytest.approx(5.161e-6)
    g = SMCGains()
    assert g.phi == pytest.approx(0.254e-3) and g.eta == pytest.approx(1270e-3)


def test_replace_keeps_calibrated_scale_and_revalidates():
    p = PlantParams()
    q = p.replace(damping=500.0)
    assert q.stiffness_scale == p.stiffness_scale and q.damping == 500.0
    with pytest.raises(ValueError, match="mass="):
        p.replace(mass=-1.0)


def test_replace_recalibrates_the_stiffness_like_the_constructor():
    via_replace = PlantParams().replace(stiffness_calibration_x=0.030)
    direct = PlantParams(stiffness_calibration_x=0.030)
    assert via_replace.stiffness_scale == direct.stiffness_scale
    assert via_replace.stiffness_scale != PlantParams().stiffness_scale
    assert via_replace == direct
    # the muscle then rests at the calibration position at full supply
    assert physics.equilibrium_position(via_replace.p_tank, via_replace) == pytest.approx(
        0.030, abs=1e-9)


def test_a_given_stiffness_scale_is_kept_by_replace_and_not_recalibrated():
    given = PlantParams(stiffness_scale=500.0)
    assert given.stiffness_scale == 500.0
    assert given.replace(stiffness_calibration_x=0.030).stiffness_scale == 500.0
    assert given.replace(damping=1.0).stiffness_scale == 500.0
    # the calibrated value is derived, not an input: the default field is still None
    assert PlantParams.__dataclass_fields__["stiffness_scale"].default is None


def test_discharge_coefficient_is_table2_and_kp_is_one_for_a_normalised_command():
    # paper-vs-package: C_f from Table 2 (0.2800), not the text's 0.2939; K_p = 1, not 1e-9
    assert PlantParams().discharge_coefficient == pytest.approx(0.28)
    assert SMCGains().kp == 1.0 and SMCGains().lam == 125.0


def test_a_calibrated_plant_survives_pickling_and_copying():
    import copy
    import pickle
    soft = PlantParams(stiffness_calibration_x=0.030)
    for clone in (pickle.loads(pickle.dumps(soft)), copy.deepcopy(soft)):
        assert clone == soft and clone.stiffness_scale == soft.stiffness_scale
        # still recalibrates on replace, like the original
        assert clone.replace(stiffness_calibration_x=physics.INCH).stiffness_scale == \
            PlantParams().stiffness_scale

