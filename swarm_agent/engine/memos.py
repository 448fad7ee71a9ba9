"""A runner's per-tick memos: one target's or one registry feature's values this tick, per
agent (see :meth:`swarm_agent.engine.Runner.resolve`)."""

from __future__ import annotations

import numpy as np

from swarm_agent import accel
from swarm_agent.targets import TargetValues

_K = accel.KernelSet("swarm_agent.engine.memos_kernels")


def _take_target(
    pos: np.ndarray, ident: np.ndarray, valid: np.ndarray, idx: np.ndarray
) -> TargetValues:
    """Rows ``idx`` of a cached target (fresh arrays: callers may keep or change them)."""
    idx = np.asarray(idx, dtype=np.int64).reshape(-1)
    m = len(idx)
    tv = TargetValues(np.empty((m, 2)), np.empty(m, dtype=np.int64), np.empty(m, dtype=bool))
    _K.take_target(pos, ident, valid, idx, tv.pos, tv.ident, tv.valid)
    return tv


class _TargetMemo:
    """One target's values this tick, per agent of the runner (see :meth:`Runner.resolve`)."""

    __slots__ = ("every", "have", "ident", "pos", "tick", "valid")

    def __init__(self, n: int) -> None:
        self.tick = -1  # the tick the values are for
        self.every = False  # resolved for every agent at once
        self.pos = np.full((n, 2), np.nan)
        self.ident = np.full(n, -1, dtype=np.int64)
        self.valid = np.zeros(n, dtype=bool)
        self.have = np.zeros(n, dtype=bool)  # which agents have a value (when not ``every``)


class _FeatureMemo:
    """One registry feature's values this tick, per agent (runners with ``cache_features``)."""

    __slots__ = ("every", "have", "tick", "vals")

    def __init__(self, n: int) -> None:
        self.tick = -1
        self.every = False
        self.vals = np.zeros(n)
        self.have = np.zeros(n, dtype=bool)
