"""Identify your own rig: its plant parameters from open-loop logs, with uncertainty
(layer ``ident``).

The procedure (``docs/identify.md``), on rig logs (:mod:`pfpa_blocks.rig.log`, CSV +
sidecar) whose sidecar names an ``"identify_role"`` (``static``, ``dynamic``,
``validation``; see :mod:`pfpa_blocks.ident.simulated_logs`) and in which every experiment
starts at rest, vented:

a. **Sensor checks** (:func:`sensor_checks`) on the static experiment's rest segments:
   the position read when vented (its zero), the pressure read when vented (atmosphere)
   and after a long full fill (the supply pressure, measured, not assumed), and the
   sensor noise (pooled scatter about each rest mean, at least the quantisation
   ``LSB/sqrt(12)``), which weights every residual below.
b. **Static map** (:func:`fit_stiffness_scale`): at each rest with the valve closed the
   pressure force balances the spring, ``A_F(x) (p - p_atm) = k_s poly(x) x``, which is
   linear in the stiffness scale ``k_s``: least squares through the origin on the
   measured (x, p) rest pairs, with its standard error.
c. **Dynamic fit** (:func:`fit_dynamics`): the discharge coefficients of the fill and
   vent branches and the damping, by :func:`scipy.optimize.least_squares` on the
   package's own plant (:func:`pfpa_blocks.sim.openloop.simulate_open_loop`) driven by the
   *logged* command, residuals in position and pressure divided by their measured
   noise. The dead time (whole ticks, 0..MAX_DELAY_TICKS) is searched with a refit at
   each candidate visited (from the best of a profile on the first fit, moving to a
   neighbour while its refitted cost is lower); one at the limit is warned about. When
   the two branches' coefficients do not differ significantly (|z| < 1.96) the fit is
   repeated with one shared coefficient (started from the split fit's values, the
   priors still on the measured supply and stiffness); either way the result says which.
d. **Uncertainty**: the dynamic fit's covariance is the Newey-West sandwich
   (:func:`pfpa_blocks.ident.uncertainty.sandwich_covariance`) of the Jacobian at the solution:
   the scores' long-run covariance per time series (each sensor of each experiment,
   Bartlett weights, bandwidth ``floor(4 (n/100)^(2/9))``), so residuals that are not
   white (quantisation without dither) widen the intervals they narrow under
   ``s^2 (J^T J)^-1``; the prior rows of steps a and b enter with their stated unit
   variance. The supply's prior standard error is that of a mean of quantised readings
   (:func:`pfpa_blocks.ident.uncertainty.quantised_mean_se`: the part of the quantisation error
   that averaging does not remove included). Standard errors, 95 % intervals
   (``value +/- 1.96 se``), correlations. A parameter is reported *not identified*
   (with a warning) when its 95 % half-interval exceeds half its value, its
   correlation with another parameter exceeds 0.99 (rule fixed before any fit), or the
   fit stopped at one of its bounds.
e. **Validation** on held-out logs: the normalised fit
   ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` of the position, for the identified
   model and for the paper's model (:class:`PlantParams` defaults), both with the
   identified dead time, and a measured-vs-model plot in the manner of the paper's
   Figure 5 (:meth:`IdentificationResult.plot`).

Entry point: :func:`identify_logs`. Bad data give a ValueError naming what is missing
(e.g. "no vent-branch data"); a fit that does not converge raises
:class:`IdentificationError` with its residual; the initial guess is never returned
silently.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..model import physics
from ..sim import kernels
from ..sim.excitation import excitation_from_dict
from ..sim.openloop import OpenLoopError, simulate_open_loop
from ..model.params import PlantParams
from ..model.valve import ValveDynamics
from ..rig.log import read_log
from ..rig.model_file import RigModel, write_rig_model
from ..rig.valve_pwm import has_counts
from ..sim.sampled import TS_DEFAULT
from .simulated_logs import ROLES
from .notes import (BranchSplitWarning, ConsistencyWarning,  # noqa: F401 (re-exported)
                    DeadTimeLimitWarning, IdentifiabilityWarning, IdentificationWarning,
                    ModelStructureWarning, Notes, ResidualWarning, SensorCheckWarning,
                    ValidationWarning)
from .residuals import residual_analysis
from .uncertainty import quantised_mean_se, sandwich_covariance

#: The PlantParams fields the identification determines (and the rig model file holds).
MODEL_FILE_FIELDS = ("stiffness_scale", "p_tank", "discharge_coefficient", "damping")
#: z for a two-sided 95 % interval.
Z95 = 1.959963984540054
#: Largest dead time tried [ticks].
MAX_DELAY_TICKS = 5
#: Rest segments: the valve command constant for at least this long [s] ...
REST_MIN_S = 0.2
#: ... of which this last part is averaged [s].
REST_WINDOW_S = 0.1
#: A command of at least this size counts as exciting its branch [-].
BRANCH_MIN_COMMAND = 0.1
#: Samples of each branch needed for a dynamic fit.
BRANCH_MIN_SAMPLES = 100
#: How the fit simulates: the sampled loop's compiled RK4 ticks (8 substeps) when numba
#: is installed, else LSODA over each run of constant command.
FIT_INTEGRATOR = "compiled" if kernels.available() else "LSODA"


class IdentificationError(RuntimeError):
    """The fit failed (did not converge, or did not move from its initial guess)."""


@dataclass(frozen=True)
class Experiment:
    """One open-loop log, in SI: command ``u`` [-], measured position ``x`` [m] and
    absolute pressure ``p`` [Pa] at consecutive ticks of ``Ts`` [s]."""

    name: str
    role: str
    u: np.ndarray
    x: np.ndarray
    p: np.ndarray
    Ts: float
    program: object = None
    path: str = ""


def valve_command_of(cols: dict, path) -> np.ndarray:
    """The command [-] the valve saw at each logged tick: the log's ``u_valve`` (the host
    decoded the PWM counts with the run's ``valve_null``/``valve_span`` as it logged them)
    where the rig logs counts, else the logged ``u`` (a rig whose valve takes u as is)."""
    if not has_counts(cols["valve_counts"]):
        return cols["u"].copy()
    missing = int(np.sum(~np.isfinite(cols["u_valve"])))
    if missing:
        raise ValueError(f"{path}: the log has PWM counts but no u_valve in {missing} rows; "
                         "u_valve is the command the valve saw")
    return cols["u_valve"].copy()


def read_experiment(path, role: str | None = None) -> Experiment:
    """Read one rig log for identification. The command of a dynamic or validation
    experiment is the one the valve saw (:func:`valve_command_of`: the log's ``u_valve``
    where the rig logs PWM counts); a static experiment keeps the logged command, whose
    levels mark its rests.

    Raises
    ------
    ValueError
        If the log is incomplete, has missing ticks (the command sequence must be whole,
        from run tick 0), has no role (pass ``role``) among
        :data:`pfpa_blocks.ident.simulated_logs.ROLES`, or has PWM counts without the command
        they decode to (``u_valve``).
    """
    cols, meta = read_log(path, allow_incomplete=True)
    if not meta.get("complete", False):
        raise ValueError(f"{path}: the run is incomplete "
                         f"({meta.get('reason') or meta.get('status') or 'no reason logged'}); "
                         "an experiment's command sequence must be whole: run it again "
                         "(read_log(path, allow_incomplete=True) of pfpa_blocks.rig.log reads "
                         "the samples it kept, for a look)")
    role = meta.get("identify_role") if role is None else role
    if role not in ROLES:
        raise ValueError(f"{path}: identify_role={role!r} is not one of {list(ROLES)}; "
                         "pass role= or write it in the sidecar")
    tick = cols["tick"]
    if len(tick) < 2:
        raise ValueError(f"{path}: {len(tick)} samples; an experiment needs at least 2")
    gaps = np.flatnonzero(np.diff(tick) != 1)
    if gaps.size:
        raise ValueError(f"{path}: ticks are not consecutive ({gaps.size} gaps, first after "
                         f"tick {int(tick[gaps[0]])}); the logged command must be whole")
    Ts = float(meta.get("Ts", TS_DEFAULT))
    # frames lost right after START leave no gap between rows: the log then starts at run
    # tick k > 0 (t_s = k Ts), where the plant has left rest, and the fit starts at rest
    t0 = float(cols["t_s"][0])
    if abs(t0) > 0.5 * Ts:
        raise ValueError(f"{path}: the log starts {t0:.3f} s after START (its first "
                         f"{round(t0 / Ts)} ticks are missing); an experiment is simulated "
                         "from rest at START, so its log must start at run tick 0")
    program = excitation_from_dict(meta["excitation"]) if "excitation" in meta else None
    # a static experiment's rests are found by the program's levels (u = 0: closed) and
    # its command is never simulated; the others are simulated with what the valve saw
    u = cols["u"].copy() if role == "static" else valve_command_of(cols, path)
    return Experiment(str(meta.get("experiment") or Path(path).stem), role, u,
                      cols["x_mm"] * 1e-3, cols["p_kpa"] * 1e3, Ts, program, str(path))


# --- a. sensor checks ------------------------------------------------------------------

@dataclass(frozen=True)
class RestSegment:
    """The end of a run of constant command: the command held [-], mean position [m]
    and pressure [Pa], and their tick-to-tick scatter ``std(diff(y)) / sqrt(2)``."""

    u: float
    x: float
    p: float
    x_step: float
    p_step: float
    n: int


def _step_scatter(y) -> float:
    """White-noise standard deviation from successive differences."""
    return float(np.std(np.diff(y), ddof=1) / math.sqrt(2.0))


def rest_segments(exp: Experiment) -> list:
    """The rest segments of an experiment: runs of constant command lasting at least
    :data:`REST_MIN_S`, averaged over their last :data:`REST_WINDOW_S`."""
    n_min = int(round(REST_MIN_S / exp.Ts))
    n_win = int(round(REST_WINDOW_S / exp.Ts))
    edges = np.r_[0, np.flatnonzero(np.diff(exp.u) != 0.0) + 1, len(exp.u)]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a >= n_min:
            sl = slice(b - n_win, b)
            out.append(RestSegment(float(exp.u[a]), float(np.mean(exp.x[sl])),
                                   float(np.mean(exp.p[sl])), _step_scatter(exp.x[sl]),
                                   _step_scatter(exp.p[sl]), n_win))
    return out


def _lsb(values) -> float:
    """The sensor's resolution seen in its readings: the smallest step between distinct
    values (rounded to 1e-9 of the range, the CSV's precision)."""
    v = np.unique(np.round(np.asarray(values), 12))
    steps = np.diff(v)
    steps = steps[steps > 1e-9 * max(np.ptp(v), 1e-30)]
    return float(np.min(steps)) if steps.size else 0.0


@dataclass(frozen=True)
class SensorCheck:
    """What the rest segments say about the sensors and the supply.

    Attributes
    ----------
    position_zero : float
        Position read when vented at rest [m] (0 for a zeroed potentiometer, up to half
        a code of quantisation).
    p_atm_read : float
        Pressure read when vented [Pa abs].
    p_supply : float
        Pressure read at rest after a long full fill [Pa abs]: the supply pressure.
    p_supply_se : float
        Its standard error [Pa]: the mean of quantised readings
        (:func:`pfpa_blocks.ident.uncertainty.quantised_mean_se`, with the pooled rms scatter of
        the rests), the part quantisation does not average away included.
    sigma_x, sigma_p : float
        Noise standard deviations of the position [m] and pressure [Pa] readings.
    lsb_x, lsb_p : float
        Their resolutions [m], [Pa].
    rest : list of RestSegment
        The rest segments with the valve closed (for the static map).
    """

    position_zero: float
    p_atm_read: float
    p_supply: float
    p_supply_se: float
    sigma_x: float
    sigma_p: float
    lsb_x: float
    lsb_p: float
    rest: list = field(default_factory=list)


def sensor_checks(static: list) -> SensorCheck:
    """Sensor checks from the static experiments' rest segments.

    Raises
    ------
    ValueError
        Naming what is missing: a vented rest (``u = -1``), a full-fill rest (``u = +1``),
        or rest segments with the valve closed (``u = 0``).
    """
    segs = [s for e in static for s in rest_segments(e)]
    vented = [s for s in segs if s.u <= -1.0]
    filled = [s for s in segs if s.u >= 1.0]
    closed = [s for s in segs if s.u == 0.0]
    if not vented:
        raise ValueError("no vented rest data: the static experiment needs u = -1 held for "
                         f">= {REST_MIN_S} s (position zero, atmospheric reading)")
    if not filled:
        raise ValueError("no supply-pressure data: the static experiment needs u = +1 held "
                         f"for >= {REST_MIN_S} s (the supply pressure at rest)")
    if len(closed) < 3:
        raise ValueError(f"no static-map data: {len(closed)} rest segments with the valve "
                         "closed (u = 0); need at least 3 at different pressures")
    xs = np.concatenate([e.x for e in static])
    ps = np.concatenate([e.p for e in static])
    lsb_x, lsb_p = _lsb(xs), _lsb(ps)
    zero = float(np.mean([s.x for s in vented]))
    # noise: the median over rests of the tick-to-tick scatter (a slow drift of a rest
    # that has not quite settled cancels in the differences), away from the position
    # sensor's clipped zero, and at least the quantisation
    away = [s for s in segs if s.x > zero + 3 * lsb_x]
    sigma_x = float(np.median([s.x_step for s in away])) if away else 0.0
    sigma_p = float(np.median([s.p_step for s in segs]))
    sigma_x = max(sigma_x, lsb_x / math.sqrt(12.0))
    sigma_p = max(sigma_p, lsb_p / math.sqrt(12.0))
    # the supply's error: the rms scatter is the phase average the quantisation theory
    # needs (a median over few rests is not, when most rests read one code); the
    # full-fill rests all read the one supply, so the noise averages over all their
    # readings and the quantisation's non-averaging part counts once
    scatter_p = math.sqrt(float(np.mean([s.p_step ** 2 for s in segs])))
    n_p = sum(s.n for s in filled)
    p_se = quantised_mean_se(scatter_p, lsb_p, n_p) if lsb_p > 0 \
        else scatter_p / math.sqrt(n_p)
    return SensorCheck(zero, float(np.mean([s.p for s in vented])),
                       float(np.mean([s.p for s in filled])), p_se, sigma_x, sigma_p, lsb_x,
                       lsb_p, closed + filled)


# --- b. static map ---------------------------------------------------------------------

def fit_stiffness_scale(rest: list, plant: PlantParams) -> tuple[float, float]:
    """Stiffness scale k_s [N/m] and its standard error from rest (x, p) pairs.

    ``A_F(x) (p - p_atm) = k_s poly(x) x`` at each rest (valve closed, or open with no
    flow): least squares through the origin, ``k_s = sum(F s) / sum(s^2)`` with
    ``F`` :func:`pfpa_blocks.model.physics.actuator_force` and ``s`` the spring force of a unit
    scale, :func:`pfpa_blocks.model.physics.spring_force`.
    """
    x = np.array([r.x for r in rest])
    p = np.array([r.p for r in rest])
    F = physics.actuator_force(x, p, plant)
    s = physics.spring_force(x, plant.replace(stiffness_scale=1.0))
    ks = float(np.sum(F * s) / np.sum(s * s))
    dof = max(len(x) - 1, 1)
    se = math.sqrt(float(np.sum((F - ks * s) ** 2)) / dof / float(np.sum(s * s)))
    return ks, se


def first_static_map(path, initial: PlantParams | None = None) -> PlantParams:
    """A first plant from one static experiment's log: ``initial`` (default the paper's)
    with the supply measured at its full-fill rest and the stiffness scale of its static
    map (steps a and b alone): what the rig's pre-START check simulates the next
    experiments on, before any fit (:func:`pfpa_blocks.ident.identify_rig.run_experiments`).

    Raises
    ------
    ValueError
        If the log lacks what steps a and b need (named, as :func:`sensor_checks`).
    """
    initial = PlantParams() if initial is None else initial
    sc = sensor_checks([read_experiment(path, role="static")])
    base = initial.replace(p_tank=sc.p_supply)
    ks, _ = fit_stiffness_scale(sc.rest, base)
    return base.replace(stiffness_scale=ks)


# --- c. dynamic fit --------------------------------------------------------------------

def _delayed(y: np.ndarray, d: int) -> np.ndarray:
    """``y`` seen ``d`` ticks late (the first value held before)."""
    return y if d == 0 else np.r_[np.full(d, y[0]), y[:-d]]


#: The valve's fitted quantities: (name, ValveDynamics field).
VALVE_FIT = (("spool_lag", "tau"), ("deadband", "deadband"))
_VALVE_FIELD = dict(VALVE_FIT)
#: Bounds of the valve's fit [SI]: the spool lag 0.1..50 ms (its lower end is where the
#: data show no lag), the dead band 0..50 % of the command.
VALVE_BOUNDS = {"spool_lag": (1e-4, 5e-2), "deadband": (0.0, 0.5)}


def _nominal(base: PlantParams, name: str, valve0: ValveDynamics | None = None) -> float:
    """The base value of a fitted quantity (the fit works on multipliers of it)."""
    if name in _VALVE_FIELD:
        return getattr(ValveDynamics() if valve0 is None else valve0, _VALVE_FIELD[name])
    return base.discharge_coefficient if name.startswith("discharge") else getattr(base, name)


def _branch_plants(base: PlantParams, names, theta, valve0: ValveDynamics | None = None):
    """(fill, vent, valve) for fit multipliers ``theta`` on ``names``: two parameter sets
    and the valve's spool (``valve0`` with its fitted fields replaced; None: ideal)."""
    vals = dict(zip(names, np.asarray(theta) * [_nominal(base, n, valve0) for n in names]))
    spool = {_VALVE_FIELD[k]: float(vals.pop(k)) for k in list(vals) if k in _VALVE_FIELD}
    valve = None if valve0 is None else dataclasses.replace(valve0, **spool)
    c_fill = vals.pop("discharge_fill", vals.pop("discharge_coefficient", None))
    c_vent = vals.pop("discharge_vent", c_fill)
    fill = base.replace(discharge_coefficient=float(c_fill),
                        **{k: float(v) for k, v in vals.items()})
    return fill, fill.replace(discharge_coefficient=float(c_vent)), valve


def _bounds(base: PlantParams, names, valve0: ValveDynamics | None = None) -> tuple:
    """Multiplier bounds: coefficients in (0, 1], the supply above the atmosphere, the
    valve's within :data:`VALVE_BOUNDS`, the rest 0.1x..10x."""
    lo, hi = [], []
    for n in names:
        if n in VALVE_BOUNDS:
            a, b = VALVE_BOUNDS[n]
            nom = _nominal(base, n, valve0)
            lo.append(a / nom)
            hi.append(b / nom)
        else:
            lo.append(1.01 * base.p_atm / base.p_tank if n == "p_tank" else 0.1)
            hi.append(1.0 / base.discharge_coefficient if n.startswith("discharge") else 10.0)
    return np.array(lo), np.array(hi)


def predict(exp: Experiment, plant: PlantParams, vent_plant: PlantParams | None = None,
            delay: int = 0, valve: ValveDynamics | None = None):
    """Model position [m] and pressure [Pa] for an experiment's logged command, from rest
    vented (the spool, if any, at the safe vent), seen ``delay`` ticks late."""
    run = simulate_open_loop(exp.u, plant, x0=0.0, p0=plant.p_atm, vent_plant=vent_plant,
                             Ts=exp.Ts, integrator=FIT_INTEGRATOR, valve=valve)
    return _delayed(run.x, delay), _delayed(run.p, delay)


def _check_branches(dynamic: list) -> None:
    u = np.concatenate([e.u for e in dynamic])
    for name, count in (("fill", int(np.sum(u >= BRANCH_MIN_COMMAND))),
                        ("vent", int(np.sum(u <= -BRANCH_MIN_COMMAND)))):
        if count < BRANCH_MIN_SAMPLES:
            raise ValueError(f"no {name}-branch data: {count} dynamic samples with "
                             f"{'u >= ' if name == 'fill' else 'u <= -'}{BRANCH_MIN_COMMAND}; "
                             f"need at least {BRANCH_MIN_SAMPLES}")


#: What each fitted quantity needs from the dynamic experiments (named when it is missing).
_NEEDS = {"discharge_fill": "a fill (u > 0) that moves the pressure",
          "discharge_vent": "a vent (u < 0) from a chamber above the atmosphere",
          "discharge_coefficient": "a command that moves the pressure",
          "damping": "motion of the actuator",
          "stiffness_scale": "rests at different pressures",
          "p_tank": "a fill that approaches the supply"}


def _check_determined(jac, names, skip=()) -> None:
    """Refuse a fit whose data leave a parameter without information (a zero column of
    the Jacobian), naming it and what it needs (never a NaN further on); the names in
    ``skip`` (the valve's) are flagged as not identified instead."""
    norms = np.linalg.norm(np.asarray(jac, float), axis=0)
    dead = [n for n, c in zip(names, norms) if n not in skip
            and not (np.isfinite(c) and c > 1e-9 * np.max(norms))]
    if dead:
        raise ValueError("the dynamic experiments do not determine " + ", ".join(dead) + ": "
                         + "; ".join(f"{n} needs {_NEEDS.get(n, 'excitation')}" for n in dead)
                         + " (the square wave and PRBS of STANDARD_EXPERIMENTS have both)")


def _free_covariance(jac, fun, streams, known, free, bandwidth=None) -> np.ndarray:
    """The Newey-West covariance of the parameters the fit left inside their bounds; a
    parameter at a bound has an infinite variance and no correlation (it is flagged)."""
    k = len(free)
    cov = np.zeros((k, k))
    cov[np.diag_indices(k)] = np.inf
    if np.any(free):
        sub = sandwich_covariance(np.asarray(jac)[:, free], fun, streams, known=known,
                                  bandwidth=bandwidth)
        cov[np.ix_(free, free)] = sub
    return cov


@dataclass
class DynamicFit:
    """The dynamic fit's outcome: parameter names, values and covariance, dead time,
    the least-squares solution and the weighted residual's rms (1 when the model
    explains the data down to the sensor noise); ``delay_costs``: the refitted cost at
    each dead time the search visited [ticks -> sum of squared weighted residuals];
    ``series``: ``(name, residuals, command)`` per time series, for
    :func:`pfpa_blocks.ident.residuals.residual_analysis`."""

    names: list
    values: np.ndarray
    cov: np.ndarray
    delay: int
    residual_rms: float
    nfev: int
    delay_costs: dict
    at_bound: list = field(default_factory=list)
    series: list = field(default_factory=list)
    sandwich: tuple = ()

    def covariance(self, bandwidth: int | None = None) -> np.ndarray:
        """The Newey-West covariance of the values, with every stream's bandwidth at
        least ``bandwidth`` [samples] (None: the rule of thumb alone)."""
        jac, fun, streams, known, nominal, free = self.sandwich
        cov = _free_covariance(jac, fun, streams, known, free, bandwidth)
        return cov * np.outer(nominal, nominal)


def fit_dynamics(dynamic: list, base: PlantParams, sigma_x: float, sigma_p: float,
                 x_floor: float, split: bool = True, delay: int | None = None,
                 priors: dict | None = None, max_nfev: int = 60,
                 start: dict | None = None,
                 valve0: ValveDynamics | None = None,
                 fixed_valve: ValveDynamics | None = None) -> DynamicFit:
    """Fit discharge coefficient(s) and damping to the dynamic experiments.

    Parameters
    ----------
    dynamic : list of Experiment
    base : PlantParams
        Everything else (stiffness scale, supply pressure: from steps a and b); its
        discharge coefficient and damping are the initial guess.
    sigma_x, sigma_p : float
        Sensor noise [m], [Pa]: each residual is divided by it.
    x_floor : float
        Position readings at or below this [m] are left out (the potentiometer's
        clipped zero biases them).
    split : bool
        Fit the fill and vent coefficients separately.
    delay : int, optional
        Dead time [ticks]; None profiles 0 to :data:`MAX_DELAY_TICKS`.
    priors : dict, optional
        ``name -> standard error`` of PlantParams fields measured by the earlier steps
        (their values are ``base``'s): fitted too, each with the residual
        ``(value - measured) / se``, so that their uncertainty reaches the others'.
    start : dict, optional
        ``name -> value`` where the search starts for fitted quantities (default:
        ``base``'s values). Only the start: the priors stay centred on ``base``.
    valve0 : ValveDynamics, optional
        The valve's spool: its lag (``spool_lag``) and dead band (``deadband``) are fitted
        too, from these values; None: nothing of the valve fitted.
    fixed_valve : ValveDynamics, optional
        With ``valve0`` None: a known spool, simulated but not fitted (None: ideal).
    """
    if valve0 is not None and fixed_valve is not None:
        raise ValueError("valve0 and fixed_valve: give one (fitted or fixed), not both")
    _check_branches(dynamic)
    priors = {} if priors is None else dict(priors)
    names = (["discharge_fill", "discharge_vent"] if split else ["discharge_coefficient"]) \
        + ["damping"] + list(priors) + ([n for n, _ in VALVE_FIT] if valve0 is not None else [])
    nominal = np.array([_nominal(base, k, valve0) for k in names])
    prior_idx = [names.index(k) for k in priors]
    prior_scale = np.array([nominal[i] / priors[k] for i, k in zip(prior_idx, priors)])
    masks = [e.x > x_floor for e in dynamic]
    # the residual vector as residual_parts lays it out: per experiment its position rows
    # (masked), then its pressure rows, one time series each; the prior rows last
    lengths = [n for e, m in zip(dynamic, masks) for n in (int(np.sum(m)), len(e.p))]

    def residual_parts(theta, d_list):
        fill, vent, valve = _branch_plants(base, names, theta, valve0)
        valve = fixed_valve if valve0 is None else valve
        out = {d: [] for d in d_list}
        for e, m in zip(dynamic, masks):
            run = simulate_open_loop(e.u, fill, x0=0.0, p0=fill.p_atm, vent_plant=vent,
                                     Ts=e.Ts, integrator=FIT_INTEGRATOR, valve=valve)
            for d in d_list:
                out[d] += [((e.x - _delayed(run.x, d)) / sigma_x)[m],
                           (e.p - _delayed(run.p, d)) / sigma_p]
        prior_res = (np.asarray(theta)[prior_idx] - 1.0) * prior_scale
        return {d: np.concatenate(v + [prior_res]) for d, v in out.items()}

    def solve(theta0, d, warm=False):
        try:
            sol = least_squares(lambda th: residual_parts(th, [d])[d], theta0,
                                bounds=_bounds(base, names, valve0), diff_step=1e-4,
                                x_scale=1.0, max_nfev=max_nfev)
        except (OpenLoopError, ValueError) as exc:
            raise IdentificationError(f"the dynamic fit failed while simulating: {exc}") from exc
        rms = float(np.sqrt(np.mean(sol.fun ** 2)))
        if sol.status <= 0:
            raise IdentificationError(f"the dynamic fit did not converge ({sol.message}); "
                                      f"weighted residual rms {rms:.3g} after {sol.nfev} "
                                      "evaluations")
        # a warm start (another delay's solution) may already be close; a cold one must move
        if not warm and np.allclose(sol.x, theta0, rtol=1e-9, atol=0.0):
            raise IdentificationError("the dynamic fit did not move from its initial guess "
                                      f"(weighted residual rms {rms:.3g}); the data do not "
                                      "constrain the parameters")
        _check_determined(sol.jac, names, skip=_VALVE_FIELD)
        return sol, rms

    start = {} if start is None else start
    theta = np.array([start.get(k, v) for k, v in zip(names, nominal)]) / nominal
    d = 0 if delay is None else int(delay)
    sol, rms = solve(theta, d)
    costs, nfev = {}, int(sol.nfev)
    if delay is None:
        # the dead time: the profile on the first fit only says where to start; every
        # candidate the search visits is refitted (warm, from its neighbour's solution),
        # and the search moves to a neighbour while its refitted cost is lower (the
        # refitted cost as a function of the delay taken to have one minimum in 0..MAX)
        parts = residual_parts(sol.x, list(range(MAX_DELAY_TICKS + 1)))
        profile = {k: float(np.sum(v ** 2)) for k, v in parts.items()}
        fits = {d: (sol, rms)}

        def refit(k, near):
            if k not in fits:
                fits[k] = solve(fits[near][0].x, k, warm=True)
            return 2.0 * float(fits[k][0].cost)

        centre = min(profile, key=profile.get)
        refit(centre, d)
        while True:
            around = [k for k in (centre - 1, centre + 1) if 0 <= k <= MAX_DELAY_TICKS]
            for k in around:
                refit(k, centre)
            best = min([centre] + around, key=lambda k: 2.0 * float(fits[k][0].cost))
            if best == centre:
                break
            centre = best
        costs = {k: 2.0 * float(f[0].cost) for k, f in sorted(fits.items())}
        nfev = sum(int(f[0].nfev) for f in fits.values())
        d = centre
        sol, rms = fits[d]
    # the time series of the residual vector (see lengths); the prior rows have unit
    # variance
    edges = np.cumsum([0] + lengths)
    streams = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
    known = slice(int(edges[-1]), None)
    free = np.asarray(sol.active_mask) == 0
    cov_theta = _free_covariance(sol.jac, sol.fun, streams, known, free)
    # each stream's residuals beside the command at the same samples (the analysis of
    # ident.residuals); the command the valve saw when the reading was taken
    series = []
    for (e, m), pos, pres in zip(zip(dynamic, masks), streams[0::2], streams[1::2]):
        u_seen = _delayed(e.u, d)
        series += [(f"{e.name} x", sol.fun[pos], u_seen[m]), (f"{e.name} p", sol.fun[pres], u_seen)]
    return DynamicFit(names, sol.x * nominal, cov_theta * np.outer(nominal, nominal), d, rms,
                      nfev, costs,
                      [k for k, a in zip(names, sol.active_mask) if a != 0],
                      series, (sol.jac, sol.fun, streams, known, nominal, free))

    


# --- d./e. the result ------------------------------------------------------------------

#: SI units of each identified quantity (the report's rows) ...
_UNITS = {"stiffness_scale": "N/m", "p_tank": "Pa", "discharge_coefficient": "-",
          "discharge_fill": "-", "discharge_vent": "-", "damping": "N s/m",
          "dead_time": "s", "spool_lag": "s", "deadband": "-"}
#: ... and how the table shows them: (unit, factor from SI).
_DISPLAY = {"p_tank": ("kPa", 1e-3), "dead_time": ("ms", 1e3), "spool_lag": ("ms", 1e3),
            "deadband": ("%", 100.0)}
#: A fitted value this many of its measurement's standard errors away is flagged.
CONSISTENCY_Z = 3.0


@dataclass(frozen=True)
class Estimate:
    """One identified parameter: value, standard error, the paper's value; for those
    measured before the fit (supply, stiffness scale), the measurement and its standard
    error (``measured``, ``measured_se``); ``structure_rejected``: the residual analysis
    rejected the model structure (the interval is then of the best wrong model, and
    ``identified`` is False)."""

    name: str
    value: float
    se: float
    paper: float
    identified: bool = True
    measured: float | None = None
    measured_se: float | None = None
    structure_rejected: bool = False

    @property
    def interval(self) -> tuple:
        """95 % interval ``value +/- 1.96 se``."""
        return (self.value - Z95 * self.se, self.value + Z95 * self.se)

    @property
    def unit(self) -> str:
        return _UNITS.get(self.name, "")

    @property
    def measured_z(self) -> float | None:
        """(value - measured) in the measurement's standard errors (None: not measured)."""
        if self.measured is None or not self.measured_se:
            return None
        return (self.value - self.measured) / self.measured_se

    @property
    def consistent(self) -> bool:
        """Within :data:`CONSISTENCY_Z` standard errors of its measurement (or not
        measured)."""
        z = self.measured_z
        return z is None or abs(z) <= CONSISTENCY_Z


def _shown(name: str, value: float) -> str:
    """A value in the table's unit, 5 significant digits."""
    return f"{value * _DISPLAY.get(name, ('', 1.0))[1]:.5g}"


def normalised_fit(y, y_hat) -> float:
    """``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` [%]."""
    y, y_hat = np.asarray(y, float), np.asarray(y_hat, float)
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - np.mean(y))))


