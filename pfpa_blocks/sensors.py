"""Sensor and valve realism: what the rig's controller really sees and commands.

Each piece is a small frozen dataclass with paper-based defaults (or, where the paper is
silent, a stated choice), validated on construction (ValueError naming the parameter
and its allowed range):

* :class:`ADC` -- the ATmega2560's 10-bit converter (Vref = 5 V): code
  ``n = clip(floor(1024 V / Vref), 0, 1023)`` (datasheet), read back at mid-code
  ``V = (n + 0.5) Vref / 1024`` (unbiased).
* :class:`Potentiometer` -- the spring-return string potentiometer, linear over a stated
  stroke (the paper does not give it; default 2 in = 50.8 mm, which covers the valid
  stroke of 39.3 mm with margin): ``V = Vs (x - x_zero) / stroke``. One code is
  50.8 mm / 1024 = 0.0496 mm. Mounted 0.1 in below rest (``x_zero = -2.54 mm``) so that
  the whole stroke reads off the ADC's rails (rest: code 51), which the firmware takes
  for a broken wire.
* :class:`PressureSensor` -- NXP MPX5700GP, 0-700 kPa gauge,
  ``Vout = Vs (0.0012858 p_gauge[kPa] + 0.04)`` (datasheet, quoted in the paper's notes);
  one code is 0.76 kPa.
* measurement noise: Gaussian on each sensor voltage before the ADC, with a seed
  (:class:`SensorSuite`; default 2.5 mV rms, half a code: the paper gives no figure).
* :class:`Estimator` -- the controller's velocity and acceleration: cascaded filtered
  backward differences, exactly as ``docs/sampled-data.md`` step 2.
* :class:`ValveDynamics` -- spool dynamics (first-order lag, default 5 ms: the Enfield
  LS-V05s' spool is not characterised in the paper; a stated choice) and a dead band
  around the null (default 5 % of the command range, chosen), as a python-control block
  (:func:`valve_block`) that replaces the ideal ``valve`` in
  :func:`pfpa_blocks.closed_loop` (``replace={"valve": valve_block(...)}``) and in the
  sampled-data loop.

All conversions are vectorised numpy and call :mod:`pfpa_blocks.physics` for the flow.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from . import physics
from .numeric import as_float as _num, clip as _clip, maximum as _maximum, sign as _sign
from .params import PlantParams, check_range as _check

#: MPX5700GP transfer function coefficients (datasheet): Vout = Vs (A p_kPa + B).
MPX5700_SLOPE_PER_KPA = 0.0012858
MPX5700_OFFSET = 0.04


@dataclass(frozen=True)
class ADC:
    """A unipolar successive-approximation ADC (ATmega2560: 10 bit, Vref = AVcc = 5 V).

    Parameters
    ----------
    bits : int
        Resolution, 1..24 (default 10).
    vref : float
        Reference voltage [V], > 0 (default 5.0).
    """

    bits: int = 10
    vref: float = 5.0

    def __post_init__(self):
        if not isinstance(self.bits, (int, np.integer)) or not 1 <= self.bits <= 24:
            raise ValueError(f"bits={self.bits!r} is outside the allowed range 1..24")
        _check("vref", self.vref, 0.0, None)

    @property
    def levels(self) -> int:
        return 2 ** int(self.bits)

    def code(self, volts):
        """ADC code(s) of a voltage: ``clip(floor(levels V / vref), 0, levels - 1)``."""
        n = np.asarray(adc_code(np.asarray(volts, dtype=float), self.levels, self.vref))
        return n.astype(np.int64) if n.ndim else int(n)

    def volts(self, code):
        """Voltage read back from a code, at mid-code: ``(n + 0.5) vref / levels``."""
        return adc_volts(np.asarray(code, dtype=float), self.levels, self.vref)

    @property
    def lsb(self) -> float:
        """One code [V]."""
        return self.vref / self.levels


@dataclass(frozen=True)
class Potentiometer:
    """String potentiometer, linear in position over ``stroke`` from ``x_zero``.

    Parameters
    ----------
    stroke : float
        Position span [m] mapped onto 0..supply volts (default 2 in = 50.8 mm; the
        paper does not state it), > 0.
    x_zero : float
        Position [m] at 0 V (default -2.54 mm: mounted 0.1 in below the unpressurised
        length). The firmware trips on the raw codes 0 and 1023 (a broken wire) whatever
        the calibration, so the default mount must put every position the actuator
        reaches strictly inside codes 1..1022 with margin: rest (x = 0, where a run is
        started), the lower limit x_min = -2 mm above code 0, the geometric limit
        (L = b / sqrt(3), x = 39.3 mm) below code 1023. 0.1 in gives rest code 51
        (2.5 mm, 50 codes, of margin), x_min code 10, x_max = 35 mm code 756, the
        geometric limit code 843; code 1022 reads 48.2 mm.
    supply : float
        Supply voltage [V] (default 5.0, the ADC reference: ratiometric).
    """

    stroke: float = 0.0508
    x_zero: float = -2.54e-3
    supply: float = 5.0

    def __post_init__(self):
        _check("stroke", self.stroke, 0.0, None)
        _check("x_zero", self.x_zero, None, None)
        _check("supply", self.supply, 0.0, None)

    def voltage(self, x):
        """Output voltage [V] for position(s) x [m] (before the ADC)."""
        return potentiometer_voltage(np.asarray(x, dtype=float), self.supply, self.x_zero,
                                     self.stroke)

    def position(self, volts):
        """Position [m] the controller computes from a voltage (the inverse map)."""
        return potentiometer_position(np.asarray(volts, dtype=float), self.supply,
                                      self.x_zero, self.stroke)

    def code_calibration(self, adc: ADC) -> tuple[float, float]:
        """The position read at ADC code n as ``offset + gain (n + 0.5)``: (offset [m],
        gain [m per code]), i.e. ``position(adc.volts(n))`` written per code (the
        firmware's ``pos_offset``, ``pos_gain``)."""
        return self.x_zero, self.stroke * adc.lsb / self.supply


@dataclass(frozen=True)
class PressureSensor:
    """NXP MPX5700GP gauge pressure sensor, ``Vout = Vs (0.0012858 p[kPa] + 0.04)``.

    Parameters
    ----------
    supply : float
        Vs [V] (default 5.0), > 0.
    p_atm : float
        Atmospheric pressure [Pa] the controller adds to the gauge reading (default
        101.3 kPa, the paper's), > 0.
    """

    supply: float = 5.0
    p_atm: float = 101.3e3

    def __post_init__(self):
        _check("supply", self.supply, 0.0, None)
        _check("p_atm", self.p_atm, 0.0, None)

    def voltage(self, p_abs, p_atm_true: float | None = None):
        """Output voltage [V] for absolute pressure(s) [Pa] (gauge against the true
        atmosphere, default the sensor's ``p_atm``)."""
        atm = self.p_atm if p_atm_true is None else p_atm_true
        return pressure_sensor_voltage(np.asarray(p_abs, dtype=float), atm, self.supply)

    def pressure(self, volts):
        """Absolute pressure [Pa] the controller computes from a voltage."""
        return pressure_sensor_pressure(np.asarray(volts, dtype=float), self.supply,
                                        self.p_atm)


# The sensors' maps as pure functions of numbers (scalars or arrays): the dataclasses'
# methods and the compiled kernel (pfpa_blocks.kernels) both call these.

def adc_code(volts, levels, vref):
    """ADC code as a float: ``clip(floor(levels V / vref), 0, levels - 1)``."""
    return _clip(np.floor(volts * (levels / vref)), 0.0, levels - 1.0)


def adc_volts(code, levels, vref):
    """Voltage read back at mid-code: ``(n + 0.5) vref / levels`` [V]."""
    return (code + 0.5) * (vref / levels)


def potentiometer_voltage(x, supply, x_zero, stroke):
    """String potentiometer output ``Vs (x - x_zero) / stroke`` [V] at position x [m]."""
    return supply * (x - x_zero) / stroke


def potentiometer_position(volts, supply, x_zero, stroke):
    """Position [m] read from a potentiometer voltage (the inverse map)."""
    return x_zero + stroke * volts / supply


def pressure_sensor_voltage(p_abs, p_atm, supply):
    """MPX5700GP output ``Vs (A p_gauge[kPa] + B)`` [V] at absolute pressure p_abs [Pa]."""
    return supply * (MPX5700_SLOPE_PER_KPA * ((p_abs - p_atm) * 1e-3) + MPX5700_OFFSET)


def pressure_sensor_pressure(volts, supply, p_atm):
    """Absolute pressure [Pa] read from an MPX5700GP voltage (the inverse map)."""
    return p_atm + (volts / supply - MPX5700_OFFSET) / MPX5700_SLOPE_PER_KPA * 1e3


def read_position(x, noise_volts, supply, x_zero, stroke, levels, vref):
    """Measured position [m]: potentiometer voltage plus noise [V], ADC, inverse map."""
    v = potentiometer_voltage(x, supply, x_zero, stroke) + noise_volts
    return potentiometer_position(adc_volts(adc_code(v, levels, vref), levels, vref),
                                  supply, x_zero, stroke)


def read_pressure(p, noise_volts, p_atm_true, supply, p_atm_sensor, levels, vref):
    """Measured absolute pressure [Pa]: sensor voltage (gauge against the true
    atmosphere) plus noise [V], ADC, inverse map (with the sensor's own p_atm)."""
    v = pressure_sensor_voltage(p, p_atm_true, supply) + noise_volts
    return pressure_sensor_pressure(adc_volts(adc_code(v, levels, vref), levels, vref),
                                    supply, p_atm_sensor)


@dataclass(frozen=True)
class Estimator:
    """Velocity and acceleration by cascaded filtered backward differences
    (``docs/sampled-data.md`` step 2): ``alpha = 1 - exp(-2 pi f_c Ts)``.

    Parameters
    ----------
    f_v : float
        Cut-off of the velocity low-pass [Hz] (default 100), in (0, 1/(2 Ts)).
    f_a : float
        Cut-off of the acceleration low-pass [Hz] (default 50), in (0, 1/(2 Ts)).
    """

    f_v: float = 100.0
    f_a: float = 50.0

    def __post_init__(self):
        _check("f_v", self.f_v, 0.0, None)
        _check("f_a", self.f_a, 0.0, None)

    def alphas(self, Ts: float):
        """Smoothing factors (alpha_v, alpha_a) at sampling period Ts [s]."""
        nyq = 0.5 / Ts
        _check("f_v", self.f_v, 0.0, nyq)
        _check("f_a", self.f_a, 0.0, nyq)
        return (1.0 - math.exp(-2.0 * math.pi * self.f_v * Ts),
                1.0 - math.exp(-2.0 * math.pi * self.f_a * Ts))

    def gains(self, Ts: float):
        """Per-tick constants for :meth:`step` (here the smoothing factors)."""
        return self.alphas(Ts)

    def step(self, memory, x_k, p_k, u_prev, gains, Ts):
        """One tick (the estimator interface of :mod:`pfpa_blocks.estimators`).

        Parameters
        ----------
        memory : tuple
            ``(x_{k-1}, v_{k-1}, a_{k-1})``: the previous *measured* position [m] and
            the previous estimates [m/s, m/s^2].
        x_k, p_k : float
            Measured position [m] and pressure [Pa] (the pressure is not used).
        u_prev : float
            Command applied in the previous tick [-] (not used).
        gains : tuple
            :meth:`gains` at ``Ts``.
        Ts : float
            Control period [s].

        Returns
        -------
        memory, x_hat, v_hat, a_hat
            The new memory and the estimates; ``x_hat`` is the measured ``x_k``.
        """
        v_k, a_k = estimator_step(x_k, memory[0], memory[1], memory[2], gains[0], gains[1],
                                  Ts)
        return (x_k, v_k, a_k), x_k, v_k, a_k


@dataclass(frozen=True)
class TrackingEstimator:
    """The default estimator (``"tracking"``; the firmware runs it: SET_PARAMS ``estimator`` 1):
    a steady-state alpha-beta-gamma tracker on a constant-acceleration model,

        predict  x- = x + Ts v + Ts^2 a / 2,  v- = v + Ts a,  a- = a
        correct  r = x_k - x-;  (x, v, a) = (x-, v-, a-) + (k1, k2, k3) r

    with the gains placing the three poles of the estimation error at
    ``exp(-2 pi bandwidth Ts)`` (Ackermann). One tuning knob, ~12 multiplications per tick.

    Parameters
    ----------
    bandwidth_hz : float
        Pole location of the error dynamics [Hz], in (0, 1/(2 Ts)) (default 20).
    """

    bandwidth_hz: float = 20.0

    def __post_init__(self):
        _check("bandwidth_hz", self.bandwidth_hz, 0.0, None)

    def gains(self, Ts: float):
        """(k1, k2, k3) for sampling period Ts."""
        _check("bandwidth_hz", self.bandwidth_hz, 0.0, 0.5 / Ts)
        A = kinematic_matrix(Ts)
        Cp = np.array([[1.0, 0.0, 0.0]]) @ A          # the error is corrected after predicting
        pole = math.exp(-2.0 * math.pi * self.bandwidth_hz * Ts)
        obs = np.vstack([Cp, Cp @ A, Cp @ A @ A])
        phi = np.linalg.matrix_power(A - pole * np.eye(3), 3)
        K = phi @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))
        # filter form: e_k = (I - K C) A e_{k-1} = (A - K C A) e_{k-1}: Ackermann on (A, CA)
        return tuple(float(k) for k in K)

    def step(self, memory, x_k, p_k, u_prev, gains, Ts):
        """One tick, as :meth:`Estimator.step`; the memory is the estimate
        ``(x_hat, v_hat, a_hat)`` of the previous tick."""
        est = tracker_step(memory, x_k, gains, Ts)
        return (est,) + est


