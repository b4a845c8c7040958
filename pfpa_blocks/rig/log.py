"""Run logs that lose nothing: every telemetry sample on disk as it arrives (layer ``rig``).

A run writes two files side by side:

``run.csv``
    one row per control tick received, in arrival order, flushed after every batch read
    from the link. Columns (:data:`CSV_COLUMNS`): ``seq`` (frame sequence number, u16,
    wraps), ``tick`` (firmware tick counter since boot), ``t_s`` (time since START [s]),
    ``x_mm`` (measured position), ``p_kpa`` (measured *absolute* pressure), ``ref_mm``
    (reference x_d), ``u`` (valve command after saturation, [-1, 1]), ``valve_counts``
    (the PWM counts the tick wrote to the valve, TELEMETRY ``valve_counts``;
    :data:`~pfpa_blocks.rig.valve_pwm.VALVE_COUNTS_NONE` on a rig without PWM),
    ``u_valve`` (the command those counts gave the valve,
    :func:`~pfpa_blocks.rig.valve_pwm.applied_command` with the run's ``valve_null`` and
    ``valve_span``; ``nan`` without counts), ``flags`` (the firmware's FLAGS bits),
    ``isr_cycles`` (duration of the previous control tick).
``run.json``
    the sidecar: parameters sent, firmware and protocol versions, package version, start
    time, and, at the end, the link statistics (samples, sequence gaps, missing ticks,
    CRC errors, ...) and whether the run is ``complete``.

The sidecar is written with ``"complete": false`` *before* the first sample, so a run
that dies for any reason (disconnect, timeout, Ctrl-C, even a killed process) is marked
incomplete on disk; it becomes ``true`` only when the run reached its duration cleanly.
:func:`read_log` reads both back and reports an incomplete run instead of hiding it.
"""
from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .valve_pwm import VALVE_COUNTS_NONE

#: CSV columns, in order (see the module docstring for units).
CSV_COLUMNS = ("seq", "tick", "t_s", "x_mm", "p_kpa", "ref_mm", "u", "valve_counts", "u_valve",
               "flags", "isr_cycles")

#: Format of the log files (bumped when the columns change).
LOG_FORMAT = 2
#: The columns of format 1 (before TELEMETRY carried the valve's PWM counts): still read,
#: with ``valve_counts`` VALVE_COUNTS_NONE and ``u_valve`` NaN (the command the valve saw
#: was not recorded), so earlier runs stay usable (e.g. for ``identify_logs``).
CSV_COLUMNS_V1 = tuple(c for c in CSV_COLUMNS if c not in ("valve_counts", "u_valve"))


def sidecar_path(csv_path) -> Path:
    """The JSON sidecar of a CSV log: same name, ``.json`` suffix."""
    return Path(csv_path).with_suffix(".json")


#: The firmware's LINK_STATUS counters that count a loss (bytes or frames that did not
#: get through): zero on a lossless link.
FIRMWARE_LOSSES = ("rx_overflow_bytes", "rx_flushed_bytes", "crc_errors", "length_errors",
                   "unknown_type_frames", "bad_length_frames", "tx_dropped_frames")


def firmware_summary(fw: dict) -> str:
    """One line of the firmware's link counters (a LINK_STATUS dict, or a difference)."""
    return (f"{fw.get('rx_bytes', 0)} B received, {fw.get('rx_overflow_bytes', 0)} B dropped "
            f"(RX buffer full), {fw.get('rx_flushed_bytes', 0)} B flushed after an overflow, "
            f"{fw.get('rx_discarded_bytes', 0)} B discarded by the decoder, "
            f"{fw.get('crc_errors', 0)} CRC errors, {fw.get('length_errors', 0)} length errors, "
            f"{fw.get('unknown_type_frames', 0)} frames of unknown type, "
            f"{fw.get('bad_length_frames', 0)} of wrong length, "
            f"{fw.get('tx_dropped_frames', 0)} frames dropped on TX, "
            f"longest loop pause {fw.get('loop_max_ms', 0)} ms")


@dataclass
class LinkStats:
    """What the link delivered and what it lost, counted (never silently dropped).

    ``samples``: telemetry rows logged; ``seq_gaps``: frames missing by sequence number
    (any message type); ``missing_ticks``: control ticks with no telemetry row;
    ``crc_errors``/``length_errors``/``discarded_bytes``: the decoder's counters;
    ``protocol_errors``: frames with a valid CRC but an unknown type or wrong length;
    ``tx_dropped_flags``: telemetry rows in which the firmware reported having dropped a
    frame itself (TX buffer full); ``fw_errors``: ERROR frames received;
    ``firmware``: the other end, the firmware's LINK_STATUS counters over the same span
    (:data:`FIRMWARE_LOSSES` and the rest; None when they could not be read).
    """

    samples: int = 0
    seq_gaps: int = 0
    missing_ticks: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    discarded_bytes: int = 0
    protocol_errors: int = 0
    tx_dropped_flags: int = 0
    fw_errors: list = field(default_factory=list)
    firmware: dict | None = None

    @property
    def lossless(self) -> bool:
        """No gap, no missing tick, no damaged frame, at either end."""
        fw_ok = self.firmware is None or not any(self.firmware.get(k) for k in FIRMWARE_LOSSES)
        return (self.seq_gaps == 0 and self.missing_ticks == 0 and self.crc_errors == 0
                and self.length_errors == 0 and self.protocol_errors == 0
                and self.tx_dropped_flags == 0 and fw_ok)

    def host_summary(self) -> str:
        """The host end's counters, one line."""
        return (f"{self.samples} samples, {self.seq_gaps} sequence gaps, "
                f"{self.missing_ticks} missing ticks, {self.crc_errors} CRC errors, "
                f"{self.length_errors} length errors, {self.discarded_bytes} bytes discarded, "
                f"{self.protocol_errors} protocol errors, "
                f"{self.tx_dropped_flags} firmware TX drops")

    def summary(self) -> str:
        """Both ends' counters, one line."""
        if self.firmware is None:
            return self.host_summary() + "; firmware counters not read"
        return self.host_summary() + "; firmware: " + firmware_summary(self.firmware)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["lossless"] = self.lossless
        return d


