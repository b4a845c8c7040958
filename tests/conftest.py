"""Shared test fixtures.

Tests that need a system toolchain (avr-gcc, simavr, chromium) call
:func:`require_tools`. On a laptop without the tools they skip with the reason; in CI
(``CI=true``, set by the runner) or with ``PFPA_REQUIRE_TOOLCHAIN=1`` a missing tool is
a failure, so CI can never pass by skipping.

Two tiers (docs/contributing.md): ``make test`` runs every test not marked
``acceptance`` (units, contracts, parity, the emulated rig, the firmware in simavr) on
every core (pytest-xdist, ``--dist loadgroup``: each module keeps to one worker, so its
module-scoped fixtures run once, and the modules of :data:`WORKER_GROUPS` share one);
``make check`` runs the ``acceptance`` tests (:data:`ACCEPTANCE`: the notebooks, the
docs build and the site in Chromium, the firmware-in-the-loop runs, the identification
runs). ``wall_clock`` (:data:`WALL_CLOCK`) marks the few tests whose subject is wall-time
behaviour (the host's heartbeat thread and deadlines on a real link, a board on a real
serial port); it is a label, not a phase: the emulated rig runs on simulated time and
the FIL is gated on the host in simulated time (rig/fil.py), so no test needs a quiet
machine.
"""
import os
import shutil
import subprocess

import pytest

from pfpa_blocks.sim import kernels

#: Test modules that must run in one pytest-xdist worker, by what they share:
#: ``firmware/build`` (``make -C firmware`` targets, the FIL's ELF and harness, the
#: rig-model builds that copy its objects: two makes in one build directory race), and
#: the notebooks that :mod:`labs_support` executes once per process and the site built
#: from them (run once, not once per worker).
WORKER_GROUPS = {
    "firmware-build": ("test_firmware_host", "test_firmware_simavr", "test_identify_rig",
                       "test_rig_cli", "test_rig_experiments", "test_rig_fil",
                       "test_rig_open_loop"),
    "executed-labs": ("test_docs", "test_labs", "test_site_browser", "test_lab_server"),
}
_GROUP_OF = {module: group for group, modules in WORKER_GROUPS.items() for module in modules}
#: The slow acceptance runs of ``make check`` (``module``, ``module::function`` or
#: ``module::function[param``): the notebooks executed once, the docs build on them and
#: the site in Chromium; the firmware-in-the-loop runs; the identification runs.
ACCEPTANCE = ("test_labs", "test_docs", "test_site_browser", "test_lab_server",
              "test_rig_fil::test_fil_logs_one_sample_per_millisecond_without_gaps",
              "test_rig_fil::test_fil_ran_the_real_firmware",
              "test_rig_fil::test_fil_is_the_host_built_tick_in_the_contracts_loop",
              "test_rig_fil::test_fil_tracking_agrees_with_the_sampled_data_simulation",
              "test_rig_experiments::*[fil",
              "test_rig_cli::test_rig_run_on_the_firmware_in_the_loop",
              "test_rig_open_loop::test_a_square_wave_through_the_firmware_in_the_loop",
              "test_identify_rig::test_the_identification_writes_its_file_through_the_writer",
              "test_identify_rig::test_identified_model_tracks_like_the_true_plant_on_the_emulator",
              "test_identify_rig::test_fil_runs_the_firmware_built_from_the_identified_file",
              "test_identify_rig::test_identify_rig_on_the_emulated_rig_meets_the_acceptance",
              "test_identify_rig::test_identify_rig_on_fil_through_the_real_firmware_meets_the_acceptance",
              "test_identify_rig::test_two_emulated_identifications_of_one_plant_and_seed_are_identical",
              "test_identify_rig::test_pfpa_rig_identify_writes_files_the_host_and_the_generator_accept",
              "test_rig_experiments::test_fil_is_reached_by_pyserial_on_its_pty_like_a_board",
              # identification runs on simulated logs (the module fixture fits two seeds)
              "test_identify::test_accuracy_and_held_out_fit",
              "test_identify::test_true_values_inside_three_standard_errors",
              "test_identify::test_identified_model_beats_the_papers_on_a_perturbed_rig",
              "test_identify::test_residual_is_at_the_sensor_noise_and_dead_time_found",
              "test_identify::test_sensor_noise_estimate_matches_the_sensor_model",
              "test_identify::test_model_file_is_accepted_by_the_rig",
              "test_identify::test_table_and_plot",
              "test_identify::test_a_vent_branch_that_differs_is_reported",
              "test_identify::test_cli_identify_writes_a_model_file_the_firmware_generator_accepts",
              "test_identify::test_the_shared_refit_keeps_its_priors_on_the_measured_values",
              # the benchmark script's run (its timings are the benchmark's, not a test's)
              "test_benchmarks_run::test_bench_simulate_runs_and_reports_the_ratios")