def kinematic_matrix(Ts: float) -> np.ndarray:
    """One tick of the constant-acceleration model, state ``(x, v, a)``:
    ``[[1, Ts, Ts^2/2], [0, 1, Ts], [0, 0, 1]]``."""
    return np.array([[1.0, Ts, 0.5 * Ts * Ts], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])


def tracker_step(memory, x_k, gains, Ts, a_predicted=None):
    """Predict with :func:`kinematic_matrix`, correct with the position residual. Pure.

    ``x- = x + Ts v + Ts^2 a / 2``, ``v- = v + Ts a``, ``a- = a`` (or ``a_predicted``
    when a model predicts the acceleration), ``r = x_k - x-``,
    ``(x, v, a) = (x-, v-, a-) + (k1, k2, k3) r``. Returns the new ``(x, v, a)``.
    """
    x, v, a = memory
    xp = x + Ts * v + 0.5 * Ts * Ts * a
    vp = v + Ts * a
    ap = a if a_predicted is None else a_predicted
    r = x_k - xp
    return xp + gains[0] * r, vp + gains[1] * r, ap + gains[2] * r


def estimator_step(x_k, x_prev, v_prev, a_prev, alpha_v, alpha_a, Ts):
    """One tick of the estimator; returns (v_k, a_k). Pure; vectorised.

    ``v_raw = (x_k - x_{k-1})/Ts; v_k = v_{k-1} + alpha_v (v_raw - v_{k-1})``,
    ``a_raw = (v_k - v_{k-1})/Ts; a_k = a_{k-1} + alpha_a (a_raw - a_{k-1})``.
    """
    v_raw = (x_k - x_prev) / Ts
    v_k = v_prev + alpha_v * (v_raw - v_prev)
    a_raw = (v_k - v_prev) / Ts
    a_k = a_prev + alpha_a * (a_raw - a_prev)
    return v_k, a_k


