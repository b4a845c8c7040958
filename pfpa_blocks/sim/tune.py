"""A fair three-way comparison: PID, SMC and PIDSMC tuned alike, judged on held-out
cases (layer ``sim``).

:func:`tune` gives each controller the same optimizer and the same number of
closed-loop evaluations on a **training set** of cases -- trajectories with
frequencies in 0.25-1.25 Hz and amplitudes in 3-8.3 mm about 12.7 mm, plants within
+/-20 % of the paper's (:data:`pfpa_blocks.sim.sweep.FACTORS`), noise seeds -- in the
realistic 1 kHz loop (each controller's registered default estimator), compiled and
batched (:func:`pfpa_blocks.sim.batch.simulate_sampled_batch`). :func:`evaluate` runs
gains on a **held-out set** drawn from another seed with disjoint noise seeds.

* **Parameters and bounds** (:data:`PARAMETERS`): each tuned parameter is searched in
  log space within a factor 10 either side of the controller's registry default (PID:
  ``kp, ki, kd``; SMC: ``lam, eta, phi``; PIDSMC: those and ``ki, kd``); everything else
  stays at its default.
* **Optimizer**: a scrambled Halton sequence of ``budget`` points in that box (the first
  point replaced by the default itself, so the search cannot end worse than the default
  on the training set); the best by the **objective**, the median over the training
  cases of the RMS tracking error after ``t_start`` (a failed run counts as infinite).
* **One evaluation** is one candidate on the whole training set; ``budget`` must be at
  least the number of tuned parameters.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from ..control.registry import CONTROLLERS
from ..model.params import PlantParams, Trajectory, check_range
from .batch import simulate_sampled_batch
from .metrics import tracking_metrics
from .sweep import FACTORS, perturbed_plant

__all__ = ["PARAMETERS", "TuneCase", "draw_cases", "evaluate", "tune", "TuneResult",
           "interval"]

#: The tuned fields of each controller's gains.
PARAMETERS = {"pid": ("kp", "ki", "kd"), "smc": ("lam", "eta", "phi"),
              "pidsmc": ("lam", "eta", "phi", "ki", "kd")}
#: Each parameter is searched within default / SPAN .. default * SPAN (log-uniform).
SPAN = 10.0
#: Ranges of the drawn cases.
FREQ_HZ = (0.25, 1.25)
AMPLITUDE_M = (3e-3, 8.3e-3)
PLANT_SPREAD = 0.2


@dataclass(frozen=True)
class TuneCase:
    """One case: a trajectory, a plant (multipliers on the paper's) and a noise seed."""

    freq_hz: float
    amplitude: float
    factors: dict
    seed: int

    def trajectory(self) -> Trajectory:
        return Trajectory(freq_hz=self.freq_hz, amplitude=self.amplitude)

    def plant(self, nominal: PlantParams) -> PlantParams:
        return perturbed_plant(nominal, self.factors)


def draw_cases(n_trajectories: int, plants_per_trajectory: int, seed: int,
               seed_offset: int) -> list[TuneCase]:
    """``n_trajectories x plants_per_trajectory`` cases drawn from ``seed``; the noise
    seeds are ``seed_offset + i`` (a held-out set takes an offset beyond the training
    set's, so the seeds are disjoint)."""
    for name, n in (("n_trajectories", n_trajectories),
                    ("plants_per_trajectory", plants_per_trajectory)):
        if not isinstance(n, (int, np.integer)) or not 1 <= n <= 10000:
            raise ValueError(f"{name}={n!r} is outside the allowed range 1..10000")
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n_trajectories):
        f = float(rng.uniform(*FREQ_HZ))
        amp = float(rng.uniform(*AMPLITUDE_M))
        for _ in range(plants_per_trajectory):
            factors = {k: float(1.0 + PLANT_SPREAD * rng.uniform(-1.0, 1.0)) for k in FACTORS}
            cases.append(TuneCase(f, amp, factors, seed_offset + len(cases)))
    return cases


def _group_scores(controller, gains, cases, duration, t_start, nominal, workers):
    """RMS and max [m] of the cases of one trajectory, one compiled batch (a task)."""
    res = simulate_sampled_batch([c.plant(nominal) for c in cases], [c.seed for c in cases],
                                 controller, model=nominal, gains=gains,
                                 trajectory=cases[0].trajectory(), sensor_suite="realistic",
                                 duration=duration, workers=workers, estimator="default")
    out = np.full((len(cases), 2), np.inf)
    for j in range(len(cases)):
        if res.errors[j] or not np.all(np.isfinite(res.x[j])):
            continue
        m = tracking_metrics(res.time, res.x[j], res.xd, t_start)
        out[j] = m.rms, m.max
    return out


