"""The scripted wander's random draws: numpy's ``Generator.random``, ``.uniform`` and
``.integers``, bit for bit, with less work per call.

Why: the wander draws a few numbers for a few robots every tick, so numpy's argument handling
in each call, not the drawing, was most of the wander's work. The streams must not change: the
demonstrators train against the scripted archers, so a different stream would be a different
trained library.

How: ``uniform(low, high)`` is numpy's ``low + (high - low) * random()``. ``integers`` for a
range below 2**32 is Lemire's method on 32-bit draws, and PCG64 makes those by splitting one
64-bit output, low half first, keeping the high half for the next 32-bit draw (numpy keeps it
inside the bit generator; here it is kept in :attr:`WanderDraws.state`, since the 64-bit
outputs come from ``random_raw``, which does not touch numpy's kept half). 64-bit draws
(``random``) never use the kept half, in numpy or here: numpy's ``random()`` is PCG64's
``next_double``, ``(x >> 11) * 2**-53`` of one output, so :meth:`WanderDraws.random_then_integers`
makes a wander turn's unit draws and waits from one ``random_raw`` call.
tests/sim_bridge/test_draws.py compares long interleaved sequences with numpy's own calls.
"""

from __future__ import annotations

import numpy as np

from swarm_agent import accel

DK = accel.KernelSet("sim_bridge.mining.draws_kernels", prefer_compiled=True)

__all__ = ["WanderDraws"]

_U32_RANGE = 2**32 - 1  # numpy switches to a whole-32-bit draw at this range


class WanderDraws:
    """A seeded ``np.random.default_rng`` (PCG64) whose uniform and bounded-integer draws
    are the same values numpy's own calls on that generator would give, in the same order.

    Only these methods may draw from :attr:`rng`: numpy's own ``integers`` would not see the
    32-bit half kept here.
    """

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        if not isinstance(self.rng.bit_generator, np.random.PCG64):
            raise TypeError("WanderDraws reproduces PCG64's 32-bit draws only")
        self._raw = self.rng.bit_generator.random_raw
        self.state = np.zeros(2, dtype=np.uint64)
        """(1 if a 32-bit half is kept, that half)."""

    def random(self, size: int) -> np.ndarray:
        """``rng.random(size)``: the unit draws ``uniform`` scales."""
        return self.rng.random(size)

    def uniform(self, low: float, high: float, size: int) -> np.ndarray:
        """``rng.uniform(low, high, size)``: numpy computes ``low + (high - low) * random()``."""
        return low + (high - low) * self.rng.random(size)

    def integers(self, low: int, high: int, size: int) -> np.ndarray:
        """``rng.integers(low, high, size)`` (int64, ``high`` excluded)."""
        span = high - low
        if not 1 <= span < _U32_RANGE:
            raise ValueError(f"integers supports ranges of 1 to 2**32 - 2 values, got {span}")
        if span == 1 or size == 0:  # numpy draws nothing for these
            return np.full(size, low, dtype=np.int64)
        out = np.empty(size, dtype=np.int64)
        # Exactly the 64-bit outputs numpy would take: one per two 32-bit draws.
        got = DK.bounded_u32(self._raw(self._halves(size)), self.state, low, span, out)
        self._complete(out, got, low, span)
        return out

    def random_then_integers(self, size: int, low: int, high: int) -> tuple[np.ndarray, ...]:
        """``rng.random(size)`` then ``rng.integers(low, high, size)``: their values, from one
        call for the raw outputs both take, in the order numpy takes them."""
        span = high - low
        if not 1 < span < _U32_RANGE or size == 0:
            return self.random(size), self.integers(low, high, size)
        unit, out = np.empty(size), np.empty(size, dtype=np.int64)
        raw = self._raw(size + self._halves(size))
        got = DK.units_then_bounded(raw, self.state, low, span, unit, out)
        self._complete(out, got, low, span)
        return unit, out

    def _halves(self, size: int) -> int:
        """64-bit outputs that ``size`` 32-bit draws take, given the kept half."""
        return (size - int(self.state[0]) + 1) // 2

    def _complete(self, out: np.ndarray, got: int, low: int, span: int) -> None:
        while got < len(out):  # a rejection used a draw: take the missing ones
            rest = out[got:]
            got += DK.bounded_u32(self._raw(self._halves(len(rest))), self.state, low, span, rest)