@dataclass
class IdentificationResult:
    """What :func:`identify_logs` found.

    Attributes
    ----------
    plant : PlantParams
        The identified plant (the paper's values for everything not identified; one
        discharge coefficient: the shared one, or, when the branches differ, their
        inverse-variance weighted mean -- see ``branches_differ``).
    estimates : dict of Estimate
        By name: ``stiffness_scale``, ``p_tank``, ``discharge_coefficient`` (or
        ``discharge_fill`` and ``discharge_vent``), ``damping``; plus ``dead_time``.
    correlations : dict
        ``(name_i, name_j) -> r`` among the dynamic fit's parameters.
    branches_differ : bool
        Whether the fill and vent coefficients differ significantly (and ``branch_z``,
        the z statistic of their difference).
    sensors : SensorCheck
    validation : dict
        Per held-out experiment: ``fit_identified`` and ``fit_paper`` (position, %),
        and the pressure's fits.
    warnings : list of str
    valve : ValveDynamics or None
        The identified spool (lag and dead band; fitted, or the fixed one passed), None
        for the ideal valve.
    residual_analysis : ResidualAnalysis
        The fit's residual analysis (:mod:`pfpa_blocks.ident.residuals`): correlations,
        the structure test (``.rejected``), ``.plot()``.
    """

    plant: PlantParams
    estimates: dict
    correlations: dict
    branches_differ: bool
    branch_z: float
    fill_plant: PlantParams
    vent_plant: PlantParams
    delay_ticks: int
    sensors: object
    residual_rms: float
    validation: dict
    experiments: list
    warnings: list = field(default_factory=list)
    valve: ValveDynamics | None = None
    residual_analysis: object = None

    def rows(self) -> list:
        """One dict per estimate, in SI: name, unit, value, se, ci_low, ci_high, paper,
        identified, and for the measured ones measured, measured_se, measured_z,
        consistent."""
        out = []
        for e in self.estimates.values():
            lo, hi = e.interval
            out.append({"name": e.name, "unit": e.unit, "value": e.value, "se": e.se,
                        "ci_low": lo, "ci_high": hi, "paper": e.paper,
                        "identified": bool(e.identified), "measured": e.measured,
                        "measured_se": e.measured_se, "measured_z": e.measured_z,
                        "consistent": e.consistent,
                        "structure_rejected": bool(e.structure_rejected)})
        return out

    def table(self) -> str:
        """Markdown table in readable units (kPa, ms, %, N/m): value, 95 % interval, the
        measured value beside the fitted one where there is one, the paper's value."""
        lines = ["| parameter | unit | value | 95 % interval | measured | paper | identified |",
                 "|---|---|---|---|---|---|---|"]
        for e in self.estimates.values():
            unit = _DISPLAY.get(e.name, (e.unit,))[0]
            if e.name == "dead_time":
                interval = "whole ticks, searched"
            else:
                lo, hi = e.interval
                interval = f"[{_shown(e.name, lo)}, {_shown(e.name, hi)}]"
            measured = ""
            if e.measured is not None:
                se_shown = f"{e.measured_se * _DISPLAY.get(e.name, ('', 1.0))[1]:.3g}"
                measured = (f"{_shown(e.name, e.measured)} +/- {se_shown}"
                            f" (fit {e.measured_z:+.1f} SE)")
                if not e.consistent:
                    measured += " **inconsistent**"
            verdict = "NO: model structure rejected" if e.structure_rejected \
                else "yes" if e.identified else "NO"
            lines.append(f"| {e.name} | {unit} | {_shown(e.name, e.value)} | {interval} | "
                         f"{measured} | {_shown(e.name, e.paper)} | {verdict} |")
        for name, v in self.validation.items():
            lines.append(f"\nvalidation `{name}`: position fit {v['fit_identified']:.1f} % "
                         f"(paper's model {v['fit_paper']:.1f} %), pressure fit "
                         f"{v['p_fit_identified']:.1f} % (paper's {v['p_fit_paper']:.1f} %)")
        lines.append(f"\nfill/vent discharge coefficients "
                     f"{'differ' if self.branches_differ else 'agree'} (z = {self.branch_z:.2f}); "
                     f"weighted residual rms {self.residual_rms:.3f}")
        if self.residual_analysis is not None:
            lines.append(f"\n{self.residual_analysis.summary()}")
        return "\n".join(lines)

    def model_dict(self) -> dict:
        """The rig model file's content (:func:`pfpa_blocks.rig.model_file.load_rig_model`):
        the identified PlantParams fields."""
        return {n: getattr(self.plant, n) for n in MODEL_FILE_FIELDS}

    @property
    def model(self) -> RigModel:
        """The identified rig model (its ``.plant``: :attr:`plant`; the sensor
        calibration: the defaults)."""
        return RigModel(plant=self.plant, valve=self.valve, source="identification")

    def write_model(self, path) -> Path:
        """Write the rig model file (JSON, :func:`pfpa_blocks.rig.model_file.write_rig_model`)
        and, beside it, ``<stem>.report.json`` with the table's numbers, correlations,
        validation and warnings."""
        path = write_rig_model(path, self.model, fields=MODEL_FILE_FIELDS)
        report = {"estimates": self.rows(), "dead_time_ticks": self.delay_ticks,
                  "branches_differ": self.branches_differ, "branch_z": self.branch_z,
                  "correlations": {f"{a}/{b}": r for (a, b), r in self.correlations.items()},
                  "validation": self.validation, "warnings": self.warnings,
                  "residual_rms": self.residual_rms,
                  "logs": [e.path for e in self.experiments]}
        path.with_name(path.stem + ".report.json").write_text(json.dumps(report, indent=2) + "\n")
        return path

    def plot(self, name: str | None = None, ax=None):
        """Measured vs model on a held-out experiment (the paper's Figure 5): command,
        position (measured, identified model, paper's model) and pressure. Returns the
        figure."""
        import matplotlib.pyplot as plt  # plotting is optional for the package

        held = [e for e in self.experiments if e.role == "validation"]
        if not held:
            raise ValueError("no validation experiment to plot")
        exp = held[0] if name is None else next(e for e in held if e.name == name)
        t = np.arange(len(exp.u)) * exp.Ts
        xi, pi = predict(exp, self.fill_plant, self.vent_plant, self.delay_ticks, self.valve)
        xp, pp = predict(exp, PlantParams(), None, self.delay_ticks)
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6),
                                 gridspec_kw={"height_ratios": [1, 2, 2]})
        axes[0].step(t, exp.u, where="post", color="k", lw=0.8)
        axes[0].set_ylabel("u [-]")
        v = self.validation[exp.name]
        axes[1].plot(t, exp.x * 1e3, ".", ms=1.5, color="0.5", label="measured")
        axes[1].plot(t, xi * 1e3, label=f"identified ({v['fit_identified']:.1f} %)")
        axes[1].plot(t, xp * 1e3, "--", label=f"paper's model ({v['fit_paper']:.1f} %)")
        axes[1].set_ylabel("x [mm]")
        axes[1].legend(loc="best", fontsize=8)
        axes[2].plot(t, exp.p * 1e-3, ".", ms=1.5, color="0.5")
        axes[2].plot(t, pi * 1e-3)
        axes[2].plot(t, pp * 1e-3, "--")
        axes[2].set_ylabel("p [kPa abs]")
        axes[2].set_xlabel("t [s]")
        axes[0].set_title(f"Dynamic simulation vs experiment ({exp.name})")
        fig.tight_layout()
        return fig


