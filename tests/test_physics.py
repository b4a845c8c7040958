"""The physics, pinned against definitions that do not reuse the code under test."""
import math

import numpy as np
import pytest

from pfpa_blocks.model import physics as ph
from pfpa_blocks.model.params import PAPER_LAMBDA, PlantParams
from pfpa_blocks.model.physics import INCH

P = PlantParams()


def test_flow_constants_follow_from_gamma_and_reproduce_table2_c1():
    c1, c2, cr = ph.flow_constants(P)
    g, R = 1.4, 287.1
    assert c1 == pytest.approx(math.sqrt(g / R) * (2 / (g + 1)) ** ((g + 1) / (2 * (g - 1))))
    assert c1 == pytest.approx(0.04040, abs=5e-5)  # Table 2 -> Eq 14 with its exponent restored
    assert c2 == pytest.approx(0.1562, abs=1e-4)   # Eq 15; Table 2's 1.156 is a slip
    assert cr == pytest.approx(0.528, abs=5e-4)


def test_mass_flux_is_continuous_at_the_critical_ratio():
    _, _, cr = ph.flow_constants(P)
    pu = 441.3e3
    below = ph.mass_flux(pu, pu * cr * (1 - 1e-12), P)
    above = ph.mass_flux(pu, pu * cr * (1 + 1e-12), P)
    assert abs(above - below) / below < 1e-6


def test_choked_mass_flux_is_c1_cf_pu_over_sqrt_t():
    c1 = ph.flow_constants(P)[0]
    for pu, pd in [(441.3e3, 101.3e3), (300e3, 120e3), (441.3e3, 200e3)]:
        assert pd / pu < 0.528
        assert ph.mass_flux(pu, pd, P) == pytest.approx(c1 * P.discharge_coefficient * pu / math.sqrt(P.temperature), rel=1e-12)


def test_mass_flux_unchoked_shape_and_no_reverse_flow():
    pu = 300e3
    ratios = np.linspace(0.6, 0.999, 50)
    psi = ph.mass_flux(pu, ratios * pu, P)
    assert np.all(np.diff(psi) < 0)          # less flow as the pressures equalise
    assert ph.mass_flux(pu, pu, P) == 0.0
    assert ph.mass_flux(pu, 1.2 * pu, P) == 0.0


def test_valve_direction_logic_eq16():
    p = 2.0e5
    fill = ph.valve_mass_flow(0.5, p, P)
    vent = ph.valve_mass_flow(-0.5, p, P)
    assert fill == pytest.approx(0.5 * P.valve_area_max * ph.mass_flux(P.p_tank, p, P))
    assert vent == pytest.approx(-0.5 * P.valve_area_max * ph.mass_flux(p, P.p_atm, P))
    assert ph.valve_mass_flow(0.0, p, P) == 0.0
    # saturation: commands beyond +/-1 give the full-open flow
    assert ph.valve_mass_flow(3.0, p, P) == pytest.approx(ph.valve_mass_flow(1.0, p, P))


def test_force_is_minus_dv_dl_times_gauge_pressure():
    x = np.linspace(0.0, 0.035, 12)
    h = 1e-7
    # dV/dL by central difference of V in L (dL = -dx)
    dV_dL = (ph.volume(x - h, P) - ph.volume(x + h, P)) / (2 * h)
    p = 3.0e5
    assert np.allclose(ph.actuator_force(x, p, P), -dV_dL * (p - P.p_atm), rtol=1e-7)


def test_volume_rate_matches_finite_difference_along_motion():
    x, v, dt = 0.012, 0.05, 1e-7
    fd = (ph.volume(x + v * dt, P) - ph.volume(x - v * dt, P)) / (2 * dt)
    assert ph.volume_rate(x, v, P) == pytest.approx(fd, rel=1e-6)


def test_closed_chamber_conserves_air_mass():
    # isothermal: m = P V / (R T); with mdot = 0, d(PV)/dt = 0
    x, v, p = 0.01, 0.03, 2.2e5
    dp = ph.chamber_pressure_rate(x, v, p, 0.0, P)
    d_pv = dp * ph.volume(x, P) + p * ph.volume_rate(x, v, P)
    assert abs(d_pv) < 1e-12 * p * ph.volume(x, P)


def test_inflow_raises_pressure_by_rt_over_v():
    x, p, mdot = 0.01, 2e5, 1e-4
    dp = ph.chamber_pressure_rate(x, 0.0, p, mdot, P)
    assert dp == pytest.approx(P.gas_constant * P.temperature * mdot / ph.volume(x, P))


