"""SET_PARAMS and SET_EXCITATION from the package's objects and back: a plant, gains,
filter, trajectory and estimator as the firmware's fields; an excitation program as its
fields (layer ``rig``)."""
from __future__ import annotations

import math

from ...model.params import RIG_PLANT_FIELDS
from ...control import estimators
from ...sim import excitation
from .messages import (EXCITATION_KINDS, EXC_MAX_LEVELS, FIRMWARE_ESTIMATORS,
                       SET_EXCITATION_FIELDS, SET_PARAMS_FIELDS, STIFFNESS_POLY, TICK_HZ)

# --- SET_PARAMS helpers ------------------------------------------------------------------


def set_params_defaults() -> dict:
    """The default SET_PARAMS values (the package's defaults in SI)."""
    return {f.name: f.default for f in SET_PARAMS_FIELDS}


def estimator_fields(estimator) -> dict:
    """The SET_PARAMS fields that make the firmware run ``estimator``.

    Parameters
    ----------
    estimator : object or str
        An instance of :data:`pfpa_blocks.control.estimators.ESTIMATORS` or a registered name
        (``"default"``: :data:`~pfpa_blocks.control.estimators.FIRMWARE_ESTIMATOR`) of one the
        firmware runs (:data:`FIRMWARE_ESTIMATORS`).

    Returns
    -------
    dict
        ``estimator`` and, for the filtered differences, ``est_fv``, ``est_fa`` [Hz], else
        ``est_k1..3`` [-, 1/s, 1/s^2]: the instance's own ``gains(Ts)`` at the tick.
    """
    if isinstance(estimator, str):
        name = estimators.FIRMWARE_ESTIMATOR if estimator == "default" else estimator
        estimator = estimators.make_estimator(name)
    name = estimators.estimator_name(estimator)
    if name not in FIRMWARE_ESTIMATORS:
        raise ValueError(f"estimator={name!r} does not run in the firmware; allowed: "
                         f"{sorted(FIRMWARE_ESTIMATORS)}")
    code = FIRMWARE_ESTIMATORS[name]
    if code == 0:
        return {"estimator": code, "est_fv": float(estimator.f_v), "est_fa": float(estimator.f_a)}
    k1, k2, k3 = estimator.gains(1.0 / TICK_HZ)
    return {"estimator": code, "est_k1": k1, "est_k2": k2, "est_k3": k3}


def set_params_from(plant=None, gains=None, filt=None, trajectory=None, estimator=None,
                    **overrides) -> dict:
    """SET_PARAMS values from the package's parameter dataclasses.

    ``plant`` (:class:`~pfpa_blocks.model.params.PlantParams`), ``gains``
    (:class:`~pfpa_blocks.model.params.SMCGains`/``PIDSMCGains``), ``filt``
    (:class:`~pfpa_blocks.model.params.FilterParams`, order 1 or 2 only), ``trajectory``
    (:class:`~pfpa_blocks.model.params.Trajectory`), ``estimator`` (an instance or registry name,
    :func:`estimator_fields`); any field can be overridden by keyword.
    """
    vals = set_params_defaults()
    if plant is not None:
        for name in RIG_PLANT_FIELDS:
            vals[name] = float(getattr(plant, name))
        if tuple(plant.stiffness_poly) != STIFFNESS_POLY:
            raise ValueError("the firmware's stiffness polynomial is fixed to the paper's "
                             f"{STIFFNESS_POLY}; got {plant.stiffness_poly}")
    if gains is not None:
        for name in ("lam", "eta", "phi", "kp", "ki", "kd"):
            if hasattr(gains, name):
                vals[name] = float(getattr(gains, name))
    if filt is not None:
        if filt.order not in (1, 2):
            raise ValueError("the firmware's command filter has order 1 or 2")
        vals["filter_order"] = filt.order
        vals["filter_fc"] = float(filt.cutoff_hz)
    if trajectory is not None:
        vals["traj_offset"] = float(trajectory.offset)
        vals["traj_amp"] = float(trajectory.amplitude)
        vals["traj_freq"] = float(trajectory.freq_hz)
        vals["traj_phase"] = float(trajectory.phase)
    if estimator is not None:
        vals.update(estimator_fields(estimator))
    unknown = set(overrides) - set(vals)
    if unknown:
        raise KeyError(f"unknown SET_PARAMS fields {sorted(unknown)}")
    vals.update(overrides)
    return vals


# --- SET_EXCITATION helpers --------------------------------------------------------------

_Q64 = 2.0 ** 64


def set_excitation_defaults() -> dict:
    """The default SET_EXCITATION values (arrays as tuples)."""
    return {f.name: (f.default,) * f.count if f.count > 1 else f.default
            for f in SET_EXCITATION_FIELDS}


def _padded(values, count: int, fill) -> tuple:
    return tuple(values) + (fill,) * (count - len(values))


