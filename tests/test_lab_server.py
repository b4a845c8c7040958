"""The repository's Jupyter configuration (jupyter/jupyter_server_config.py, used by
``make labs`` and ``make labs-instructor``), through jupyter_server's own contents
manager and jupyter_client's kernel manager, configured from that file:

* saving a lab that has been run (outputs, execution counts, widget state, the kernel's
  language_info, cell timings) writes the stored file byte for byte, so a lab session
  leaves ``git status`` clean: for a run made up here, and for the real runs of every lab
  and solution (the session's executions, tests/labs_support.py);
* the students' file browser does not list ``solutions/``; the instructors' does;
* a kernel started with that configuration does not warn that it runs over TCP without
  encryption (and it does without the configuration: the check can fail).
"""
from __future__ import annotations

import asyncio
import copy
import json
import shutil
import subprocess

import nbformat
import pytest

import labs_support

jupyter_server = pytest.importorskip("jupyter_server", reason="jupyter_server (the labs or dev extra) is not installed")
from jupyter_server.services.contents.filemanager import (  # noqa: E402
    AsyncFileContentsManager, FileContentsManager)
from traitlets.config import Config  # noqa: E402
from traitlets.config.loader import PyFileConfigLoader  # noqa: E402

CONFIG = labs_support.ROOT / "jupyter" / "jupyter_server_config.py"
EVERY = labs_support.notebooks() + labs_support.solutions()
EVERY_IDS = [str(p.relative_to(labs_support.LABS)) for p in EVERY]


def repo_config(role: str, monkeypatch) -> Config:
    """The configuration ``make labs`` (role student) or ``make labs-instructor`` loads."""
    monkeypatch.setenv("PFPA_LABS_ROLE", role)
    return PyFileConfigLoader(CONFIG.name, path=str(CONFIG.parent)).load_config()


@pytest.fixture
def labs_copy(tmp_path):
    """A copy of labs/ (the server's root in ``make labs``)."""
    root = tmp_path / "labs"
    shutil.copytree(labs_support.LABS, root, ignore=shutil.ignore_patterns(".ipynb_checkpoints"))
    return root


def save(root, config, relpath: str, notebook, manager=AsyncFileContentsManager) -> bytes:
    """Save ``notebook`` as JupyterLab does (a PUT of the notebook model through the
    server's contents manager: the asynchronous one, JupyterLab's default, or the
    synchronous one) and return the file's bytes."""
    cm = manager(root_dir=str(root), config=config)
    model = {"type": "notebook", "format": "json", "content": json.loads(nbformat.writes(notebook))}
    saved = cm.save(model, relpath)
    if asyncio.iscoroutine(saved):
        asyncio.run(saved)
    return (root / relpath).read_bytes()


def as_run(notebook):
    """A notebook as a run leaves it: outputs, counts, widget state, run metadata."""
    nb = copy.deepcopy(notebook)
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.2"}
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    for n, cell in enumerate(nb.cells):
        cell.metadata["execution"] = {"iopub.execute_input": "2026-12-22T02:00:00Z"}
        if cell.cell_type == "code":
            cell.execution_count = n + 1
            cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="ran\n")]
            cell.metadata["scrolled"] = True
    return nb


@pytest.mark.parametrize("role, manager", [("student", AsyncFileContentsManager),
                                           ("instructor", FileContentsManager)])
def test_a_saved_run_is_the_stored_file(role, manager, labs_copy, monkeypatch):
    config = repo_config(role, monkeypatch)
    for path in EVERY:
        rel = str(path.relative_to(labs_support.LABS))
        stored = path.read_bytes()
        ran = as_run(nbformat.read(path, as_version=4))
        assert save(labs_copy, config, rel, ran, manager) == stored, \
            f"{rel}: saving a run changed the file"
    # without the repository's configuration the same save writes the outputs: the
    # comparison above can fail
    rel = EVERY_IDS[0]
    assert save(labs_copy, Config(), rel, as_run(nbformat.read(EVERY[0], as_version=4))) != \
        EVERY[0].read_bytes()


@pytest.mark.parametrize("path", EVERY, ids=EVERY_IDS)
def test_saving_the_executed_lab_leaves_it_unchanged(path, labs_copy, monkeypatch):
    run = labs_support.executed()[path.name]
    assert run.error is None, run.error
    rel = str(path.relative_to(labs_support.LABS))
    assert any(c.get("execution_count") for c in run.notebook.cells if c.cell_type == "code")
    assert save(labs_copy, repo_config("student", monkeypatch), rel, run.notebook) == \
        path.read_bytes(), f"{rel}: saving the executed notebook changed the stored file"


@pytest.mark.parametrize("role, listed", [("student", False), ("instructor", True)])
def test_solutions_are_listed_for_instructors_only(role, listed, labs_copy, monkeypatch):
    cm = FileContentsManager(root_dir=str(labs_copy), config=repo_config(role, monkeypatch))
    names = {entry["name"] for entry in cm.get("", content=True)["content"]}
    assert {p.name for p in labs_support.notebooks()} <= names
    assert ("solutions" in names) == listed, sorted(names)


@pytest.mark.parametrize("configured", [True, False])
def test_kernel_does_not_warn_of_unencrypted_tcp(configured, tmp_path, monkeypatch):
    from jupyter_client import KernelManager

    config = repo_config("student", monkeypatch) if configured else Config()
    km = KernelManager(kernel_name="python3", config=config)
    log = tmp_path / "kernel.log"
    with open(log, "w") as sink:
        km.start_kernel(stdout=sink, stderr=sink, stdin=subprocess.DEVNULL)
        kc = km.client()
        try:
            kc.start_channels()
            kc.wait_for_ready(timeout=120)
            reply = kc.execute_interactive("x = 6 * 7", timeout=60)
            assert reply["content"]["status"] == "ok"
        finally:
            kc.stop_channels()
            km.shutdown_kernel(now=True)
    warned = "without encryption" in log.read_text()
    assert warned != configured, log.read_text()[-2000:]
