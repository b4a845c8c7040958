"""Simulating a loop: solver defaults for this stiff plant, and errors that say where
(layer ``sim``).

The plant is stiff (M/c ~ 0.1 ms against ~1 s of motion, paper-vs-package row 22): explicit RK45
takes ~100x more steps than LSODA, so LSODA is the default. Absolute tolerances are set
per state from its physical scale (pascals and metres differ by 10^7).
"""
from __future__ import annotations

import numpy as np
import control as ct

from . import continuous
from . import fast as _fast_path  # composes the blocks without ct's per-call overhead
from .loops import initial_state
from .results import SimulationError, SimulationResult, state_scales

__all__ = ["SimulationError", "SimulationResult", "simulate", "state_scales", "KERNELS"]

#: Values of ``simulate(kernel=...)``.
KERNELS = ("auto", "compiled", "python")


def simulate(loop: ct.InputOutputSystem, duration: float = 10.0, dt: float = 1e-3,
             initial: np.ndarray | None = None, f_load=0.0, params: dict | None = None,
             method: str = "LSODA", rtol: float = 1e-6, atol_scale: float = 1e-6,
             fast: bool = True, kernel: str = "auto") -> SimulationResult:
    """Simulate a closed loop from ``t = 0`` to ``duration``.

    Parameters
    ----------
    loop : ct.InputOutputSystem
        A loop from :func:`pfpa_blocks.closed_loop` (or any system with input ``f_load``).
    duration : float
        End time [s], > 0.
    dt : float
        Spacing of the output time points [s] (default 1 ms), in (0, duration].
    initial : array_like, optional
        Initial state (default :func:`pfpa_blocks.sim.loops.initial_state`).
    f_load : float or array_like
        External load force [N] on the free end (scalar or one value per time point).
    params : dict, optional
        Parameter overrides passed to the blocks (e.g. ``{"plant": other}``).
    method : str
        ``scipy.integrate.solve_ivp`` method (default LSODA; RK45 is ~100x slower here).
    rtol : float
        Relative tolerance.
    atol_scale : float
        Absolute tolerance as a fraction of each state's typical magnitude: the solver's
        ``atol`` is ``atol_scale * state_scales(loop.state_labels)``
        (:func:`pfpa_blocks.sim.results.state_scales`: 1e5 Pa for a pressure, 1e-2 m for a
        position, ...), so with the default 1e-6 a pressure is resolved to 0.1 Pa and a
        position to 10 nm.
    fast : bool
        ``True`` (default): the compiled loop or, where it cannot run, the package's fast
        path (blocks composed directly, without python-control's per-call overhead) when
        one is available for this loop. ``False``: the reference path,
        ``ct.input_output_response``, always (so ``kernel="compiled"`` with
        ``fast=False`` is refused, ValueError naming both).
    kernel : {"auto", "compiled", "python"}
        ``"auto"`` (default): the compiled loop (:mod:`pfpa_blocks.sim.continuous`: the same
        functions compiled with numba, integrated by LSODA) when it supports the loop and
        ``fast`` is True, else the Python paths; ``"compiled"`` refuses (ValueError with
        the reason) a loop it does not support; ``"python"``: the Python paths (fast,
        else reference).

    Returns
    -------
    SimulationResult
        A ``ct.TimeResponseData`` with named outputs, states and inputs, saying which
        path ran: ``path`` (``"compiled"``, ``"fast"`` or ``"reference"``), ``kernel``
        (``"compiled"`` or ``"python"``) and ``kernel_reason`` (why a Python path ran,
        or None).

    Raises
    ------
    SimulationError
        If the solver fails or a state becomes non-finite: the message gives the time
        and the state at the last good point.
    """
    T = _time_points(duration, dt)
    X0 = initial_state(loop) if initial is None else np.asarray(initial, dtype=float)
    atol = atol_scale * state_scales(loop.state_labels)
    U = np.broadcast_to(np.asarray(f_load, dtype=float), T.shape).copy()
    if kernel not in KERNELS:
        raise ValueError(f"kernel={kernel!r} is not known; allowed: {list(KERNELS)}")
    if kernel == "compiled" and not fast:
        raise ValueError("kernel='compiled' and fast=False cannot both hold: fast=False "
                         "asks for the reference path (ct.input_output_response); pass "
                         "one of them")
    if not fast:
        compiled, reason = None, "fast=False asks for the reference path"
    elif kernel == "python":
        compiled, reason = None, "kernel='python' was asked for"
    else:
        compiled, reason = continuous.support(loop, params, method)
    if compiled is None and kernel == "compiled":
        raise ValueError(f"kernel='compiled' cannot run this loop: {reason}")
    if compiled is not None:
        res, path = continuous.simulate_compiled(compiled, T, U, X0, rtol, atol), "compiled"
    elif fast and _fast_path.supports(loop):
        res = _fast_path.simulate_fast(loop, T, U, X0, params=params, method=method,
                                       rtol=rtol, atol=atol)
        path = "fast"
    else:
        res, path = _reference_path(loop, T, U, X0, params, method, rtol, atol), "reference"
        if fast:
            reason += f"; the fast path refused it: {_fast_path.why_unsupported(loop)}"
    _check_result(res, loop, duration=T[-1], message=getattr(res, "message", None))
    res.path = path
    res.kernel = "python" if compiled is None else "compiled"
    res.kernel_reason = reason
    return res


