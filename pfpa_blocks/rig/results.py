"""Rig data as a simulation result: the same type as :func:`pfpa_blocks.sim.simulate`
(layer ``rig``).

:class:`RigResult` is a :class:`pfpa_blocks.sim.simulate.SimulationResult` (a
``ct.TimeResponseData``) with outputs ``x`` [m], ``xd`` [m], ``u`` [-] and ``p`` [Pa,
absolute], so ``res["x"]``, :func:`pfpa_blocks.sim.metrics.response_metrics`, the tracking
plots and the comparison table work on rig data unchanged. Extra attributes: ``meta``
(the sidecar), ``stats`` (:class:`~pfpa_blocks.rig.log.LinkStats`), ``flags``, ``seq``,
``tick``, ``complete``, ``log_path``.
"""
from __future__ import annotations

import numpy as np

from ..sim.results import SimulationResult
from .log import LinkStats, read_log

#: Output signals of a rig result, in order, in SI.
RIG_OUTPUTS = ("x", "xd", "u", "p")


class RigResult(SimulationResult):
    """A rig (or emulator, or firmware-in-the-loop) run; see the module docstring."""


def rig_result(t_s, x_m, xd_m, u, p_pa, flags=None, seq=None, tick=None, meta=None,
               stats=None, complete=True, log_path=None, sysname="rig") -> RigResult:
    """Build a :class:`RigResult` from per-tick arrays in SI units."""
    t = np.asarray(t_s, dtype=float)
    outputs = np.vstack([np.asarray(a, dtype=float).reshape(-1) for a in (x_m, xd_m, u, p_pa)]) \
        if t.size else np.zeros((len(RIG_OUTPUTS), 0))
    res = RigResult(t, outputs, None, None, output_labels=list(RIG_OUTPUTS), sysname=sysname,
                    title=f"{sysname} run", issiso=False, squeeze=False)
    res.flags = np.asarray(flags if flags is not None else np.zeros(t.size), dtype=np.int64)
    res.seq = None if seq is None else np.asarray(seq, dtype=np.int64)
    res.tick = None if tick is None else np.asarray(tick, dtype=np.int64)
    res.meta = dict(meta or {})
    res.stats = stats
    res.complete = bool(complete)
    res.log_path = log_path
    return res


def load_result(path) -> RigResult:
    """Read a CSV log (and sidecar) written by a rig run back as a :class:`RigResult`."""
    cols, meta = read_log(path)
    link = meta.get("link")
    stats = None
    if isinstance(link, dict):
        stats = LinkStats(**{k: v for k, v in link.items() if k in LinkStats.__dataclass_fields__})
    return rig_result(cols["t_s"], cols["x_mm"] * 1e-3, cols["ref_mm"] * 1e-3, cols["u"],
                      cols["p_kpa"] * 1e3, flags=cols["flags"], seq=cols["seq"],
                      tick=cols["tick"], meta=meta, stats=stats,
                      complete=bool(meta.get("complete", False)), log_path=str(path),
                      sysname=str(meta.get("rig", "rig")))
