"""Identify a rig by running the experiments on it: :func:`identify_rig` (layer ``ident``).

The same standard experiments as the simulated logs
(:data:`pfpa_blocks.ident.simulated_logs.STANDARD_EXPERIMENTS`: one definition), run on any
:class:`~pfpa_blocks.rig.Rig` (the emulated rig, the firmware in the loop, a board)
through the firmware's open-loop excitation mode (controller ``"open"``: the valve command
generated on the board from the program, every safety trip active, telemetry every
tick), each logged as a rig log whose sidecar names its role, then
:func:`pfpa_blocks.ident.identify.identify_logs` on those logs.

Every experiment must start at rest, vented: before each one the rig waits
:data:`VENT_S` stopped, its valve at the safe vent (``Rig.run``'s ``rest_s``).
"""
from __future__ import annotations

import tempfile
from contextlib import nullcontext
from pathlib import Path

from .identify import IdentificationResult, first_static_map, identify_logs
from ..rig.serial_rig import RunIncomplete
from .simulated_logs import STANDARD_EXPERIMENTS

#: How long the valve vents before each experiment [s] (the actuator is back at rest,
#: vented, well within it: the vent's time constant is tens of milliseconds).
VENT_S = 1.0
#: The open-loop mode's controller name.
OPEN = "open"


def run_experiments(rig, out, experiments: dict | None = None, progress=None,
                    run_kwargs: dict | None = None) -> list[Path]:
    """Run the identification experiments on ``rig``, one log each.

    Parameters
    ----------
    rig : Rig
        A connected rig whose firmware has the open-loop mode.
    out : path-like
        Directory for the logs (``<name>.csv`` + ``<name>.json``; created).
    experiments : dict, optional
        ``name -> ExperimentSpec`` (default :data:`STANDARD_EXPERIMENTS`).
    progress : callable, optional
        ``progress(name, spec)`` before each experiment.
    run_kwargs : dict, optional
        More keywords for every ``rig.run`` (e.g. the trips ``x_max`` [m], ``p_max`` [Pa],
        or ``plant``: the model the pre-START check simulates; default the paper's for
        the static experiment, then the rig's first static map from it,
        :func:`pfpa_blocks.ident.identify.first_static_map`).

    Returns
    -------
    list of Path
        The CSV logs, in the order run.

    Raises
    ------
    ValueError
        A program that would leave the stroke or exceed the pressure limit is refused
        before START (by the rig's pre-START check), naming the field and the plant it
        was simulated on.
    RunIncomplete
        An experiment was cut short (its log is marked incomplete); after an
        over-pressure trip the message says that the supply is above ``p_max``.
    """
    experiments = STANDARD_EXPERIMENTS if experiments is None else experiments
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    user_plant = (run_kwargs or {}).get("plant")
    check_plant = user_plant          # None: the paper's, until a static map is measured
    paths = []
    for name, spec in experiments.items():
        if progress is not None:
            progress(name, spec)
        path = out / f"{name}.csv"
        kwargs = dict(run_kwargs or {})
        if check_plant is not None:
            kwargs["plant"] = check_plant
        try:
            rig.run(OPEN, excitation=spec.program, duration=spec.duration_s, out=path,
                    rest_s=VENT_S, meta={"identify_role": spec.role, "experiment": name},
                    **kwargs)
        except RunIncomplete as exc:
            if "OVERPRESSURE" not in str(exc.reason):
                raise
            raise RunIncomplete(f"{exc} -- experiment {name!r}: the rig's supply is above the "
                                "pressure trip p_max (SET_PARAMS, up to 800 kPa): raise it in "
                                "run_kwargs if the actuator is rated for the supply, or lower "
                                "the regulator", exc.reason, exc.result, exc.log_path) from exc
        except ValueError as exc:
            which = ("the plant passed as run_kwargs['plant']" if user_plant is not None
                     else "this rig's first static map (the supply and stiffness scale of "
                     "its static experiment)" if check_plant is not None
                     else "the paper's plant (PlantParams())")
            raise ValueError(f"experiment {name!r} refused before START, simulated on "
                             f"{which}: {exc}. Pass the rig's own plant: run_kwargs="
                             "{'plant': PlantParams(...)} (pfpa rig identify --plant "
                             "my_rig.json)") from exc
        paths.append(path)
        if spec.role == "static" and user_plant is None:
            try:
                check_plant = first_static_map(path)
            except ValueError:
                pass                     # the identification names what is missing
    return paths


def identify_rig(rig, experiments: dict | None = None, out=None, run_kwargs: dict | None = None,
                 **identify_kwargs) -> IdentificationResult:
    """Run the experiments on a rig and identify its plant.

    Parameters
    ----------
    rig : Rig
    experiments : dict, optional
        ``name -> ExperimentSpec`` (default :data:`STANDARD_EXPERIMENTS`).
    out : path-like, optional
        Directory for the experiments' logs (default: a temporary one, removed; the
        result then keeps the logs' data but not the files).
    run_kwargs : dict, optional
        As :func:`run_experiments`.
    **identify_kwargs :
        Passed to :func:`pfpa_blocks.ident.identify.identify_logs` (``initial``, ``split``,
        ``delay``).

    Returns
    -------
    IdentificationResult
    """
    logs = tempfile.TemporaryDirectory(prefix="pfpa-identify-") if out is None \
        else nullcontext(out)
    with logs as directory:
        return identify_logs(run_experiments(rig, directory, experiments,
                                             run_kwargs=run_kwargs), **identify_kwargs)
