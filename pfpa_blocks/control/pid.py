"""A classical PID position controller, designed on the linearised plant at mid-stroke
(layer ``control``).

The law (the same one the firmware runs, ``docs/sampled-data.md``, section "PID"):

    e_p = x_d - x
    u_c = sat( Kp e_p + Ki I + Kd D ),     sat to [-1, 1]
    dI/dt = e_p            (frozen while the output saturates and e_p pushes it further)
    Tf dD/dt + D = de_p/dt (first-order filtered derivative of the error)

followed by the same 20 Hz command filter as SMC/PIDSMC (default; ``filter_params=None``
removes it), then the valve. In continuous time the derivative uses the state
``z`` with ``dz/dt = (e_p - z) / Tf`` and ``D = (e_p - z) / Tf``, i.e.
``D = s / (Tf s + 1) e_p``.

Design method (:func:`design_pid`): loop shaping to a crossover frequency and a phase
margin on the linear model ``L(s) = C(s) F(s) G(s)`` at mid-stroke (12.7 mm), where
``G`` is the valve command -> position model of :mod:`pfpa_blocks.control.linear` (average of
the fill and vent branches by default) and ``F`` the command filter. The integral
corner is put a factor ``integral_ratio`` below crossover (``Ki = Kp w_c /
integral_ratio``) and the derivative filter a factor ``derivative_ratio`` above it
(``Tf = 1 / (derivative_ratio w_c)``). Then ``C(j w_c)`` is linear in ``(Kp, Kd)``, and
the two real conditions ``|L(j w_c)| = 1``, ``arg L(j w_c) = -180 deg + PM`` give them by
one 2x2 solve. The achieved margins are then measured (``ct.stability_margins``) on the
design branch and on both valve branches, and the closed loop's poles are checked.

Defaults: crossover 5 Hz, phase margin 60 deg, integral_ratio 5, derivative_ratio 10.
They are a conventional, moderately aggressive single-loop design (crossover well below
the filter's 20 Hz and the plant's 6 Hz lag, so the loop is robust to the 2.2x fill/vent
gain difference). They follow from those loop-shaping criteria alone and are not tuned
against the SMC/PIDSMC tracking results.
"""
from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field

import control as ct
import numpy as np

from ..model import blocks
from . import linear
from ..model.params import FilterParams, PlantParams, check_range

#: Default design targets.
DEFAULT_CROSSOVER_HZ = 5.0
DEFAULT_PHASE_MARGIN_DEG = 60.0
DEFAULT_INTEGRAL_RATIO = 5.0
DEFAULT_DERIVATIVE_RATIO = 10.0
#: Achieved phase margin must match the target to this many degrees, else the design
#: is rejected (e.g. a second crossover appeared).
PM_TOLERANCE_DEG = 0.5


@dataclass(frozen=True)
class PIDGains:
    """Gains of the classical PID, in SI.

    Parameters
    ----------
    kp : float
        Proportional gain [1/m] (command per metre of error), > 0.
    ki : float
        Integral gain [1/(m s)], >= 0.
    kd : float
        Derivative gain [s/m], >= 0.
    t_f : float
        Time constant T_f of the derivative filter [s], > 0.
    """

    kp: float
    ki: float
    kd: float
    t_f: float

    def __post_init__(self):
        check_range("kp", float(self.kp), 0.0, None)
        check_range("ki", float(self.ki), 0.0, None, low_open=False)
        check_range("kd", float(self.kd), 0.0, None, low_open=False)
        check_range("t_f", float(self.t_f), 0.0, None)

    def transfer_function(self) -> ct.TransferFunction:
        """``C(s) = Kp + Ki / s + Kd s / (Tf s + 1)`` (error in, command out, unsaturated)."""
        s = ct.tf("s")
        return ct.tf(self.kp + self.ki / s + self.kd * s / (self.t_f * s + 1.0),
                     inputs="e_p", outputs="u_c", name="pid_linear")

    def to_dict(self) -> dict:
        """``{"kp", "ki", "kd", "t_f"}`` in the units above."""
        return asdict(self)


