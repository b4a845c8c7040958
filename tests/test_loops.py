"""closed_loop wiring, replacement of blocks, and simulate's failures."""
import control as ct
import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.model import physics as ph


def test_blocks_have_named_signals():
    plant = pb.plant()
    assert plant.state_labels == ["x", "v", "p"]
    assert plant.output_labels == ["x", "v", "a", "p"]
    assert plant.input_labels == ["mdot", "f_load"]
    assert pb.valve().input_labels == ["u", "p"]
    assert pb.reference().output_labels == ["xd", "xd_dot", "xd_ddot", "xd_dddot"]
    assert pb.smc().output_labels == ["u_c", "s"]


def test_plant_rests_at_equilibrium():
    P = pb.PlantParams()
    plant = pb.plant(P)
    x = 0.015
    X = np.array([x, 0.0, ph.equilibrium_pressure(x, P)])
    assert np.allclose(plant.dynamics(0, X, np.array([0.0, 0.0])), 0.0, atol=1e-6)


def test_command_filter_gain_and_derivative_output():
    for order in (1, 2, 3):
        filt = pb.command_filter(pb.FilterParams(cutoff_hz=20.0, order=order))
        mag = abs(filt(2j * np.pi * 20.0)[0, 0])
        assert abs(filt(0)[0, 0]) == pytest.approx(1.0, rel=1e-9)
        assert mag == pytest.approx(1 / np.sqrt(2), rel=1e-6)
        # derivative output = s * filter
        w = 2j * np.pi * 7.0
        assert filt(w)[1, 0] == pytest.approx(w * filt(w)[0, 0], rel=1e-9)


def test_reference_derivatives_match_finite_differences():
    traj = pb.Trajectory(freq_hz=1.0)
    ref = pb.reference(traj)
    t, h = 0.37, 1e-6
    y = ref.output(t, [], [])
    yp, ym = ref.output(t + h, [], []), ref.output(t - h, [], [])
    assert np.allclose((yp[:3] - ym[:3]) / (2 * h), y[1:], rtol=1e-6)
    assert y[0] == pytest.approx(traj.offset + traj.amplitude * np.sin(2 * np.pi * t))


def test_loop_is_an_interconnect_with_the_expected_signals():
    loop = pb.closed_loop("pidsmc")
    assert isinstance(loop, ct.InterconnectedSystem)
    for sig in ("x", "p", "xd", "u", "u_c", "mdot", "s"):
        assert sig in loop.output_labels
    assert loop.input_labels == ["f_load"]
    names = {s.name for s in loop.syslist}
    assert {"reference", "smc", "command_filter", "pid_action", "valve", "plant"} <= names


def test_a_user_block_with_the_same_signal_names_replaces_ours():
    P = pb.PlantParams()

    def half_valve(t, x, u, params):  # a valve with half the flow
        return np.array([0.5 * ph.valve_mass_flow(u[0], u[1], P)])
    user_valve = ct.nlsys(None, half_valve, inputs=["u", "p"], outputs=["mdot"], name="valve")
    loop = pb.closed_loop("smc", replace={"valve": user_valve})
    assert any(s is user_valve for s in loop.syslist)
    res = pb.simulate(loop, duration=0.3)
    # the loop's mass flow is the user's valve, at every output point
    assert np.allclose(res["mdot"], 0.5 * ph.valve_mass_flow(res["u"], res["p"], P), rtol=1e-12)
    assert np.max(np.abs(res["mdot"])) > 0


def test_bad_loop_arguments_are_named():
    with pytest.raises(ValueError, match=r"controller='lqr' is not registered; allowed: \["):
        pb.closed_loop("lqr")
    with pytest.raises(ValueError, match=r"replace key 'pump'"):
        pb.closed_loop("smc", replace={"pump": pb.valve()})
    with pytest.raises(ValueError, match=r"filter_params=None is not allowed for 'pidsmc'"):
        pb.closed_loop("pidsmc", filter_params=None)
    with pytest.raises(ValueError, match="leaves the reachable stroke"):
        pb.closed_loop("smc", trajectory=pb.Trajectory(offset=0.036, amplitude=0.008))
    with pytest.raises(ValueError, match=r"10\.000 mm to 34\.000 mm .*reachable stroke"):
        pb.closed_loop("pidsmc", trajectory=pb.Trajectory(offset=0.022, amplitude=0.012))


