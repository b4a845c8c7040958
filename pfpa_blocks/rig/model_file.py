"""Your own actuator on the firmware: one JSON file for the compiled tables and the host
(layer ``rig``).

The firmware's SMC and PIDSMC run on model terms tabulated per ADC code for one plant and
one sensor calibration (``firmware/pfpa_rig/model_tables.h``); a parameter set whose
model or calibration differs is refused at START (``MODEL_NOT_COMPILED``). For a rig
whose actuator or sensors differ from the paper's, write them in a *rig model file* and
use the same file on both sides::

    python firmware/tools/gen_model_tables.py --model my_rig.json   # the tables
    make -C firmware upload PORT=/dev/ttyACM0                       # re-flash

and, on the host::

    from pfpa_blocks import Trajectory
    from pfpa_blocks.rig import connect, load_rig_model
    m = load_rig_model("my_rig.json")
    with connect("auto") as rig:
        run = rig.run("pidsmc", Trajectory(), plant=m.plant, **m.calibration)

The file is a JSON object whose keys are :class:`~pfpa_blocks.model.params.PlantParams` fields
(any subset; the others keep the paper's values) and, optionally, the sensor
calibration fields of SET_PARAMS (``pos_offset``, ``pos_gain``, ``pres_offset``), e.g.
``{"mass": 0.9, "turns": 1.6, "pos_gain": 9.92e-5}``, and, optionally, the valve's spool
(:class:`~pfpa_blocks.model.valve.ValveDynamics`, as the identification finds it):
``valve_tau`` [s] and ``valve_deadband`` [-], both or neither (the sampled loop, the
emulator and the firmware read them from here; a file without them means the ideal
valve). :func:`write_rig_model` writes one
(the identification's output, :mod:`pfpa_blocks.ident.identify`); :func:`load_rig_model` reads it
back to the same :class:`RigModel`.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model.params import RIG_PLANT_FIELDS, PlantParams
from ..model.valve import ValveDynamics
from . import protocol as P
from .serial_rig import check_set_params

#: SET_PARAMS fields of the sensor calibration that the compiled tables depend on.
CALIBRATION_FIELDS = ("pos_offset", "pos_gain", "pres_offset")
#: Every SET_PARAMS field the compiled tables depend on (the fast path needs them
#: bit-equal): the rig's plant fields but the valve aperture (the tables hold no valve
#: term), and the sensor calibration.
TABLE_FIELDS = tuple(f for f in RIG_PLANT_FIELDS if f != "valve_area_max") + CALIBRATION_FIELDS
#: The valve's keys in the file and the ValveDynamics fields they hold.
VALVE_FIELDS = {"valve_tau": "tau", "valve_deadband": "deadband"}


@dataclass(frozen=True)
class RigModel:
    """A rig's plant and sensor calibration, as read from a rig model file.

    Attributes
    ----------
    plant : PlantParams
        The actuator, valve and supply.
    calibration : dict
        SET_PARAMS overrides for the sensor calibration (``pos_offset`` [m], ``pos_gain``
        [m per ADC code], ``pres_offset`` [Pa]); empty for the defaults.
    source : str
        Where it was read from (for the generated header's comment).
    valve : ValveDynamics or None
        The valve's spool lag and dead band (None: the ideal valve).
    """

    plant: PlantParams = field(default_factory=PlantParams)
    calibration: dict = field(default_factory=dict)
    source: str = "the defaults"
    valve: ValveDynamics | None = None

    def set_params(self, **more) -> dict:
        """The SET_PARAMS values of this model (plus any other fields given), checked
        against the protocol's ranges."""
        values = P.set_params_from(plant=self.plant, **self.calibration, **more)
        return check_set_params(values)

    def table_values(self) -> dict:
        """The :data:`TABLE_FIELDS` of :meth:`set_params` as float32 (as the host sends
        them): what a parameter set must carry, bit for bit, to run on tables compiled
        for this model."""
        values = self.set_params()
        return {k: float(np.float32(values[k])) for k in TABLE_FIELDS}


def load_rig_model(path) -> RigModel:
    """Read and check a rig model file (see the module docstring for the format).

    Raises
    ------
    ValueError
        The file is not a JSON object, names an unknown field (the message lists the
        allowed ones), or a value is outside its allowed range (the message names the
        field and the range).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a rig model file holds one JSON object, got "
                         f"{type(data).__name__}")
    plant_names = {f.name for f in dataclasses.fields(PlantParams)}
    unknown = sorted(set(data) - plant_names - set(CALIBRATION_FIELDS) - set(VALVE_FIELDS))
    if unknown:
        raise ValueError(f"{path}: unknown fields {unknown}; allowed are the PlantParams "
                         f"fields {sorted(plant_names)}, the calibration fields "
                         f"{list(CALIBRATION_FIELDS)} and the valve's {list(VALVE_FIELDS)}")
    given = [k for k in VALVE_FIELDS if k in data]
    if given and len(given) != len(VALVE_FIELDS):
        raise ValueError(f"{path}: {given} without {sorted(set(VALVE_FIELDS) - set(given))}; "
                         f"the valve's fields {list(VALVE_FIELDS)} come together")
    try:
        valve = ValveDynamics(**{f: float(data[k]) for k, f in VALVE_FIELDS.items()}) \
            if given else None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: valve: {exc}") from None
    plant_kw = {k: (tuple(v) if isinstance(v, list) else v)
                for k, v in data.items() if k in plant_names}
    try:
        plant = PlantParams(**plant_kw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    calibration = {k: float(data[k]) for k in CALIBRATION_FIELDS if k in data}
    model = RigModel(plant=plant, calibration=calibration, source=str(path), valve=valve)
    try:
        model.set_params()          # the firmware's ranges (and its fixed stiffness polynomial)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    return model


def write_rig_model(path, model: RigModel, fields=None) -> Path:
    """Write a rig model file that :func:`load_rig_model` reads back to ``model``.

    Parameters
    ----------
    path : path-like
        The JSON file to write.
    model : RigModel
        Plant, sensor calibration and valve (its ``valve_tau``/``valve_deadband`` keys
        written when it has one).
    fields : sequence of str, optional
        The PlantParams fields to write (default: those that differ from the paper's
        :class:`~pfpa_blocks.model.params.PlantParams` defaults); the calibration is always
        written.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        A field is not a PlantParams field, or the model is outside the firmware's
        ranges (checked as :func:`load_rig_model` checks, before anything is written).
    """
    plant_names = [f.name for f in dataclasses.fields(PlantParams)]
    if fields is None:
        paper = PlantParams()
        fields = [n for n in plant_names if getattr(model.plant, n) != getattr(paper, n)]
    unknown = sorted(set(fields) - set(plant_names))
    if unknown:
        raise ValueError(f"fields={unknown} are not PlantParams fields; allowed: {plant_names}")
    model.set_params()              # refused here rather than when the file is read
    data = {n: (list(v) if isinstance(v, tuple) else v)
            for n in plant_names if n in fields for v in [getattr(model.plant, n)]}
    data.update({k: float(model.calibration[k]) for k in CALIBRATION_FIELDS
                 if k in model.calibration})
    if model.valve is not None:
        data.update({k: float(getattr(model.valve, f)) for k, f in VALVE_FIELDS.items()})
    path = Path(path)
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path
