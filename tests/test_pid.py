"""The classical PID: design and margins, errors, anti-windup, the 1 kHz discretization,
and the nonlinear closed loop on the paper's trajectories."""
import math

import control as ct
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.sim import analysis
from pfpa_blocks.control import linear, pid
from pfpa_blocks.sim.experiments import Scenario, compare, paper_scenarios

P = pb.PlantParams()
X_MID = 0.0127


def _loop_frequency_response(gains, x, branch, w):
    """L(jw) evaluated by hand: G = C (jwI - A)^-1 B from the analytic matrices, the
    first-order 20 Hz Butterworth, and the PID formula (independent of ct.margins)."""
    sys = linear.analytic_jacobian(x, P, branch)
    A, b = sys.A, sys.B[:, 0]
    G = np.array([np.linalg.solve(1j * wk * np.eye(3) - A, b)[0] for wk in w])
    wf = 2 * math.pi * 20.0
    F = wf / (1j * w + wf)
    s = 1j * w
    C = gains.kp + gains.ki / s + gains.kd * s / (gains.t_f * s + 1)
    return C * F * G


def test_default_design_meets_its_targets_checked_by_hand():
    d = pid.design_pid(params=P)
    w = np.logspace(-1, 4, 200_001)
    L = _loop_frequency_response(d.gains, X_MID, "average", w)
    k = int(np.argmin(np.abs(np.abs(L) - 1.0)))
    pm_hand = 180.0 + math.degrees(np.angle(L[k]) - 2 * math.pi * (np.angle(L[k]) > 0))
    assert w[k] / (2 * math.pi) == pytest.approx(5.0, rel=1e-3)
    assert pm_hand == pytest.approx(60.0, abs=0.1)
    assert d.phase_margin == pytest.approx(pm_hand, abs=0.1)
    assert d.phase_margin >= 45.0
    assert d.gain_margin > 2.0  # > 6 dB
    assert np.all(np.real(d.closed_loop_poles) < 0)


def test_margins_on_both_valve_branches_at_mid_stroke():
    d = pid.design_pid(params=P)
    for branch in ("fill", "vent"):
        gm, pm, wgc = d.branch_margins[branch]
        assert pm >= 45.0 and gm > 2.0
    # the fill branch has the higher gain: its crossover is higher
    assert d.branch_margins["fill"][2] > 5.0 > d.branch_margins["vent"][2]


@pytest.mark.parametrize("x", [x * 1e-3 for x in linear.STROKE_POSITIONS_MM])
def test_mid_stroke_design_stays_stable_across_the_stroke(x):
    g = pid.default_gains(P)
    for branch in linear.BRANCHES:
        cl = ct.feedback(pid.loop_transfer(g, x, P, branch), 1)
        assert np.all(np.real(ct.poles(cl)) < 0), (x, branch)
        gm, pm, _, _ = pid.margins(pid.loop_transfer(g, x, P, branch))
        assert gm > 1.0 and pm > 30.0, (x, branch, gm, pm)


def test_registered_and_default_gains():
    assert "pid" in pb.CONTROLLERS
    assert pid.default_gains(P) == pid.design_pid(params=P).gains
    assert {sc.controller for sc in paper_scenarios()} >= {"pid", "smc", "pidsmc"}
    loop = pb.closed_loop("pid")
    assert "u_c" in loop.output_labels and "u" in loop.output_labels
    assert {"pid_gains", "plant", "trajectory"} <= set(loop.params)
    nofilter = pb.closed_loop("pid", filter_params=None)
    assert "u_c" not in nofilter.output_labels


@pytest.mark.parametrize("pm", [130.0, 20.0])
def test_unreachable_phase_margin_is_rejected_by_value(pm):
    with pytest.raises(ValueError, match=f"phase_margin_deg={pm!r}"):
        pid.design_pid(params=P, phase_margin_deg=pm)


def test_solved_but_wrong_loop_is_rejected():
    # 120 deg is inside the PID's phase range at 5 Hz, but the solved gains cross over
    # again at low frequency: the design must say so rather than return it
    with pytest.raises(ValueError, match="phase_margin_deg=120.0"):
        pid.design_pid(params=P, phase_margin_deg=120.0)


@pytest.mark.parametrize("kw, name", [({"crossover_hz": -1.0}, "crossover_hz=-1.0"),
                                      ({"phase_margin_deg": 180.0}, "phase_margin_deg=180.0"),
                                      ({"x": 0.03}, "x=0.03"),
                                      ({"branch": "up"}, "branch='up'")])
