"""Resolving targets with hierarchy context for a batch of agents.

:func:`~swarm_agent.targets.hierarchy.resolve_all` says *which* members a ``(level, subpath)``
names for each member; :class:`IdHierResolver` turns that into world ids per row of a context
(cached per target and hierarchy); the context then picks the one a behavior uses
(:func:`swarm_agent.domains.robot_context.select_among`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from swarm_agent.context import BatchContext
from swarm_agent.targets.hierarchy import HierarchyView, resolve_all

__all__ = ["IdHierResolver"]


class IdHierResolver:
    """A :class:`~swarm_agent.domains.robot_context.RobotContext` ``hier_resolver`` over a
    hierarchy.

    Maps each context row to its member id, resolves ``(level, subpath)`` with
    :func:`resolve_all` (cached per target), and returns world ids per row.

    Args:
        view: the current hierarchy.
        row_ids: member id of each row of the robot context.
        world_id: member id -> world id, for members that are robots.
    """

    def __init__(
        self, view: HierarchyView, row_ids: Sequence[str], world_id: Mapping[str, int]
    ) -> None:
        self.view = view
        self.row_ids = list(row_ids)
        self.world_id = dict(world_id)
        self._cache: dict[tuple[int, str], list[np.ndarray]] = {}
        self._csr: dict[tuple[int, str], tuple[np.ndarray, np.ndarray]] = {}

    def _per_row(self, level: int, subpath: str) -> list[np.ndarray]:
        key = (level, subpath)
        per_row = self._cache.get(key)
        if per_row is None:
            table = resolve_all(self.view, level, subpath)
            empty = np.zeros(0, dtype=np.int64)
            per_row = []
            for mid in self.row_ids:
                ids = [self.world_id[x] for x in table.get(mid, ()) if x in self.world_id]
                per_row.append(np.asarray(ids, dtype=np.int64) if ids else empty)
            self._cache[key] = per_row
        return per_row

    def __call__(
        self, ctx: BatchContext, idx: np.ndarray, level: int, subpath: str
    ) -> list[np.ndarray]:
        per_row = self._per_row(level, subpath)
        return [per_row[i] for i in idx]

    def csr(self, level: int, subpath: str) -> tuple[np.ndarray, np.ndarray]:
        """The same lists for every row as CSR ``(offsets (rows + 1,), ids)``: row i's ids are
        ``ids[offsets[i]:offsets[i + 1]]`` (what :meth:`RobotContext.hier_members` gathers
        from)."""
        key = (level, subpath)
        e = self._csr.get(key)
        if e is None:
            per_row = self._per_row(level, subpath)
            lens = np.fromiter(map(len, per_row), dtype=np.int64, count=len(per_row))
            off = np.zeros(len(per_row) + 1, dtype=np.int64)
            np.cumsum(lens, out=off[1:])
            flat = np.concatenate([*per_row, np.zeros(0, np.int64)]).astype(np.int64)
            off.flags.writeable = False
            flat.flags.writeable = False
            e = self._csr[key] = (off, flat)
        return e
