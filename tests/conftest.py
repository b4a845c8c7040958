"""Shared test fixtures.

Tests that need a system toolchain (avr-gcc, simavr, chromium) call
:func:`require_tools`. On a laptop without the tools they skip with the reason; in CI
(``CI=true``, set by the runner) or with ``PFPA_REQUIRE_TOOLCHAIN=1`` a missing tool is
a failure, so CI can never pass by skipping.
"""
import os
import shutil
import subprocess

import pytest

from pfpa_blocks import kernels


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
