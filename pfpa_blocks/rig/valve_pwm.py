"""What the valve's PWM counts mean: the one decoding of the duty the firmware writes
(layer ``rig``).

The firmware drives the proportional valve with Timer4's fast PWM (TOP = ICR4 =
:data:`PWM_TOP`, 10 kHz) and writes ``round((valve_null + valve_span u) TOP)`` counts to
OCR4A every tick (``pfpa_valve_counts``, firmware/pfpa_rig/pfpa_control.cpp), so the valve
sees the command in steps of ``1 / (valve_span TOP)``, not the float ``u`` the controller
computed. TELEMETRY's ``valve_counts`` reports those counts; :func:`applied_command` turns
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


def applied_command(counts, valve_null: float, valve_span: float, top: int = PWM_TOP):
    """The valve command [-] that ``counts`` of PWM duty give the valve.

    ``u = (counts / top - valve_null) / valve_span``, clipped to [-1, 1] (the valve's spool
    is fully open at the ends). This is the duty as the firmware's rounding and the FIL's
    plant define it, ``OCR / TOP``. A real ATmega2560 in fast PWM mode holds OC4A high for
    ``OCR + 1`` of every ``TOP + 1`` timer counts, a duty of ``(OCR + 1) / (TOP + 1)``: on a
    bench valve the duty is higher by ``(1 - OCR / TOP) / (TOP + 1)``, half a count at duty
    0.5 and one count at OCR = 0 (before the RC filter and the amplifier). The firmware,
    the FIL and this function keep ``OCR / TOP`` (the behaviour is left as it is); a
    valve_null found on a bench includes the offset at the null.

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
    u = np.clip((c / top - valve_null) / valve_span, -1.0, 1.0)
    return float(u) if u.ndim == 0 else u


def has_counts(counts) -> bool:
    """True if every sample of ``counts`` is a real PWM count, not :data:`VALVE_COUNTS_NONE`
    (an empty sequence has none)."""
    c = np.asarray(counts)
    return bool(c.size) and not np.any(c == VALVE_COUNTS_NONE)
