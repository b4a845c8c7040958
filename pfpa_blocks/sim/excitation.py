"""Open-loop excitation programs: the valve command as a pure function of the tick index
(layer ``sim``).

Each program is a small frozen dataclass, validated on construction (ValueError naming
the field, its value and the allowed range), whose :meth:`command` maps the tick index
``k`` (0, 1, 2, ... at the control period ``Ts``) to a valve command ``u`` in [-1, 1].
Everything is computed from integers where it matters (tick counts, the PRBS's linear
feedback shift register), so a firmware can generate the same commands bit for bit:

* :class:`SquareWave` -- ``offset +/- amplitude``, high during the first half period.
* :class:`Staircase` -- ``levels[i]`` held for ``dwell_s`` (one dwell, or one per level);
  the last level is held after the end.
* :class:`PRBS` -- ``offset +/- amplitude`` from a maximal-length Fibonacci LFSR
  (:data:`LFSR_TAPS`) clocked once per ``bit_period_s``.
* :class:`Chirp` -- ``offset + amplitude sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T)))`` for
  ``t < T = duration_s``, then ``offset``.

:data:`EXCITATIONS` is the registry (name -> class); :func:`excitation_from_dict` reads a
program back from :meth:`to_dict` (the form kept in a log's sidecar).
:func:`check_excitation` refuses a program that would drive a given plant out of its
stroke or above a pressure limit, simulated open loop on the package's plant
(:func:`pfpa_blocks.sim.openloop.simulate_open_loop`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .openloop import simulate_open_loop
from ..model.params import PlantParams, check_range
from .sampled import TS_DEFAULT

#: Feedback taps (1-based bit positions) of maximal-length LFSRs, by register length.
LFSR_TAPS = {5: (5, 3), 7: (7, 6), 9: (9, 5), 11: (11, 9), 15: (15, 14)}


def ticks(seconds: float, Ts: float, name: str) -> int:
    """A duration [s] as a whole number of ticks of ``Ts`` [s] (at least one).

    Raises ValueError naming ``name`` unless ``seconds`` is within 1e-6 of a positive
    multiple of ``Ts``: the firmware counts ticks, so a program must too.
    """
    n = round(seconds / Ts)
    if n < 1 or abs(n * Ts - seconds) > 1e-6 * max(Ts, abs(seconds)):
        raise ValueError(f"{name}={seconds!r} s is not a positive whole number of ticks "
                         f"of Ts={Ts:g} s")
    return int(n)


def _check_extent(kind: str, offset: float, amplitude: float) -> None:
    """``offset +/- amplitude`` must stay inside the command range [-1, 1]."""
    check_range(f"{kind}.offset", offset, -1.0, 1.0, low_open=False, high_open=False)
    check_range(f"{kind}.amplitude", amplitude, 0.0, 1.0 - abs(offset), high_open=False)


class _Program:
    """Shared behaviour: vectorised commands and the dict form."""

    kind = ""

    def command(self, k: int, Ts: float = TS_DEFAULT) -> float:  # pragma: no cover
        raise NotImplementedError

    def commands(self, n: int, Ts: float = TS_DEFAULT) -> np.ndarray:
        """Commands at ticks 0..n-1 [-]."""
        return np.array([self.command(k, Ts) for k in range(int(n))], dtype=float)

    def to_dict(self) -> dict:
        """``{"kind": name, field: value, ...}`` (JSON-safe)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {"kind": self.kind, **{k: list(v) if isinstance(v, tuple) else v
                                      for k, v in d.items()}}


class _TwoLevel(_Program):
    """A program that switches between ``offset + amplitude`` and ``offset - amplitude``."""

    def high_low(self) -> tuple:
        """The two commands ``(offset + amplitude, offset - amplitude)`` [-]: the first half
        period of a square wave and a PRBS's 1 bit, then the other half and the 0 bit."""
        return self.offset + self.amplitude, self.offset - self.amplitude


