"""Kernels of :mod:`swarm_agent.rng`: the counter-based draws, one splitmix64 per agent.

Plain Python, compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel

_GOLD = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0
_MASK32 = np.uint64(0xFFFFFFFF)


@kernel
def _mix(x):
    """``rng._mix`` (splitmix64) on a uint64 or a uint64 array (wrapping arithmetic)."""
    z = x + _GOLD
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@kernel
def uniform(uid, base):
    """``rng.uniform``'s draws: splitmix64 of ``uid ^ base``, top 53 bits as a float. Written
    as array arithmetic, which numpy runs vectorized and numba compiles to a loop."""
    return (_mix(uid ^ base) >> _S11).astype(np.float64) * _INV53