@dataclass(frozen=True)
class PIDDesign:
    """What :func:`design_pid` returns.

    Attributes
    ----------
    gains : PIDGains
    x : float
        Design position [m].
    branch : str
        Valve branch of the design model.
    crossover_hz, phase_margin_deg : float
        The targets.
    gain_margin, phase_margin, gain_crossover_hz, phase_crossover_hz : float
        Achieved on the design model: gain margin (ratio, not dB), phase margin [deg],
        gain-crossover and phase-crossover frequencies [Hz].
    branch_margins : dict
        ``{branch: (gain_margin, phase_margin_deg, gain_crossover_hz)}`` for all branches.
    closed_loop_poles : ndarray
        Poles of the linear closed loop on the design model [rad/s].
    """

    gains: PIDGains
    x: float
    branch: str
    crossover_hz: float
    phase_margin_deg: float
    gain_margin: float
    phase_margin: float
    gain_crossover_hz: float
    phase_crossover_hz: float
    branch_margins: dict = field(default_factory=dict)
    closed_loop_poles: np.ndarray = field(default=None, repr=False)


def _filter_tf(filter_params):
    if filter_params is None:
        return ct.tf(1, 1)
    return ct.tf(blocks.command_filter(filter_params)[0, 0])


def loop_transfer(gains: PIDGains, x: float = linear.MID_STROKE,
                  params: PlantParams | None = None, branch: str = "average",
                  filter_params: FilterParams | None | str = "default") -> ct.TransferFunction:
    """Open-loop ``L(s) = C(s) F(s) G(s)`` of the PID on the linear model at x.

    Parameters
    ----------
    gains : PIDGains
    x : float
        Position [m] of the linear model.
    params : PlantParams, optional
    branch : {"fill", "vent", "average"}
    filter_params : FilterParams, None or "default"
        Command filter (default 20 Hz first order; None: no filter).
    """
    filter_params = FilterParams() if filter_params == "default" else filter_params
    g = ct.tf(linear.siso(linear.analytic_jacobian(x, params, branch)))
    return ct.minreal(gains.transfer_function() * _filter_tf(filter_params) * g, verbose=False)


def margins(L: ct.TransferFunction) -> tuple[float, float, float, float]:
    """(gain margin [ratio], phase margin [deg], gain crossover [Hz], phase crossover [Hz]).

    Infinite gain margin is returned as ``inf``.
    """
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(L, returnall=False)
    return float(gm), float(pm), float(wgc) / (2 * math.pi), float(wpc) / (2 * math.pi)


