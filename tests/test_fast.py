"""The fast path (pfpa_blocks.sim.fast) against python-control's reference path."""
import warnings

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import pfpa_blocks as pb
from pfpa_blocks.sim import fast
from pfpa_blocks.model import physics, sensors
from pfpa_blocks.sim.simulate import state_scales
from pfpa_blocks.model.valve import ValveDynamics, valve_block


def _both(loop, duration, f_load=0.0, params=None):
    res_fast = pb.simulate(loop, duration=duration, f_load=f_load, params=params, fast=True,
                           kernel="python")
    res_ct = pb.simulate(loop, duration=duration, f_load=f_load, params=params, fast=False)
    return res_fast, res_ct


def test_fast_path_agrees_with_input_output_response():
    loop = pb.closed_loop("pidsmc", trajectory=pb.Trajectory(freq_hz=1.0))
    res_fast, res_ct = _both(loop, 0.4)
    assert res_fast.path == "fast" and res_fast.kernel == "python"
    assert res_ct.path == "reference" and res_ct.kernel == "python"
    assert res_ct.kernel_reason == "fast=False asks for the reference path"
    assert np.max(np.abs(res_fast["x"] - res_ct["x"])) <= 1e-9
    assert list(res_fast.output_labels) == list(res_ct.output_labels)
    assert np.allclose(np.asarray(res_fast.outputs), np.asarray(res_ct.outputs),
                       rtol=1e-9, atol=1e-12)
    assert np.allclose(np.asarray(res_fast.states), np.asarray(res_ct.states),
                       rtol=1e-9, atol=1e-12)
    # the run actually moved (not a trivial agreement)
    assert np.ptp(res_fast["x"]) > 1e-3


def test_fast_path_with_a_time_varying_input_and_parameter_override():
    loop = pb.closed_loop("smc")
    n = 301
    f_load = 2.0 * np.sin(np.linspace(0, 6, n))          # N, interpolated between points
    other = pb.PlantParams().replace(damping=380.0)
    res_fast, res_ct = _both(loop, 0.3, f_load=f_load, params={"plant": other})
    assert np.max(np.abs(res_fast["x"] - res_ct["x"])) <= 1e-9
    nominal = pb.simulate(loop, duration=0.3, f_load=f_load)
    assert np.max(np.abs(nominal["v"] - res_fast["v"])) > 1e-5   # the override acted


def test_signal_order_respects_the_wiring():
    loop = pb.closed_loop("pidsmc")
    p = fast.plan(loop)
    names = [p.blocks[k].name for k in p.order]
    before = lambda a, b: names.index(a) < names.index(b)
    assert before("plant", "smc") and before("reference", "smc")
    assert before("smc", "command_filter") and before("command_filter", "pid_action")
    assert before("pid_action", "valve")
    # the plant's outputs do not depend on mdot (no feed-through), the valve's do on u and p
    plant = next(b for b in p.blocks if b.name == "plant")
    valve = next(b for b in p.blocks if b.name == "valve")
    assert not plant.feedthrough[:, list(plant.sys.input_labels).index("mdot")].any()
    assert valve.feedthrough.all()


def test_a_replaced_block_is_honoured():
    traj = pb.Trajectory(freq_hz=1.0)
    real_valve = valve_block(ValveDynamics(tau=4e-3, deadband=0.05))
    loop = pb.closed_loop("pidsmc", trajectory=traj, replace={"valve": real_valve})
    assert fast.supports(loop)
    res_fast, res_ct = _both(loop, 0.3)
    assert np.max(np.abs(res_fast["x"] - res_ct["x"])) <= 1e-9
    ideal = pb.simulate(pb.closed_loop("pidsmc", trajectory=traj), duration=0.3)
    assert np.max(np.abs(ideal["x"] - res_fast["x"])) > 1e-6     # the new valve is used


def _algebraic_plant():
    # a "plant" whose pressure output depends directly on the mass flow: with the valve
    # (mdot depends on p) this closes an algebraic loop
    def out(t, x, u, prm):
        return np.array([0.01, 0.0, 0.0, 2e5 + 1e6 * u[0]])
    return ct.nlsys(None, out, name="plant", inputs=["mdot", "f_load"],
                    outputs=["x", "v", "a", "p"])


def test_an_algebraic_loop_is_refused_clearly():
    loop = pb.closed_loop("smc", replace={"plant": _algebraic_plant()})
    with pytest.warns(fast.FastPathWarning, match="algebraic loop"):
        assert not fast.supports(loop)
    with pytest.raises(fast.FastPathUnsupported, match="algebraic loop.*valve|algebraic loop.*plant"):
        fast.simulate_fast(loop, np.linspace(0, 0.01, 3), np.zeros(3), np.zeros(loop.nstates))


