"""Kernels of :mod:`swarm_agent.libm`: elementwise loops over the C library's functions.

``math.atan2`` and ``math.log2`` are the C library's on both kernel paths: CPython's ``math``
module calls them, and numba compiles ``math.*`` to calls of the same symbols.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_agent.accel import kernel


@kernel
def atan2_into(y: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = atan2(y[i], x[i])`` (flat float64 arrays of one length)."""
    for i in range(out.shape[0]):
        out[i] = math.atan2(y[i], x[i])


@kernel
def log2_into(x: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = log2(x[i])`` for ``x[i] > 0`` (flat float64 arrays of one length)."""
    for i in range(out.shape[0]):
        out[i] = math.log2(x[i])
