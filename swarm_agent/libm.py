"""Elementary functions whose results are the same on every CPU.

numpy runs float64 ``arctan2``, ``log2``, ``exp``, ``log``, ``arctan``, ``tan``, ``**`` and
most other transcendental ufuncs through SIMD loops picked at import for the CPU it finds. On a
CPU with AVX-512 these are Intel's SVML routines, which differ from the C library's result in
the last bit for 0.1-10% of inputs (``sin``, ``cos``, ``sqrt`` and ``hypot`` agree). A
simulation turns one bit into a different run, so the same seed gave another trained library
and other Figure 5 numbers on an AVX-512 machine than on an AVX2 one (docs/decisions.md,
"Numbers that do not depend on the CPU"). A seeded run must be reproducible on a laptop, a CI
runner and every Dask worker alike, so every such function on a result path goes through
here: the C library's, on both kernel paths (:mod:`swarm_agent.accel`).
"""

from __future__ import annotations

import numpy as np

from swarm_agent import accel

__all__ = ["arctan2", "log2"]

_K = accel.KernelSet("swarm_agent.libm_kernels")


def _flat(a: np.ndarray | float) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).reshape(-1)


def arctan2(y: np.ndarray | float, x: np.ndarray | float) -> np.ndarray:
    """``np.arctan2(y, x)`` (broadcast alike) computed by the C library's ``atan2``."""
    yb, xb = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    out = np.empty(yb.shape, dtype=np.float64)
    _K.atan2_into(_flat(yb), _flat(xb), out.reshape(-1))
    return out


def log2(x: np.ndarray | float) -> np.ndarray:
    """``np.log2(x)`` for positive ``x``, computed by the C library's ``log2``."""
    xa = np.asarray(x, dtype=np.float64)
    out = np.empty(xa.shape, dtype=np.float64)
    _K.log2_into(_flat(xa), out.reshape(-1))
    return out
