"""Parameter sets for the PFPA, its pneumatics, its controllers and the experiment
(layer ``model``).

Every value is in SI (m, kg, s, Pa absolute, K) so that the physics never converts units.
The paper's tables mix mm, kPa and N-s/mm; the field docstrings give the paper's value
and unit beside the SI default. Each dataclass validates itself on construction and
raises :class:`ValueError` naming the parameter, its value and the allowed range.

Tables:

* Table 1 (actuator) and Table 2 (pneumatics) -> :class:`PlantParams`
* Table 3 (SMC) -> :class:`SMCGains`; Table 4 (PIDSMC) -> :class:`PIDSMCGains`
* the experiment (sinusoid 0.5 / 1.0 Hz, 8.255 mm about 12.7 mm) -> :class:`Trajectory`
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .physics import INCH, calibrate_stiffness_scale, reachable_stroke

#: Table 1's stiffness polynomial coefficients lambda_0..lambda_4, for x in inches.
PAPER_LAMBDA = (18.2, -4.72, 0.430, -0.0184, 0.000339)


def check_range(name: str, value: float, low: float | None = None, high: float | None = None,
                low_open: bool = True, high_open: bool = True) -> None:
    """Raise ValueError naming the parameter, its value and the allowed range unless
    ``low < value < high`` (``<=`` at a closed end; ``None`` is an open infinite end).

    Parameters
    ----------
    name : str
        The parameter's name, as the caller spells it.
    value : float
        Its value (NaN and infinities are refused).
    low, high : float or None
        The bounds, in the parameter's unit.
    low_open, high_open : bool
        Whether each end is excluded (default True).
    """
    ok = math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        lb = "(" if low_open or low is None else "["
        hb = ")" if high_open or high is None else "]"
        raise ValueError(f"{name}={value!r} is outside the allowed range {lb}{lo}, {hi}{hb}")


class _StiffnessScale:
    """The ``stiffness_scale`` field of :class:`PlantParams`: reads as k_s [N/m], either
    the value given or, when None was given, the calibrated one; stores only what was
    given, so a copy with another ``stiffness_calibration_x`` recalibrates."""

    def __set_name__(self, owner, name):
        self.given, self.value = f"_{name}_given", f"_{name}_value"

    def __get__(self, obj, owner=None):
        if obj is None:
            return None  # the field's default: calibrate
        return obj.__dict__[self.value]

    def __set__(self, obj, value):
        # the frozen dataclass's __init__ assigns through object.__setattr__, so this runs
        # once, at construction; __post_init__ fills in the calibrated value
        obj.__dict__[self.given] = value
        obj.__dict__[self.value] = value


@dataclass(frozen=True)
class PlantParams:
    """Actuator (Table 1) and pneumatic system (Table 2) parameters, in SI.

    Parameters
    ----------
    mass : float
        M, moving mass of the free end [kg] (paper: 0.05 kg).
    damping : float
        c, viscous damping [N s/m] (paper: 0.44 N-s/mm = 440 N s/m).
    length0 : float
        L0, initial (unpressurised) length [m] (paper: 127 mm).
    fiber_length : float
        b, length of one helical braid fibre [m] (paper: 151.9 mm).
    turns : float
        n, number of turns of one fibre around the tube [-] (paper: 1).
    radius : float
        r, mean tube radius [m] (paper: 7.62 mm).
    thickness : float
        t, tube wall thickness [m] (paper: 3.175 mm).
    youngs_modulus : float
        E [Pa] (paper: 3447 kPa).
    poisson_ratio : float
        nu [-], in (0, 0.5) (paper: 0.49). ``radius``, ``thickness``, ``youngs_modulus``
        and ``poisson_ratio`` are Eq 6's material prefactor ``tE/(r L0) (2 - 1/nu)``,
        which is negative for nu < 0.5 and so cannot be a stiffness; the model uses the
        calibrated ``stiffness_scale`` instead (``docs/paper-vs-package.md``, row 1).
        They stay so that the parameter set is Table 1 complete and
        :func:`pfpa_blocks.model.physics.eq6_prefactor` can show that sign.
    stiffness_poly : tuple of 5 floats
        lambda_0..lambda_4 of Eq 7, applied to x in **inches**.
    stiffness_scale : float or None
        k_s [N/m], replaces Eq 6's prefactor. Give a value to use your rig's; ``None``
        (default) calibrates it so that the static equilibrium at full supply gauge
        pressure is ``stiffness_calibration_x``
        (:func:`pfpa_blocks.model.physics.calibrate_stiffness_scale`). Reading the attribute
        always gives k_s in N/m (the calibrated value when None was given); copies made
        with :meth:`replace` recalibrate unless k_s was given.
    stiffness_calibration_x : float
        x [m] reached at rest with the chamber at full supply pressure, used when
        ``stiffness_scale`` is None (default 1 in = 25.4 mm, 4.4 mm beyond the top of
        the paper's trajectory).
    p_tank : float
        Supply pressure, absolute [Pa] (paper: 441.3 kPa).
    p_atm : float
        Atmospheric pressure [Pa] (paper: 101.3 kPa).
    gas_constant : float
        R, specific gas constant of air [J/(kg K)] (paper: 287.1).
    temperature : float
        T [K] (paper: 273.0 K; isothermal model).
    gamma : float
        Ratio of specific heats [-] (paper: 1.4). C1, C2 and C_r follow from it.
    discharge_coefficient : float
        C_f [-] (paper: 0.2800 in Table 2, 0.2939 in the text; we use the table).
    valve_area_max : float
        A_max, aperture at full command [m^2] (paper: +/-5.161 mm^2).
    """

    mass: float = 0.05
    damping: float = 440.0
    length0: float = 0.127
    fiber_length: float = 0.1519
    turns: float = 1.0
    radius: float = 7.62e-3
    thickness: float = 3.175e-3
    youngs_modulus: float = 3447e3
    poisson_ratio: float = 0.49
    stiffness_poly: tuple = PAPER_LAMBDA
    stiffness_scale: float | None = _StiffnessScale()
    stiffness_calibration_x: float = INCH
    p_tank: float = 441.3e3
    p_atm: float = 101.3e3
    gas_constant: float = 287.1
    temperature: float = 273.0
    gamma: float = 1.4
    discharge_coefficient: float = 0.28
    valve_area_max: float = 5.161e-6

    def __post_init__(self):
        for name in ("mass", "damping", "length0", "fiber_length", "turns", "radius",
                     "thickness", "youngs_modulus", "p_atm", "gas_constant",
                     "temperature", "valve_area_max"):
            check_range(name, float(getattr(self, name)), 0.0, None)
        check_range("poisson_ratio", self.poisson_ratio, 0.0, 0.5)
        check_range("gamma", self.gamma, 1.0, None)
        check_range("discharge_coefficient", self.discharge_coefficient, 0.0, 1.0,
                    high_open=False)
        b = self.fiber_length
        check_range("length0", self.length0, b / math.sqrt(3.0), b)
        check_range("p_tank", self.p_tank, self.p_atm, None)
        if len(self.stiffness_poly) != 5 or not all(map(math.isfinite, self.stiffness_poly)):
            raise ValueError(f"stiffness_poly={self.stiffness_poly!r} must be 5 finite "
                             "coefficients lambda_0..lambda_4")
        check_range("stiffness_calibration_x", self.stiffness_calibration_x,
                    0.0, self.x_max)
        if self._stiffness_scale_given is None:
            self.__dict__["_stiffness_scale_value"] = calibrate_stiffness_scale(self)
        check_range("stiffness_scale", float(self.stiffness_scale), 0.0, None)

    @property
    def x_max(self) -> float:
        """Largest contraction [m] with valid geometry, where L reaches b/sqrt(3)."""
        return self.length0 - self.fiber_length / math.sqrt(3.0)

    @property
    def x_min(self) -> float:
        """Smallest position [m] of the stroke: the unpressurised length (x = 0)."""
        return 0.0

    def replace(self, **changes) -> "PlantParams":
        """Return a copy with some fields changed (validated again).

        ``stiffness_scale`` is carried as it was given: a given k_s is kept, a
        calibrated one is calibrated again for the copy (so
        ``PlantParams().replace(stiffness_calibration_x=0.03)`` equals
        ``PlantParams(stiffness_calibration_x=0.03)``). Use this rather than
        ``dataclasses.replace``, which would copy the calibrated value as if given.
        """
        changes.setdefault("stiffness_scale", self._stiffness_scale_given)
        return dataclasses.replace(self, **changes)


#: The :class:`PlantParams` fields the rig's controller model is made of: the ones the
#: host sends in SET_PARAMS (as float32) and the emulator rebuilds its model from. The
#: rest stay on the host: the Eq 6 material constants are not used by the model, the
#: stiffness polynomial is compiled into the firmware, and the calibration position only
#: matters when ``stiffness_scale`` is computed, which is then sent.
RIG_PLANT_FIELDS = ("mass", "damping", "length0", "fiber_length", "turns", "stiffness_scale",
                    "p_tank", "p_atm", "gas_constant", "temperature", "gamma",
                    "discharge_coefficient", "valve_area_max")


@dataclass(frozen=True)
class SMCGains:
    """Sliding mode controller gains (Table 3), in SI.

    Parameters
    ----------
    lam : float
        lambda, bandwidth of the sliding surface [rad/s] (paper: "125 Hz"; we read
        125 rad/s, paper-vs-package row 16; pass ``2*pi*125`` for the other reading).
    eta : float
        Reaching gain [m/s^3] (paper: 1270 mm/s^3).
    phi : float
        Boundary-layer width on s [m/s^2] (paper: 0.254 mm/s^2).
    kp : float
        Gain on the command [-]. With the command normalised to the valve aperture,
        ``kp = 1`` is the consistent value; the paper's 1e-9 belongs to its own mixed
        units (paper-vs-package row 16).
    deadband_comp : float
        The valve in the law (``docs/smc-design.md``): the dead band [-] the command
        compensates with a smoothed inverse, in [0, 1); 0 (default, the paper's ideal
        valve): off.
    deadband_width : float
        Smoothing width [-] of that inverse, > 0 when ``deadband_comp`` > 0.
    spool_tau : float
        The spool time constant [s] the command predicts one tick ahead, >= 0; 0
        (default): off.
    """

    lam: float = 125.0
    eta: float = 1.27
    phi: float = 2.54e-4
    kp: float = 1.0
    deadband_comp: float = 0.0
    deadband_width: float = 0.0
    spool_tau: float = 0.0

    def __post_init__(self):
        check_range("lam", self.lam, 0.0, None)
        check_range("eta", self.eta, 0.0, None, low_open=False)
        check_range("phi", self.phi, 0.0, None)
        check_range("kp", self.kp, 0.0, None)
        check_range("deadband_comp", self.deadband_comp, 0.0, 1.0, low_open=False)
        check_range("spool_tau", self.spool_tau, 0.0, None, low_open=False)
        if self.deadband_comp > 0:
            check_range("deadband_width", self.deadband_width, 0.0, None)
        else:
            check_range("deadband_width", self.deadband_width, 0.0, None, low_open=False)

    def valve_options(self):
        """``(deadband, width, tau)`` of the valve in the law, or None when both are off."""
        if self.deadband_comp == 0 and self.spool_tau == 0:
            return None
        return (float(self.deadband_comp), float(self.deadband_width), float(self.spool_tau))


@dataclass(frozen=True)
class PIDSMCGains(SMCGains):
    """PIDSMC gains (Table 4): the SMC gains plus integral and derivative action
    applied after the command filter (Eq 30, paper-vs-package row 17).

    Parameters
    ----------
    ki : float
        Integral gain on the filtered command [1/s] (paper: 0.01).
    kd : float
        Derivative gain on the filtered command [s] (paper: 0.01).
    """

    ki: float = 0.01
    kd: float = 0.01

    def __post_init__(self):
        super().__post_init__()
        check_range("ki", self.ki, 0.0, None, low_open=False)
        check_range("kd", self.kd, 0.0, None, low_open=False)


@dataclass(frozen=True)
class FilterParams:
    """The low-pass filter on the controller command.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off frequency [Hz] (paper: 20 Hz).
    order : int
        Butterworth order, 1 to 4 (default 1).
    """

    cutoff_hz: float = 20.0
    order: int = 1

    def __post_init__(self):
        check_range("cutoff_hz", self.cutoff_hz, 0.0, None)
        if self.order not in (1, 2, 3, 4):
            raise ValueError(f"order={self.order!r} is outside the allowed range 1..4")


def resolve_filter(filter_params) -> "FilterParams | None":
    """The command filter a ``filter_params`` argument means: a :class:`FilterParams`
    itself, ``None`` (no filter) or ``"default"`` (``FilterParams()``, the paper's 20 Hz
    first order). The one place that reads the ``"default"`` sentinel; anything else is a
    ValueError naming it."""
    if filter_params is None or isinstance(filter_params, FilterParams):
        return filter_params
    if isinstance(filter_params, str) and filter_params == "default":
        return FilterParams()
    raise ValueError(f"filter_params={filter_params!r}: give a FilterParams, None (no "
                     "filter) or 'default'")


@dataclass(frozen=True)
class Trajectory:
    """Sinusoidal reference ``x_d = offset + amplitude sin(2 pi freq t + phase)``.

    Parameters
    ----------
    freq_hz : float
        Frequency [Hz] (paper: 0.5 and 1.0 Hz), in (0, 20].
    amplitude : float
        Amplitude [m] (paper: 8.255 mm), >= 0.
    offset : float
        Mean position [m] (paper: 12.7 mm).
    phase : float
        Phase [rad] (default 0: start at the offset, moving up).
    """

    freq_hz: float = 0.5
    amplitude: float = 8.255e-3
    offset: float = 12.7e-3
    phase: float = 0.0

    def __post_init__(self):
        check_range("freq_hz", self.freq_hz, 0.0, 20.0, high_open=False)
        check_range("amplitude", self.amplitude, 0.0, None, low_open=False)
        check_range("offset", self.offset, None, None)
        check_range("phase", self.phase, None, None)

    @property
    def x_low(self) -> float:
        """Lowest position of the trajectory [m]."""
        return self.offset - self.amplitude

    @property
    def x_high(self) -> float:
        """Highest position of the trajectory [m]."""
        return self.offset + self.amplitude

    def check_stroke(self, plant: PlantParams) -> None:
        """Raise ValueError if the trajectory leaves the stroke the supply can reach.

        The reachable stroke (:func:`pfpa_blocks.model.physics.reachable_stroke`) runs from the
        rest position at atmospheric pressure to the rest position at full supply
        pressure (25.4 mm for the paper's plant), inside the geometric stroke
        ``[x_min, x_max)`` (39.3 mm): above it no valve command can hold the actuator.
        """
        lo, hi = reachable_stroke(plant)
        if self.x_low < lo or self.x_high > hi:
            raise ValueError(
                f"trajectory from {self.x_low * 1e3:.3f} mm to {self.x_high * 1e3:.3f} mm "
                f"(offset +/- amplitude) leaves the reachable stroke [{lo * 1e3:.3f}, "
                f"{hi * 1e3:.3f}] mm: the rest positions between atmospheric pressure and "
                f"the full supply p_tank={plant.p_tank:g} Pa (geometric stroke "
                f"[{plant.x_min * 1e3:.3f}, {plant.x_max * 1e3:.3f}) mm)")


#: The paper's two test frequencies [Hz].
PAPER_FREQUENCIES_HZ = (0.5, 1.0)

#: Table 5 as printed, for display beside our numbers only (never a test expectation).
PAPER_TABLE5_MM = {
    ("smc", 0.5): {"rms_mm": 0.0105, "mean_mm": 2.46e-5, "max_mm": 4.60},
    ("smc", 1.0): {"rms_mm": 0.0153, "mean_mm": 3.24e-5, "max_mm": 5.00},
    ("pidsmc", 0.5): {"rms_mm": 0.0101, "mean_mm": 2.10e-5, "max_mm": 4.20},
    ("pidsmc", 1.0): {"rms_mm": 0.0137, "mean_mm": 2.64e-5, "max_mm": 4.00},
}
