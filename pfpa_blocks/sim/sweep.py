"""Model-mismatch sweeps and Monte Carlo: the plant perturbed, the controller's model not
(layer ``sim``).

The controller keeps its own model (the paper's parameters) while the *plant* gets
multipliers on its stiffness scale, damping, discharge coefficient and supply gauge
pressure (default +/-20 %). Each case is one simulation in any setting (``"ideal"``
continuous, ``"sampled"`` 1 kHz, ``"realistic"`` 1 kHz with sensors and valve); the
result is a tidy table, one row per case.

The sampled-data settings run compiled in batches of :data:`BATCH_CASES` cases
(:mod:`pfpa_blocks.sim.batch`: one compiled call per batch, on all cores of this process by
default); the continuous setting one case per task. Any
:class:`concurrent.futures.Executor` can run the tasks (default for the continuous
setting, or without numba: a local process pool over all cores); a Dask cluster's
``client.get_executor()`` works unchanged. The case parameters
and each case's noise seed are drawn up front from one seed, so the table does not
depend on the executor, the number of workers or the completion order::

    from pfpa_blocks.sim.sweep import mismatch_cases, sweep
    table = sweep(mismatch_cases(64, seed=1), controller="pidsmc", duration=5.0)
    table.to_csv("sweep.csv")

    from dask.distributed import Client, LocalCluster     # optional extra: dask
    with Client(LocalCluster(n_workers=4)) as client:
        same = sweep(mismatch_cases(64, seed=1), executor=client.get_executor(), ...)
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels
from .batch import BatchUnsupported, simulate_sampled_batch
from .experiments import SETTINGS
from .loops import closed_loop
from .metrics import response_metrics, tracking_metrics
from ..model.params import PlantParams, Trajectory, check_range
from .sampled import simulate_sampled
from .simulate import simulate

#: Plant parameters a mismatch case can scale, and how each multiplier is applied.
FACTORS = ("stiffness_scale", "damping", "discharge_coefficient", "p_supply_gauge")


@dataclass(frozen=True)
class Case:
    """One mismatch case: multipliers on plant parameters, and a noise seed."""

    index: int
    factors: dict
    seed: int

    def plant(self, nominal: PlantParams) -> PlantParams:
        """The perturbed plant (the controller's model stays ``nominal``)."""
        return perturbed_plant(nominal, self.factors)


def perturbed_plant(nominal: PlantParams, factors: dict) -> PlantParams:
    """Apply multipliers: ``stiffness_scale``, ``damping``, ``discharge_coefficient``
    (capped at 1) and ``p_supply_gauge`` (on ``p_tank - p_atm``)."""
    changes = {}
    for name, f in factors.items():
        check_range(f"factors[{name!r}]", float(f), 0.0, None)
        if name == "stiffness_scale":
            changes[name] = nominal.stiffness_scale * f
        elif name == "damping":
            changes[name] = nominal.damping * f
        elif name == "discharge_coefficient":
            changes[name] = min(nominal.discharge_coefficient * f, 1.0)
        elif name == "p_supply_gauge":
            changes["p_tank"] = nominal.p_atm + (nominal.p_tank - nominal.p_atm) * f
        else:
            raise ValueError(f"factor {name!r} is not known; allowed: {list(FACTORS)}")
    return nominal.replace(**changes)


def mismatch_cases(n: int = 64, spread: float | dict = 0.2, seed: int = 0,
                   design: str = "random", factors=FACTORS) -> list[Case]:
    """Mismatch cases drawn reproducibly from ``seed``.

    Parameters
    ----------
    n : int
        Number of cases, 1..100000 (``design="grid"``: points per factor, 1..20).
    spread : float or dict
        Relative half-range of each multiplier, in [0, 1) (default 0.2: +/-20 %); a
        dict gives one per factor.
    seed : int
        Seed for the multipliers and the per-case noise seeds.
    design : str
        ``"random"`` (uniform Monte Carlo), ``"lhs"`` (Latin hypercube) or ``"grid"``
        (full factorial with ``n`` levels per factor).
    factors : sequence of str
        Which of :data:`FACTORS` to vary.
    """
    if not isinstance(n, (int, np.integer)) or not 1 <= n <= 100000:
        raise ValueError(f"n={n!r} is outside the allowed range 1..100000")
    factors = list(factors)
    for name in factors:
        if name not in FACTORS:
            raise ValueError(f"factor {name!r} is not known; allowed: {list(FACTORS)}")
    spreads = {f: (spread[f] if isinstance(spread, dict) else spread) for f in factors}
    for f, s in spreads.items():
        check_range(f"spread[{f!r}]", float(s), 0.0, 1.0, low_open=False)
    rng = np.random.default_rng(seed)
    d = len(factors)
    if design == "random":
        unit = rng.uniform(-1.0, 1.0, size=(n, d))
    elif design == "lhs":
        unit = np.empty((n, d))
        for j in range(d):
            unit[:, j] = (rng.permutation(n) + rng.uniform(size=n)) / n * 2.0 - 1.0
    elif design == "grid":
        if n > 20:
            raise ValueError(f"n={n!r} is outside the allowed range 1..20 for design='grid'")
        levels = np.linspace(-1.0, 1.0, n) if n > 1 else np.zeros(1)
        mesh = np.meshgrid(*([levels] * d), indexing="ij")
        unit = np.column_stack([m.ravel() for m in mesh])
    else:
        raise ValueError(f"design={design!r} is not known; allowed: ['random', 'lhs', 'grid']")
    seeds = np.random.SeedSequence(seed).spawn(len(unit))
    return [Case(i, {f: float(1.0 + spreads[f] * unit[i, j]) for j, f in enumerate(factors)},
                 int(seeds[i].generate_state(1)[0]))
            for i in range(len(unit))]


@dataclass(frozen=True)
class SweepConfig:
    """What every case of a sweep simulates (picklable, sent to the workers)."""

    controller: str = "pidsmc"
    setting: str = "ideal"
    freq_hz: float = 1.0
    duration: float = 5.0
    t_start: float = 1.0
    nominal: PlantParams = field(default_factory=PlantParams)
    gains: object = None

    def __post_init__(self):
        if self.setting not in SETTINGS:
            raise ValueError(f"setting={self.setting!r} is not known; allowed: {list(SETTINGS)}")
        check_range("duration", self.duration, 0.0, None)
        check_range("t_start", self.t_start, 0.0, self.duration, low_open=False)


def _row(case: Case, config: SweepConfig) -> dict:
    """A case's row before its metrics: what was simulated."""
    row = {"case": case.index, "seed": case.seed, "controller": config.controller,
           "setting": config.setting, "freq_hz": config.freq_hz, "duration_s": config.duration}
    row.update({f"{k}_factor": v for k, v in case.factors.items()})
    return row


def _finish(row: dict, metrics=None, error: str = "") -> dict:
    """The row with its metrics in mm, or NaN metrics and the error."""
    if metrics is None:
        row.update(rms_mm=math.nan, mean_mm=math.nan, max_mm=math.nan, bias_mm=math.nan,
                   ok=False, error=error)
    else:
        row.update(metrics.as_mm())
        row.update(ok=True, error="")
    return row


def run_case(case: Case, config: SweepConfig) -> dict:
    """Simulate one case and return its row (metrics in mm; NaN and ``error`` on failure)."""
    row = _row(case, config)
    try:
        plant = case.plant(config.nominal)
        traj = Trajectory(freq_hz=config.freq_hz)
        if config.setting == "ideal":
            loop = closed_loop(config.controller, plant=plant, model=config.nominal,
                               gains=config.gains, trajectory=traj)
            res = simulate(loop, duration=config.duration)
        else:
            res = simulate_sampled(config.controller, plant=plant, model=config.nominal,
                                   gains=config.gains, trajectory=traj,
                                   sensor_suite=config.setting, duration=config.duration,
                                   seed=case.seed)
        return _finish(row, response_metrics(res, config.t_start))
    except Exception as exc:  # noqa: BLE001 - a failed case is a row, not a crash
        return _finish(row, error=f"{type(exc).__name__}: {exc}")


def run_cases(cases, config: SweepConfig, workers: int | None = 1) -> list:
    """The rows of several cases: a sampled-data setting as one compiled batch
    (:func:`pfpa_blocks.sim.batch.simulate_sampled_batch`, ``workers`` threads), the same
    rows :func:`run_case` gives; the continuous setting, or a batch the compiled loop
    cannot run, case by case."""
    cases = list(cases)
    if config.setting == "ideal":
        return [run_case(c, config) for c in cases]
    rows, plants, kept = {}, [], []
    for c in cases:
        try:
            plants.append(c.plant(config.nominal))
            kept.append(c)
        except Exception as exc:  # noqa: BLE001 - a failed case is a row, not a crash
            rows[c.index] = _finish(_row(c, config), error=f"{type(exc).__name__}: {exc}")
    if kept:
        try:
            res = simulate_sampled_batch(
                plants, [c.seed for c in kept], config.controller, model=config.nominal,
                gains=config.gains, trajectory=Trajectory(freq_hz=config.freq_hz),
                sensor_suite=config.setting, duration=config.duration, workers=workers)
        except BatchUnsupported:
            return [run_case(c, config) for c in cases]
        for j, c in enumerate(kept):
            row = _row(c, config)
            rows[c.index] = (_finish(row, error=res.errors[j]) if res.errors[j] else
                             _finish(row, tracking_metrics(res.time, res.x[j], res.xd,
                                                           config.t_start)))
    return [rows[c.index] for c in cases]


#: Cases per compiled batch (one task of an executor, one progress step).
BATCH_CASES = 32


class SweepTable(list):
    """A tidy table: a list of row dicts (one per case, sorted by case), with helpers."""

    @property
    def columns(self) -> list:
        cols = []
        for r in self:
            cols += [k for k in r if k not in cols]
        return cols

    def column(self, name: str) -> np.ndarray:
        return np.array([r.get(name) for r in self])

    def to_csv(self, path) -> None:
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns)
            w.writeheader()
            w.writerows(self)

    def to_pandas(self):  # pragma: no cover - pandas is optional
        import pandas as pd
        return pd.DataFrame(list(self), columns=self.columns)

    def summary(self) -> dict:
        """Min / median / max of the error metrics over the successful cases [mm]."""
        ok = [r for r in self if r.get("ok")]
        out = {"cases": len(self), "failed": len(self) - len(ok)}
        for key in ("rms_mm", "mean_mm", "max_mm"):
            vals = np.array([r[key] for r in ok])
            if len(vals):
                out[key] = {"min": float(vals.min()), "median": float(np.median(vals)),
                            "max": float(vals.max())}
        return out


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    from tqdm.auto import tqdm  # a runtime dependency
    return tqdm(total=total, desc=desc, file=sys.stderr)