def _flag(name: str, value: float, se: float, worst_corr: float, out: list,
          at_bound: bool = False) -> bool:
    """The identification rule of the module docstring (d)."""
    ok = (math.isfinite(se) and Z95 * se <= 0.5 * abs(value) and worst_corr <= 0.99
          and not at_bound)
    if not ok:
        msg = (f"{name} is not identified by these data (value {value:.4g}, standard error "
               f"{se:.3g}, largest correlation {worst_corr:.3f}"
               f"{', at a bound of the fit' if at_bound else ''})")
        out.add(msg, IdentifiabilityWarning, stacklevel=4)
    return bool(ok)


def identify_logs(paths, initial: PlantParams | None = None, split: str = "auto",
                  delay: int | None = None, valve="ideal") -> IdentificationResult:
    """Identify the plant from open-loop rig logs (the module docstring's procedure).

    Parameters
    ----------
    paths : sequence of path-like
        CSV logs with their sidecars; each sidecar's ``identify_role`` says whether it is
        ``static`` (staircase: sensor checks and static map), ``dynamic`` (fitted) or
        ``validation`` (held out).
    initial : PlantParams, optional
        Initial guess and every parameter not identified (default: the paper's).
    split : {"auto", "always", "never"}
        Fill and vent discharge coefficients: apart when they differ significantly
        (``auto``), always apart, or one shared.
    delay : int, optional
        Dead time [ticks]; None: searched (0 to :data:`MAX_DELAY_TICKS`).
    valve : "fit", "ideal" or ValveDynamics
        The valve's spool: its lag and dead band fitted (``"fit"``, from
        :class:`~pfpa_blocks.model.valve.ValveDynamics`'s defaults), the ideal valve
        (``"ideal"``, the default for now: none), or a known one held fixed. ``"fit"``
        is not the default yet because on a valve with no lag the fitted lag stalls at
        its lower bound (0.1 ms) and the fit degrades (docs/identify.md, E8's known
        defect); pass it for a rig whose valve lags.

    Returns
    -------
    IdentificationResult
    """
    if split not in ("auto", "always", "never"):
        raise ValueError(f"split={split!r} is not one of ['auto', 'always', 'never']")
    if not (isinstance(valve, ValveDynamics) or valve in ("fit", "ideal")):
        raise ValueError(f"valve={valve!r} is not one of ['fit', 'ideal'] or a ValveDynamics")
    valve0 = ValveDynamics() if valve == "fit" else None
    fixed_valve = valve if isinstance(valve, ValveDynamics) else None
    initial = PlantParams() if initial is None else initial
    exps = [read_experiment(p) for p in paths]
    by_role = {r: [e for e in exps if e.role == r] for r in ROLES}
    if not by_role["static"]:
        raise ValueError("no static experiment (identify_role='static': a staircase with "
                         "vented, full-fill and closed-valve rests)")
    if not by_role["dynamic"]:
        raise ValueError("no dynamic experiment (identify_role='dynamic': square wave, PRBS)")
    notes = Notes()

    # a. sensor checks
    sc = sensor_checks(by_role["static"])
    if abs(sc.position_zero) > 2 * sc.lsb_x:
        notes.add(f"position reads {sc.position_zero * 1e3:.3f} mm when vented "
                  f"(more than 2 codes): check the potentiometer's zero", SensorCheckWarning)
    if abs(sc.p_atm_read - initial.p_atm) > 3 * sc.lsb_p:
        notes.add(f"pressure reads {sc.p_atm_read * 1e-3:.2f} kPa when vented, "
                  f"{initial.p_atm * 1e-3:.2f} kPa expected: check the sensor offset",
                  SensorCheckWarning)
    for e in exps:
        if (e.x[0] > sc.position_zero + 3 * sc.lsb_x + 5 * sc.sigma_x
                or e.p[0] > sc.p_atm_read + 3 * sc.lsb_p + 5 * sc.sigma_p):
            raise ValueError(f"{e.name}: does not start at rest vented (x = "
                             f"{e.x[0] * 1e3:.3f} mm, p = {e.p[0] * 1e-3:.2f} kPa)")
    base = initial.replace(p_tank=sc.p_supply)

    # b. static map
    ks, ks_se = fit_stiffness_scale(sc.rest, base)
    base = base.replace(stiffness_scale=ks)

    # c. dynamic fit (the measured supply and stiffness refined with their priors)
    x_floor = sc.position_zero + 3 * sc.lsb_x
    priors = {"stiffness_scale": ks_se, "p_tank": sc.p_supply_se}
    fit = fit_dynamics(by_role["dynamic"], base, sc.sigma_x, sc.sigma_p, x_floor,
                       split=split != "never", delay=delay, priors=priors, valve0=valve0,
                       fixed_valve=fixed_valve)
    z = 0.0
    if split != "never":
        var = fit.cov[0, 0] + fit.cov[1, 1] - 2 * fit.cov[0, 1]
        z = float((fit.values[0] - fit.values[1]) / math.sqrt(var)) if var > 0 else math.inf
        if split == "auto" and abs(z) < Z95:
            # the shared fit starts where the split one ended; its priors stay on the
            # measured values (base), else the dynamic data would count twice
            start = dict(zip(fit.names[2:], fit.values[2:]),
                         discharge_coefficient=float(np.mean(fit.values[:2])))
            fit = fit_dynamics(by_role["dynamic"], base, sc.sigma_x, sc.sigma_p, x_floor,
                               split=False, delay=fit.delay, priors=priors, start=start,
                               valve0=valve0, fixed_valve=fixed_valve)
    differ = "discharge_fill" in fit.names
    # the residual analysis; a rejected structure takes the covariance whose bandwidth is
    # the residuals' correlation length (the rule of docs/identify.md, fixed before the
    # coverage study), and every interval is marked
    analysis = residual_analysis(fit.series)
    cov = fit.cov
    if analysis.rejected:
        bandwidth = analysis.correlation_length()
        cov = fit.covariance(bandwidth=bandwidth)
        notes.add(f"{analysis.summary()}: the model lacks a dynamic of the rig, so its "
                  "values are those of the best wrong model; the intervals are the "
                  f"Newey-West covariance's with a bandwidth of {bandwidth} ticks (the "
                  "residuals' correlation length) and are marked 'model structure "
                  "rejected'. Look at res.residual_analysis.plot(); a correlation at a few "
                  "lags points at a delay or the valve, a slow one at the chamber (tubing, "
                  "a leak)", ModelStructureWarning)
    se = np.sqrt(np.diag(cov))
    with np.errstate(all="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    if fit.residual_rms > 2.0:
        notes.add(f"weighted residual rms {fit.residual_rms:.2f} (1 = sensor noise): the "
                  "model does not explain the data down to the noise", ResidualWarning)

    plant_fill, vent_plant, valve_fit = _branch_plants(
        base, fit.names, fit.values / [_nominal(base, n, valve0) for n in fit.names], valve0)
    valve_fit = fixed_valve if valve0 is None else valve_fit
    if differ:
        w = 1.0 / np.array([cov[0, 0], cov[1, 1]])
        if not (np.all(np.isfinite(w)) and np.sum(w) > 0):
            raise IdentificationError("the fill and vent discharge coefficients have no "
                                      "finite variance (a coefficient at a bound of the fit); "
                                      "pass split='never' for one shared coefficient")
        c_plant = float(np.sum(w * fit.values[:2]) / np.sum(w))
        notes.add(f"fill ({plant_fill.discharge_coefficient:.4f}) and vent "
                  f"({vent_plant.discharge_coefficient:.4f}) discharge coefficients differ "
                  f"(z = {z:.1f}); the rig model file holds one: {c_plant:.4f}",
                  BranchSplitWarning)
        plant = plant_fill.replace(discharge_coefficient=c_plant)
    else:
        plant = plant_fill

    paper = PlantParams()
    measured = {"p_tank": (sc.p_supply, sc.p_supply_se), "stiffness_scale": (ks, ks_se)}
    estimates = {}
    for i, name in enumerate(fit.names):
        others = [abs(corr[i, j]) for j in range(len(fit.names)) if j != i]
        m, m_se = measured.get(name, (None, None))
        estimates[name] = Estimate(name, float(fit.values[i]), float(se[i]),
                                   _nominal(paper, name),
                                   _flag(name, float(fit.values[i]), float(se[i]),
                                         max(others, default=0.0), notes,
                                         name in fit.at_bound) and not analysis.rejected,
                                   m, m_se, analysis.rejected)
        est = estimates[name]
        if not est.consistent:
            notes.add(f"{name}: the fit ({_shown(name, est.value)}) is {est.measured_z:+.1f} of "
                      f"its measurement's standard errors from the measured "
                      f"{_shown(name, est.measured)} {_DISPLAY.get(name, (est.unit,))[0]} "
                      f"(beyond {CONSISTENCY_Z:g}): the model explains the dynamic "
                      "experiments with another value than the rests show", ConsistencyWarning)
    at_limit = delay is None and fit.delay >= MAX_DELAY_TICKS
    if at_limit:
        notes.add(f"dead time {fit.delay} ticks is the largest the search tries "
                  f"(MAX_DELAY_TICKS = {MAX_DELAY_TICKS}): the rig's may be longer; pass "
                  "delay= with a known value, or check the sensors' delay",
                  DeadTimeLimitWarning)
    estimates["dead_time"] = Estimate("dead_time", fit.delay * TS_DEFAULT, 0.0, 0.0,
                                      identified=not at_limit)
    correlations = {(a, b): float(corr[i, j]) for i, a in enumerate(fit.names)
                    for j, b in enumerate(fit.names) if j > i}

    # e. validation
    validation = {}
    for e in by_role["validation"]:
        xi, pi = predict(e, plant_fill, vent_plant, fit.delay, valve_fit)
        xp, pp = predict(e, paper, None, fit.delay)
        validation[e.name] = {"fit_identified": normalised_fit(e.x, xi),
                              "fit_paper": normalised_fit(e.x, xp),
                              "p_fit_identified": normalised_fit(e.p, pi),
                              "p_fit_paper": normalised_fit(e.p, pp)}
    if not validation:
        notes.add("no validation experiment (identify_role='validation'): the model is "
                  "not checked on held-out data", ValidationWarning)
    return IdentificationResult(plant, estimates, correlations, differ, z, plant_fill,
                                vent_plant, fit.delay, sc, fit.residual_rms,
                                validation, exps, notes, valve_fit, analysis)
