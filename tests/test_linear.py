"""Operating points, the two linearisations, the stroke analysis and linear vs nonlinear."""
import io
import json
import math
import re
from contextlib import redirect_stderr, redirect_stdout

import control as ct
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim import analysis
from pfpa_blocks import cli
from pfpa_blocks.control import linear
from pfpa_blocks.model import physics

P = pb.PlantParams()
POSITIONS = [x * 1e-3 for x in linear.STROKE_POSITIONS_MM]


def test_stroke_positions_are_the_issue_list():
    assert linear.STROKE_POSITIONS_MM == (4.4, 8.0, 12.7, 17.0, 21.0)


@pytest.mark.parametrize("x", POSITIONS)
def test_operating_point_balances_forces(x):
    op = linear.operating_point(x, P)
    # independent check: the closed-form static balance of the physics module
    assert op.p_eq == pytest.approx(float(physics.equilibrium_pressure(x, P)), rel=1e-9)
    assert op.states[0] == x and op.states[1] == 0.0
    # and the plant block itself is at rest there with the valve closed
    rhs = pb.plant(P).dynamics(0.0, op.states, np.array([0.0, 0.0]))
    assert np.max(np.abs(rhs)) < 1e-6
    assert P.p_atm < op.p_eq < P.p_tank


@pytest.mark.parametrize("x", POSITIONS)
@pytest.mark.parametrize("branch", linear.BRANCHES)
def test_analytic_and_ct_linearize_agree(x, branch):
    ana = linear.analytic_jacobian(x, P, branch)
    num = linear.numeric_jacobian(x, P, branch)
    assert linear.relative_error(num.A, ana.A) < 1e-4
    assert linear.relative_error(num.B, ana.B) < 1e-4
    assert np.allclose(num.C, np.eye(3)) and np.allclose(num.D, 0.0)


def test_relative_error_measure_sees_a_wrong_entry():
    A = np.array([[0.0, 1.0], [-3e5, -8.8e3]])
    B = A.copy()
    B[1, 0] *= 1 + 2e-4
    assert linear.relative_error(B, A) == pytest.approx(2e-4, rel=1e-6)
    B = A.copy()
    B[0, 0] = 1e-3 * 3e5  # a zero entry that is not zero
    assert linear.relative_error(B, A) > 1e-4


def test_linear_models_keep_signal_names():
    for sys in (linear.analytic_jacobian(0.0127, P), linear.numeric_jacobian(0.0127, P),
                linear.default_linearize(0.0127, P)):
        assert list(sys.state_labels) == ["plant_x", "plant_v", "plant_p"]
        assert list(sys.input_labels) == ["u", "f_load"]
        assert list(sys.output_labels) == ["x", "v", "p"]


def test_ct_linearize_default_eps_lands_on_the_fill_branch():
    """A forward difference at u = 0 sees only the fill side (the valve's kink:
    ``pfpa_blocks.control.linear``, branch ``"fill"``)."""
    x = 0.0127
    default = linear.default_linearize(x, P)
    fill = linear.analytic_jacobian(x, P, "fill")
    vent = linear.analytic_jacobian(x, P, "vent")
    assert default.B[2, 0] == pytest.approx(fill.B[2, 0], rel=1e-6)
    assert abs(default.B[2, 0] - vent.B[2, 0]) > 0.5 * vent.B[2, 0]
    # a negative eps (backward difference) gives the vent branch
    sys = linear.open_loop(P)
    op = linear.operating_point(x, P)
    back = ct.linearize(sys, op.states, op.inputs, eps=-1e-7)
    assert back.B[2, 0] == pytest.approx(vent.B[2, 0], rel=1e-6)


def test_per_state_eps_beats_the_default_step():
    """The default eps = 1e-6 on a pressure in pascals loses digits; per-state steps don't."""
    x = 0.0127
    ana = linear.analytic_jacobian(x, P, "fill")
    err_default = linear.relative_error(linear.default_linearize(x, P).A, ana.A)
    err_scaled = linear.relative_error(linear.numeric_jacobian(x, P, "fill").A, ana.A)
    assert err_scaled < 1e-6
    assert err_default > 10 * err_scaled


