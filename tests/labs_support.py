"""Execute the lab notebooks once per test session, for tests/test_labs.py and
tests/test_docs.py, and build the site from the executed copies once.

Each notebook runs top to bottom in a fresh ``python3`` kernel (nbclient), two at a time
(one per core of the build machine). The executed copies are kept in memory so that
the docs test can render them without running them again (``PFPA_DOCS_EXECUTE=false``).
"""
from __future__ import annotations

import asyncio
import atexit
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LABS = ROOT / "labs"
#: Wall-time guidelines [s], one notebook and all of them (reported by tests/test_labs.py,
#: not asserted: the build machine is shared).
NOTEBOOK_BUDGET_S = 150.0
TOTAL_BUDGET_S = 600.0
#: Timeout of one cell [s].
CELL_TIMEOUT_S = 600


@dataclass
class LabRun:
    """The outcome of executing one notebook."""

    path: Path
    notebook: object          # the executed nbformat.NotebookNode (partial on error)
    seconds: float
    error: str | None         # None, or the failing cell's source and traceback


SOLUTIONS = LABS / "solutions"


def notebooks() -> list[Path]:
    """The lab notebooks, in order."""
    return sorted(LABS.glob("*.ipynb"))


def solutions() -> list[Path]:
    """The instructor's solution notebooks (labs/solutions/, kept off the site)."""
    return sorted(SOLUTIONS.glob("*.ipynb"))


def solution_of(lab: Path) -> Path:
    """Where the solution notebook of a lab lives."""
    return SOLUTIONS / f"{lab.stem}_solutions.ipynb"


async def _run_one(path: Path, sem: asyncio.Semaphore) -> LabRun:
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError

    async with sem:
        nb = nbformat.read(path, as_version=4)
        client = NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                allow_errors=False, resources={"metadata": {"path": str(path.parent)}},
                                config=kernel_config())
        t0 = time.perf_counter()
        error = None
        try:
            await client.async_execute(env=_kernel_env())
        except (CellExecutionError, CellTimeoutError) as exc:
            error = str(exc)
        except Exception as exc:  # kernel died, could not start, ...
            error = f"{type(exc).__name__}: {exc}"
        return LabRun(path, nb, time.perf_counter() - t0, error)


async def _run_all(paths, parallel: int):
    sem = asyncio.Semaphore(parallel)
    return await asyncio.gather(*(_run_one(p, sem) for p in paths))


@lru_cache(maxsize=1)
def kernel_config():
    """The kernel manager's part of the repository's Jupyter configuration
    (jupyter/jupyter_server_config.py, what ``make labs`` uses): the kernels get CurveZMQ
    keys, so none warns that it runs over TCP without encryption."""
    from traitlets.config import Config
    from traitlets.config.loader import PyFileConfigLoader

    config = PyFileConfigLoader("jupyter_server_config.py", path=str(ROOT / "jupyter")).load_config()
    return Config({"KernelManager": config.KernelManager})


def _kernel_env() -> dict:
    """The kernels' environment: ours, with matplotlib's inline backend (the Makefile's
    MPLBACKEND=Agg would stop figures from being captured as outputs)."""
    env = dict(os.environ)
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    env.setdefault("PYDEVD_DISABLE_FILE_VALIDATION", "1")
    return env


#: Notebooks executed side by side (one per core of the build machine, at most 2).
PARALLEL = max(1, min(2, os.cpu_count() or 1))
#: Wall time [s] of :func:`executed`'s run of every notebook (set by it).
EXECUTION_WALL_S: list[float] = []


@lru_cache(maxsize=1)
def executed() -> dict[str, LabRun]:
    """Execute every lab and solution notebook once (cached for the session); keyed by
    file name."""
    t0 = time.perf_counter()
    runs = asyncio.run(_run_all(notebooks() + solutions(), PARALLEL))
    EXECUTION_WALL_S.append(time.perf_counter() - t0)
    return {r.path.name: r for r in runs}


def record_notebook_times() -> Path | None:
    """With ``PFPA_RECORD_MEASUREMENTS=1``, write the measurement file
    ``benchmarks/data/notebook_times.json`` (the docs' run-time table, mkdocs_hooks.py)
    from this session's executions; otherwise write nothing (a test run leaves the
    repository as it was). Returns the file written, or None."""
    if os.environ.get("PFPA_RECORD_MEASUREMENTS") != "1":
        return None
    import importlib.util

    spec = importlib.util.spec_from_file_location("pfpa_measurements",
                                                  ROOT / "benchmarks" / "measurements.py")
    measurements = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(measurements)
    runs = executed()
    values = {"notebooks": {str(r.path.relative_to(LABS)): round(r.seconds, 1)
                            for r in runs.values()},
              "count": len(runs), "parallel": PARALLEL,
              "wall_s": round(EXECUTION_WALL_S[-1], 1)}
    return measurements.write("notebook_times", values,
                              "PFPA_RECORD_MEASUREMENTS=1 pytest tests/test_labs.py")


@lru_cache(maxsize=1)
def site_hooks():
    """The site's mkdocs_hooks.py as a module (its rules for pages and labs)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "mkdocs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass
class SiteBuild:
    """The site built from the executed labs."""

    root: Path                # the built site
    returncode: int
    log: str                  # mkdocs' stdout and stderr


@lru_cache(maxsize=1)
def built_site() -> SiteBuild:
    """Build the site once per session with ``mkdocs build --strict``, from a temporary
    copy of docs/ holding the executed notebooks (``PFPA_DOCS_EXECUTE=false``)."""
    import nbformat

    tmp = Path(tempfile.mkdtemp(prefix="pfpa-site-"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    docs = tmp / "docs"
    shutil.copytree(ROOT / "docs", docs, symlinks=False)   # resolves docs/labs -> labs/
    runs = executed()
    for lab in notebooks():
        nbformat.write(runs[lab.name].notebook, docs / "labs" / lab.name)
    site = tmp / "site"
    env = dict(os.environ, PFPA_DOCS_DIR=str(docs), PFPA_DOCS_EXECUTE="false",
               NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "-f", str(ROOT / "mkdocs.yml"), "-d", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    return SiteBuild(site, proc.returncode, proc.stdout + proc.stderr)