def sweep(cases, controller: str = "pidsmc", setting: str = "ideal", freq_hz: float = 1.0,
          duration: float = 5.0, t_start: float = 1.0, nominal: PlantParams | None = None,
          gains=None, executor: cf.Executor | None = None, max_workers: int | None = None,
          progress: bool = True) -> SweepTable:
    """Run mismatch cases in parallel and return the tidy table.

    Parameters
    ----------
    cases : list of Case or int
        From :func:`mismatch_cases` (an int ``n`` means ``mismatch_cases(n)``).
    controller, setting, freq_hz, duration, t_start
        What each case simulates (``setting`` in ``"ideal"``, ``"sampled"``,
        ``"realistic"``); metrics after ``t_start``.
    nominal : PlantParams, optional
        The controller's model and the unperturbed plant (default: the paper's).
    gains : optional
        Controller gains (default: the registered defaults).
    executor : concurrent.futures.Executor, optional
        Where to run the tasks (a batch of :data:`BATCH_CASES` sampled-data cases, or one
        continuous case), e.g. ``dask.distributed.Client.get_executor()``. Default: the
        sampled-data settings in this process, each batch compiled on ``max_workers``
        threads (default: all cores); the continuous setting (or without numba) on a
        ``ProcessPoolExecutor`` with ``max_workers`` processes, shut down at the end.
    progress : bool
        Show a progress bar on stderr (tqdm if installed).

    Returns
    -------
    SweepTable
        One row per case, sorted by ``case``: the multipliers (``<factor>_factor``), the
        metrics ``rms_mm``, ``mean_mm``, ``max_mm``, ``bias_mm``, ``ok`` and ``error``.
    """
    if isinstance(cases, (int, np.integer)):
        cases = mismatch_cases(int(cases))
    cases = list(cases)
    config = SweepConfig(controller, setting, freq_hz, duration, t_start,
                         PlantParams() if nominal is None else nominal, gains)
    size = 1 if setting == "ideal" else BATCH_CASES
    chunks = [cases[i:i + size] for i in range(0, len(cases), size)]
    bar = _progress(len(cases), progress, f"sweep {controller}/{setting}")
    rows = []
    if executor is None and setting != "ideal" and kernels.available():
        try:  # in this process: each batch on all cores (compiled code runs without the GIL)
            for chunk in chunks:
                rows += run_cases(chunk, config, workers=max_workers)
                if bar is not None:
                    bar.update(len(chunk))
        finally:
            if bar is not None:
                bar.close()
        return SweepTable(sorted(rows, key=lambda r: r["case"]))
    own = executor is None
    if own:
        workers = max_workers or os.cpu_count() or 1
        executor = cf.ProcessPoolExecutor(max_workers=workers)
    try:
        futures = [executor.submit(run_cases, chunk, config) for chunk in chunks]
        for fut in cf.as_completed(futures):
            done = fut.result()
            rows += done
            if bar is not None:
                bar.update(len(done))
    finally:
        if bar is not None:
            bar.close()
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    return SweepTable(sorted(rows, key=lambda r: r["case"]))