def test_stiffness_polynomial_is_read_in_inches():
    x = np.linspace(0.0, 0.025, 200)
    k = ph.stiffness(x, P)
    assert np.all(k > 0) and np.all(np.diff(k) < 0)  # softens smoothly, never changes sign
    # the printed mm reading changes sign twice inside the tracking range (paper-vs-package row 1)
    xm = np.linspace(4.4, 21.0, 400)
    poly_mm = sum(c * xm ** i for i, c in enumerate(PAPER_LAMBDA))
    assert np.sum(np.diff(np.sign(poly_mm)) != 0) == 2
    assert ph.stiffness(INCH, P) / P.stiffness_scale == pytest.approx(sum(PAPER_LAMBDA))


def test_spring_force_gradient_matches_finite_difference():
    x = np.linspace(0.001, 0.03, 9)
    h = 1e-8
    fd = (ph.spring_force(x + h, P) - ph.spring_force(x - h, P)) / (2 * h)
    assert np.allclose(ph.spring_force_gradient(x, P), fd, rtol=1e-6)


def test_static_map_monotonic_and_covers_trajectory_inside_supply():
    x = np.linspace(4.4e-3, 21.0e-3, 300)
    p_eq = ph.equilibrium_pressure(x, P)
    assert np.all(np.diff(p_eq) > 0)
    assert p_eq[0] > P.p_atm and p_eq[-1] < P.p_tank
    # with margin: the top of the trajectory needs well under the supply's gauge pressure
    assert (p_eq[-1] - P.p_atm) < 0.8 * (P.p_tank - P.p_atm)
    for xi in (5e-3, 12.7e-3, 20e-3):
        assert ph.equilibrium_position(ph.equilibrium_pressure(xi, P), P) == pytest.approx(xi, abs=1e-12)


def test_calibration_reaches_its_target_at_full_supply():
    assert ph.equilibrium_position(P.p_tank, P) == pytest.approx(P.stiffness_calibration_x, abs=1e-9)
    other = PlantParams(stiffness_calibration_x=0.030)
    assert other.stiffness_scale < P.stiffness_scale  # softer spring to reach further
    assert ph.equilibrium_position(other.p_tank, other) == pytest.approx(0.030, abs=1e-9)


def test_equilibrium_position_rejects_bad_pressure():
    with pytest.raises(ValueError, match=r"p=50000.0 Pa is outside the allowed range"):
        ph.equilibrium_position(50e3, P)


def test_functions_are_vectorised():
    x = np.linspace(0.0, 0.03, 7)
    p = np.full(7, 2.5e5)
    for fn in (ph.volume, ph.force_area, ph.stiffness):
        assert np.shape(fn(x, P)) == (7,)
    assert np.shape(ph.valve_mass_flow(np.linspace(-1, 1, 7), p, P)) == (7,)
    assert np.shape(ph.mass_flux(p, x * 0 + 1.5e5, P)) == (7,)


def test_the_scalar_fast_helpers_give_numpys_values_on_floats_and_arrays():
    from pfpa_blocks.model import numeric
    values = [-2.0, -0.5, 0.0, 0.3, 1.7, float("nan")]
    arr = np.array(values)
    pairs = [(numeric.clip(v, -1.0, 1.0), np.clip(v, -1.0, 1.0)) for v in values]
    pairs += [(numeric.maximum(v, 0.1), np.maximum(v, 0.1)) for v in values]
    pairs += [(numeric.sign(v), np.sign(v)) for v in values]
    pairs += [(numeric.where(v > 0, v, -v), np.where(v > 0, v, -v)) for v in values]
    with np.errstate(invalid="ignore"):
        pairs += [(numeric.sqrt(v), np.sqrt(v)) for v in values]
        pairs.append((numeric.sqrt(arr), np.sqrt(arr)))
    pairs += [(numeric.clip(arr, -1.0, 1.0), np.clip(arr, -1.0, 1.0)),
              (numeric.sign(arr), np.sign(arr)), (numeric.maximum(arr, 0.1), np.maximum(arr, 0.1))]
    for got, want in pairs:
        np.testing.assert_array_equal(np.asarray(got, float), np.asarray(want, float))
    assert type(numeric.clip(0.3, -1.0, 1.0)) is float
    assert type(numeric.as_float(np.float64(2.0))) is float
    assert numeric.as_float([1, 2]).dtype == np.float64


def test_eq6_prefactor_is_negative_so_the_model_uses_a_calibrated_scale():
    # Table 1's material fields give Eq 6's prefactor tE/(r L0) (2 - 1/nu): for any
    # nu < 0.5 it is negative, which is why k_s is calibrated instead
    for nu in (0.3, 0.49, 0.4999):
        assert ph.eq6_prefactor(P.replace(poisson_ratio=nu)) < 0.0
    thicker = P.replace(thickness=2 * P.thickness)
    assert ph.eq6_prefactor(thicker) == pytest.approx(2 * ph.eq6_prefactor(P), rel=1e-12)