@dataclass(frozen=True)
class SensorSuite:
    """What the sampled-data controller measures, and how.

    ``None`` for a sensor means the exact value; ``estimator=None`` means the exact
    velocity and acceleration of the plant (the ``"sampled"`` setting). The default
    instance is the ``"realistic"`` setting: both sensors through the 10-bit ADC with
    noise, and the default estimator (:class:`TrackingEstimator`, chosen by the rule of
    ``docs/estimation.md``; the firmware still runs :class:`Estimator`, pass it to
    compare with the rig).

    Parameters
    ----------
    potentiometer : Potentiometer or None
    pressure : PressureSensor or None
    adc : ADC
    noise_volts : float
        Standard deviation [V] of the Gaussian noise on each sensor voltage (default
        2.5 mV, half a code), >= 0.
    seed : int or None
        Seed of the noise generator (same seed, same noise).
    estimator : object or None
        Velocity/acceleration estimator (any of :data:`pfpa_blocks.estimators.ESTIMATORS`;
        default ``TrackingEstimator()``, the package's default estimator,
        :data:`pfpa_blocks.estimators.DEFAULT_ESTIMATOR`).
    delay_ticks : int
        Ticks between sampling and use (default 1: the conversions started in the
        previous tick, ``docs/sampled-data.md`` step 1), 0..10.
    """

    potentiometer: Potentiometer | None = field(default_factory=Potentiometer)
    pressure: PressureSensor | None = field(default_factory=PressureSensor)
    adc: ADC = field(default_factory=ADC)
    noise_volts: float = 2.5e-3
    seed: int | None = 0
    estimator: object = field(default_factory=TrackingEstimator)  # docs/estimation.md
    delay_ticks: int = 1

    def __post_init__(self):
        _check("noise_volts", self.noise_volts, 0.0, None, low_open=False)
        if not isinstance(self.delay_ticks, (int, np.integer)) or not 0 <= self.delay_ticks <= 10:
            raise ValueError(f"delay_ticks={self.delay_ticks!r} is outside the allowed range 0..10")

    @classmethod
    def exact(cls) -> "SensorSuite":
        """Exact x, v, a, P at the tick, no delay (the ``"sampled"`` setting)."""
        return cls(potentiometer=None, pressure=None, noise_volts=0.0, estimator=None,
                   delay_ticks=0)

    def position_noise_variance(self) -> float:
        """Variance [m^2] of the measured position about the true one: the ADC's
        quantisation, ``LSB^2 / 12``, plus the noise voltage mapped to metres,
        ``(noise_volts stroke / supply)^2`` (the two are independent). 0 without a
        potentiometer (exact position)."""
        pot = self.potentiometer
        if pot is None:
            return 0.0
        lsb_m = pot.stroke * self.adc.lsb / pot.supply
        noise_m = self.noise_volts * pot.stroke / pot.supply
        return lsb_m * lsb_m / 12.0 + noise_m * noise_m

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def _noise_draw(self, x, p, rng: np.random.Generator | None):
        """The noise voltages [V] of one reading (position, then pressure, each only for
        a sensor that is present): the order :meth:`noise` draws them up front."""
        wx = wp = 0.0
        if self.noise_volts > 0 and rng is not None:
            if self.potentiometer is not None:
                wx = self.noise_volts * rng.standard_normal(np.shape(x))
            if self.pressure is not None:
                wp = self.noise_volts * rng.standard_normal(np.shape(p))
        return wx, wp

    def codes(self, x, p, rng: np.random.Generator | None, p_atm_true: float):
        """ADC codes (position, pressure) of the true x [m] and P [Pa abs], the noise
        included; None for a sensor read exactly (no converter, no code)."""
        wx, wp = self._noise_draw(x, p, rng)
        levels, vref = float(self.adc.levels), float(self.adc.vref)
        pot, sensor = self.potentiometer, self.pressure
        cx = cp = None
        if pot is not None:
            cx = adc_code(potentiometer_voltage(np.asarray(x, dtype=float), pot.supply,
                                                pot.x_zero, pot.stroke) + wx, levels, vref)
        if sensor is not None:
            cp = adc_code(pressure_sensor_voltage(np.asarray(p, dtype=float), p_atm_true,
                                                  sensor.supply) + wp, levels, vref)
        as_code = (lambda c: int(c) if np.ndim(c) == 0 else c.astype(np.int64))
        return (None if cx is None else as_code(cx)), (None if cp is None else as_code(cp))

    def read(self, codes, x, p):
        """(x [m], P [Pa abs]) the controller computes from ``codes`` (:meth:`codes`);
        the true x, p where a code is None."""
        cx, cp = codes
        levels, vref = float(self.adc.levels), float(self.adc.vref)
        if cx is not None:
            pot = self.potentiometer
            x = potentiometer_position(adc_volts(np.asarray(cx, dtype=float), levels, vref),
                                       pot.supply, pot.x_zero, pot.stroke)
        if cp is not None:
            sensor = self.pressure
            p = pressure_sensor_pressure(adc_volts(np.asarray(cp, dtype=float), levels, vref),
                                         sensor.supply, sensor.p_atm)
        return (float(x), float(p)) if np.ndim(x) == 0 and np.ndim(p) == 0 else (x, p)

    def noise(self, rng: np.random.Generator | None, n: int) -> np.ndarray:
        """Noise voltages [V] of ``n`` ticks, shape ``(n, 2)`` (position, pressure),
        drawn up front in the order :meth:`measure` draws them tick by tick (position
        then pressure, each only for a sensor that is present); zeros without noise."""
        out = np.zeros((n, 2))
        cols = [i for i, s in enumerate((self.potentiometer, self.pressure)) if s is not None]
        if self.noise_volts > 0 and rng is not None and cols:
            out[:, cols] = self.noise_volts * rng.standard_normal((n, len(cols)))
        return out

    def measure_with_noise(self, x, p, noise_x, noise_p, p_atm_true: float):
        """Measured (x, P) [m, Pa abs] with given noise voltages [V] (see :meth:`noise`):
        the compiled loop's form of :meth:`measure`, the same scalar cores."""
        levels, vref = float(self.adc.levels), float(self.adc.vref)
        pot, sensor = self.potentiometer, self.pressure
        if pot is not None:
            x = read_position(np.asarray(x, dtype=float), noise_x, pot.supply, pot.x_zero,
                              pot.stroke, levels, vref)
        if sensor is not None:
            p = read_pressure(np.asarray(p, dtype=float), noise_p, p_atm_true,
                              sensor.supply, sensor.p_atm, levels, vref)
        return x, p

    def measure(self, x, p, rng: np.random.Generator | None, p_atm_true: float):
        """Measured (x, P) [m, Pa abs] from the true values, through the sensors."""
        return self.read(self.codes(x, p, rng, p_atm_true), x, p)


