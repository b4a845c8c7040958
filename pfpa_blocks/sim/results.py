"""What a simulation returns, and the per-state scales its solver tolerances use
(layer ``sim``).

A leaf module (python-control and numpy only), shared by the continuous simulators
(:mod:`pfpa_blocks.sim.simulate`, :mod:`pfpa_blocks.sim.fast`) and the sampled-data loop.
"""
from __future__ import annotations

import control as ct
import numpy as np


class SimulationError(RuntimeError):
    """The ODE solver failed or produced a non-finite state; says when and where."""


#: Typical magnitude of a state, by the end of its label: pressures [Pa], positions
#: [m], velocities [m/s], the SMC error integral [m s] and the PIDSMC command integral [s].
STATE_SCALE_BY_SUFFIX = (("_p", 1e5), ("_x", 1e-2), ("_v", 1e-1), ("int_e", 1e-4),
                         ("int_u_f", 1.0))


def state_scales(labels) -> np.ndarray:
    """Typical magnitude of each state, from its label (1.0 when unknown).

    :func:`pfpa_blocks.sim.simulate.simulate` sets the solver's absolute tolerance per state
    to ``atol_scale * state_scales(loop.state_labels)`` (default ``atol_scale = 1e-6``:
    0.1 Pa, 10 nm, 0.1 um/s, ...), because pascals and metres differ by 10^7 and one
    scalar ``atol`` would be either meaningless for the pressure or far too loose for
    the position. To reproduce ``simulate`` with python-control alone::

        atol = 1e-6 * state_scales(loop.state_labels)
        ct.input_output_response(loop, T, U, X0, solve_ivp_method="LSODA",
                                 solve_ivp_kwargs={"rtol": 1e-6, "atol": atol})

    Parameters
    ----------
    labels : sequence of str
        State labels, e.g. ``loop.state_labels`` (``"plant_p"``, ``"smc_int_e"``, ...).

    Returns
    -------
    ndarray
        One scale per label, in the state's own unit (see
        :data:`STATE_SCALE_BY_SUFFIX`).
    """
    return np.asarray([next((s for suffix, s in STATE_SCALE_BY_SUFFIX if lbl.endswith(suffix)),
                            1.0) for lbl in labels])


class SimulationResult(ct.TimeResponseData):
    """``ct.TimeResponseData`` plus access to signals by name: ``res["x"]``, and which
    path computed it.

    Attributes
    ----------
    path : str or None
        The engine that ran: ``"compiled"``, ``"fast"`` or ``"reference"``
        (:func:`pfpa_blocks.simulate`), ``"sampled"``
        (:func:`pfpa_blocks.simulate_sampled`); None for a response wrapped by hand.
    kernel : str or None
        ``"compiled"`` (numba) or ``"python"``.
    kernel_reason : str or None
        Why a Python path ran (None when the compiled one did).
    """

    path: str | None = None
    kernel: str | None = None
    kernel_reason: str | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        labels = list(self.output_labels)
        if name in labels:
            return np.asarray(self.outputs)[labels.index(name)]
        if self.state_labels is not None and name in self.state_labels:
            return np.asarray(self.states)[list(self.state_labels).index(name)]
        raise KeyError(f"signal {name!r} not in outputs {labels}")

    @classmethod
    def from_response(cls, resp: ct.TimeResponseData, **extra) -> "SimulationResult":
        """Wrap a python-control response; ``extra`` become attributes (``nfev``, ...)."""
        res = cls(resp.time, resp.outputs, resp.states, resp.inputs,
                  output_labels=resp.output_labels, input_labels=resp.input_labels,
                  state_labels=resp.state_labels, sysname=resp.sysname,
                  title=resp.title, params=resp.params, return_x=True, squeeze=False)
        for key, value in extra.items():
            setattr(res, key, value)
        return res
