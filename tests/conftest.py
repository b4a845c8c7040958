"""Shared test fixtures.

Tests that need a system toolchain (avr-gcc, simavr, chromium) call
:func:`require_tools`. On a laptop without the tools they skip with the reason; in CI
(``CI=true``, set by the runner) or with ``PFPA_REQUIRE_TOOLCHAIN=1`` a missing tool is
a failure, so CI can never pass by skipping.

``make test`` runs the suite in two phases: every test not marked ``wall_clock`` on every
core (pytest-xdist, ``--dist loadgroup``; the modules of :data:`WORKER_GROUPS` each in
one worker), then the ``wall_clock`` tests (:data:`WALL_CLOCK`) in one process. Each
module keeps to one worker: its module-scoped fixtures (a simulation, a firmware run)
are then computed once, not once per worker.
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
    "executed-labs": ("test_docs", "test_labs", "test_site_browser"),
}
_GROUP_OF = {module: group for group, modules in WORKER_GROUPS.items() for module in modules}
#: Tests (``module`` or ``module::function``) whose outcome depends on wall-clock time:
#: they run the emulated rig or the FIL, whose firmware stops a run when no host frame
#: came for ``hb_timeout`` (0.25 s) of wall time, and a host starved of CPU misses it
#: (measured: HB_TIMEOUT in FIL and emulator runs beside a second pytest-xdist worker at
#: load 6-7 on 2 cores). Labs 05 and 08 run the emulated rig.
WALL_CLOCK = ("test_identify_rig", "test_rig_cli", "test_rig_experiments", "test_rig_faults",
              "test_rig_fil", "test_rig_log", "test_rig_open_loop",
              "test_benchmarks_run::test_bench_rig_runs_and_reports_every_quantity",
              "test_docs", "test_labs", "test_site_browser")


def pytest_configure(config):
    config.addinivalue_line("markers", "wall_clock: depends on wall-clock time "
                                       "(conftest.WALL_CLOCK)")
    # pytest-xdist registers it only where it runs (not under -p no:xdist)
    config.addinivalue_line("markers", "xdist_group(name): the tests share one worker")


def pytest_collection_modifyitems(items):
    """Put each test in its module's ``--dist loadgroup`` group (or its
    :data:`WORKER_GROUPS` group), and mark those of :data:`WALL_CLOCK` ``wall_clock``."""
    for item in items:
        module = item.path.stem
        item.add_marker(pytest.mark.xdist_group(_GROUP_OF.get(module, module)))
        if module in WALL_CLOCK or f"{module}::{item.originalname}" in WALL_CLOCK:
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
