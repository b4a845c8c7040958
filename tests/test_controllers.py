"""The SMC law, derived again numerically: the closed loop must obey its reaching law."""
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.model import physics as ph
from pfpa_blocks.control.controllers import (integral_for_zero_surface, sliding_surface,
                                             smc_law, smc_terms)

P = pb.PlantParams()


def third_derivative_of_x(x, v, p, u, params):
    """x''' by a directional finite difference of the plant's own acceleration.

    This uses only physics.acceleration and physics.plant_derivatives (the plant), not
    smc_terms (the controller's model), so it checks the derivation of f and g."""
    mdot = ph.valve_mass_flow(u, p, params)
    dx, dv, dp = ph.plant_derivatives(x, v, p, mdot, params)
    h = 1e-7
    ap = ph.acceleration(x + h * dx, v + h * dv, p + h * dp, params)
    am = ph.acceleration(x - h * dx, v - h * dv, p - h * dp, params)
    return (ap - am) / (2 * h)


@pytest.mark.parametrize("seed", range(3))
def test_law_makes_x_triple_dot_what_the_surface_needs(seed):
    """At random states inside the valve's authority, x''' = f + g A_v holds pointwise."""
    rng = np.random.default_rng(seed)
    for _ in range(20):
        x = rng.uniform(0.005, 0.02)
        v = rng.uniform(-0.05, 0.05)
        p = ph.equilibrium_pressure(x, P) + rng.uniform(-2e4, 2e4)
        a = float(ph.acceleration(x, v, p, P))
        u = rng.uniform(-1, 1)
        f, g_fill, g_vent = smc_terms(x, v, a, p, P)
        g = g_fill if u >= 0 else g_vent
        expected = third_derivative_of_x(x, v, p, u, P)
        assert f + g * u * P.valve_area_max == pytest.approx(expected, rel=1e-5, abs=1e-3)


def test_sliding_dynamics_reaching_law_along_a_trajectory():
    """Exact model, no filter, no saturation: s' = -eta sat(s/phi) and s enters and
    stays in the boundary layer |s| <= phi."""
    gains = pb.SMCGains()
    loop = pb.closed_loop("smc", filter_params=None, gains=gains)
    X0 = pb.initial_state(loop)
    i_int = loop.state_labels.index("smc_int_e")
    s0 = 5 * gains.phi
    X0[i_int] += s0 / gains.lam ** 3   # start off the surface: s(0) = 5 phi
    res = pb.simulate(loop, duration=0.05, dt=1e-4, initial=X0, rtol=1e-10, atol_scale=1e-10)
    x, v, p, u, s = res["x"], res["v"], res["p"], res["u"], res["s"]
    assert np.max(np.abs(u)) < 1.0, "the test needs the valve unsaturated"
    assert s[0] == pytest.approx(s0, rel=1e-6)
    # s' from the plant: e''' + 3 lam e'' + 3 lam^2 e' + lam^3 e
    lam = gains.lam
    e = x - res["xd"]
    e1 = v - res["xd_dot"]
    e2 = res["a"] - res["xd_ddot"]
    e3 = np.array([third_derivative_of_x(*z, P) for z in zip(x, v, p, u)]) - res["xd_dddot"]
    s_dot = e3 + 3 * lam * e2 + 3 * lam ** 2 * e1 + lam ** 3 * e
    target = -gains.eta * np.clip(s / gains.phi, -1, 1)
    assert np.max(np.abs(s_dot - target)) < 1e-3 * gains.eta
    # reaching at rate eta: |s| falls to phi in (s0 - phi)/eta, then stays inside
    t_reach = (s0 - gains.phi) / gains.eta
    inside = res.time > t_reach * 1.05
    assert np.all(np.abs(s[inside]) <= gains.phi * 1.001)
    assert np.all(np.abs(s[res.time < t_reach * 0.95]) > gains.phi)