@pytest.mark.parametrize("x", POSITIONS)
def test_closed_valve_conserves_air_mass_so_one_pole_is_at_zero(x):
    eig = np.linalg.eigvals(linear.analytic_jacobian(x, P).A)
    eig = eig[np.argsort(np.abs(eig))]
    assert abs(eig[0]) < 1e-9 * abs(eig[-1])
    assert np.all(np.abs(eig[1:].imag) < 1e-9) and np.all(eig[1:].real < 0)
    # the zero pole belongs to the invariant air mass m = p V(x) / (R T): its gradient
    # (dV/dx by a central difference of the volume) is a left null vector of A
    dm = np.array([(physics.volume(x + 1e-9, P) - physics.volume(x - 1e-9, P)) / 2e-9
                   * linear.operating_point(x, P).p_eq,
                   0.0, physics.volume(x, P)])
    A = linear.analytic_jacobian(x, P).A
    assert np.max(np.abs(dm @ A)) < 1e-6 * np.max(np.abs(dm)) * np.max(np.abs(A))


def test_stroke_analysis_shape_and_physics():
    rows = linear.stroke_analysis(params=P)
    assert len(rows) == len(linear.STROKE_POSITIONS_MM) * 3
    by = {(r["x_mm"], r["branch"]): r for r in rows}
    fills = [by[(x, "fill")]["kv_mm_s"] for x in linear.STROKE_POSITIONS_MM]
    vents = [by[(x, "vent")]["kv_mm_s"] for x in linear.STROKE_POSITIONS_MM]
    for x, kf, kv in zip(linear.STROKE_POSITIONS_MM, fills, vents):
        avg = by[(x, "average")]["kv_mm_s"]
        assert kf > avg > kv > 0
        assert avg == pytest.approx(0.5 * (kf + kv), rel=1e-9)
        assert by[(x, "fill")]["zeros"] == []  # no finite zeros u -> x
    # the tank's authority falls as the chamber pressure rises along the stroke
    assert all(a > b for a, b in zip(fills, fills[1:]))
    p = [by[(x, "fill")]["p_eq_kpa"] for x in linear.STROKE_POSITIONS_MM]
    assert all(a < b for a, b in zip(p, p[1:]))


def test_velocity_gain_matches_the_nonlinear_open_loop():
    """K_v predicts the early velocity of the nonlinear plant under a small constant
    command (integrator): after the ~25 ms lag, before the pressure moves far."""
    x0 = 0.0127
    op = linear.operating_point(x0, P)
    sys = linear.open_loop(P)
    t = np.linspace(0.0, 0.2, 2001)
    for u, branch in ((0.01, "fill"), (-0.01, "vent")):
        resp = ct.input_output_response(sys, t, np.vstack([np.full(t.shape, u), 0 * t]),
                                        op.states, solve_ivp_method="LSODA",
                                        solve_ivp_kwargs={"rtol": 1e-8, "atol": [1e-12, 1e-10, 1e-4]})
        v_end = resp.outputs[1][-1]
        kv = linear.velocity_gain(linear.analytic_jacobian(x0, P, branch))
        assert v_end == pytest.approx(kv * u, rel=0.02)


@pytest.mark.parametrize("bad", [-1e-3, 0.0, 0.0255, 0.04, float("nan")])
def test_position_outside_the_stroke_is_rejected_by_value(bad):
    with pytest.raises(ValueError, match="x=" + re.escape(repr(float(bad)))):
        linear.operating_point(bad, P)
    with pytest.raises(ValueError, match="outside the usable stroke"):
        linear.analytic_jacobian(bad, P)


def test_bad_branch_is_rejected_by_value():
    with pytest.raises(ValueError, match="branch='both'"):
        linear.analytic_jacobian(0.0127, P, "both")


def test_bode_plot_writes_a_png(tmp_path):
    path = linear.bode_plot(tmp_path / "bode.png", positions_mm=(4.4, 21.0), params=P)
    assert path.stat().st_size > 10_000


# --- Linear vs nonlinear step ----------------------------------------------------------

@pytest.fixture(scope="module")
def steps():
    return {s: analysis.step_comparison(s * 1e-3, params=P, duration=0.4)
            for s in (0.1, -0.1, 0.01, 8.0)}


def test_small_step_down_matches_the_linear_vent_model(steps):
    c = steps[-0.1]
    assert c.branch == "vent"
    assert np.max(np.abs(c.u_nonlinear)) < 0.5  # no saturation
    assert c.peak_error < 0.05 and c.rise_error < 0.05


