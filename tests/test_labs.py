"""The lab notebooks: each runs top to bottom without error (its wall time is reported,
not asserted: the build machine is shared, and timing belongs in benchmarks/), is stored
clean, and follows the lab template (objectives, theory with equation numbers,
student time, prerequisites and rig need in the first cell, exercises with points,
self-checks, public API only). The instructor's solution notebooks (labs/solutions/) run
too, and cover every exercise of their lab with the lab's points.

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
SOLUTIONS = labs_support.solutions()
EVERY = NOTEBOOKS + SOLUTIONS
EVERY_IDS = [str(p.relative_to(labs_support.LABS)) for p in EVERY]
FIRST_CELL_FIELDS = labs_support.site_hooks().LAB_FIRST_CELL_FIELDS
_EXERCISE = re.compile(r"^(\d+)\. \*\*(.+?)\*\*(?: \*\((\d+) points\)\*)?", re.M)
_SOLVED = re.compile(r"^### Exercise (\d+): (.+?) \((\d+) points\)", re.M)

#: The labs that must exist (the others are added as their APIs land).
REQUIRED = {"01_modeling.ipynb", "02_linearization_pid.ipynb", "03_sliding_mode.ipynb",
            "04_pidsmc_tuning.ipynb", "05_running_the_rig.ipynb", "06_robustness.ipynb",
            "07_state_estimation.ipynb", "08_identifying_your_rig.ipynb"}


def test_required_notebooks_exist():
    missing = REQUIRED - set(IDS)
    assert not missing, f"missing lab notebooks: {sorted(missing)}"


@pytest.mark.parametrize("path", EVERY, ids=EVERY_IDS)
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


@pytest.mark.parametrize("path", EVERY, ids=EVERY_IDS)
def test_notebook_runs(path):
    run = labs_support.executed()[path.name]
    if run.error is not None:
        pytest.fail(f"{path.name} failed after {run.seconds:.1f} s:\n{run.error}", pytrace=False)
    if path.parent == labs_support.LABS:
        figures = sum(1 for c in run.notebook.cells if c.cell_type == "code"
                      for o in c.get("outputs", []) if "image/png" in o.get("data", {}))
        assert figures >= 1, f"{path.name} produced no figure"


def _exercises(nb) -> list[tuple[int, str, int | None]]:
    cell = next(c.source for c in nb.cells if c.cell_type == "markdown" and "## Exercises" in c.source)
    body = cell.split("## Exercises", 1)[1]
    return [(int(n), title, int(pts) if pts else None) for n, title, pts in _EXERCISE.findall(body)]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_first_cell_states_student_time_prerequisites_and_rig(path):
    first = nbformat.read(path, as_version=4).cells[0].source
    missing = [f for f in FIRST_CELL_FIELDS if not re.search(rf"\*\*{f}:\*\* *\S", first)]
    assert not missing, f"{path.name}: the first cell does not state {missing}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_every_exercise_carries_points(path):
    exercises = _exercises(nbformat.read(path, as_version=4))
    assert exercises, f"{path.name}: no numbered exercises"
    assert [n for n, _, _ in exercises] == list(range(1, len(exercises) + 1))
    unscored = [f"{n}. {t}" for n, t, pts in exercises if not pts]
    assert not unscored, f"{path.name}: exercises without '*(N points)*': {unscored}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_solution_covers_every_exercise_with_its_points(path):
    solution = labs_support.solution_of(path)
    assert solution.exists(), f"{path.name} has no solution notebook at {solution}"
    text = "\n".join(c.source for c in nbformat.read(solution, as_version=4).cells
                     if c.cell_type == "markdown")
    lab = {n: (t.rstrip("."), pts) for n, t, pts in _exercises(nbformat.read(path, as_version=4))}
    solved = {int(n): (t, int(pts)) for n, t, pts in _SOLVED.findall(text)}
    assert solved == lab, f"{solution.name}: exercises/points differ from the lab's:\n{solved}\n{lab}"
    blocks = re.split(r"^### Exercise \d+", text, flags=re.M)[1:]
    empty = [i + 1 for i, b in enumerate(blocks)
             if not re.search(r"\*\*Expected outcome\.\*\* \S", b) or "**Grading.**" not in b]
    assert not empty, f"{solution.name}: exercises without an expected outcome and grading: {empty}"


def test_every_solution_belongs_to_a_lab():
    labs = {labs_support.solution_of(p) for p in NOTEBOOKS}
    stray = [p.name for p in SOLUTIONS if p not in labs]
    assert not stray, f"solution notebooks without a lab: {stray}"


def test_total_run_time():
    runs = labs_support.executed()
    total = sum(r.seconds for r in runs.values())
    report = ", ".join(f"{name} {r.seconds:.1f} s" for name, r in sorted(runs.items()))
    print(f"\nnotebook run times: {report}; total {total:.1f} s "
          f"(guideline: {labs_support.TOTAL_BUDGET_S:.0f} s for all, "
          f"{labs_support.NOTEBOOK_BUDGET_S:.0f} s for one)")
    assert sorted(runs) == sorted(p.name for p in EVERY), "every lab and solution was executed"
    written = labs_support.record_notebook_times()   # PFPA_RECORD_MEASUREMENTS=1 only
    if written:
        print(f"measurement file written: {written.relative_to(labs_support.ROOT)}")
