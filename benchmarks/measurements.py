"""Measurement files: the numbers the docs print, as a test, a benchmark or a script
measured them, with when and on what machine.

``benchmarks/data/<name>.json`` holds one object::

    {"name": ..., "measured": "2026-12-22T02:10:00+00:00", "machine": "2 cores, x86_64,
     <CPU model>, Linux 6.1", "load_average": [1m, 5m, 15m] (at the end of the run),
     "command": "what produced it", "values": {...}}

The site's hooks (mkdocs_hooks.py) substitute ``{{ measured NAME KEY FORMAT }}`` in a
page by ``values[KEY]`` (a dotted path) formatted with ``FORMAT``, and
``{{ measured-at NAME }}`` by the date, machine and load; a missing file or key fails
the build. Nothing here is typed by hand: rerun the command to refresh a file.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"


def machine() -> str:
    """Cores, architecture, CPU model and OS of this machine (no host name)."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    parts = [f"{os.cpu_count()} cores", platform.machine(), model,
             f"{platform.system()} {platform.release().split('-')[0]}"]
    return ", ".join(p for p in parts if p)


def write(name: str, values: dict, command: str, data_dir: Path = DATA) -> Path:
    """Write ``data_dir/<name>.json`` with ``values`` and when/where/how they were
    measured; returns the path."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    record = {"name": name,
              "measured": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
              "machine": machine(), "load_average": load, "command": command,
              "values": values}
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / f"{name}.json"
    path.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def read(name: str, data_dir: Path = DATA) -> dict:
    """The record of ``data_dir/<name>.json`` (FileNotFoundError if it was never written)."""
    return json.loads((data_dir / f"{name}.json").read_text(encoding="utf-8"))


def value(record: dict, key: str):
    """``record["values"]`` at the dotted path ``key`` (KeyError naming the key)."""
    node = record["values"]
    for part in key.split("."):
        if isinstance(node, list):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise KeyError(f"{record['name']}: no value {key!r} (at {part!r})")
    return node


def when_and_where(record: dict) -> str:
    """"2026-12-22 on 2 cores, ... (load average 2.1)" for a page."""
    day = record["measured"][:10]
    load = record.get("load_average")
    at = f" (load average {load[0]:.1f} at the end)" if load else ""
    return f"{day} on {record['machine']}{at}, by `{record['command']}`"
