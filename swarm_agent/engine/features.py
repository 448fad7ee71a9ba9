"""Feature matrices as models read them: finite, the same in training and running."""

from __future__ import annotations

import numpy as np

from swarm_agent import accel

_K = accel.KernelSet("swarm_agent.engine.features_kernels")


def finite_features(x: np.ndarray) -> None:
    """Make a float64 feature matrix finite in place, as ``np.nan_to_num(x, nan=0.0,
    posinf=1e6, neginf=-1e6)``: models need finite inputs, and training sees exactly what
    running sees."""
    if x.size:
        _K.finite_matrix(x)
