"""The batch context: what behaviors, features and target resolvers see.

A domain (a world: forage, mining, or controllers over subordinates) subclasses
:class:`BatchContext` and adds its own arrays. Index arrays ``idx`` passed to behaviors and
features are positions in ``[0, n)`` of the context's agents.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_agent import rng
from swarm_agent.targets import TargetValues

__all__ = ["BatchContext"]


class BatchContext:
    """Engine-side state shared by every agent of one runner.

    Attributes:
        n: number of agents.
        seed: the run's seed; every random draw derives from it.
        tick: the current tick (set by the runner before each step).
        uid: (n,) uint64 stable per-agent keys for random streams (e.g. global agent numbers).
        counter: (n,) per-agent counter that basic behaviors may set and features read.
        status: (n,) per-agent integer status that basic behaviors set and features read.
    """

    def __init__(self, n: int, *, seed: int, uid: np.ndarray | None = None) -> None:
        self.n = int(n)
        self.seed = int(seed)
        self.tick = 0
        self.uid = (
            np.arange(n, dtype=np.uint64) if uid is None else np.asarray(uid, dtype=np.uint64)
        )
        if self.uid.shape != (self.n,):
            raise ValueError(f"uid must have shape ({n},), got {self.uid.shape}")
        self.counter = np.zeros(self.n)
        self.status = np.zeros(self.n, dtype=np.int64)

    def uniform(self, idx: np.ndarray, stream: int) -> np.ndarray:
        """Uniform [0, 1) draws for agents ``idx``, independent of how they are batched."""
        return rng.uniform(self.seed, self.uid[idx], self.tick, stream)

    def positions(self, idx: np.ndarray) -> np.ndarray:
        """(k, 2) positions of agents ``idx``; domains with a world override this."""
        return np.zeros((len(idx), 2))

    def resolve_hier(self, idx: np.ndarray, level: int, subpath: str, select: str) -> TargetValues:
        """Resolve a target with hierarchy context (domains in a hierarchy override this)."""
        return TargetValues.empty(len(idx))

    def describe(self) -> dict[str, Any]:
        """A short description for logs."""
        return {"n": self.n, "seed": self.seed, "tick": self.tick}
