"""Kernels of :mod:`swarm_agent.engine.features`: feature matrices made finite. Plain Python,
compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel


@kernel
def finite_matrix(x):
    """In place, ``np.nan_to_num(x, nan=0.0, posinf=1e6, neginf=-1e6)`` of a 2-D array."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            x[i, j] = finite_value(x[i, j])


@kernel
def finite_value(v):
    """``v`` made finite as :func:`finite_matrix` does: NaN 0, +-inf +-1e6."""
    if v != v:
        return 0.0
    if v == np.inf:
        return 1e6
    if v == -np.inf:
        return -1e6
    return v
