"""The one controller registry: every entry declares its chains, gains and firmware id."""
import ast
from pathlib import Path

import numpy as np
import pytest

import pfpa_blocks as pb
from pfpa_blocks.control import registry
from pfpa_blocks.sim import sampled
from pfpa_blocks.rig import protocol

PACKAGE = Path(pb.__file__).parent


@pytest.mark.parametrize("name", ["smc", "pidsmc", "pid"])
def test_each_controller_declares_both_chains_gains_and_a_firmware_id(name):
    spec = registry.CONTROLLERS[name]
    model = pb.PlantParams()
    gains = spec.default_gains(model)
    chain = spec.chain(model, gains, pb.FilterParams())
    assert "u" in chain[-1].output_labels
    discrete = spec.sampled_chain(model, gains, pb.FilterParams())
    assert isinstance(discrete, registry.SampledChain) and hasattr(discrete.law, "step")
    assert protocol.CONTROLLERS[name.upper()] == spec.firmware_id


def test_the_sampled_and_firmware_tables_are_views_of_the_registry():
    with_sampled = {n for n, s in registry.CONTROLLERS.items() if s.sampled_chain is not None}
    assert set(sampled.SAMPLED_CONTROLLERS) == with_sampled
    assert sampled.SAMPLED_CONTROLLERS is registry.SAMPLED_CONTROLLERS
    ids = [s.firmware_id for s in registry.CONTROLLERS.values() if s.firmware_id is not None]
    ids.append(registry.OPEN_LOOP_FIRMWARE_ID)    # the open-loop mode: no ControllerSpec
    assert len(ids) == len(set(ids)) == len(protocol.CONTROLLERS)
    assert protocol.CONTROLLERS[registry.OPEN_LOOP.upper()] == registry.OPEN_LOOP_FIRMWARE_ID


def test_a_firmware_id_cannot_be_taken_twice():
    with pytest.raises(ValueError, match=r"firmware_id=0 is already used by 'smc'"):
        registry.register_controller("clash_test_only", lambda m, g, f: [], lambda m: None,
                                     firmware_id=0)
    assert "clash_test_only" not in registry.CONTROLLERS
    with pytest.raises(ValueError, match=r"firmware_id=3 is already used by 'open'"):
        registry.register_controller("clash_test_only", lambda m, g, f: [], lambda m: None,
                                     firmware_id=registry.OPEN_LOOP_FIRMWARE_ID)


def test_a_sampled_chain_needs_a_registered_controller():
    with pytest.raises(ValueError, match=r"controller='nope' is not registered"):
        registry.register_sampled_controller("nope", lambda m, g, f: None)


def test_no_module_registers_a_controller_on_import_except_the_registry():
    for path in PACKAGE.rglob("*.py"):
        if path.name == "registry.py":
            continue
        tree = ast.parse(path.read_text())
        for node in tree.body:  # module-level statements run on import
            for call in ast.walk(node):
                if isinstance(call, ast.Call) and getattr(call.func, "id", getattr(
                        call.func, "attr", "")) in ("register_controller",
                                                    "register_sampled_controller"):
                    if not isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                        pytest.fail(f"{path.name}:{call.lineno} registers a controller on import")


def test_each_controller_has_a_registered_default_estimator_and_the_realistic_setting_runs_it(
        numba_present):
    from pfpa_blocks.control import estimators
    from pfpa_blocks.control.registry import default_estimator
    from pfpa_blocks.sim import sampled
    for name in pb.CONTROLLERS:
        assert default_estimator(name) in estimators.ESTIMATORS
    assert default_estimator("not_a_controller") == estimators.DEFAULT_ESTIMATOR
    for name in ("smc", "pidsmc"):
        kw = dict(sensor_suite="realistic", duration=0.2, seed=4)
        asked = sampled.simulate_sampled(name, estimator=default_estimator(name), **kw)
        for est in ("suite", "default"):
            got = sampled.simulate_sampled(name, estimator=est, **kw)
            np.testing.assert_array_equal(got["x"], asked["x"])
    # two controllers with different defaults: the default is really per controller
    assert len({default_estimator(n) for n in ("smc", "pidsmc")}) == 2


def test_an_unknown_default_estimator_is_refused_naming_it():
    with pytest.raises(ValueError, match="estimator='nope'.*allowed"):
        pb.register_controller("bad_est_test", lambda m, g, f: [], lambda m: None,
                               default_estimator="nope")
    assert "bad_est_test" not in pb.CONTROLLERS
