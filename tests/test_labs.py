"""The lab notebooks: each runs top to bottom without error, within its time budget, is
stored clean, and follows the lab template (objectives, theory with equation numbers,
exercises, self-checks, public API only).

The notebooks are executed once per session by :mod:`labs_support` (shared with
tests/test_docs.py, which renders the executed copies).
"""
from __future__ import annotations

import re

import nbformat
import pytest

import labs_support

NOTEBOOKS = labs_support.notebooks()
IDS = [p.name for p in NOTEBOOKS]

#: The labs that must exist (the others are added as their APIs land).
REQUIRED = {"01_modeling.ipynb", "02_linearization_pid.ipynb", "03_sliding_mode.ipynb",
            "04_pidsmc_tuning.ipynb", "05_running_the_rig.ipynb", "06_robustness.ipynb",
            "07_state_estimation.ipynb", "08_identifying_your_rig.ipynb"}


def test_required_notebooks_exist():
    missing = REQUIRED - set(IDS)
    assert not missing, f"missing lab notebooks: {sorted(missing)}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.outputs or c.execution_count is not None)]
    assert not dirty, (f"{path.name}: cells {dirty} carry outputs; clear them with "
                       f"`jupyter nbconvert --clear-output --inplace {path}`")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_follows_the_lab_template(path):
    nb = nbformat.read(path, as_version=4)
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# Lab ")
    assert "Learning objectives" in text
    assert "## Exercises" in text
    assert re.search(r"\bEqs? \d+", text), "theory must cite the paper's equation numbers"
    assert code.count("assert ") >= 3, "at least three self-check asserts"
    # public API only: no private names from the package
    private = re.findall(r"pfpa_blocks(?:\.\w+)*\._\w+|\bpb(?:\.\w+)*\._\w+"
                         r"|from pfpa_blocks[\w.]* import[^\n]*\b_\w+", code)
    assert not private, f"{path.name} uses private names: {private}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs(path):
    run = labs_support.executed()[path.name]
    if run.error is not None:
        pytest.fail(f"{path.name} failed after {run.seconds:.1f} s:\n{run.error}", pytrace=False)
    assert run.seconds < labs_support.NOTEBOOK_BUDGET_S, (
        f"{path.name} took {run.seconds:.0f} s, over its {labs_support.NOTEBOOK_BUDGET_S:.0f} s budget")
    figures = sum(1 for c in run.notebook.cells if c.cell_type == "code"
                  for o in c.get("outputs", []) if "image/png" in o.get("data", {}))
    assert figures >= 1, f"{path.name} produced no figure"


def test_total_run_time():
    runs = labs_support.executed()
    total = sum(r.seconds for r in runs.values())
    report = ", ".join(f"{name} {r.seconds:.1f} s" for name, r in sorted(runs.items()))
    print(f"\nlab run times: {report}; total {total:.1f} s")
    assert total < labs_support.TOTAL_BUDGET_S, f"labs took {total:.0f} s in all: {report}"