def _now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _jsonable(value):
    """Make parameter values JSON-safe (NaN/inf as strings, dataclasses as dicts)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "__dataclass_fields__"):
        return _jsonable(asdict(value))
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


class RunLog:
    """Writes one run's CSV and sidecar as samples arrive.

    Parameters
    ----------
    path : path-like
        The CSV file (its directory is created). The sidecar is :func:`sidecar_path`.
    meta : dict
        Written into the sidecar (parameters, versions, controller, ...).
    overwrite : bool
        Refuse to replace an existing log unless True.
    """

    def __init__(self, path, meta: dict | None = None, overwrite: bool = True):
        self.path = Path(path)
        if self.path.suffix.lower() != ".csv":
            raise ValueError(f"path={str(path)!r}: the log file name must end in .csv")
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists; pass overwrite=True or choose another name")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.sidecar = sidecar_path(self.path)
        self.meta = {"log_format": LOG_FORMAT, "columns": list(CSV_COLUMNS),
                     "units": {"t_s": "s", "x_mm": "mm", "p_kpa": "kPa (absolute)",
                               "ref_mm": "mm", "u": "-", "valve_counts": "PWM counts",
                               "u_valve": "-", "isr_cycles": "CPU cycles"},
                     "start_time": _now_iso(), "complete": False, "status": "running",
                     **_jsonable(meta or {})}
        self._write_sidecar()
        self._fh = open(self.path, "w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._fh)
        self._csv.writerow(CSV_COLUMNS)
        self._fh.flush()
        self.rows = 0
        self.closed = False

    def append(self, seq: int, tick: int, t_s: float, x: float, p: float, xd: float,
               u: float, valve_counts: int, u_valve: float, flags: int,
               isr_cycles: int) -> None:
        """One telemetry sample in SI (x, xd [m], p [Pa]); written in the CSV's units."""
        self._csv.writerow((seq, tick, f"{t_s:.3f}", f"{x * 1e3:.9g}", f"{p * 1e-3:.9g}",
                            f"{xd * 1e3:.9g}", f"{u:.9g}", valve_counts, f"{u_valve:.9g}",
                            flags, isr_cycles))
        self.rows += 1

    def flush(self) -> None:
        """Push the rows written so far to the operating system (so a crash keeps them)."""
        if not self.closed:
            self._fh.flush()

    def finish(self, complete: bool, stats: LinkStats | None = None, reason: str | None = None,
               **extra) -> None:
        """Close the CSV and write the final sidecar. Safe to call more than once."""
        if self.closed:
            return
        self._fh.flush()
        try:
            os.fsync(self._fh.fileno())
        except OSError:
            pass
        self._fh.close()
        self.closed = True
        self.meta.update({"complete": bool(complete), "status": "complete" if complete else "incomplete",
                          "end_time": _now_iso(), "rows": self.rows, "reason": reason,
                          **_jsonable(extra)})
        if stats is not None:
            self.meta["link"] = stats.to_dict()
        self._write_sidecar()

    def _write_sidecar(self) -> None:
        tmp = self.sidecar.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.meta, indent=2, default=str) + "\n", encoding="utf-8")
        os.replace(tmp, self.sidecar)


def read_log(path, allow_incomplete: bool = True) -> tuple[dict, dict]:
    """Read a CSV log and its sidecar.

    Returns
    -------
    columns : dict of ndarray
        One array per CSV column, in the CSV's units (mm, kPa, s).
    meta : dict
        The sidecar (``meta["complete"]`` says whether the run finished cleanly; a missing
        sidecar counts as incomplete).

    Raises
    ------
    ValueError
        If the CSV's header is neither :data:`CSV_COLUMNS` nor a format-1 log's
        (:data:`CSV_COLUMNS_V1`), or the run is incomplete and ``allow_incomplete`` is
        False.
    """
    path = Path(path)
    side = sidecar_path(path)
    meta = json.loads(side.read_text(encoding="utf-8")) if side.exists() else {
        "complete": False, "status": "no sidecar"}
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        names = tuple(header or ())
        if names not in (CSV_COLUMNS, CSV_COLUMNS_V1):
            raise ValueError(f"{path}: header {header} is not the rig log's {list(CSV_COLUMNS)} "
                             f"(nor format 1's {list(CSV_COLUMNS_V1)})")
        rows = [r for r in reader if len(r) == len(names)]  # a torn last line is skipped
    ints = {"seq", "tick", "valve_counts", "flags", "isr_cycles"}
    cols = {}
    for i, name in enumerate(names):
        dtype = np.int64 if name in ints else float
        cols[name] = np.array([r[i] for r in rows], dtype=dtype) if rows else np.zeros(0, dtype)
    if names == CSV_COLUMNS_V1:
        cols["valve_counts"] = np.full(len(rows), VALVE_COUNTS_NONE, dtype=np.int64)
        cols["u_valve"] = np.full(len(rows), math.nan)
    cols = {name: cols[name] for name in CSV_COLUMNS}
    if not meta.get("complete", False) and not allow_incomplete:
        raise ValueError(f"{path}: the run is incomplete ({meta.get('reason') or meta.get('status')}); "
                         "pass allow_incomplete=True to read the samples it kept")
    return cols, meta
