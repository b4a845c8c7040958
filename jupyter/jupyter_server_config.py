"""The repository's own Jupyter server configuration, used by ``make labs`` (students)
and ``make labs-instructor`` (the Makefile puts this folder on JUPYTER_CONFIG_PATH).

* Notebooks are saved without outputs: the pre-save hook clears every code cell's
  outputs and execution count, and drops what a run adds to the metadata (the widget
  state, cell timings and scroll/collapse flags; the kernel's language_info is kept as
  the stored file has it, or left out if it has none). The labs
  are stored that way (tests/test_labs.py), so opening, running and saving a lab leaves
  ``git status`` clean; the figures come back by running the notebook.
* The students' file browser does not list ``solutions/`` (``PFPA_LABS_ROLE`` unset or
  ``student``); ``make labs-instructor`` sets ``PFPA_LABS_ROLE=instructor`` and lists it.
* Kernels get CurveZMQ keys from the server (the python3 kernelspec declares it supports
  them), so the kernel does not warn "running over TCP without encryption".
"""
from __future__ import annotations

import json
import os
from pathlib import Path

#: Notebook metadata a run adds and a stored lab does not carry.
RUN_METADATA = ("widgets", "language_info")
#: Cell metadata a run or the browser adds (timings, scroll and collapse state).
RUN_CELL_METADATA = ("execution", "scrolled", "collapsed", "jupyter", "trusted",
                     "ExecuteTime")


def strip_run_state(notebook: dict, stored_metadata: dict | None = None) -> dict:
    """Clear what running a notebook adds, in place (outputs, execution counts, run
    metadata); a key of :data:`RUN_METADATA` keeps the value ``stored_metadata`` (the
    notebook metadata of the file being overwritten) gives it. Returns the notebook."""
    metadata = notebook.setdefault("metadata", {})
    for key in RUN_METADATA:
        if stored_metadata and key in stored_metadata:
            metadata[key] = stored_metadata[key]
        else:
            metadata.pop(key, None)
    for cell in notebook.get("cells", []):
        for key in RUN_CELL_METADATA:
            cell.get("metadata", {}).pop(key, None)
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
    return notebook


def save_without_outputs(model, path=None, contents_manager=None, **kwargs):
    """jupyter_server's pre-save hook: a notebook is written without its run state."""
    if model.get("type") != "notebook" or not isinstance(model.get("content"), dict):
        return
    # the file being overwritten, read from disk: JupyterLab's contents manager is the
    # asynchronous one, whose get() a (synchronous) hook cannot await
    stored = None
    root = getattr(contents_manager, "root_dir", None)
    if root and path:
        try:
            stored = json.loads((Path(root) / path.lstrip("/")).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            stored = None
    strip_run_state(model["content"], stored.get("metadata", {}) if stored else None)


c = get_config()  # noqa: F821 (defined by traitlets when it loads this file)
c.ContentsManager.pre_save_hook = save_without_outputs
if os.environ.get("PFPA_LABS_ROLE", "student") != "instructor":
    c.ContentsManager.hide_globs = [
        "__pycache__", "*.pyc", "*.pyo", ".DS_Store", "*~", "*.so", "*.dylib",  # the defaults
        "solutions",
    ]
c.KernelManager.transport_encryption = "auto"