def test_bad_design_inputs_are_rejected_by_value(kw, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.").replace("(", r"\(")):
        pid.design_pid(params=P, **kw)


def test_gains_validate():
    with pytest.raises(ValueError, match="kp=0.0"):
        pid.PIDGains(kp=0.0, ki=1.0, kd=1.0, t_f=1e-3)
    with pytest.raises(ValueError, match="t_f=0"):
        pid.PIDGains(kp=1.0, ki=1.0, kd=1.0, t_f=0)


def test_continuous_block_saturates_and_clamps():
    g = pid.PIDGains(kp=500.0, ki=3000.0, kd=10.0, t_f=3e-3)
    blk = pid.pid(g)
    e = 0.01  # 10 mm error: Kp e = 5, far beyond the valve
    state = np.array([0.0, e])  # z = e: no derivative
    u_in = np.array([X_MID - e, X_MID])  # x, xd
    assert blk.output(0.0, state, u_in)[0] == 1.0
    assert blk.dynamics(0.0, state, u_in)[0] == 0.0  # clamped: integral frozen
    # saturated low by a wound-down integral while the error is positive: integrate
    state = np.array([-1.0, 1e-4])
    u_in = np.array([X_MID - 1e-4, X_MID])
    assert blk.output(0.0, state, u_in)[0] == -1.0
    assert blk.dynamics(0.0, state, u_in)[0] == pytest.approx(1e-4)
    # in the linear range it is exactly Kp e + Ki I + Kd D
    state = np.array([1e-5, 0.0])
    out = blk.output(0.0, state, np.array([X_MID - 1e-4, X_MID]))[0]
    assert out == pytest.approx(500.0 * 1e-4 + 3000.0 * 1e-5 + 10.0 * 1e-4 / 3e-3)


def test_discrete_pid_matches_the_continuous_law_in_the_linear_range():
    """The firmware's 1 kHz discretization (docs/sampled-data.md, PID) against C(s)."""
    g = pid.default_gains(P)
    ts = 1e-3
    t = np.arange(0.0, 1.5, ts)
    e = 1e-4 * np.sin(2 * math.pi * 2.0 * t)
    cont = np.squeeze(ct.forced_response(ct.ss(g.transfer_function()), t, e).outputs)
    dpid = pid.DiscretePID(g, ts)
    disc = np.array([dpid.step(0.0, ek) for ek in e])  # x = 0, xd = e
    assert np.max(np.abs(cont)) < 0.5  # no saturation in this test
    late = t > 0.5
    assert np.max(np.abs(disc[late] - cont[late])) < 0.03 * np.max(np.abs(cont[late]))


def test_discrete_pid_anti_windup_releases_at_once():
    g = pid.default_gains(P)
    dpid = pid.DiscretePID(g, 1e-3)
    for _ in range(1000):  # one second saturated by a 10 mm error
        assert dpid.step(0.0, 0.01) == 1.0
    assert dpid.integral == 0.0  # never integrated while pushing into saturation
    # the error reverses: the command leaves saturation on the first tick
    assert dpid.step(0.0, -1e-4) < 0.0


def test_discrete_pid_has_no_start_kick():
    g = pid.default_gains(P)
    dpid = pid.DiscretePID(g, 1e-3)
    u0 = dpid.step(0.0, 1e-4)
    assert u0 == pytest.approx(g.kp * 1e-4 + g.ki * 1e-7)


@pytest.fixture(scope="module")
def tracking_rows():
    scenarios = [Scenario("pid", f, duration=3.0, t_start=1.0) for f in (0.5, 1.0)]
    return {r["freq_hz"]: r for r in compare(scenarios, keep_results=True)}


def test_pid_tracks_both_paper_trajectories_inside_the_stroke(tracking_rows):
    traj = pb.Trajectory()
    ref_rms_mm = traj.amplitude / math.sqrt(2) * 1e3
    lo, hi = linear.usable_stroke(P)
    for f, row in tracking_rows.items():
        x = row["result"]["x"]
        assert lo < x.min() and x.max() < hi, f
        # "tracks": the error carries much less power than the reference's swing
        assert row["rms_mm"] < 0.5 * ref_rms_mm, (f, row["rms_mm"])
    assert tracking_rows[0.5]["rms_mm"] < 0.1 * ref_rms_mm


def test_one_hz_is_valve_limited(tracking_rows):
    """At 1 Hz the reference's peak speed exceeds what venting gives at full opening
    (K_v on the vent branch), so the command must saturate; at 0.5 Hz it need not."""
    traj = pb.Trajectory(freq_hz=1.0)
    v_peak = traj.amplitude * 2 * math.pi * traj.freq_hz
    kv_vent = linear.velocity_gain(linear.analytic_jacobian(X_MID, P, "vent"))
    assert v_peak > kv_vent
    assert np.max(np.abs(tracking_rows[1.0]["result"]["u"])) > 0.999
    assert np.max(np.abs(tracking_rows[0.5]["result"]["u"])) < 0.999
    assert tracking_rows[1.0]["rms_mm"] > tracking_rows[0.5]["rms_mm"]


def test_sampled_data_pid_tracks_like_the_continuous_one():
    """The 1 kHz law (registered for pfpa_blocks.sim.sampled) against the continuous loop."""
    sampled = pytest.importorskip("pfpa_blocks.sim.sampled")
    assert "pid" in sampled.SAMPLED_CONTROLLERS
    traj = pb.Trajectory(freq_hz=0.5)
    rs = sampled.simulate_sampled("pid", trajectory=traj, duration=1.5)
    rc = pb.simulate(pb.closed_loop("pid", trajectory=traj), duration=1.5)
    xc = np.interp(rs.time, rc.time, rc["x"])
    assert np.max(np.abs(rs["x"] - xc)) < 0.02 * traj.amplitude


def test_documented_gains_are_the_current_design():
    """docs/sampled-data.md and docs/linearization.md quote the default gains."""
    import pathlib
    import re as _re
    g = pid.design_pid(params=P).gains
    root = pathlib.Path(__file__).resolve().parents[1] / "docs"
    text = (root / "sampled-data.md").read_text()
    quoted = {k: float(_re.search(rf"`{k} = ([0-9.e-]+)`", text).group(1))
              for k in ("Kp", "Ki", "Kd", "Tf")}
    assert quoted["Kp"] == pytest.approx(g.kp, rel=1e-4)
    assert quoted["Ki"] == pytest.approx(g.ki, rel=1e-4)
    assert quoted["Kd"] == pytest.approx(g.kd, rel=1e-4)
    assert quoted["Tf"] == pytest.approx(g.t_f, rel=1e-4)
    assert f"{g.kp:.2f}" in (root / "linearization.md").read_text()


def test_tracking_comparison_plot(tracking_rows, tmp_path):
    path = analysis.plot_tracking_comparison(list(tracking_rows.values()), tmp_path / "t.png",
                                        t_start=1.0)
    assert path.stat().st_size > 10_000