#: Tests of wall-time behaviour (at most 10, tests/test_suite_phases.py): a board on a
#: real serial port, the host's heartbeat thread and deadlines on a wall-clock link.
WALL_CLOCK = ("test_rig_experiments::*[board",
              "test_rig_faults::test_on_a_wall_clock_link_the_heartbeat_thread_beats_and_a_silent_device_times_out")


def _matches(item, entries) -> bool:
    module, name = item.path.stem, item.name
    for entry in entries:
        mod, _, test = entry.partition("::")
        if mod != module:
            continue
        if not test or test == item.originalname:
            return True
        if test.startswith("*[") and f"[{test[2:]}" in name:
            return True
    return False


def pytest_configure(config):
    config.addinivalue_line("markers", "acceptance: a slow acceptance run of make check "
                                       "(conftest.ACCEPTANCE)")
    config.addinivalue_line("markers", "wall_clock: a test of wall-time behaviour "
                                       "(conftest.WALL_CLOCK)")
    # pytest-xdist registers it only where it runs (not under -p no:xdist)
    config.addinivalue_line("markers", "xdist_group(name): the tests share one worker")


def pytest_collection_modifyitems(items):
    """Put each test in its module's ``--dist loadgroup`` group (or its
    :data:`WORKER_GROUPS` group); mark those of :data:`ACCEPTANCE` ``acceptance`` and
    those of :data:`WALL_CLOCK` ``wall_clock``."""
    for item in items:
        module = item.path.stem
        item.add_marker(pytest.mark.xdist_group(_GROUP_OF.get(module, module)))
        if _matches(item, ACCEPTANCE):
            item.add_marker(pytest.mark.acceptance)
        if _matches(item, WALL_CLOCK):
            item.add_marker(pytest.mark.wall_clock)


def toolchain_required() -> bool:
    """True when a missing system tool must fail the test instead of skipping it."""
    return (os.environ.get("CI", "").lower() == "true"
            or os.environ.get("PFPA_REQUIRE_TOOLCHAIN", "") == "1")


def _have_pkg_config(lib: str) -> bool:
    if shutil.which("pkg-config") is None:
        return False
    return subprocess.run(["pkg-config", "--exists", lib]).returncode == 0


def require_tools(*tools: str, pkg_config: tuple = ()) -> None:
    """Skip (or, in CI, fail) unless every executable and pkg-config library exists."""
    missing = [t for t in tools if shutil.which(t) is None]
    missing += [f"pkg-config:{lib}" for lib in pkg_config if not _have_pkg_config(lib)]
    if not missing:
        return
    msg = (f"missing system tools {missing}; install them with "
           f"`sudo bash scripts/install-system-deps.sh`")
    if toolchain_required():
        pytest.fail(msg + " (CI/PFPA_REQUIRE_TOOLCHAIN set: a missing tool is a failure)")
    pytest.skip(msg)


@pytest.fixture
def numba_present():
    """Skip (fail under CI=true) when numba, which the compiled kernels need, is missing."""
    if not kernels.available():
        msg = "numba is not installed (pip install -e '.[fast]')"
        if toolchain_required():
            pytest.fail(msg + " (CI: the compiled kernel must be tested)")
        pytest.skip(msg)
