"""What the sampled-data controller measures, and how: the sensors of
:mod:`pfpa_blocks.model.sensors` and an estimator of :mod:`pfpa_blocks.control.estimators`
in one configuration (layer ``control``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.params import check_range as _check
from ..model.sensors import (ADC, NOISE_VOLTS_DEFAULT, Potentiometer, PressureSensor,
                             adc_code, adc_volts, position_noise_variance,
                             potentiometer_position, potentiometer_voltage,
                             pressure_sensor_pressure, pressure_sensor_voltage,
                             read_position, read_pressure)
from .estimators import DEFAULT_ESTIMATOR, make_estimator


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
        Velocity/acceleration estimator (any of :data:`pfpa_blocks.control.estimators.ESTIMATORS`;
        default ``TrackingEstimator()``, the package's default estimator,
        :data:`pfpa_blocks.control.estimators.DEFAULT_ESTIMATOR`).
    delay_ticks : int
        Ticks between sampling and use (default 1: the conversions started in the
        previous tick, ``docs/sampled-data.md`` step 1), 0..10.
    """

    potentiometer: Potentiometer | None = field(default_factory=Potentiometer)
    pressure: PressureSensor | None = field(default_factory=PressureSensor)
    adc: ADC = field(default_factory=ADC)
    noise_volts: float = NOISE_VOLTS_DEFAULT
    seed: int | None = 0
    # the default estimator is declared once, in control.estimators (docs/estimation.md)
    estimator: object = field(default_factory=lambda: make_estimator(DEFAULT_ESTIMATOR))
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
        return position_noise_variance(self.potentiometer, self.adc, self.noise_volts)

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


