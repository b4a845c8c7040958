"""The lists that place tests in ``make test``'s phases (tests/conftest.py) name tests that
exist: a renamed module or function would otherwise drop silently out of its phase."""
from pathlib import Path

import conftest

TESTS = Path(__file__).resolve().parent


def _entries():
    yield from conftest.WALL_CLOCK
    for modules in conftest.WORKER_GROUPS.values():
        yield from modules


def test_every_listed_module_and_function_exists():
    for entry in _entries():
        module, _, function = entry.partition("::")
        path = TESTS / f"{module}.py"
        assert path.is_file(), f"{entry!r}: no {path.name} in tests/"
        assert not function or f"def {function}(" in path.read_text(), \
            f"{entry!r}: {path.name} has no test {function}"


def test_a_module_is_in_one_worker_group_at_most():
    modules = [m for group in conftest.WORKER_GROUPS.values() for m in group]
    assert len(modules) == len(set(modules)), conftest.WORKER_GROUPS