def _chirp_end_tick(program, Ts: float) -> int:
    """The first tick k at which ``program`` (a Chirp) holds its offset: k Ts >= T, as
    :meth:`~pfpa_blocks.sim.excitation.Chirp.command` decides it."""
    k = max(1, math.ceil(program.duration_s / Ts))
    while k > 1 and (k - 1) * Ts >= program.duration_s:
        k -= 1
    while k * Ts < program.duration_s:
        k += 1
    return k


def excitation_fields(program, Ts: float = 1.0 / TICK_HZ) -> dict:
    """The SET_EXCITATION values that make the firmware's OPEN mode generate ``program``.

    The firmware's commands are then ``float32(program.commands(n))`` exactly for the
    square wave, the staircase and the PRBS (tick counts and the LFSR are integers, the
    levels are the program's own commands rounded once to float32), and within the sine
    table's error for the chirp (its phase is exact integer arithmetic, see the
    SET_EXCITATION notes above).

    Raises
    ------
    ValueError
        If the program does not fit the message: a staircase of more than
        :data:`EXC_MAX_LEVELS` levels, or a dwell above 65535 ticks (naming the field).
    """
    kind = program.kind
    if kind not in EXCITATION_KINDS:
        raise ValueError(f"program.kind={kind!r} is not one the firmware runs; allowed: "
                         f"{sorted(EXCITATION_KINDS)}")
    v = set_excitation_defaults()
    v["exc_kind"] = EXCITATION_KINDS[kind]
    n = EXC_MAX_LEVELS
    if kind in ("square", "prbs"):
        v["exc_level"] = _padded(program.high_low(), n, 0.0)
        v["exc_hold_ticks"] = (excitation.ticks(program.period_s / 2.0, Ts, "square.period_s/2")
                               if kind == "square" else
                               excitation.ticks(program.bit_period_s, Ts, "prbs.bit_period_s"))
        if kind == "prbs":
            v["exc_prbs_order"], v["exc_prbs_seed"] = int(program.order), int(program.seed)
    elif kind == "staircase":
        if len(program.levels) > n:
            raise ValueError(f"staircase.levels has {len(program.levels)} levels; the "
                             f"firmware takes at most {n} (one SET_EXCITATION frame)")
        dwell = program.dwell_ticks(Ts)
        for i, d in enumerate(dwell):
            if d > 2 ** 16 - 1:
                raise ValueError(f"staircase.dwell_s[{i}]={d * Ts!r} s is {d} ticks; the "
                                 f"allowed range is [1, {2 ** 16 - 1}] ticks")
        v["exc_n_levels"] = len(program.levels)
        v["exc_level"] = _padded(program.levels, n, 0.0)
        v["exc_dwell"] = _padded(dwell, n, 1)
    else:
        rate = (program.f1_hz - program.f0_hz) / program.duration_s
        v["exc_amplitude"], v["exc_offset"] = float(program.amplitude), float(program.offset)
        v["exc_chirp_a"] = int(round(program.f0_hz * Ts * _Q64))
        v["exc_chirp_b"] = int(round(0.5 * rate * Ts * Ts * _Q64))
        v["exc_hold_ticks"] = _chirp_end_tick(program, Ts)
    return v


def excitation_from_fields(values: dict, Ts: float = 1.0 / TICK_HZ):
    """The program (:data:`pfpa_blocks.sim.excitation.EXCITATIONS`) that SET_EXCITATION
    ``values`` describe: :func:`excitation_fields` backwards.

    A chirp comes back with ``duration_s`` = its end tick times ``Ts`` and ``f1_hz`` such
    that its sweep rate is the wire's (its commands are the original's to ~1e-15).
    """
    kinds = {c: k for k, c in EXCITATION_KINDS.items()}
    kind = kinds[int(values["exc_kind"])]
    hold = int(values["exc_hold_ticks"])
    if kind in ("square", "prbs"):
        hi, lo = (float(x) for x in values["exc_level"][:2])
        shape = dict(amplitude=(hi - lo) / 2.0, offset=(hi + lo) / 2.0)
        if kind == "square":
            return excitation.SquareWave(period_s=2 * hold * Ts, **shape)
        return excitation.PRBS(bit_period_s=hold * Ts, seed=int(values["exc_prbs_seed"]),
                               order=int(values["exc_prbs_order"]), **shape)
    if kind == "staircase":
        n = int(values["exc_n_levels"])
        return excitation.Staircase(levels=tuple(float(x) for x in values["exc_level"][:n]),
                                    dwell_s=tuple(int(d) * Ts for d in values["exc_dwell"][:n]))
    f0 = int(values["exc_chirp_a"]) / _Q64 / Ts
    duration = hold * Ts
    f1 = f0 + 2.0 * int(values["exc_chirp_b"]) / _Q64 / (Ts * Ts) * duration
    return excitation.Chirp(amplitude=float(values["exc_amplitude"]), f0_hz=f0, f1_hz=f1,
                            duration_s=duration, offset=float(values["exc_offset"]))
