"""Steps 5-7 of the 1 kHz tick (``docs/sampled-data.md``) and the zero-order-hold
integrator, as pure functions of numbers (layer ``sim``).

:func:`pfpa_blocks.sim.sampled.controller_step` (the Python tick) and the compiled kernel
(:mod:`pfpa_blocks.sim.kernels`) both call these, so the discrete chain is written once.
"""
from __future__ import annotations

from ..model.numeric import clip

__all__ = ["df2t_update", "df2t_step", "post_filter_action", "saturate", "rk4_integrator",
           "rk4_tick"]


def df2t_update(b, a, z, u, out):
    """One step of a digital filter in direct form II transposed, into ``out``. Pure
    apart from writing ``out`` (a list or array of ``len(z)``).

    ``y = b0 u + z0``; ``z_i <- b_{i+1} u - a_{i+1} y + z_{i+1}``; the last
    ``z_{n-1} <- b_n u - a_n y`` (``a[0] = 1``). Returns ``y``.
    """
    y = b[0] * u + z[0]
    n = len(z)
    for i in range(n - 1):
        out[i] = b[i + 1] * u - a[i + 1] * y + z[i + 1]
    out[n - 1] = b[n] * u - a[n] * y
    return y


def df2t_step(b, a, z, u):
    """One step of the direct form II transposed filter (:func:`df2t_update`). Pure.
    Returns ``(y, new_z)`` with ``new_z`` a tuple."""
    new = [0.0] * len(z)
    y = df2t_update(b, a, z, u, new)
    return y, tuple(new)


def post_filter_action(uf, uf_prev, integral, ki, kd, Ts):
    """Step 6, the PIDSMC's integral and derivative after the filter (Eq 30):
    ``J_k = J_{k-1} + Ts u_f,k``, ``u = u_f + K_i J_k + K_d (u_f,k - u_f,k-1) / Ts``.
    Returns ``(u, J_k)``; ``Ts`` [s]."""
    integral = integral + Ts * uf
    return uf + ki * integral + kd * ((uf - uf_prev) / Ts), integral


def saturate(u):
    """Step 7: the valve command clipped to [-1, 1]."""
    return clip(u, -1.0, 1.0)


def rk4_integrator(rhs):
    """The zero-order-hold tick ``tick(t, s, u_ext, Ts, substeps)`` for one right-hand
    side ``rhs(t, s, u_ext)``: ``substeps`` classical RK4 steps over one control period
    ``Ts`` [s] with the command held. (A closure, so that a compiled kernel calls its
    compiled ``rhs`` directly rather than receiving it as a value.)"""
    def tick(t, s, u_ext, Ts, substeps):
        h = Ts / substeps
        for i in range(substeps):
            ti = t + i * h
            k1 = rhs(ti, s, u_ext)
            k2 = rhs(ti + 0.5 * h, s + (0.5 * h) * k1, u_ext)
            k3 = rhs(ti + 0.5 * h, s + (0.5 * h) * k2, u_ext)
            k4 = rhs(ti + h, s + h * k3, u_ext)
            s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return s
    return tick


def rk4_tick(rhs, t, s, u_ext, Ts, substeps):
    """Advance the plant side over one control period ``Ts`` [s] with the command held
    (zero-order hold): ``substeps`` classical RK4 steps of ``rhs(t, s, u_ext)``
    (:func:`rk4_integrator`)."""
    return rk4_integrator(rhs)(t, s, u_ext, Ts, substeps)