def _pidsmc_filter(output, with_derivative=True):
    f = pb.command_filter(pb.FilterParams(), input="u_c", output=output)
    if with_derivative:
        return f
    return ct.ss(f.A, f.B, f.C[:1], f.D[:1], inputs=["u_c"], outputs=[output],
                 name="command_filter")


def test_a_filter_without_its_derivative_output_is_refused_with_the_expected_names():
    with pytest.raises(ValueError) as exc:
        pb.closed_loop("pidsmc", replace={"command_filter": _pidsmc_filter("u_f", False)})
    msg = str(exc.value)
    assert "lacks ['u_f_dot']" in msg and "'pid_action'" in msg
    assert "outputs ['u_f', 'u_f_dot']" in msg  # what the package's filter provides


def test_a_filter_whose_output_is_named_u_in_pidsmc_is_refused():
    with pytest.raises(ValueError, match=r"lacks \['u_f', 'u_f_dot'\].*pid_action"):
        pb.closed_loop("pidsmc", replace={"command_filter": _pidsmc_filter("u")})


def test_an_unconnected_input_of_a_replacement_is_named():
    valve = ct.nlsys(None, lambda t, x, u, prm: np.zeros(1), inputs=["cmd", "p"],
                     outputs=["mdot"], name="valve")
    with pytest.raises(ValueError, match=r"block 'valve' has inputs \['cmd'\].*inputs \['u', 'p'\]"):
        pb.closed_loop("smc", replace={"valve": valve})


def test_two_sources_of_one_signal_are_refused():
    # a valve that also reports a pressure "p" would fight the plant's measurement
    valve = ct.nlsys(None, lambda t, x, u, prm: np.zeros(2), inputs=["u", "p"],
                     outputs=["mdot", "p"], name="valve")
    with pytest.raises(ValueError, match=r"signal 'p' is an output of both"):
        pb.closed_loop("smc", replace={"valve": valve})
    with pytest.raises(ValueError, match=r"lacks \['u_c'\], which \['command_filter'\] read"):
        pb.closed_loop("smc", replace={"smc": pb.smc(output="u")})


def test_loop_info_says_the_filter_was_replaced():
    loop = pb.closed_loop("pidsmc", replace={"command_filter": _pidsmc_filter("u_f")})
    assert loop.pfpa.filter is None and loop.pfpa.replaced == ("command_filter",)
    assert pb.closed_loop("pidsmc").pfpa.filter == pb.FilterParams()
    from pfpa_blocks.sim import sampled
    with pytest.raises(ValueError, match=r"\['command_filter'\] were replaced"):
        sampled.simulate_sampled(loop, duration=0.01)


def test_simulate_rejects_bad_times():
    loop = pb.closed_loop("smc")
    with pytest.raises(ValueError, match=r"duration=-1.*\(0, inf\)"):
        pb.simulate(loop, duration=-1)
    with pytest.raises(ValueError, match=r"dt=0.*\(0, duration"):
        pb.simulate(loop, duration=1, dt=0)


@pytest.mark.parametrize("fast", [False, True])
def test_solver_failure_says_when_and_where(fast):
    P = pb.PlantParams()

    def broken(t, x, u, params):  # a valve that fails at t = 0.05 s
        return np.array([np.nan if t > 0.05 else ph.valve_mass_flow(u[0], u[1], P)])
    loop = pb.closed_loop("smc", replace={"valve": ct.nlsys(None, broken, inputs=["u", "p"],
                                                             outputs=["mdot"], name="valve")})
    with pytest.raises(pb.SimulationError, match=r"after t=0\.0[45]\d* s .*plant_x="):
        pb.simulate(loop, duration=0.2, fast=fast)


def test_result_has_named_signals_and_is_time_response_data():
    res = pb.simulate(pb.closed_loop("smc"), duration=0.2, dt=1e-3)
    assert isinstance(res, ct.TimeResponseData)
    assert res["x"].shape == res.time.shape == (201,)
    assert res.time[-1] == pytest.approx(0.2)
    assert np.all(np.isfinite(res["p"]))
