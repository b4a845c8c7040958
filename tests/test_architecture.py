"""The package's module import graph: no cycles, and the layering of docs/architecture.md.

The graph is read from the source with ``ast``: every ``import``/``from ... import`` of a
``pfpa_blocks`` module, at module level *and* inside functions (a function-level import
that breaks a cycle is still a cycle), except those under ``if TYPE_CHECKING:``
(annotations only, never executed).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pfpa_blocks"


def _modules() -> dict[str, tuple[Path, bool]]:
    """``{dotted name: (file, is_package)}`` for every module of pfpa_blocks."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Import nodes of a module, skipping ``if TYPE_CHECKING:`` bodies."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def _targets(module: str, is_pkg: bool, node, modules) -> set[str]:
    """The pfpa_blocks modules an import node loads (a submodule if the imported name
    is one, else the package or module named)."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name.split(".")[0] == "pfpa_blocks"}
    if node.level:
        base = module.split(".") if is_pkg else module.split(".")[:-1]
        base = base[:len(base) - (node.level - 1)]
        full = ".".join(base + ([node.module] if node.module else []))
    else:
        full = node.module or ""
    if full.split(".")[0] != "pfpa_blocks":
        return set()
    return {f"{full}.{a.name}" if f"{full}.{a.name}" in modules else full for a in node.names}


def import_graph() -> dict[str, set[str]]:
    """``{module: modules it imports}`` within pfpa_blocks."""
    modules = _modules()
    graph = {}
    for name, (path, is_pkg) in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        graph[name] = {t for node in _imports(tree)
                       for t in _targets(name, is_pkg, node, modules) if t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt, path + [nxt])
                if found:
                    return found
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start, [start])
            if found:
                return found
    return None


def test_the_graph_reader_sees_function_level_imports_and_skips_type_checking(tmp_path):
    src = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import X\n"
           "def f():\n    from . import c\n")
    nodes = list(_imports(ast.parse(src)))
    mods = {"pfpa_blocks.a": None, "pfpa_blocks.b": None, "pfpa_blocks.c": None}
    found = set().union(*(_targets("pfpa_blocks.a", False, n, mods) for n in nodes))
    assert found == {"pfpa_blocks.c"}


def test_find_cycle_reports_a_cycle_and_accepts_a_dag():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "pfpa_blocks.model.physics" in graph and "pfpa_blocks.rig.protocol" in graph
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


DOC = PACKAGE.parent / "docs" / "architecture.md"


def documented_layers() -> list[set[str]]:
    """The ```layers block of docs/architecture.md, bottom layer first: each line names
    the entries of ``pfpa_blocks/`` (subpackages and top-level modules) of one layer."""
    text = DOC.read_text()
    block = text.split("```layers\n", 1)[1].split("```", 1)[0]
    return [{name.strip() for name in line.split(",")} for line in block.splitlines()
            if line.strip()]


def _layer_of(module: str, layers) -> int:
    """Index of a module's layer: the layer of its top-level entry
    (``pfpa_blocks.sim.sampled`` is in ``sim``; the package's ``__init__`` is
    ``pfpa_blocks``)."""
    short = module[len("pfpa_blocks."):] if module != "pfpa_blocks" else module
    top = short.split(".")[0]
    for i, layer in enumerate(layers):
        if top in layer:
            return i
    raise AssertionError(f"{module} is in no layer of docs/architecture.md")


def layer_violations(graph: dict[str, set[str]], layers) -> list[str]:
    """Every import of a module in the same or a higher layer, from another entry:
    modules of one subpackage import each other freely (the no-cycle test holds them)."""
    wrong = []
    for module, targets in sorted(graph.items()):
        here = _layer_of(module, layers)
        for target in sorted(targets):
            same_entry = (module.split(".")[:2] == target.split(".")[:2]
                          and module != "pfpa_blocks" and target != "pfpa_blocks")
            if not same_entry and _layer_of(target, layers) >= here:
                wrong.append(f"{module} (layer {here}) imports {target} "
                             f"(layer {_layer_of(target, layers)})")
    return wrong


def test_every_entry_of_the_package_is_in_a_documented_layer():
    layers = documented_layers()
    entries = {p.stem if p.suffix == ".py" else p.name for p in PACKAGE.iterdir()
               if (p.suffix == ".py" and p.stem != "__init__")
               or (p.is_dir() and (p / "__init__.py").exists())}
    documented = set().union(*layers) - {"pfpa_blocks"}
    assert entries == documented
    assert len(entries) + 1 <= 12  # the __init__ counts as an entry too


def test_every_module_imports_only_lower_layers_of_the_documented_layering():
    wrong = layer_violations(import_graph(), documented_layers())
    assert not wrong, "\n".join(wrong)


def test_the_layering_check_catches_an_upward_import_and_allows_a_sibling():
    layers = [{"model"}, {"control"}, {"sim"}]
    graph = {"pfpa_blocks.model.physics": {"pfpa_blocks.sim.sampled"},   # upward: wrong
             "pfpa_blocks.sim.sampled": {"pfpa_blocks.sim.kernels",    # sibling: fine
                                         "pfpa_blocks.model.physics"}, # downward: fine
             "pfpa_blocks.sim.kernels": set()}
    assert layer_violations(graph, layers) == [
        "pfpa_blocks.model.physics (layer 0) imports pfpa_blocks.sim.sampled (layer 2)"]
    with pytest.raises(AssertionError, match="in no layer"):
        _layer_of("pfpa_blocks.nowhere", layers)


def test_the_real_tree_with_a_deliberate_upward_import_fails_the_check():
    graph = import_graph()
    graph["pfpa_blocks.model.physics"] = graph["pfpa_blocks.model.physics"] | {
        "pfpa_blocks.control.estimators"}
    assert layer_violations(graph, documented_layers()) == [
        "pfpa_blocks.model.physics (layer 1) imports pfpa_blocks.control.estimators (layer 2)"]


def test_every_module_of_a_subpackage_names_its_layer_in_its_docstring():
    missing = []
    for path in sorted(PACKAGE.glob("*/*.py")):
        if path.name == "__init__.py":
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if f"layer ``{path.parent.name}``" not in doc:
            missing.append(str(path.relative_to(PACKAGE)))
    assert not missing, "modules whose docstring does not name their layer: " + ", ".join(missing)


def test_no_module_imports_an_old_path_from_before_the_layout():
    from pfpa_blocks._legacy import MOVED

    old = {f"pfpa_blocks.{m}" for m in MOVED}
    used = {(m, t) for m, ts in import_graph().items() for t in ts if t in old}
    assert not used


def test_an_old_module_path_still_imports_with_a_warning_naming_the_new_place():
    import importlib
    import sys

    sys.modules.pop("pfpa_blocks.sampled", None)
    with pytest.warns(DeprecationWarning, match="pfpa_blocks.sim.sampled"):
        old = importlib.import_module("pfpa_blocks.sampled")
    from pfpa_blocks.sim import sampled

    assert old is sampled
    sys.modules.pop("pfpa_blocks.sensors", None)
    with pytest.warns(DeprecationWarning, match="pfpa_blocks.control.sensing"):
        old_sensors = importlib.import_module("pfpa_blocks.sensors")
    from pfpa_blocks.control.sensing import SensorSuite
    from pfpa_blocks.model.sensors import ADC

    assert old_sensors.SensorSuite is SensorSuite and old_sensors.ADC is ADC


def _documented_chains() -> dict[str, list[tuple]]:
    """Rows of the chains table: ``{controller: [(block, inputs, outputs, states)]}``."""
    rows: dict[str, list[tuple]] = {}
    for line in DOC.read_text().splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0] in ("smc", "pidsmc", "pid"):
            split = [[s.strip() for s in c.replace("`", "").split(",")] for c in cells[2:]]
            rows.setdefault(cells[0], []).append((cells[1], *split))
    return rows


