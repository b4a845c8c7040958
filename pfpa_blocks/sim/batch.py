"""Many sampled-data runs in one call: one controller, many plants and noise seeds
(layer ``sim``).

A mismatch sweep or a Monte Carlo runs the same discrete controller against many
perturbed plants, each with its own noise seed. :func:`simulate_sampled_batch` builds
the compiled loop's constants once (:func:`pfpa_blocks.sim.kernels.sampled_support`, as
:func:`pfpa_blocks.sim.sampled.simulate_sampled` does) and runs every case through the same
compiled tick (:func:`pfpa_blocks.sim.kernels.sampled_loop`) in :func:`batch_loop`, one
slice of the cases per core in Python threads (compiled code runs without the GIL): no
process start-up, no per-case Python. Each
case is the run ``simulate_sampled(..., plant=plant, seed=seed, kernel="compiled")``
gives (``tests/test_batch.py`` holds them equal).
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import os
from dataclasses import dataclass, replace as _dc_replace

import numpy as np

from ..model import blocks
from . import kernels
from .kernels import PLANT_SIZE, PlantRecord, as_record, flat, plant_from, sampled_loop
from ..model.params import FilterParams, PlantParams, Trajectory
from ..model.physics import equilibrium_pressure
from .sampled import TS_DEFAULT, _sensing, plant_side, sampled_controller
from ..model.valve import valve_block

__all__ = ["BatchResult", "BatchUnsupported", "simulate_sampled_batch", "batch_loop"]


class BatchUnsupported(ValueError):
    """The compiled loop cannot run this batch (the message says why); run the cases
    one by one with :func:`pfpa_blocks.sim.sampled.simulate_sampled` instead."""


def batch_loop(x_out, failed, plants, S0, x0, T, fl, R, W, Ts, substeps, delay, sensing,
               estimator, est_gains, est_model, law, model, smc_gains, pid_gains, b, a,
               order, post, side_shape, comp):
    """Run :func:`pfpa_blocks.sim.kernels.sampled_loop` for every case ``i``: the plant laid
    flat in ``plants[i]``
    (:func:`pfpa_blocks.sim.kernels.flat`), its initial state ``S0[i]`` and noise ``W[i]``;
    the other arguments as there, ``side_shape = (valve_kind, tau, deadband, i_spool, ix,
    iv, ip)``. Writes the position [m] of every tick into ``x_out[i]`` and the tick after
    which the state became non-finite (or -1) into ``failed[i]``."""
    valve_kind, tau, deadband, i_spool, ix, iv, ip = side_shape
    n = T.shape[0]
    for i in range(plants.shape[0]):
        plant = plant_from(plants[i], 0)
        S = np.empty((S0.shape[1], n))
        log = np.empty((15, n))
        side = (plant, plant, valve_kind, tau, deadband, i_spool, ix, iv, ip)
        failed[i] = sampled_loop(S, log, S0[i].copy(), x0, T, fl, R, W[i], Ts, substeps,
                                 delay, sensing, estimator, est_gains, est_model, law,
                                 model,
                                 smc_gains, pid_gains, b, a, order, post, side, comp)
        for k in range(n):
            x_out[i, k] = S[ix, k]


@dataclass(frozen=True)
class BatchResult:
    """What :func:`simulate_sampled_batch` returns.

    Attributes
    ----------
    time : ndarray
        The ticks [s], shape (n,).
    x : ndarray
        The plant's position [m] at every tick, shape (cases, n); NaN after a failure.
    xd : ndarray
        The reference [m], shape (n,).
    errors : list of str
        ``""`` for a case that ran, else why it did not.
    """

    time: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    errors: list


def simulate_sampled_batch(plants, seeds, controller: str = "pidsmc",
                           model: PlantParams | None = None, gains=None,
                           trajectory: Trajectory | None = None,
                           filter_params: FilterParams | None | str = "default",
                           sensor_suite: str = "realistic", duration: float = 5.0,
                           Ts: float = TS_DEFAULT, substeps: int = 8,
                           workers: int | None = None, estimator="suite") -> BatchResult:
    """Sampled-data runs of one controller against many plants, compiled, in parallel.

    Parameters
    ----------
    plants : sequence of PlantParams
        One plant per case (the valve's and the plant's parameters), all with the same
        ``p_atm``.
    seeds : sequence of int
        One noise seed per case.
    controller, model, gains, trajectory, filter_params
        As for :func:`pfpa_blocks.sim.sampled.simulate_sampled` (``model``: the controller's
        model, default the paper's plant; the same for every case).
    sensor_suite : {"sampled", "realistic"}
        The setting (:func:`pfpa_blocks.sim.sampled.setting`).
    duration : float
        End time [s], > 0.
    Ts : float
        Control period [s].
    substeps : int
        RK4 steps per tick.
    workers : int, optional
        Threads, each running a slice of the cases (default: all cores).
    estimator : object, str or None
        As for :func:`pfpa_blocks.sim.sampled.simulate_sampled`: ``"suite"`` (default)
        the setting's own, else an instance, a registered name, ``"default"`` or None.

    Returns
    -------
    BatchResult

    Raises
    ------
    BatchUnsupported
        If the compiled loop cannot run this controller and setting (the reason).
    ValueError
        If the plants and seeds differ in number, or the plants' ``p_atm`` differ.
    """
    plants, seeds = list(plants), [int(s) for s in seeds]
    if len(plants) != len(seeds) or not plants:
        raise ValueError(f"plants ({len(plants)}) and seeds ({len(seeds)}): give one seed "
                         "per plant, at least one")
    if len({p.p_atm for p in plants}) > 1:
        raise ValueError("plants: every case needs the same p_atm (the pressure sensor's "
                         "reference)")
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration={duration!r} s is outside the allowed range (0, inf)")
    model = PlantParams() if model is None else model
    trajectory = Trajectory() if trajectory is None else trajectory
    _, suite, valve = _sensing(sensor_suite, None, None, estimator, controller)
    ctrl = sampled_controller(controller, model, gains, trajectory, filter_params, Ts,
                              suite.estimator)
    valve_sys = valve_block(valve, plants[0]) if valve is not None \
        else blocks.valve(plants[0])
    plant_sys = blocks.plant(plants[0])
    labels = list(plant_side(valve_sys, plant_sys).state_labels)
    kern, reason = kernels.sampled_support(ctrl, suite, valve_sys, plant_sys, labels, "rk4")
    if kern is None:
        raise BatchUnsupported(f"the compiled loop cannot run this batch: {reason}")
    n = int(math.floor(duration / Ts + 1e-9)) + 1
    T = np.arange(n) * Ts
    R = np.ascontiguousarray(np.vstack(blocks.reference_signals(T, trajectory)))
    x0 = float(trajectory.offset + trajectory.amplitude * math.sin(trajectory.phase))
    ix, iv, ip = (labels.index(f"plant_{q}") for q in ("x", "v", "p"))
    errors, good = [""] * len(plants), []
    for i, plant in enumerate(plants):
        try:
            trajectory.check_stroke(plant)
            good.append(i)
        except ValueError as exc:
            errors[i] = f"ValueError: {exc}"
    m = len(good)
    flat_plants = np.empty((m, PLANT_SIZE))
    S0 = np.zeros((m, len(labels)))
    W = np.empty((m, n, 2))
    for j, i in enumerate(good):
        flat_plants[j] = flat(as_record(plants[i], PlantRecord))
        S0[j, ix], S0[j, ip] = x0, float(equilibrium_pressure(x0, plants[i]))
        case_suite = _dc_replace(suite, seed=seeds[i])
        W[j] = case_suite.noise(case_suite.rng(), n)
    x_good = np.full((m, n), np.nan)
    failed = np.full(m, -1, dtype=np.int64)
    _, _, valve_kind, tau, deadband, i_spool, *_ = kern.side
    constants = (float(Ts), int(substeps), int(suite.delay_ticks), kern.sensing,
                 kern.estimator, kern.est_gains, kern.est_model, kern.law, kern.model,
                 kern.smc_gains,
                 kern.pid_gains, kern.b, kern.a, kern.order, kern.post,
                 (valve_kind, tau, deadband, i_spool, ix, iv, ip), kern.comp)
    run = kernels.compiled(batch_loop)
    fl = np.zeros(n)

    def run_slice(sl):
        with np.errstate(all="ignore"):
            run(x_good[sl], failed[sl], flat_plants[sl], S0[sl], x0, T, fl, R, W[sl],
                *constants)
    threads = min(m, max(1, workers or os.cpu_count() or 1))
    bounds = np.linspace(0, m, threads + 1).round().astype(int) if m else []
    slices = [slice(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]
    with kernels.first_call_notice("batch loop"):
        if len(slices) == 1:
            run_slice(slices[0])
        elif slices:
            with cf.ThreadPoolExecutor(len(slices)) as pool:
                list(pool.map(run_slice, slices))
    x = np.full((len(plants), n), np.nan)
    for j, i in enumerate(good):
        if failed[j] >= 0:
            errors[i] = (f"SimulationError: sampled-data simulation failed after "
                         f"t={T[failed[j]]:.6g} s (non-finite state)")
            x_good[j, failed[j] + 1:] = np.nan
        x[i] = x_good[j]
    return BatchResult(T, x, R[0].copy(), errors)