def test_small_step_up_rise_matches_but_its_overshoot_crosses_onto_the_vent_branch(steps):
    """Up-step: the rise happens on the fill branch and matches; the overshoot is
    corrected by venting, whose gain is 2.2x lower, so the nonlinear peak is higher than
    any single-branch linear model predicts. The piecewise-linear (switched) model
    reproduces it: the departure is the valve's kink, not an amplitude effect."""
    c = steps[0.1]
    assert c.branch == "fill"
    assert c.rise_error < 0.05
    assert c.peak_nonlinear > c.peak_linear
    assert abs(c.peak_switched - c.peak_nonlinear) / c.peak_nonlinear < 0.01
    assert abs(c.rise_switched - c.rise_nonlinear) / c.rise_nonlinear < 0.01
    # amplitude-independent: ten times smaller step, same normalised peak
    assert steps[0.01].peak_nonlinear == pytest.approx(c.peak_nonlinear, rel=0.01)


def test_large_step_departs_from_the_linear_model(steps):
    """An 8 mm step saturates the valve: the nonlinear loop rises at the valve's speed
    limit, several times slower than the linear model, and overshoots less."""
    c = steps[8.0]
    assert np.max(np.abs(c.u_nonlinear)) > 0.999
    assert c.rise_nonlinear > 2.0 * c.rise_linear
    assert c.peak_nonlinear < c.peak_linear
    assert c.x_nonlinear.max() < linear.usable_stroke(P)[1]
    # while the linear model is homogeneous: same normalised shape as the small step
    assert c.peak_linear == pytest.approx(steps[0.1].peak_linear, rel=1e-6)


def test_step_features_on_a_known_curve():
    t = np.linspace(0, 1, 1001)
    y = 1 - np.exp(-t / 0.1)  # first order: t90 = 0.1 ln 10
    peak, t90 = analysis.step_features(t, 2.0 * y, 2.0)
    assert t90 == pytest.approx(0.1 * math.log(10), abs=1e-4)
    assert peak == pytest.approx(y.max())


def test_step_plot(tmp_path, steps):
    path = analysis.plot_step_comparison([steps[0.1], steps[8.0]], tmp_path / "s.png")
    assert path.stat().st_size > 10_000


# --- CLI -------------------------------------------------------------------------------

def test_cli_linearize_json():
    out = io.StringIO()
    with redirect_stdout(out):
        assert cli.main(["linearize", "--x-mm", "17", "--json"]) == 0
    rep = json.loads(out.getvalue())
    for key in ("x_mm", "p_eq_kpa", "poles", "zeros", "pid_gains", "gain_margin",
                "phase_margin_deg"):
        assert key in rep
    assert rep["x_mm"] == 17.0
    assert rep["p_eq_kpa"] == pytest.approx(physics.equilibrium_pressure(0.017, P) / 1e3,
                                            rel=1e-9)
    assert len(rep["poles"]) == 3 and min(abs(p) for p in rep["poles"]) < 1e-6
    assert set(rep["pid_gains"]) == {"kp", "ki", "kd", "t_f"}
    assert rep["gain_margin"] > 1 and rep["phase_margin_deg"] > 45


def test_cli_linearize_rejects_a_position_outside_the_stroke():
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        assert cli.main(["linearize", "--x-mm", "30", "--json"]) == 2
    assert "30" in err.getvalue() and "stroke" in err.getvalue()


@pytest.mark.parametrize("x0", [0.0044, 0.021])
def test_closed_valve_stiffness_matches_a_nonlinear_load_test(x0):
    """DC behaviour: with the valve closed a 1 N load moves the nonlinear plant by
    1/k_closed (the trapped air, the spring and the force area all resist)."""
    op = linear.operating_point(x0, P)
    sys = linear.open_loop(P)
    t = np.linspace(0.0, 0.4, 401)
    resp = ct.input_output_response(sys, t, np.vstack([0 * t, np.ones_like(t)]), op.states,
                                    solve_ivp_method="LSODA",
                                    solve_ivp_kwargs={"rtol": 1e-9, "atol": [1e-13, 1e-11, 1e-5]})
    dx = resp.outputs[0][-1] - x0
    k = linear.closed_valve_stiffness(linear.analytic_jacobian(x0, P))
    assert dx == pytest.approx(1.0 / k, rel=0.01)
    row = [r for r in linear.stroke_analysis((x0 * 1e3,), P, ("fill",))][0]
    parts = row["spring_gradient"] + row["pneumatic_stiffness"] + row["area_stiffness"]
    assert row["closed_valve_stiffness"] == pytest.approx(parts, rel=1e-6)
    assert row["closed_valve_stiffness"] > row["spring_gradient"] > 0