def test_initial_integral_puts_the_surface_at_zero():
    lam = 125.0
    e, e1, e2 = 1e-3, -0.05, 0.3
    i0 = integral_for_zero_surface(e, e1, e2, lam)
    assert sliding_surface(e, e1, e2, i0, lam) == pytest.approx(0.0, abs=1e-12)


def test_law_picks_the_vent_branch_for_negative_demand():
    x, v, a = 0.0127, 0.0, 0.0
    p = float(ph.equilibrium_pressure(x, P))
    g = pb.SMCGains()
    up, _ = smc_law(x, v, a, p, x, 0, 0, 1.0, 0.0, P, g)     # x_d''' > 0: fill
    down, _ = smc_law(x, v, a, p, x, 0, 0, -1.0, 0.0, P, g)  # x_d''' < 0: vent
    _, g_fill, g_vent = smc_terms(x, v, a, p, P)
    assert up > 0 > down
    assert up * g_fill == pytest.approx(-down * g_vent, rel=1e-9)   # same |A_v g|


def test_law_without_authority_asks_for_full_opening():
    x = 0.0127
    g = pb.SMCGains()
    u, _ = smc_law(x, 0.0, 0.0, P.p_tank, x, 0, 0, 1.0, 0.0, P, g)  # chamber at tank pressure
    assert u == 1.0
    u, _ = smc_law(x, 0.0, 0.0, P.p_atm, x, 0, 0, -1.0, 0.0, P, g)  # chamber at atmosphere
    assert u == -1.0


def test_law_output_is_clipped_to_the_valve_range_before_the_filter():
    """A demand beyond the valve must not wind up the command filter: the law's output
    stays in [-1, 1] even where N/g is huge (venting close to atmospheric pressure)."""
    rng = np.random.default_rng(7)
    g = pb.SMCGains()
    x = rng.uniform(0.004, 0.021, 500)
    p = P.p_atm + rng.uniform(1.0, 3e5, 500)
    xd3 = rng.uniform(-2e5, 2e5, 500)  # [m/s^3]: about +/-5x the full-opening demand
    u, _ = smc_law(x, 0.0, 0.0, p, x, 0, 0, xd3, 0.0, P, g)
    assert np.all(np.abs(u) <= 1.0)
    assert np.any(u == 1.0) and np.any(u == -1.0)
    # and inside the range the law is the unclipped N/g
    inside = np.abs(u) < 1.0
    f, g_fill, g_vent = smc_terms(x, 0.0, 0.0, p, P)
    num = xd3 - f - g.eta * np.clip(0.0 / g.phi, -1, 1)
    gg = np.where(num >= 0, g_fill, g_vent)
    assert np.allclose(u[inside], (num / gg / P.valve_area_max)[inside], rtol=1e-12)


def test_controller_uses_its_own_model_copy():
    softer = P.replace(stiffness_scale=P.stiffness_scale * 0.8)
    res_a = pb.simulate(pb.closed_loop("smc"), duration=0.4)
    res_b = pb.simulate(pb.closed_loop("smc", model=softer), duration=0.4)
    loop_b = pb.closed_loop("smc", model=softer)
    assert loop_b.pfpa.plant is not loop_b.pfpa.model
    assert np.max(np.abs(res_a["u"] - res_b["u"])) > 1e-3


def test_pidsmc_with_zero_ki_kd_is_smc():
    gains = pb.PIDSMCGains(ki=0.0, kd=0.0)
    tight = dict(duration=0.3, rtol=1e-10, atol_scale=1e-10)
    a = pb.simulate(pb.closed_loop("pidsmc", gains=gains), **tight)
    b = pb.simulate(pb.closed_loop("smc", gains=pb.SMCGains()), **tight)
    assert np.max(np.abs(a["x"] - b["x"])) < 1e-9  # same loop up to solver tolerance


def test_pid_action_block_is_eq30_after_the_filter():
    act = pb.pid_action(pb.PIDSMCGains(ki=2.0, kd=0.5))
    y = act.output(0.0, np.array([0.3]), np.array([0.1, -0.4]))
    assert y[0] == pytest.approx(0.1 + 2.0 * 0.3 + 0.5 * -0.4)