def design_pid(x: float = linear.MID_STROKE, params: PlantParams | None = None,
               crossover_hz: float = DEFAULT_CROSSOVER_HZ,
               phase_margin_deg: float = DEFAULT_PHASE_MARGIN_DEG,
               branch: str = "average",
               integral_ratio: float = DEFAULT_INTEGRAL_RATIO,
               derivative_ratio: float = DEFAULT_DERIVATIVE_RATIO,
               filter_params: FilterParams | None | str = "default") -> PIDDesign:
    """Loop-shape a PID to a crossover frequency and phase margin (see module doc).

    Parameters
    ----------
    x : float
        Design position [m] (default mid-stroke, 12.7 mm).
    params : PlantParams, optional
        Plant model (default: the paper's).
    crossover_hz : float
        Target gain-crossover frequency [Hz], > 0.
    phase_margin_deg : float
        Target phase margin [deg], in (0, 180).
    branch : {"fill", "vent", "average"}
        Valve branch of the design model.
    integral_ratio : float
        Crossover / integral corner (``Ki = Kp w_c / integral_ratio``), > 0.
    derivative_ratio : float
        Derivative-filter corner / crossover (``Tf = 1 / (derivative_ratio w_c)``), > 0.
    filter_params : FilterParams, None or "default"
        The command filter in the loop (default 20 Hz first order).

    Returns
    -------
    PIDDesign
        Gains and the margins they achieve on the linear model.

    Raises
    ------
    ValueError
        Naming the value, if a target is out of range, if the phase margin cannot be
        met at that crossover with Kp > 0 and Kd >= 0 (the PID's phase there spans only
        ``-atan(1/integral_ratio)`` to ``90 deg - atan(1/derivative_ratio)``), or if the
        achieved loop does not have the targeted margin (another crossover) or is
        unstable.
    """
    params = PlantParams() if params is None else params
    _check_targets(crossover_hz, phase_margin_deg, integral_ratio, derivative_ratio)
    linear.check_branch(branch)
    filter_params = FilterParams() if filter_params == "default" else filter_params
    x = linear.check_position(x, params)

    wc = 2.0 * math.pi * crossover_hz
    g = ct.tf(linear.siso(linear.analytic_jacobian(x, params, branch)))
    fg = complex(np.squeeze((_filter_tf(filter_params) * g)(1j * wc)))
    gains = _gains_for_crossover(fg, crossover_hz, phase_margin_deg, integral_ratio,
                                 derivative_ratio)
    L = loop_transfer(gains, x, params, branch, filter_params)
    gm, pm, wgc, wpc = margins(L)
    cl_poles = np.asarray(ct.poles(ct.feedback(L, 1)))
    _check_achieved(pm, wgc, cl_poles, crossover_hz, phase_margin_deg)
    by_branch = {br: margins(loop_transfer(gains, x, params, br, filter_params))[:3]
                 for br in linear.BRANCHES}
    return PIDDesign(gains=gains, x=x, branch=branch, crossover_hz=float(crossover_hz),
                     phase_margin_deg=float(phase_margin_deg), gain_margin=gm,
                     phase_margin=pm, gain_crossover_hz=wgc, phase_crossover_hz=wpc,
                     branch_margins=by_branch, closed_loop_poles=cl_poles)


def _check_targets(crossover_hz, phase_margin_deg, integral_ratio, derivative_ratio) -> None:
    """Raise ValueError naming the first design target outside its range."""
    check_range("crossover_hz", float(crossover_hz), 0.0, None)
    check_range("phase_margin_deg", float(phase_margin_deg), 0.0, 180.0)
    check_range("integral_ratio", float(integral_ratio), 0.0, None)
    check_range("derivative_ratio", float(derivative_ratio), 0.0, None)


def _check_achieved(pm: float, wgc: float, cl_poles: np.ndarray, crossover_hz: float,
                    phase_margin_deg: float) -> None:
    """Raise ValueError unless the solved loop has the targeted phase margin [deg] (within
    :data:`PM_TOLERANCE_DEG`) at the targeted crossover [Hz] (within 0.1 %) and a stable
    closed loop: the solve fixes the loop's value at w_c only, so another crossover or an
    unstable loop has to be caught here."""
    if (not np.isfinite(pm) or abs(pm - phase_margin_deg) > PM_TOLERANCE_DEG
            or abs(wgc - crossover_hz) > 1e-3 * crossover_hz or np.any(cl_poles.real >= 0)):
        raise ValueError(
            f"phase_margin_deg={phase_margin_deg!r} at crossover_hz={crossover_hz!r} cannot "
            f"be met: the solved PID gives phase margin {pm:.2f} deg at {wgc:.3g} Hz "
            f"(another crossover or an unstable loop; max closed-loop pole real part "
            f"{cl_poles.real.max():.3g})")