@pytest.mark.parametrize("controller", ["smc", "pidsmc", "pid"])
def test_the_documented_chain_is_the_registered_one(controller):
    import pfpa_blocks as pb

    loop = pb.closed_loop(controller)
    chain = [k for k in loop.pfpa.blocks if k not in ("reference", "valve", "plant")]
    documented = _documented_chains()[controller]
    assert [row[0] for row in documented] == chain
    for name, inputs, outputs, states in documented:
        sys = loop.pfpa.blocks[name]
        assert list(sys.input_labels) == inputs
        assert list(sys.output_labels) == outputs
        assert list(sys.state_labels) == states


def _documented_sampled_chains() -> dict[str, tuple[str, bool]]:
    """Rows of the sampled-chain table: ``{controller: (law class, has post gains)}``."""
    rows = {}
    for line in DOC.read_text().splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and cells[0] in ("smc", "pidsmc", "pid"):
            rows[cells[0]] = (cells[1], cells[4] != "none")
    return rows


@pytest.mark.parametrize("controller", ["smc", "pidsmc", "pid"])
def test_the_documented_sampled_chain_is_the_registered_one(controller):
    from pfpa_blocks.model.params import FilterParams
    from pfpa_blocks.control.registry import CONTROLLERS

    spec = CONTROLLERS[controller]
    chain = spec.sampled_chain(None, spec.default_gains(None), FilterParams())
    law = type(chain.law)
    assert _documented_sampled_chains()[controller] == (
        f"{law.__module__.rsplit('.', 1)[1]}.{law.__name__}", chain.post is not None)


def test_an_old_module_as_an_attribute_of_the_package_warns_and_gives_the_new_one():
    import pfpa_blocks as pb
    from pfpa_blocks.model import blocks

    with pytest.warns(DeprecationWarning, match="pfpa_blocks.model.blocks"):
        assert pb.blocks is blocks
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        pb.nosuch  # noqa: B018
