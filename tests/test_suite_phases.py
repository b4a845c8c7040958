"""The lists that place tests in ``make test``'s and ``make check``'s tiers
(tests/conftest.py) name tests that exist: a renamed module or function would otherwise
drop silently out of its tier. At most 10 tests are ``wall_clock``."""
import subprocess
import sys
from pathlib import Path

import conftest

TESTS = Path(__file__).resolve().parent


def _entries():
    yield from conftest.WALL_CLOCK
    yield from conftest.ACCEPTANCE
    for modules in conftest.WORKER_GROUPS.values():
        yield from modules


def test_every_listed_module_and_function_exists():
    for entry in _entries():
        module, _, function = entry.partition("::")
        path = TESTS / f"{module}.py"
        assert path.is_file(), f"{entry!r}: no {path.name} in tests/"
        if function.startswith("*["):
            assert f'"{function[2:]}"' in path.read_text(), f"{entry!r}: no such parameter"
        else:
            assert not function or f"def {function}(" in path.read_text(), \
                f"{entry!r}: {path.name} has no test {function}"


def test_a_module_is_in_one_worker_group_at_most():
    modules = [m for group in conftest.WORKER_GROUPS.values() for m in group]
    assert len(modules) == len(set(modules)), conftest.WORKER_GROUPS


def test_at_most_ten_tests_are_wall_clock():
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                          "-m", "wall_clock", "-p", "no:randomly", "-p", "no:xdist",
                          str(TESTS)], capture_output=True, text=True, cwd=TESTS.parent)
    ids = [ln for ln in out.stdout.splitlines() if "::" in ln]
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert 1 <= len(ids) <= 10, ids
