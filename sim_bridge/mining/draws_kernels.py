"""Kernel of the wander's draws (draws.py): numpy's bounded 32-bit integers.
See :mod:`sim_bridge.mining.jit`.
"""

from __future__ import annotations

import numpy as np

from sim_bridge.mining.jit import kernel

__all__ = [
    "bounded_u32",
]


@kernel
def bounded_u32(raw, state, low, rng_excl, k):
    """Up to k draws of ``low + [0, rng_excl)`` exactly as numpy's ``Generator.integers``
    makes them for a range below 2**32 (Lemire's method on 32-bit halves of the 64-bit
    outputs ``raw``; the low half first, the high half kept for the next draw).

    ``state`` is (has a kept half, that half), updated in place. Returns the accepted values;
    fewer than k when ``raw`` ran out (only after a rejection, roughly one draw in 10**8).
    """
    mask = np.uint64(0xFFFFFFFF)
    n_ex = np.uint64(rng_excl)
    threshold = (mask - (n_ex - np.uint64(1))) % n_ex  # (UINT32_MAX - rng) % rng_excl
    out = np.empty(k, np.int64)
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
    return out[:i]
