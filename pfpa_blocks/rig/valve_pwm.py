"""What the valve's PWM counts mean: the one decoding of the duty the firmware writes
(layer ``rig``).

The firmware drives the proportional valve with Timer4's fast PWM (TOP = ICR4 =
:data:`PWM_TOP`, 10 kHz), which holds the pin high for ``OCR + 1`` of every ``TOP + 1``
timer counts (:func:`duty_of`), and writes ``round((valve_null + valve_span u) (TOP + 1)) -
1`` counts (at least 0) to OCR4A every tick (``pfpa_valve_counts``,
firmware/pfpa_rig/pfpa_control.cpp), so the valve sees the command in steps of
``1 / (valve_span (TOP + 1))``, not the float ``u`` the controller computed. TELEMETRY's ``valve_counts`` reports those counts; :func:`applied_command` turns
them back into the command the valve saw. The FIL's plant (``FilPlant.valve_command``)
and the host's run log (its ``u_valve`` column) call it, and the identification
(``identify.valve_command_of``) reads that column, so the plant on the firmware's pins, the
log and the fit agree by construction.

A rig with no PWM (the emulated rig: its valve takes ``u`` as is) sends
:data:`VALVE_COUNTS_NONE`.
"""
from __future__ import annotations

import numpy as np

#: Timer4's TOP (ICR4): 16 MHz / (TOP + 1) = 10 kHz PWM. Generated into the firmware's
#: protocol_gen.h as PFPA_PWM_TOP.
PWM_TOP = 1599

#: TELEMETRY ``valve_counts`` of a rig whose valve takes the command as is (no PWM: the
#: emulated rig). Above every count a TOP of :data:`PWM_TOP` can give.
VALVE_COUNTS_NONE = 0xFFFF


def duty_of(counts, top: int = PWM_TOP):
    """The duty [0..1] of OCR4A = ``counts`` with TOP = ``top``: ``(counts + 1) / (top + 1)``.

    The ATmega2560's fast PWM (non-inverting) sets the pin at BOTTOM and clears it on the
    compare match, so it is high for ``OCR + 1`` of the ``TOP + 1`` counts of a period
    (OCR = 0: a one-count spike; OCR = TOP: always high). The lowest duty is
    ``1 / (top + 1)``, not 0.
    """
    return (np.asarray(counts) + 1.0) / (top + 1.0)


def counts_of(duty: float, top: int = PWM_TOP) -> int:
    """The OCR4A counts nearest to ``duty`` [0..1] under :func:`duty_of`:
    ``round(duty (top + 1)) - 1``, at least 0 (what ``pfpa_valve_counts`` writes, to its
    fixed point's 0.05 counts)."""
    return max(int(np.floor(duty * (top + 1.0) + 0.5)) - 1, 0)


def command_of_duty(duty, valve_null: float, valve_span: float):
    """The valve command [-1, 1] of PWM ``duty``: ``(duty - valve_null) / valve_span``,
    clipped (the valve's spool is fully open at the ends)."""
    u = np.clip((np.asarray(duty) - valve_null) / valve_span, -1.0, 1.0)
    return float(u) if u.ndim == 0 else u


def applied_command(counts, valve_null: float, valve_span: float, top: int = PWM_TOP):
    """The valve command [-] that ``counts`` of PWM duty give the valve.

    ``u = (duty_of(counts) - valve_null) / valve_span``, clipped to [-1, 1], with the duty
    ``(counts + 1) / (top + 1)`` that a real ATmega2560's fast PWM gives (:func:`duty_of`);
    the firmware rounds to it, the FIL's plant and the host's log decode with it.

    Parameters
    ----------
    counts : int or array_like of int
        PWM compare values (OCR4A), 0 .. ``top``.
    valve_null, valve_span : float
        The SET_PARAMS calibration: duty ``valve_null + valve_span u`` [duty, 0..1];
        ``valve_span`` > 0.
    top : int
        The PWM TOP (ICR4) > 0 [counts].

    Returns
    -------
    float or ndarray
        The command the valve saw, [-1, 1].

    Raises
    ------
    ValueError
        If ``top`` is not positive, ``valve_span`` is not positive, or a count is outside
        0 .. ``top`` (for example :data:`VALVE_COUNTS_NONE`: there is no applied command).
    """
    if not top > 0:
        raise ValueError(f"top={top!r} is outside the allowed range: > 0 counts")
    if not valve_span > 0:
        raise ValueError(f"valve_span={valve_span!r} is outside the allowed range: > 0")
    c = np.asarray(counts)
    if c.size and (np.min(c) < 0 or np.max(c) > top):
        bad = c[(c < 0) | (c > top)].flat[0]
        raise ValueError(f"counts={int(bad)!r} is outside the allowed range [0, {top}]")
    return command_of_duty(duty_of(c, top), valve_null, valve_span)


def has_counts(counts) -> bool:
    """True if every sample of ``counts`` is a real PWM count, not :data:`VALVE_COUNTS_NONE`
    (an empty sequence has none)."""
    c = np.asarray(counts)
    return bool(c.size) and not np.any(c == VALVE_COUNTS_NONE)
