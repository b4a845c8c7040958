"""The module paths from before the subpackage layout, kept importable.

``import pfpa_blocks.sampled`` (and ``from pfpa_blocks import sensors``) still work in a
user's old script: a meta-path finder answers for the old names with the module now at
the new place, and warns once with a ``DeprecationWarning`` that names it. The old
``sensors`` module was split in three (the hardware, the estimators, the valve's spool),
so its old name gives a module holding the public names of all three. Nothing in the
package imports an old path (``tests/test_architecture.py``).
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings

#: old module (after ``pfpa_blocks.``) -> the module(s) that hold its names now
MOVED: dict[str, tuple[str, ...]] = {
    **{m: (f"model.{m}",) for m in ("numeric", "physics", "params", "blocks")},
    "sensors": ("model.sensors", "control.estimators", "control.sensing", "model.valve"),
    **{m: (f"control.{m}",) for m in ("controllers", "linear", "pid", "estimators",
                                       "registry")},
    **{m: (f"sim.{m}",) for m in ("discrete", "results", "metrics", "loops", "fast",
                                   "kernels", "continuous", "simulate", "sampled", "batch",
                                   "openloop", "excitation", "experiments", "sweep",
                                   "analysis")},
    "tuning": ("course.tuning",),
    **{m: (f"ident.{m}",) for m in ("uncertainty", "simulated_logs", "identify",
                                     "identify_rig")},
    "identify_cli": ("ident.cli",),
}
_PACKAGE = __name__.rpartition(".")[0]


class _Alias(importlib.abc.Loader):
    def __init__(self, old: str, new: tuple[str, ...]):
        self.old, self.new = old, new

    def create_module(self, spec):
        places = ", ".join(f"{_PACKAGE}.{n}" for n in self.new)
        warnings.warn(f"{_PACKAGE}.{self.old} moved to {places} (docs/architecture.md); "
                      "import it from there", DeprecationWarning, stacklevel=3)
        modules = [importlib.import_module(f"{_PACKAGE}.{n}") for n in self.new]
        if len(modules) == 1:
            return modules[0]
        merged = types.ModuleType(spec.name, f"Names of {places}, under their old module.")
        for module in modules:
            for name in dir(module):
                if not name.startswith("_") and not isinstance(getattr(module, name),
                                                               types.ModuleType):
                    setattr(merged, name, getattr(module, name))
        return merged

    def exec_module(self, module):
        pass


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        prefix, _, old = fullname.partition(".")
        if prefix != _PACKAGE or old not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, _Alias(old, MOVED[old]))


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
