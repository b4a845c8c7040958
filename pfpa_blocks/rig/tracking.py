"""Closing the loop: a model-based controller on a rig, with one rig model or another
(layer ``rig``).

The identification (:mod:`pfpa_blocks.ident.identify`) ends with a rig model file; SMC and
PIDSMC use it as their model of the plant. :func:`compare_models` runs the same
controller, reference and gains on the same rig once per model (typically the
identified one and the paper's) and returns each run's tracking metrics, whatever they
show. On the emulated rig one :class:`~pfpa_blocks.rig.emulator.SimulatedRig` serves
every model (it computes the law from the model sent); on the firmware in the loop each
model needs the firmware compiled with its tables (:func:`fil_rig_for`).
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from ..sim.metrics import response_metrics
from .emulator import SimulatedRig
from .fil import FilRig
from .model_file import RigModel, write_rig_model
from .model_firmware import build_model_firmware


def tracking_metrics(rig, model: RigModel, controller: str = "pidsmc", trajectory=None,
                     duration: float = 4.0, t_start: float = 2.0, out=None, **run_kwargs):
    """One closed-loop run of ``controller`` on ``rig`` with ``model`` as its model.

    Parameters
    ----------
    rig : Rig
    model : RigModel
        Sent in SET_PARAMS (its plant and calibration).
    controller : str
        ``"smc"`` or ``"pidsmc"`` (the model-based ones; ``"pid"`` ignores the model).
    trajectory : Trajectory, optional
        Default: the rig's (0.5 Hz).
    duration, t_start : float
        Run length [s] and start of the metrics window [s] (after the start-up transient).
    out : path-like, optional
        The run's log.
    **run_kwargs :
        More SET_PARAMS fields for ``rig.run`` (e.g. ``hb_timeout``).

    Returns
    -------
    ResponseMetrics
        Of the position error from ``t_start`` on (rms, mean, max [m]).
    """
    run = rig.run(controller, trajectory, duration, plant=model.plant, out=out,
                  **model.calibration, **run_kwargs)
    return response_metrics(run, t_start=t_start)


def compare_models(models: dict, open_rig, controller: str = "pidsmc", trajectory=None,
                   duration: float = 4.0, t_start: float = 2.0, log_dir=None,
                   **run_kwargs) -> dict:
    """The tracking metrics of one controller on one rig, per model.

    Parameters
    ----------
    models : dict
        ``label -> RigModel``.
    open_rig : callable
        ``open_rig(model)`` -> a context manager yielding the rig on which ``model`` can
        run (the same simulated rig each time, or a FIL rig with that model's firmware).
    controller, trajectory, duration, t_start, run_kwargs :
        As :func:`tracking_metrics`.
    log_dir : path-like, optional
        Each run's log as ``<log_dir>/<controller>_<label>.csv``.

    Returns
    -------
    dict
        ``label -> ResponseMetrics``.
    """
    out = {}
    for label, model in models.items():
        log = None if log_dir is None else \
            Path(log_dir) / f"{controller}_{label.replace(' ', '_')}.csv"
        with open_rig(model) as rig:
            out[label] = tracking_metrics(rig, model, controller, trajectory, duration,
                                          t_start, out=log, **run_kwargs)
    return out


def simulated_rig_for(true_plant, **rig_kwargs):
    """``open_rig`` for :func:`compare_models`: a fresh emulated rig on ``true_plant`` per
    run (the same plant and sensor noise stream for every model)."""
    @contextmanager
    def open_rig(model):
        with SimulatedRig(plant=true_plant, **rig_kwargs) as rig:
            yield rig
    return open_rig


def fil_rig_for(true_plant, directory, **rig_kwargs):
    """``open_rig`` for :func:`compare_models` on the firmware in the loop: for each model
    the firmware compiled with its tables (:func:`build_model_firmware`, under
    ``directory/<n>``; the paper's model runs the default build), ``true_plant`` on its pins."""
    directory = Path(directory)
    count = [0]

    @contextmanager
    def open_rig(model):
        elf = None
        if model.plant != RigModel().plant or model.calibration:
            count[0] += 1
            sub = directory / f"model{count[0]}"
            sub.mkdir(parents=True, exist_ok=True)
            model_file = write_rig_model(sub / "model.json", model)
            elf = build_model_firmware(model_file, sub)
        with FilRig(elf=elf, plant=true_plant, **rig_kwargs) as rig:
            yield rig
    return open_rig