def _gains_for_crossover(fg: complex, crossover_hz: float, phase_margin_deg: float,
                         integral_ratio: float, derivative_ratio: float) -> PIDGains:
    """The PID whose loop ``C F G`` has gain 1 and phase ``-180 deg + PM`` at the
    crossover, given ``fg = F(j w_c) G(j w_c)``: ``C(j w_c)`` is linear in (Kp, Kd) once
    ``Ki = Kp w_c / integral_ratio`` and ``Tf = 1 / (derivative_ratio w_c)``, so one
    2x2 real solve gives them. Raises ValueError if that needs Kp <= 0 or Kd < 0."""
    wc = 2.0 * math.pi * crossover_hz
    wanted = np.exp(1j * math.radians(-180.0 + phase_margin_deg)) / fg  # C(j wc)
    t_f = 1.0 / (derivative_ratio * wc)
    a = 1.0 - 1j / integral_ratio                 # Kp (1 + wc/(integral_ratio j wc))
    b = 1j * wc / (1.0 + 1j * wc * t_f)           # Kd j wc / (1 + j wc Tf)
    kp, kd = np.linalg.solve([[a.real, b.real], [a.imag, b.imag]], [wanted.real, wanted.imag])
    if kp <= 0 or kd < 0:
        need = math.degrees(np.angle(wanted))
        lo, hi = math.degrees(np.angle(a)), math.degrees(np.angle(b))
        raise ValueError(
            f"phase_margin_deg={phase_margin_deg!r} cannot be met at crossover_hz="
            f"{crossover_hz!r}: the PID would need {need:.1f} deg of phase there, but with "
            f"Kp > 0, Kd >= 0 it gives only {lo:.1f} to {hi:.1f} deg "
            f"(reachable phase margins about {phase_margin_deg - need + lo:.1f} to "
            f"{phase_margin_deg - need + hi:.1f} deg)")
    return PIDGains(kp=float(kp), ki=float(kp * wc / integral_ratio), kd=float(kd), t_f=t_f)


@functools.lru_cache(maxsize=16)
def default_design(params: PlantParams | None = None) -> PIDDesign:
    """:func:`design_pid` with its defaults (cached per plant model)."""
    return design_pid(params=params)


def default_gains(model: PlantParams | None = None) -> PIDGains:
    """The registered default gains: the default design on the controller's model."""
    return default_design(model).gains


def saturated_command(e_p, integral, deriv, gains: PIDGains):
    """(unsaturated command, saturated command, integrating?) for one evaluation.

    The integrator is frozen (conditional integration, clamping) while the unsaturated
    command is beyond [-1, 1] and the error has the same sign as it.
    """
    v = gains.kp * e_p + gains.ki * integral + gains.kd * deriv
    integrating = not (abs(v) > 1.0 and e_p * v > 0.0)
    return v, min(max(v, -1.0), 1.0), integrating


def pid(gains: PIDGains | None = None, name: str = "pid", output: str = "u_c",
        model: PlantParams | None = None) -> ct.NonlinearIOSystem:
    """The PID as a python-control system (continuous time).

    Parameters
    ----------
    gains : PIDGains, optional
        Default: :func:`default_gains` of ``model``.
    name, output : str
        System name and the name of the (saturated) command output.
    model : PlantParams, optional
        Only used to design the default gains.

    Returns
    -------
    ct.NonlinearIOSystem
        Inputs ``x`` [m], ``xd`` [m]; states ``I`` [m s] (integral of e_p) and ``z`` [m]
        (derivative-filter state, ``D = (e_p - z)/Tf``); output ``output`` in [-1, 1].
        Parameter key ``"pid_gains"``. Start at ``z = e_p(0)`` for no initial
        derivative kick (zero when the loop starts on the reference).
    """
    gains = default_gains(model) if gains is None else gains

    def update(t, state, inputs, prm):
        return np.array(pid_rates(prm["pid_gains"], state[0], state[1], inputs[0], inputs[1]))

    def out(t, state, inputs, prm):
        return np.array([pid_output(prm["pid_gains"], state[0], state[1], inputs[0],
                                    inputs[1])])

    return ct.nlsys(update, out, name=name, params={"pid_gains": gains},
                    inputs=["x", "xd"], states=["I", "z"], outputs=[output])


def pid_rates(gains, integral, z, x, xd):
    """State derivatives ``(dI/dt [m], dz/dt [m/s])`` of the continuous PID (:func:`pid`)
    at the integral ``I`` [m s], filter state ``z`` [m], position ``x`` and reference
    ``xd`` [m]: ``dI/dt = e_p`` unless clamped, ``dz/dt = D = (e_p - z)/Tf``. Pure."""
    e = xd - x
    d = (e - z) / gains.t_f
    integrating = saturated_command(e, integral, d, gains)[2]
    return (e if integrating else 0.0), d