def main(argv=None) -> int:
    """``python -m pfpa_blocks.sim.sweep``: run a mismatch Monte Carlo and print a summary."""
    ap = argparse.ArgumentParser(description="model-mismatch Monte Carlo")
    ap.add_argument("--cases", type=int, default=64)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--controller", default="pidsmc")
    ap.add_argument("--setting", default="ideal", choices=SETTINGS)
    ap.add_argument("--freq", type=float, default=1.0)
    ap.add_argument("--spread", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--csv", default=None)
    ap.add_argument("--twice", action="store_true", help="run twice and check equality")
    args = ap.parse_args(argv)
    try:
        cases = mismatch_cases(args.cases, args.spread, args.seed)
        t0 = time.perf_counter()
        table = sweep(cases, args.controller, args.setting, args.freq, args.duration,
                      min(1.0, args.duration / 2), max_workers=args.workers)
        wall = time.perf_counter() - t0
    except ValueError as exc:
        print(f"pfpa sweep: error: {exc}", file=sys.stderr)
        return 2
    out = {"wall_s": wall, **table.summary()}
    if args.twice:
        again = sweep(cases, args.controller, args.setting, args.freq, args.duration,
                      min(1.0, args.duration / 2), max_workers=args.workers)
        out["same_table_twice"] = _same(table, again)
    if args.csv:
        table.to_csv(args.csv)
    print(json.dumps(out, indent=2))
    return 0


def _same(a, b) -> bool:
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b):
        if ra.keys() != rb.keys():
            return False
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and isinstance(vb, float) and math.isnan(va) and math.isnan(vb):
                continue
            if va != vb:
                return False
    return True


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
