"""The rig's sensors: what the controller's converter reads (layer ``model``).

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
  (:class:`pfpa_blocks.control.sensing.SensorSuite`; default :data:`NOISE_VOLTS_DEFAULT`,
  2.5 mV rms, half a code: the paper gives no figure).

The estimators that turn these readings into velocity and acceleration are in
:mod:`pfpa_blocks.control.estimators`; the valve's spool lag and dead band in
:mod:`pfpa_blocks.model.valve`.
All conversions are vectorised numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .numeric import clip as _clip
from .params import check_range as _check

#: MPX5700GP transfer function coefficients (datasheet): Vout = Vs (A p_kPa + B).
MPX5700_SLOPE_PER_KPA = 0.0012858
MPX5700_OFFSET = 0.04

#: Standard deviation [V] of the Gaussian noise on each sensor voltage in the realistic
#: setting: half a code of the 10-bit converter (the paper gives no figure).
NOISE_VOLTS_DEFAULT = 2.5e-3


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
# methods and the compiled kernel (pfpa_blocks.sim.kernels) both call these.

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


def position_noise_variance(pot: "Potentiometer | None", adc: "ADC", noise_volts: float) -> float:
    """Variance [m^2] of the measured position about the true one: the ADC's
    quantisation, ``LSB^2 / 12``, plus the noise voltage mapped to metres,
    ``(noise_volts stroke / supply)^2`` (the two are independent). 0 without a
    potentiometer (exact position)."""
    if pot is None:
        return 0.0
    lsb_m = pot.stroke * adc.lsb / pot.supply
    noise_m = noise_volts * pot.stroke / pot.supply
    return lsb_m * lsb_m / 12.0 + noise_m * noise_m