# --- valve spool dynamics and dead band ------------------------------------------------

@dataclass(frozen=True)
class ValveDynamics:
    """Proportional valve spool: first-order lag and a dead band around the null.

    The spool position ``y`` follows the command, ``tau dy/dt = sat(u) - y``; the
    opening is ``sign(y) max(|y| - deadband, 0) / (1 - deadband)`` (a closed centre of
    width ``deadband`` either side, full opening at ``|y| = 1``).

    Parameters
    ----------
    tau : float
        Spool time constant [s] (default 5 ms; chosen, the paper is silent), >= 0
        (0: no lag).
    deadband : float
        Half-width of the closed centre as a fraction of full command (default 0.05;
        chosen), in [0, 1).
    """

    tau: float = 5e-3
    deadband: float = 0.05

    def __post_init__(self):
        _check("tau", self.tau, 0.0, None, low_open=False)
        _check("deadband", self.deadband, 0.0, 1.0, low_open=False)


def spool_rate(u, y, tau: float):
    """Spool velocity dy/dt = (sat(u) - y) / tau [1/s] (first-order lag, tau [s] > 0)."""
    return (min(max(u, -1.0), 1.0) - y) / tau


def deadband_opening(y, deadband: float):
    """Normalised opening for spool position(s) y: ``sign(y) max(|y|-d, 0)/(1-d)``."""
    y = _clip(_num(y), -1.0, 1.0)
    return _sign(y) * _maximum(abs(y) - deadband, 0.0) / (1.0 - deadband)


