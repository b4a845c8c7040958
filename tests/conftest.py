"""Shared test fixtures.

Tests that need a system toolchain (avr-gcc, simavr, chromium) call
:func:`require_tools`. On a laptop without the tools they skip with the reason; in CI
(``CI=true``, set by the runner) or with ``PFPA_REQUIRE_TOOLCHAIN=1`` a missing tool is
a failure, so CI can never pass by skipping.

``make test`` runs the suite on every core (pytest-xdist, ``--dist loadgroup``). The
modules in :data:`WORKER_GROUPS` share something that is not safe to split between
workers, so each group runs in one worker, in file order.
"""
import os
import shutil
import subprocess

import pytest

from pfpa_blocks import kernels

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


def pytest_collection_modifyitems(items):
    """Mark the tests of :data:`WORKER_GROUPS` for ``--dist loadgroup``."""
    for item in items:
        group = _GROUP_OF.get(item.path.stem)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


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
