"""numpy's ``where``, ``clip``, ``maximum``, ``sqrt`` and ``sign``, fast on Python floats
(and :func:`as_float`, the conversion that keeps a scalar a Python float) (layer ``model``).

The physics and the control laws are written once and called both on arrays (plots,
vectorised outputs) and on one float at a time (every right-hand side evaluation of a
simulation, every 1 kHz tick). A numpy ufunc applied to a Python float costs 1-10 us
(0-d arrays, dispatch), which would dominate a right-hand side of ~30 us; these functions
give numpy's result for arrays and the same IEEE value as a plain Python float for
scalars (NaN passes through as numpy's does).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["as_float", "where", "clip", "maximum", "sqrt", "sign", "SCALAR_CORES"]


def as_float(x):
    """``x`` as a Python float (scalars, 0-d arrays) or a float ndarray."""
    if type(x) is float:
        return x
    if isinstance(x, np.ndarray) and x.ndim > 0:
        return x if x.dtype == np.float64 else x.astype(float)
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a


# The scalar branch of each function is its own pure function, so that a compiled kernel
# (pfpa_blocks.sim.kernels) can substitute it for the array-aware wrapper: SCALAR_CORES.

def as_float_scalar(x):
    """:func:`as_float` for one number."""
    return float(x)


def where_scalar(cond, a, b):
    """:func:`where` for scalars: a plain conditional."""
    return a if cond else b


def clip_scalar(x, low, high):
    """:func:`clip` for one number."""
    return low if x < low else (high if x > high else x)


def maximum_scalar(x, low):
    """:func:`maximum` for one number."""
    return low if x < low else x


def sqrt_scalar(x):
    """:func:`sqrt` for one number: NaN for a negative one."""
    return math.sqrt(x) if x >= 0.0 else math.nan


def sign_scalar(x):
    """:func:`sign` for one number."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (0.0 if x == 0.0 else math.nan))


def where(cond, a, b):
    """``np.where(cond, a, b)``; a plain conditional when all three are scalars."""
    if isinstance(cond, np.ndarray) or isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.where(cond, a, b)
    return where_scalar(cond, a, b)


def clip(x, low, high):
    """``np.clip(x, low, high)`` for scalar bounds."""
    if isinstance(x, np.ndarray):
        return np.clip(x, low, high)
    return clip_scalar(x, low, high)


def maximum(x, low):
    """``np.maximum(x, low)`` for a scalar ``low``."""
    if isinstance(x, np.ndarray):
        return np.maximum(x, low)
    return maximum_scalar(x, low)


def sqrt(x):
    """``np.sqrt(x)``; NaN (not an exception) for a negative scalar."""
    if isinstance(x, np.ndarray):
        return np.sqrt(x)
    return sqrt_scalar(x)


def sign(x):
    """``np.sign(x)``: -1, 0 or +1 (NaN for NaN)."""
    if isinstance(x, np.ndarray):
        return np.sign(x)
    return sign_scalar(x)


#: Each array-aware function and its scalar core (what a compiled kernel calls instead).
SCALAR_CORES = {as_float: as_float_scalar, where: where_scalar, clip: clip_scalar,
                maximum: maximum_scalar, sqrt: sqrt_scalar, sign: sign_scalar}