def valve_block(dyn: ValveDynamics | None = None, params: PlantParams | None = None,
                name: str = "valve") -> ct.NonlinearIOSystem:
    """The 5/3 valve with spool lag and dead band, as a python-control block.

    Same signals as :func:`pfpa_blocks.blocks.valve` (inputs ``u``, ``p``; output
    ``mdot``) plus a state ``spool`` [-] when ``tau > 0``, so it replaces the ideal
    valve: ``closed_loop(..., replace={"valve": valve_block()})``. The flow is
    :func:`pfpa_blocks.physics.valve_mass_flow` at the dead-banded spool opening.
    Parameter keys ``"plant"`` and ``"valve_dynamics"``.
    """
    dyn = ValveDynamics() if dyn is None else dyn
    params = PlantParams() if params is None else params

    if dyn.tau > 0:
        def update(t, state, inputs, prm):
            return np.array([spool_rate(float(inputs[0]), state[0],
                                        prm["valve_dynamics"].tau)])

        def output(t, state, inputs, prm):
            d = prm["valve_dynamics"]
            opening = deadband_opening(state[0], d.deadband)
            return np.array([physics.valve_mass_flow(opening, inputs[1], prm["plant"])],
                            dtype=float)

        return ct.nlsys(update, output, name=name,
                        params={"plant": params, "valve_dynamics": dyn},
                        inputs=["u", "p"], outputs=["mdot"], states=["spool"])

    def output_static(t, state, inputs, prm):
        opening = deadband_opening(inputs[0], prm["valve_dynamics"].deadband)
        return np.array([physics.valve_mass_flow(opening, inputs[1], prm["plant"])],
                        dtype=float).reshape(-1)

    return ct.nlsys(None, output_static, name=name,
                    params={"plant": params, "valve_dynamics": dyn},
                    inputs=["u", "p"], outputs=["mdot"])