def test_a_block_that_python_control_evaluates_differently_is_refused():
    # an output that depends on an input only through a branch the probes never reach
    # would be mis-ordered; the plan is checked against ct and refused
    class Sneaky:
        calls = 0

    def out(t, x, u, prm):
        Sneaky.calls += 1
        return np.array([u[0] if Sneaky.calls > 40 else 0.0])
    sneaky = ct.nlsys(None, out, name="sneaky", inputs=["u_c"], outputs=["u"])
    loop = pb.closed_loop("smc", filter_params=None, replace={})
    loop2 = ct.interconnect([*loop.syslist[:1], pb.smc(output="u_c"), sneaky,
                             loop.syslist[-2], loop.syslist[-1]],
                            inputs=["f_load"], outputs=["x", "u"], check_unused=False)
    reason = fast.why_unsupported(loop2)
    # either refused, or (if the probes saw the dependence) it agrees with ct
    if reason is None:
        ul_ct, _ = loop2._compute_static_io(0.0, np.zeros(loop2.nstates), np.zeros(1))
        f = fast.rhs_function(loop2)
        f(0.0, np.zeros(loop2.nstates))
        assert np.allclose(f.evaluator.ulist(), ul_ct, equal_nan=True)
    else:
        assert "disagrees" in reason or "feed-through" in reason


def test_not_an_interconnection_is_not_supported_and_not_warned():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not fast.supports(pb.plant())


P = pb.PlantParams()


@settings(max_examples=100, deadline=None)
@given(x=st.floats(0.0, 0.035), v=st.floats(-0.3, 0.3), p=st.floats(1.0e5, 4.5e5),
       u=st.floats(-1.2, 1.2))
def test_physics_scalar_and_array_calls_agree(x, v, p, u):
    # the physics is one implementation for scalars and arrays (fast kernels for scalars)
    arr = lambda z: np.array([z, z])
    pairs = [
        (physics.valve_mass_flow(u, p, P), physics.valve_mass_flow(arr(u), arr(p), P)),
        (physics.acceleration(x, v, p, P), physics.acceleration(arr(x), arr(v), arr(p), P)),
        (physics.chamber_pressure_rate(x, v, p, 1e-4 * u, P),
         physics.chamber_pressure_rate(arr(x), arr(v), arr(p), arr(1e-4 * u), P)),
        (physics.mass_flux(p, P.p_atm, P), physics.mass_flux(arr(p), P.p_atm, P)),
    ]
    for scalar, vector in pairs:
        assert isinstance(vector, np.ndarray) and vector.shape == (2,)
        assert np.allclose(vector, scalar, rtol=1e-13, atol=0.0)
    s_u, s_s = pb.controllers.smc_law(x, v, 0.0, p, 0.0127, 0.0, 0.0, 0.0, 0.0, P, pb.SMCGains())
    a_u, a_s = pb.controllers.smc_law(arr(x), arr(v), arr(0.0), arr(p), 0.0127, 0.0, 0.0, 0.0,
                                      0.0, P, pb.SMCGains())
    assert np.allclose(a_u, s_u, rtol=1e-12) and np.allclose(a_s, s_s, rtol=1e-12)


def test_fast_path_input_validation():
    loop = pb.closed_loop("smc")
    with pytest.raises(ValueError, match="T must"):
        fast.simulate_fast(loop, np.array([0.0]), np.zeros(1), pb.initial_state(loop))
    with pytest.raises(ValueError, match="X0"):
        fast.simulate_fast(loop, np.linspace(0, 0.01, 3), np.zeros(3), np.zeros(2))


def test_dependence_hidden_at_the_start_is_still_found():
    # valve with spool lag and dead band + plant: at the start the spool is closed (inside
    # the dead band), so mdot does not depend on p there; the plan must still order the
    # plant before the valve, and agree with python-control once the spool opens
    from pfpa_blocks.sim import sampled
    side = sampled.plant_side(valve_block(ValveDynamics(5e-3, 0.05)), pb.plant())
    p = fast.plan(side)
    names = [p.blocks[k].name for k in p.order]
    assert names.index("plant") < names.index("valve")
    ideal = fast.plan(sampled.plant_side(pb.valve(), pb.plant()))   # memoryless valve
    assert [ideal.blocks[k].name for k in ideal.order] == ["plant", "valve"]
    x0 = 0.0127
    X0 = np.array([0.0, x0, 0.0, float(physics.equilibrium_pressure(x0, P))])
    T = np.linspace(0.0, 0.05, 51)
    U = np.vstack([np.where(T < 0.02, 0.6, -0.6), np.zeros_like(T)])
    atol = 1e-6 * state_scales(side.state_labels)
    res_fast = fast.simulate_fast(side, T, U, X0, method="LSODA", rtol=1e-8, atol=atol)
    res_ct = ct.input_output_response(side, T, U, X0, solve_ivp_method="LSODA",
                                      solve_ivp_kwargs={"rtol": 1e-8, "atol": atol})
    assert np.allclose(np.asarray(res_fast.states), np.asarray(res_ct.states),
                       rtol=1e-9, atol=1e-12)
    assert np.ptp(res_fast["x"]) > 1e-4


def test_a_missing_python_control_internal_is_a_refusal_naming_it(monkeypatch):
    loop = pb.closed_loop("smc")  # built before the attribute goes
    monkeypatch.delattr(ct.NonlinearIOSystem, "_rhs")
    reason = fast.why_unsupported(loop)
    assert reason is not None and "lacks an attribute" in reason
    assert "_rhs" in reason and ct.__version__ in reason