def _time_points(duration: float, dt: float) -> np.ndarray:
    """Output times 0, dt, ..., ~duration [s], after checking both."""
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration={duration!r} s is outside the allowed range (0, inf)")
    if not np.isfinite(dt) or not 0 < dt <= duration:
        raise ValueError(f"dt={dt!r} s is outside the allowed range (0, duration={duration}]")
    n = int(round(duration / dt)) + 1
    return np.linspace(0.0, (n - 1) * dt, n)


def _reference_path(loop, T, U, X0, params, method, rtol, atol) -> SimulationResult:
    """``ct.input_output_response`` with the same solver settings; a solver exception
    becomes a :class:`SimulationError` giving the last time and state with a finite
    derivative (recorded by shadowing ``loop._rhs`` for the duration of the call)."""
    last_good = {"t": 0.0, "x": X0}
    rhs = loop._rhs

    def watched_rhs(t, x, u):
        dx = rhs(t, x, u)
        if np.all(np.isfinite(dx)):
            last_good["t"], last_good["x"] = t, np.array(x)
        return dx
    loop._rhs = watched_rhs  # instance attribute shadows the method during this call
    try:
        with np.errstate(all="ignore"):
            resp = ct.input_output_response(
                loop, T, U, X0, params=params, ignore_errors=True, return_states=True,
                solve_ivp_method=method, solve_ivp_kwargs={"rtol": rtol, "atol": atol})
    except (RuntimeError, ValueError, ZeroDivisionError, FloatingPointError) as exc:
        raise SimulationError(
            f"simulation failed after t={last_good['t']:.6g} s ({exc}); last good state: "
            + _describe(loop.state_labels, last_good["x"])) from exc
    finally:
        del loop._rhs
    return SimulationResult.from_response(resp, message=getattr(resp, "message", None))


def _check_result(res, loop, duration=None, message=None) -> None:
    """Raise SimulationError if the run stopped early or holds non-finite values."""
    states = np.atleast_2d(np.asarray(res.states))
    good = np.all(np.isfinite(states), axis=0) & np.all(
        np.isfinite(np.atleast_2d(np.asarray(res.outputs))), axis=0)
    t = np.asarray(res.time)
    stopped_early = duration is not None and (len(t) == 0 or t[-1] < duration * (1 - 1e-9))
    if good.all() and not stopped_early and not message:
        return
    last = int(np.argmin(good)) - 1 if not good.all() else len(t) - 1
    last = max(last, 0)
    where = _describe(loop.state_labels, states[:, last])
    why = message or ("non-finite state or output" if not good.all() else "solver stopped early")
    raise SimulationError(f"simulation failed after t={t[last]:.6g} s ({why}); "
                          f"last good state: {where}")


def _describe(labels, state) -> str:
    return ", ".join(f"{lbl}={val:.6g}" for lbl, val in zip(labels, state))