def pid_output(gains, integral, z, x, xd):
    """The continuous PID's saturated command ``u_c`` in [-1, 1] (:func:`pid`). Pure."""
    e = xd - x
    return saturated_command(e, integral, (e - z) / gains.t_f, gains)[1]


def pid_tick(gains: PIDGains, ts: float, state, x: float, xd: float):
    """One 1 kHz tick of the firmware's PID (``docs/sampled-data.md``, "PID", 4a-4f). Pure.

    Parameters
    ----------
    gains : PIDGains
        The PID gains.
    ts : float
        Sample period [s].
    state : tuple or None
        ``(I [m s], D [m/s], e_prev [m])`` from the previous tick; None at the first
        tick (start-up: ``I = D = 0``, ``e_prev = e_0``).
    x, xd : float
        Measured and desired position [m].

    Returns
    -------
    u : float
        The saturated command ``u_c,k`` in [-1, 1].
    state : tuple
        ``(I_k, D_k, e_k)``.
    """
    first = state is None
    integral, deriv, e_prev = (0.0, 0.0, 0.0) if first else state
    u, integral, deriv, e = pid_update(gains, ts, first, integral, deriv, e_prev,
                                       float(x), float(xd))
    return u, (integral, deriv, e)


def pid_update(gains, ts, first, integral, deriv, e_prev, x, xd):
    """:func:`pid_tick` on numbers (the compiled kernel calls it too). Pure.

    ``first``: the start-up tick (``I = D = 0``, ``e_prev = e_0``; the other memory
    arguments are then ignored). Returns ``(u, I_k, D_k, e_k)``.
    """
    e = xd - x
    if first:
        integral, deriv, e_prev = 0.0, 0.0, e
    deriv = (gains.t_f * deriv + (e - e_prev)) / (gains.t_f + ts)
    candidate = integral + ts * e
    _, u, integrating = saturated_command(e, candidate, deriv, gains)
    if integrating:
        integral = candidate
    else:
        u = saturated_command(e, integral, deriv, gains)[1]
    return u, integral, deriv, e


class DiscretePID:
    """The firmware's 1 kHz PID (``docs/sampled-data.md``, section "PID"), in Python.

    Call :meth:`step` once per tick; it returns the saturated command ``u_c,k``.

    Parameters
    ----------
    gains : PIDGains
        The PID gains.
    ts : float
        Sample period [s] (default 1 ms).
    """

    def __init__(self, gains: PIDGains, ts: float = 1e-3):
        check_range("ts", float(ts), 0.0, None)
        self.gains, self.ts = gains, float(ts)
        self.reset()

    def reset(self):
        """Start-up state: ``I = 0``, ``D = 0``, ``e_{-1} = e_0`` (set at the first tick)."""
        self.state = None

    @property
    def integral(self) -> float:
        """The error integral I [m s]."""
        return 0.0 if self.state is None else self.state[0]

    def step(self, x: float, xd: float) -> float:
        """One tick of steps 4a-4f (:func:`pid_tick`).

        Parameters
        ----------
        x : float
            Measured position [m].
        xd : float
            Desired position [m].

        Returns
        -------
        float
            The saturated command ``u_c,k`` in [-1, 1].
        """
        u, self.state = pid_tick(self.gains, self.ts, self.state, x, xd)
        return u


@dataclass(frozen=True)
class SampledPIDLaw:
    """Step 4 of the sampled-data loop (:mod:`pfpa_blocks.sim.sampled`) for ``"pid"``:
    :func:`pid_tick` on the measured position and the reference. State
    ``(I, D, e_prev)``; no sliding surface (``s = nan``).

    Parameters
    ----------
    gains : PIDGains
        The PID gains.
    """

    gains: PIDGains

    def step(self, state, k, meas, ref, Ts):
        """``(u_law, new_state, nan)`` for one tick (the sampled loop's law interface)."""
        u, new = pid_tick(self.gains, Ts, state, meas.x, ref.xd)
        return u, new, float("nan")