def evaluate(controller: str, gains, cases, duration: float = 6.0, t_start: float = 2.0,
             nominal: PlantParams | None = None, workers: int | None = None,
             executor=None) -> np.ndarray:
    """RMS and max tracking error [m] of ``gains`` on each case, shape (cases, 2)
    (``inf`` for a case that failed). Cases sharing a trajectory run as one compiled
    batch, in this process or, with ``executor`` (anything with ``submit``, e.g. a
    ``concurrent.futures`` pool or a Dask ``Client``), one batch per task."""
    nominal = PlantParams() if nominal is None else nominal
    out = np.full((len(cases), 2), np.inf)
    groups: dict = {}
    for i, c in enumerate(cases):
        groups.setdefault((c.freq_hz, c.amplitude), []).append(i)
    args = [(controller, gains, [cases[i] for i in idx], duration, t_start, nominal, workers)
            for idx in groups.values()]
    if executor is None:
        scores = [_group_scores(*a) for a in args]
    else:
        scores = [f.result() for f in [executor.submit(_group_scores, *a) for a in args]]
    for idx, sc in zip(groups.values(), scores):
        out[idx] = sc
    return out


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` returns: the tuned ``gains``, the ``default`` gains, every
    candidate's training objective [m] (``history``, in order; the first is the
    default's), the number of ``evaluations`` and the ``wall_s``."""

    controller: str
    gains: object
    default: object
    history: list
    evaluations: int
    wall_s: float


def _box(controller, default):
    names = PARAMETERS[controller]
    centre = np.array([math.log(getattr(default, n)) for n in names])
    return names, centre - math.log(SPAN), centre + math.log(SPAN)


def tune(controller: str, budget: int, cases=None, duration: float = 6.0,
         t_start: float = 2.0, seed: int = 0, nominal: PlantParams | None = None,
         workers: int | None = None, executor=None) -> TuneResult:
    """Tune ``controller``'s gains with ``budget`` closed-loop evaluations on ``cases``.

    Parameters
    ----------
    controller : str
        ``"pid"``, ``"smc"`` or ``"pidsmc"``.
    budget : int
        Evaluations (candidates, each on every training case), at least the number of
        tuned parameters (:data:`PARAMETERS`).
    cases : list of TuneCase, optional
        The training set (default ``draw_cases(4, 3, seed=1, seed_offset=0)``).
    duration, t_start : float
        Run length and start of the metrics [s].
    seed : int
        Seed of the Halton scrambling.
    executor : optional
        Where the batches run (:func:`evaluate`): None, this process; a
        ``concurrent.futures`` pool or a Dask ``Client``, one trajectory's batch per task.
    """
    if controller not in PARAMETERS:
        raise ValueError(f"controller={controller!r} is not tunable; allowed: "
                         f"{sorted(PARAMETERS)}")
    n_par = len(PARAMETERS[controller])
    if not isinstance(budget, (int, np.integer)) or budget < n_par:
        raise ValueError(f"budget={budget!r} is outside the allowed range {n_par}..inf "
                         f"(at least one evaluation per tuned parameter of {controller!r}: "
                         f"{list(PARAMETERS[controller])})")
    check_range("duration", duration, t_start, None)
    nominal = PlantParams() if nominal is None else nominal
    cases = draw_cases(4, 3, seed=1, seed_offset=0) if cases is None else list(cases)
    default = CONTROLLERS[controller].default_gains(nominal)
    names, lo, hi = _box(controller, default)
    t0 = time.perf_counter()
    unit = qmc.Halton(d=n_par, scramble=True, seed=seed).random(budget)
    history, best, best_obj = [], default, math.inf
    for k in range(budget):
        if k == 0:
            cand = default
        else:
            logs = lo + unit[k] * (hi - lo)
            cand = dataclasses.replace(default, **{n: float(math.exp(v))
                                                   for n, v in zip(names, logs)})
        scores = evaluate(controller, cand, cases, duration, t_start, nominal, workers,
                          executor)
        obj = float(np.median(scores[:, 0]))
        history.append(obj)
        if obj < best_obj:
            best, best_obj = cand, obj
    return TuneResult(controller, best, default, history, budget, time.perf_counter() - t0)


def interval(values, stat, n_boot: int = 2000, seed: int = 0, level: float = 0.95):
    """``(estimate, low, high)``: ``stat`` of ``values`` and its percentile-bootstrap
    interval (``n_boot`` resamples)."""
    v = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    boots = np.array([stat(v[rng.integers(0, len(v), len(v))]) for _ in range(n_boot)])
    a = (1.0 - level) / 2.0
    return float(stat(v)), float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))