@dataclass(frozen=True)
class SquareWave(_TwoLevel):
    """Square wave ``offset + amplitude`` for the first half period, ``offset -
    amplitude`` for the second.

    Parameters
    ----------
    amplitude : float
        Half the peak-to-peak command [-], in (0, 1 - |offset|].
    period_s : float
        Period [s], a whole even number of ticks.
    offset : float
        Mean command [-], in [-1, 1] (default 0).
    """

    amplitude: float = 0.5
    period_s: float = 1.0
    offset: float = 0.0
    kind = "square"

    def __post_init__(self):
        _check_extent(self.kind, self.offset, self.amplitude)
        check_range("square.period_s", self.period_s, 0.0, None)

    def command(self, k: int, Ts: float = TS_DEFAULT) -> float:
        half = ticks(self.period_s / 2.0, Ts, "square.period_s/2")
        return self.high_low()[(int(k) // half) % 2]


@dataclass(frozen=True)
class Staircase(_Program):
    """Levels held in turn; the last one is held after the end.

    Parameters
    ----------
    levels : tuple of float
        Commands [-], each in [-1, 1]; at least one.
    dwell_s : float or tuple of float
        How long each level is held [s]: one value for all, or one per level; whole
        numbers of ticks.
    """

    levels: tuple = (0.0,)
    dwell_s: float | tuple = 1.0
    kind = "staircase"

    def __post_init__(self):
        object.__setattr__(self, "levels", tuple(float(v) for v in self.levels))
        if not self.levels:
            raise ValueError("staircase.levels=() is empty; give at least one level")
        for i, v in enumerate(self.levels):
            check_range(f"staircase.levels[{i}]", v, -1.0, 1.0, low_open=False, high_open=False)
        dwell = self.dwell_s if isinstance(self.dwell_s, (tuple, list)) \
            else (self.dwell_s,) * len(self.levels)
        if len(dwell) != len(self.levels):
            raise ValueError(f"staircase.dwell_s has {len(dwell)} values for "
                             f"{len(self.levels)} levels; give one value or one per level")
        for i, d in enumerate(dwell):
            check_range(f"staircase.dwell_s[{i}]", float(d), 0.0, None)
        if isinstance(self.dwell_s, list):
            object.__setattr__(self, "dwell_s", tuple(float(d) for d in self.dwell_s))

    def dwell_ticks(self, Ts: float = TS_DEFAULT) -> tuple:
        """Ticks each level is held."""
        dwell = self.dwell_s if isinstance(self.dwell_s, tuple) \
            else (self.dwell_s,) * len(self.levels)
        return tuple(ticks(d, Ts, f"staircase.dwell_s[{i}]") for i, d in enumerate(dwell))

    def ends(self, Ts: float = TS_DEFAULT) -> np.ndarray:
        """The tick at which each level ends (exclusive)."""
        return np.cumsum(self.dwell_ticks(Ts))

    def duration_s(self, Ts: float = TS_DEFAULT) -> float:
        """Time to go through every level once [s]."""
        return float(self.ends(Ts)[-1] * Ts)

    def command(self, k: int, Ts: float = TS_DEFAULT) -> float:
        i = int(np.searchsorted(self.ends(Ts), int(k), side="right"))
        return self.levels[min(i, len(self.levels) - 1)]

    def commands(self, n: int, Ts: float = TS_DEFAULT) -> np.ndarray:
        i = np.searchsorted(self.ends(Ts), np.arange(int(n)), side="right")
        return np.asarray(self.levels)[np.minimum(i, len(self.levels) - 1)]


def lfsr_bits(order: int, seed: int, n: int) -> np.ndarray:
    """The first ``n`` output bits (0/1) of the Fibonacci LFSR of length ``order``.

    The register holds ``order`` bits (bit 0 is the output); each clock outputs bit 0,
    computes the XOR of the tapped bits (:data:`LFSR_TAPS`, 1-based from the output
    end), shifts right and inserts the XOR at the top. Integers only.
    """
    taps = LFSR_TAPS[order]
    state = int(seed)
    out = np.empty(int(n), dtype=np.int64)
    for j in range(int(n)):
        out[j] = state & 1
        fb = 0
        for t in taps:
            fb ^= (state >> (order - t)) & 1
        state = (state >> 1) | (fb << (order - 1))
    return out


@dataclass(frozen=True)
class PRBS(_TwoLevel):
    """Pseudo-random binary sequence ``offset +/- amplitude``.

    Parameters
    ----------
    amplitude : float
        [-], in (0, 1 - |offset|].
    bit_period_s : float
        How long each bit is held [s], a whole number of ticks.
    seed : int
        Initial register, in [1, 2^order - 1] (zero would lock the register).
    order : int
        Register length, one of :data:`LFSR_TAPS` (default 9: 511 bits per period).
    offset : float
        Mean command [-], in [-1, 1] (default 0).
    """

    amplitude: float = 0.5
    bit_period_s: float = 0.02
    seed: int = 1
    order: int = 9
    offset: float = 0.0
    kind = "prbs"

    def __post_init__(self):
        _check_extent(self.kind, self.offset, self.amplitude)
        check_range("prbs.bit_period_s", self.bit_period_s, 0.0, None)
        if self.order not in LFSR_TAPS:
            raise ValueError(f"prbs.order={self.order!r} is not one of {sorted(LFSR_TAPS)}")
        if not isinstance(self.seed, (int, np.integer)) or not 1 <= self.seed < 2 ** self.order:
            raise ValueError(f"prbs.seed={self.seed!r} is outside the allowed range "
                             f"1..{2 ** self.order - 1}")
        object.__setattr__(self, "_bits", lfsr_bits(self.order, self.seed,
                                                    2 ** self.order - 1))

    def command(self, k: int, Ts: float = TS_DEFAULT) -> float:
        j = int(k) // ticks(self.bit_period_s, Ts, "prbs.bit_period_s")
        bit = self._bits[j % len(self._bits)]
        return self.high_low()[0 if bit else 1]


@dataclass(frozen=True)
class Chirp(_Program):
    """Linear chirp from ``f0_hz`` to ``f1_hz`` over ``duration_s``, then ``offset``.

    Parameters
    ----------
    amplitude : float
        [-], in (0, 1 - |offset|].
    f0_hz, f1_hz : float
        Start and end frequencies [Hz], in (0, 1/(2 Ts)) at the default Ts.
    duration_s : float
        Sweep time [s], > 0.
    offset : float
        Mean command [-], in [-1, 1] (default 0).
    """

    amplitude: float = 0.5
    f0_hz: float = 0.5
    f1_hz: float = 20.0
    duration_s: float = 5.0
    offset: float = 0.0
    kind = "chirp"

    def __post_init__(self):
        _check_extent(self.kind, self.offset, self.amplitude)
        nyq = 0.5 / TS_DEFAULT
        check_range("chirp.f0_hz", self.f0_hz, 0.0, nyq)
        check_range("chirp.f1_hz", self.f1_hz, 0.0, nyq)
        check_range("chirp.duration_s", self.duration_s, 0.0, None)

    def command(self, k: int, Ts: float = TS_DEFAULT) -> float:
        t = int(k) * Ts
        if t >= self.duration_s:
            return self.offset
        rate = (self.f1_hz - self.f0_hz) / self.duration_s
        return self.offset + self.amplitude * math.sin(
            2.0 * math.pi * (self.f0_hz * t + 0.5 * rate * t * t))


#: The excitation registry: name -> program class.
EXCITATIONS = {cls.kind: cls for cls in (SquareWave, Staircase, PRBS, Chirp)}


def excitation_from_dict(d: dict):
    """The program described by ``d`` (as written by ``to_dict``)."""
    d = dict(d)
    kind = d.pop("kind", None)
    if kind not in EXCITATIONS:
        raise ValueError(f"kind={kind!r} is not a known excitation; allowed: "
                         f"{sorted(EXCITATIONS)}")
    cls = EXCITATIONS[kind]
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def _driving_fields(program) -> str:
    """The fields that set how far a program fills the chamber (for messages)."""
    if isinstance(program, Staircase):
        return "staircase.levels / staircase.dwell_s"
    return f"{program.kind}.amplitude / {program.kind}.offset"


def check_excitation(program, plant: PlantParams, duration_s: float, x0: float = 0.0,
                     x_limit: float | None = None, p_limit: float | None = None,
                     Ts: float = TS_DEFAULT, integrator: str = "LSODA") -> dict:
    """Refuse a program that would leave the stroke or exceed a pressure limit.

    The program is simulated open loop on ``plant`` from rest at ``x0`` (the package's
    plant stepping, :func:`pfpa_blocks.sim.openloop.simulate_open_loop`).

    Parameters
    ----------
    program : SquareWave, Staircase, PRBS or Chirp
        The excitation (a program of :data:`EXCITATIONS`).
    plant : PlantParams
        The plant it will drive (the paper's, or your rig's best guess).
    duration_s : float
        How long the program runs [s], > 0.
    x0 : float
        Initial rest position [m] (default 0: vented).
    x_limit : float, optional
        Largest allowed position [m] (default: ``plant.x_max``, the valid stroke).
    p_limit : float, optional
        Largest allowed absolute pressure [Pa] (default: no limit beyond the supply).
    integrator : {"LSODA", "rk4"}
        As :func:`pfpa_blocks.sim.openloop.simulate_open_loop` (default the faster one).

    Returns
    -------
    dict
        ``x_peak`` [m] and ``p_peak`` [Pa] of the simulated run.

    Raises
    ------
    ValueError
        Naming the program's fields that drive the chamber (or ``plant.p_tank`` when the
        supply alone exceeds the limit), the peak reached and the limit.
    """
    check_range("duration_s", duration_s, 0.0, None)
    x_limit = plant.x_max if x_limit is None else float(x_limit)
    check_range("x_limit", x_limit, plant.x_min, plant.x_max, high_open=False)
    n = ticks(duration_s, Ts, "duration_s") + 1
    u = program.commands(n, Ts)
    run = simulate_open_loop(u, plant, x0=x0, Ts=Ts, integrator=integrator)
    x_peak, p_peak = float(np.max(run.x)), float(np.max(run.p))
    if x_peak >= x_limit:
        k = int(np.argmax(run.x >= x_limit))
        raise ValueError(f"{_driving_fields(program)}: the excitation drives x to "
                         f"{x_peak * 1e3:.2f} mm (limit {x_limit * 1e3:.2f} mm first reached "
                         f"at t={k * Ts:.3f} s); allowed range [{plant.x_min * 1e3:g}, "
                         f"{x_limit * 1e3:.2f}) mm")
    if p_limit is not None and p_peak > p_limit:
        field = "plant.p_tank" if plant.p_tank > p_limit and p_peak > 0.999 * plant.p_tank \
            else _driving_fields(program)
        raise ValueError(f"{field}: the excitation drives the pressure to "
                         f"{p_peak * 1e-3:.1f} kPa abs; allowed range (0, "
                         f"{p_limit * 1e-3:.1f}] kPa abs")
    return {"x_peak": x_peak, "p_peak": p_peak}
