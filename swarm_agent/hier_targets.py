"""Resolving targets with hierarchy context for a batch of agents.

:func:`~swarm_agent.hierarchy_path.resolve_all` says *which* members a ``(level, subpath)``
names for each member; this turns that into rows of the context (CSR arrays, cached per target
and hierarchy) and picks, vectorized, the one the behavior uses (closest, farthest, first, or
the centroid of all of them).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from swarm_agent.hierarchy_path import HierarchyView, resolve_all
from swarm_agent.targets import TargetValues

__all__ = ["HierResolver", "IdHierResolver"]


class HierResolver:
    """Hierarchy-context targets for the rows of one context.

    Args:
        view: the current hierarchy.
        row_ids: member id of each row of the context (agents or controllers).
        id_to_row: rows (in the position source) of members that have a position.
        positions: ``positions(rows) -> (k, 2)`` for rows of the position source.
        idents: world id (or any integer identity) of each position-source row.
    """

    def __init__(
        self,
        view: HierarchyView,
        row_ids: Sequence[str],
        id_to_row: Mapping[str, int],
        positions: Callable[[np.ndarray], np.ndarray],
        idents: np.ndarray | None = None,
    ) -> None:
        self.view = view
        self.row_ids = list(row_ids)
        self.id_to_row = dict(id_to_row)
        self.positions = positions
        self.idents = idents
        self._csr: dict[tuple[int, str], tuple[np.ndarray, np.ndarray]] = {}

    def rows_for(self, level: int, subpath: str) -> tuple[np.ndarray, np.ndarray]:
        """(offsets (n+1,), rows (m,)) of the members each row's target names."""
        key = (level, subpath)
        hit = self._csr.get(key)
        if hit is None:
            table = resolve_all(self.view, level, subpath)
            lens, flat = [], []
            for mid in self.row_ids:
                rows = [self.id_to_row[x] for x in table.get(mid, ()) if x in self.id_to_row]
                lens.append(len(rows))
                flat.extend(rows)
            off = np.concatenate(([0], np.cumsum(lens))).astype(np.int64)
            hit = self._csr[key] = (off, np.asarray(flat, dtype=np.int64))
        return hit

    def __call__(
        self, idx: np.ndarray, my_pos: np.ndarray, level: int, subpath: str, select: str
    ) -> TargetValues:
        """Resolve for rows ``idx`` whose own positions are ``my_pos`` (k, 2)."""
        off, flat = self.rows_for(level, subpath)
        k = len(idx)
        start, stop = off[idx], off[np.asarray(idx) + 1]
        lens = stop - start
        out = TargetValues.empty(k)
        total = int(lens.sum())
        if total == 0:
            return out
        seg = np.repeat(np.arange(k), lens)
        first = np.repeat(start - np.concatenate(([0], np.cumsum(lens)[:-1])), lens)
        rows = flat[np.arange(total) + first]
        pos = self.positions(rows)
        has = lens > 0
        if select == "centroid":
            sx = np.bincount(seg, pos[:, 0], minlength=k)
            sy = np.bincount(seg, pos[:, 1], minlength=k)
            c = np.column_stack((sx, sy)) / np.maximum(lens, 1)[:, None]
            pos_out = np.where(has[:, None], c, np.nan)
            return TargetValues(pos_out, np.full(k, -1, dtype=np.int64), has)
        if select == "first":
            pick = np.concatenate(([0], np.cumsum(lens)[:-1]))[has]
        else:
            d = np.linalg.norm(pos - my_pos[seg], axis=1)
            key = d if select == "closest" else -d
            # lexsort by (segment, key): the first entry of each segment is its best
            order = np.lexsort((key, seg))
            firsts = np.concatenate(([0], np.cumsum(lens)[:-1]))[has]
            pick = order[firsts]
        chosen = rows[pick]
        p = out.pos.copy()
        p[has] = pos[pick]
        ident = out.ident.copy()
        ident[has] = chosen if self.idents is None else self.idents[chosen]
        return TargetValues(p, ident, has)


class IdHierResolver:
    """A :class:`~swarm_agent.domains.robot.RobotContext` ``hier_resolver`` over a hierarchy.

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

    def __call__(self, ctx: object, idx: np.ndarray, level: int, subpath: str) -> list[np.ndarray]:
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
        return [per_row[i] for i in idx]
