"""Kernels of the wander's draws (draws.py): numpy's unit floats and bounded 32-bit integers
from PCG64's raw 64-bit outputs. See :mod:`sim_bridge.mining`.
"""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel

__all__ = [
    "bounded_u32",
    "units_then_bounded",
]

_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53: numpy's next_double is (x >> 11) * 2**-53


@kernel
def bounded_u32(raw, state, low, rng_excl, out):
    """Up to k = len(out) draws of ``low + [0, rng_excl)`` into ``out``, exactly as numpy's
    ``Generator.integers`` makes them for a range below 2**32 (Lemire's method on 32-bit
    halves of the 64-bit outputs ``raw``; the low half first, the high half kept for the next
    draw).

    ``state`` is (has a kept half, that half), updated in place. Returns how many were
    accepted; fewer than k when ``raw`` ran out (only after a rejection, roughly one draw in
    10**8).
    """
    k = len(out)
    mask = np.uint64(0xFFFFFFFF)
    n_ex = np.uint64(rng_excl)
    threshold = (mask - (n_ex - np.uint64(1))) % n_ex  # (UINT32_MAX - rng) % rng_excl
    r = 0
    i = 0
    while i < k:
        if state[0] != 0:
            v = state[1]
            state[0] = 0
        elif r < len(raw):
            x = raw[r]
            r += 1
            v = x & mask
            state[1] = x >> np.uint64(32)
            state[0] = 1
        else:
            break
        m = v * n_ex
        if (m & mask) >= threshold:  # numpy: leftover < rng_excl and leftover < threshold
            out[i] = low + np.int64(m >> np.uint64(32))
            i += 1
    return i


@kernel
def units_then_bounded(raw, state, low, rng_excl, unit, out):
    """numpy's ``random(k)`` into ``unit`` (one 64-bit output each, the first k of ``raw``;
    the kept 32-bit half is not involved), then :func:`bounded_u32` into ``out`` from the
    rest of ``raw``. Returns how many integers were accepted."""
    k = len(unit)
    for j in range(k):
        unit[j] = (raw[j] >> np.uint64(11)) * _TO_UNIT
    return bounded_u32(raw[k:], state, low, rng_excl, out)
