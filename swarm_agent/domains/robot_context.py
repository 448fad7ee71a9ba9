"""The context of physical (or simulated) robots: sensor frame in, actuator frame out.

:class:`RobotContext` is what a robot domain's behaviors, features and target resolvers see. Each
tick the runner hands it the newest :class:`~swarm_agent.hardware.SensorFrame` and the
:class:`~swarm_agent.hardware.ActuatorFrame` to fill (``set_frame``); rows of both frames are the
context's agents, so an index array ``idx`` addresses frame rows directly.

Perception is CSR-shaped (observations sorted by observer row). :meth:`RobotContext.percepts`
gathers the observations of any subset of rows as flat arrays plus a segment number per
observation, and the module's helpers (:func:`closest_percept`, :func:`count_percepts`) reduce
them per agent without a Python loop over agents.

Targets with hierarchy context are resolved through two injected callables, because only the
runner knows the hierarchy and, in distributed mode, where other agents are:

* ``hier_resolver(ctx, idx, level, subpath) -> list`` of one int array of world ids per agent;
* ``lookup(ids) -> (pos (m, 2), valid (m,))``: positions of named agents. The default reads the
  sensor frame's own rows (batch mode, where every robot is a row); a distributed agent passes a
  lookup over the states other agents publish.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_agent import accel
from swarm_agent.context import BatchContext
from swarm_agent.errors import TargetError
from swarm_agent.hardware import ActuatorFrame, FrameColumn, SensorFrame
from swarm_agent.targets import SELECT_MODES, TargetValues

_K = accel.KernelSet("swarm_agent.domains.robot_context_kernels")

__all__ = [
    "HierResolver",
    "Lookup",
    "Percepts",
    "RobotContext",
    "closest_percept",
    "count_percepts",
    "make_frame",
    "seg_argmin",
    "select_among",
]

HierResolver = Callable[[BatchContext, np.ndarray, int, str], Sequence[np.ndarray]]
#: (positions, ids, valid) of the agents a hierarchy-context target names, per asker
Kept = tuple[np.ndarray, np.ndarray, np.ndarray]
Lookup = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

def _per_agent(value: float | np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be finite and >= 0 for every agent")
    return a


def make_frame(
    pos: Sequence[Sequence[float]] | np.ndarray,
    *,
    percepts: Sequence[tuple[int, int, int, Sequence[float], int]] = (),
    tick: int = 0,
    columns: Sequence[FrameColumn] = (),
    **fields: Any,
) -> SensorFrame:
    """A :class:`SensorFrame` from plain values, for drivers and hand-built tests.

    ``percepts`` are ``(observer_row, type, id, (dx, dy), flags)``; they are sorted by observer
    and their distances computed. Other frame fields (``heading``, ``type``, ``ids``...) and the
    domain's ``columns`` (``SensorFrame.extra``) may be given as keywords; the rest take
    :meth:`SensorFrame.empty` defaults.
    """
    p = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
    frame = SensorFrame.empty(len(p), columns)
    frame.tick = int(tick)
    frame.pos = p.copy()
    for name, val in fields.items():
        if name in frame.extra:
            cur = frame.extra[name]
            frame.extra[name] = np.asarray(val, dtype=cur.dtype).reshape(cur.shape)
            continue
        if name == "extra":
            raise AttributeError("give a domain's columns as keywords (with columns=)")
        cur = getattr(frame, name)  # AttributeError names an unknown field
        setattr(frame, name, np.asarray(val, dtype=cur.dtype).reshape(cur.shape))
    rows = sorted(percepts, key=lambda r: r[0])
    if rows:
        rel = np.array([r[3] for r in rows], dtype=np.float64).reshape(-1, 2)
        frame.p_owner = np.array([r[0] for r in rows], dtype=np.int64)
        frame.p_type = np.array([r[1] for r in rows], dtype=np.int64)
        frame.p_id = np.array([r[2] for r in rows], dtype=np.int64)
        frame.p_rel = rel
        frame.p_dist = np.hypot(rel[:, 0], rel[:, 1])
        frame.p_flags = np.array([int(r[4]) for r in rows], dtype=np.int64)
    return frame


@dataclass(frozen=True, slots=True)
class Percepts:
    """The observations of a batch of k agents, flattened.

    Attributes:
        k: number of agents in the batch.
        flat: (m,) indices into the frame's ``p_*`` arrays.
        seg: (m,) position in the batch (0..k-1) of the observer of each entry, ascending.
    """

    k: int
    flat: np.ndarray
    seg: np.ndarray


def seg_argmin(seg: np.ndarray, key: np.ndarray, tie: np.ndarray, k: int) -> np.ndarray:
    """Per segment 0..k-1, the entry index with the smallest ``key`` (ties: smallest ``tie``).

    ``seg`` must be ascending (entries of one agent contiguous); -1 for segments with no entry
    and for segments holding a NaN key. Linear time, no sort.
    """
    return np.asarray(_K.seg_argmin(
        np.asarray(seg, dtype=np.int64),
        np.asarray(key, dtype=np.float64),
        np.asarray(tie, dtype=np.int64),
        int(k),
    ))


def select_among(
    ids: np.ndarray, seg: np.ndarray, pos: np.ndarray, my_pos: np.ndarray, select: str
) -> TargetValues:
    """One target per asking agent among candidates (ids, ascending segment, positions).

    ``select``: ``closest`` / ``farthest`` from ``my_pos`` (k, 2) (ties to the smaller id),
    ``first`` (first candidate) or ``centroid`` (mean position, ident -1).
    """
    k = len(my_pos)
    if select in ("closest", "farthest"):
        near = _K.select_nearest(
            np.asarray(ids, dtype=np.int64),
            np.asarray(seg, dtype=np.int64),
            np.asarray(pos, dtype=np.float64).reshape(-1, 2),
            np.asarray(my_pos, dtype=np.float64).reshape(-1, 2),
            select == "farthest",
        )
        return TargetValues(*near)
    tv = TargetValues.empty(k)
    if ids.size == 0:
        return tv
    if select == "centroid":
        cnt = np.bincount(seg, minlength=k).astype(np.float64)
        sums = np.zeros((k, 2))
        np.add.at(sums, seg, pos)
        ok = cnt > 0
        tv.pos[ok] = sums[ok] / cnt[ok, None]
        tv.valid[ok] = True
        return tv
    key = np.arange(len(ids), dtype=np.float64)  # "first"
    pick = seg_argmin(seg, key, ids, k)
    ok = pick >= 0
    pick = pick[ok]
    tv.pos[ok] = pos[pick]
    tv.ident[ok] = ids[pick]
    tv.valid[ok] = True
    return tv


def closest_percept(
    frame: SensorFrame, pc: Percepts, keep: np.ndarray, key: np.ndarray | None = None
) -> np.ndarray:
    """Per agent of the batch, the percept index minimising ``key`` among ``keep`` (-1 if none).

    ``keep`` and ``key`` are (m,) over ``pc.flat``; ``key`` defaults to the percept distance.
    Ties go to the smaller world id, so the choice never depends on the order of observations.
    """
    by_percept = key is None
    kv = frame.p_dist if by_percept else np.asarray(key, dtype=np.float64)
    keep = np.asarray(keep, dtype=np.bool_)
    sel = np.flatnonzero(keep)  # the kept entries, in order: seg stays ascending
    flat = pc.flat[sel]
    best = seg_argmin(pc.seg[sel], kv[flat] if by_percept else kv[sel], frame.p_id[flat], pc.k)
    out = np.full(pc.k, -1, np.int64)
    hit = best >= 0
    out[hit] = flat[best[hit]]
    return out


def count_percepts(pc: Percepts, keep: np.ndarray) -> np.ndarray:
    """(k,) number of kept observations per agent of the batch."""
    return np.bincount(pc.seg[keep], minlength=pc.k).astype(np.float64)


class RobotContext(BatchContext):
    """Engine context over n robots described by one sensor frame per tick.

    Attributes:
        frame: the current :class:`SensorFrame` (rows are the context's agents).
        act: the :class:`ActuatorFrame` behaviors write into (rows of ``idx`` only).
        type_names: type name by type code (``type_names[code]``): the domain's percepts.
        columns: the domain's per-robot frame columns (``SensorFrame.extra``).
        speed: (n,) cruise speed in units per tick; motion behaviors never ask for more.
        attributes: the domain's other per-robot attributes by name, (n,) float64 each (e.g.
            an action's range); ``Domain.attributes`` names them and gives their defaults.
        world_size: (width, height) when known, so random walks turn back at the walls.
        home: (n, 2) each robot's position at the first frame it was seen in.
        wander_heading: (n,) current random-walk heading (NaN before the first draw).
        wander_next: (n,) tick at which the random walk draws a new heading.
        hier_resolver: callable naming the agents a hierarchy-context target refers to.
        lookup: callable giving positions of agents by world id.

    The context names no domain: a domain's context (its type names, columns and attribute
    defaults) is built by the runner from its ``Domain`` (mining's:
    ``swarm_agent.domains.mining.context``). ``speed`` defaults to one unit per tick.
    """

    def __init__(
        self,
        n: int,
        *,
        seed: int,
        uid: np.ndarray | None = None,
        type_names: Sequence[str] = (),
        columns: Sequence[FrameColumn] = (),
        speed: float | np.ndarray = 1.0,
        attributes: Mapping[str, float | np.ndarray] | None = None,
        world_size: tuple[float, float] | None = None,
        hier_resolver: HierResolver | None = None,
        lookup: Lookup | None = None,
    ) -> None:
        super().__init__(n, seed=seed, uid=uid)
        self.type_names = tuple(type_names)
        self._codes = {name: i for i, name in enumerate(self.type_names)}
        self.columns = tuple(columns)
        self.speed = _per_agent(speed, self.n, "speed")
        if attributes and "speed" in attributes:
            raise ValueError("speed is its own keyword, not one of a domain's attributes")
        self.attributes = {
            str(name): _per_agent(v, self.n, str(name)) for name, v in (attributes or {}).items()
        }
        self.world_size = (
            None if world_size is None else (float(world_size[0]), float(world_size[1]))
        )
        self.hier_resolver = hier_resolver
        self.lookup = lookup
        self.frame = SensorFrame.empty(self.n, self.columns)
        self.act = ActuatorFrame.zeros(self.n)
        self.home = np.full((self.n, 2), np.nan)
        self.wander_heading = np.full(self.n, np.nan)
        self.wander_next = np.zeros(self.n, dtype=np.int64)
        self._off = self.frame.percept_slices()
        self._id_order: np.ndarray | None = None
        self._sorted_ids = np.zeros(0, dtype=np.int64)

    # -- per tick ---------------------------------------------------------------------------
    def set_frame(self, frame: SensorFrame, act: ActuatorFrame | None = None) -> None:
        """Install this tick's readings (and optionally the actuator frame to fill).

        Also sets ``tick`` from the frame and records ``home`` for robots seen for the first time.
        """
        if frame.n != self.n:
            raise ValueError(f"sensor frame has {frame.n} rows, context has {self.n} agents")
        if act is not None:
            if len(act.vel) != self.n:
                raise ValueError(f"actuator frame has {len(act.vel)} rows, context has {self.n}")
            self.act = act
        self.frame = frame
        self.tick = int(frame.tick)
        self._off = frame.percept_slices()
        self._id_order = None
        fresh = np.isnan(self.home[:, 0])
        if fresh.any():
            self.home[fresh] = frame.pos[fresh]

    # -- names and ids ----------------------------------------------------------------------
    def type_code(self, name: str | int) -> int:
        """Type code of a type name (or a code, passed through); :class:`TargetError` if unknown."""
        if isinstance(name, int) and not isinstance(name, bool):
            if 0 <= name < len(self.type_names):
                return name
        elif isinstance(name, str) and name.lower() in self._codes:
            return self._codes[name.lower()]
        raise TargetError(f"unknown type {name!r} (known: {', '.join(self.type_names)})")

    def rows_of(self, ids: np.ndarray) -> np.ndarray:
        """Frame rows of world ids (-1 for ids that are not robots of this frame)."""
        ids = np.asarray(ids, dtype=np.int64)
        order, sorted_ids = self._ids_sorted()
        if sorted_ids.size == 0:
            return np.full(ids.shape, -1, dtype=np.int64)
        j = np.clip(np.searchsorted(sorted_ids, ids), 0, len(order) - 1)
        return np.where(sorted_ids[j] == ids, order[j], -1).astype(np.int64)

    def _ids_sorted(self) -> tuple[np.ndarray, np.ndarray]:
        """(stable argsort of the frame's ids, the sorted ids), once per frame."""
        if self._id_order is None:
            self._id_order = np.argsort(self.frame.ids, kind="stable")
            self._sorted_ids = self.frame.ids[self._id_order]
        return self._id_order, self._sorted_ids

    def frame_lookup(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of robots of this frame by world id (the batch-mode ``lookup``)."""
        rows = self.rows_of(ids)
        valid = rows >= 0
        pos = np.full((len(rows), 2), np.nan)
        pos[valid] = self.frame.pos[rows[valid]]
        return pos, valid

    # -- perception -------------------------------------------------------------------------
    @property
    def percept_offsets(self) -> np.ndarray:
        """(n + 1,) CSR offsets: row i's observations are ``p_*[off[i]:off[i + 1]]``."""
        return self._off

    def positions(self, idx: np.ndarray) -> np.ndarray:
        """(k, 2) positions of agents ``idx`` from the frame."""
        return np.asarray(self.frame.pos[idx])

    def percepts(self, idx: np.ndarray) -> Percepts:
        """The observations of agents ``idx`` as flat percept indices with batch segments."""
        idx = np.asarray(idx, dtype=np.int64)
        return Percepts(len(idx), *_K.csr_gather(self._off, idx))

    def percept_targets(self, idx: np.ndarray, best: np.ndarray) -> TargetValues:
        """TargetValues of chosen percepts (``best`` from :func:`closest_percept`, -1 = none)."""
        f = self.frame
        idx = np.asarray(idx, dtype=np.int64)
        best = np.asarray(best, dtype=np.int64)
        return TargetValues(*_K.percept_targets(best, idx, f.pos, f.p_rel, f.p_id))

    # -- hierarchy context ------------------------------------------------------------------
    def hier_members(
        self, idx: np.ndarray, level: int, subpath: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The agents a hierarchy reference names, other than the asker, with known positions.

        Returns ``(ids, seg, pos)``: world ids, batch segment of the asking agent (ascending), and
        positions. Empty when no resolver is installed.
        """
        idx = np.asarray(idx, dtype=np.int64)
        empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
        if self.hier_resolver is None or len(idx) == 0:
            return empty
        csr = getattr(self.hier_resolver, "csr", None)
        if csr is not None:  # every row's ids as (offsets, ids): gather instead of listing
            off, flat = csr(level, subpath)
            if self.lookup is None:  # batch mode: the frame's own rows
                off = np.asarray(off, dtype=np.int64)
                flat = np.asarray(flat, dtype=np.int64)
                order, sorted_ids = self._ids_sorted()
                f = self.frame
                kept: Kept = _K.hier_keep_csr(off, flat, idx, f.ids, sorted_ids, order, f.pos)
                return kept
            starts = off[idx]
            lens = off[idx + 1] - starts
            total = int(lens.sum())
            if total == 0:
                return empty
            run_start = np.cumsum(lens) - lens
            ids = flat[np.arange(total, dtype=np.int64) - np.repeat(run_start - starts, lens)]
        else:
            lists = self.hier_resolver(self, idx, level, subpath)
            if len(lists) != len(idx):
                raise TargetError(
                    f"hier_resolver returned {len(lists)} id lists for {len(idx)} agents"
                )
            lens = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
            if lens.sum() == 0:
                return empty
            ids = np.concatenate(lists).astype(np.int64, copy=False).ravel()
        if self.lookup is None and len(ids) == lens.sum():  # batch mode: the frame's own rows
            order, sorted_ids = self._ids_sorted()
            f = self.frame
            rows_kept: Kept = _K.hier_keep(ids, lens, idx, f.ids, sorted_ids, order, f.pos)
            return rows_kept
        # a lookup (distributed: the states other agents publish)
        seg = np.repeat(np.arange(len(idx), dtype=np.int64), lens)
        pos, valid = (self.lookup or self.frame_lookup)(ids)
        pos = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
        # a target is another agent: the asker is dropped from its own group
        keep = np.asarray(valid, dtype=bool) & (ids != self.frame.ids[idx][seg])
        keep &= np.isfinite(pos).all(axis=1)
        return ids[keep], seg[keep], pos[keep]

    def resolve_hier(self, idx: np.ndarray, level: int, subpath: str, select: str) -> TargetValues:
        """One target per agent among the agents a hierarchy reference names (asker excluded).

        ``select``: ``closest`` / ``farthest`` (by distance from the asker, ties to the smaller
        id), ``first`` (first in the resolver's order) or ``centroid`` (mean position, ident -1).
        """
        if select not in SELECT_MODES:
            raise TargetError(f"hier select {select!r} not in {SELECT_MODES}")
        idx = np.asarray(idx, dtype=np.int64)
        ids, seg, pos = self.hier_members(idx, level, subpath)
        return select_among(ids, seg, pos, self.frame.pos[idx], select)

    def describe(self) -> dict[str, Any]:
        """A short description for logs."""
        return {**super().describe(), "percepts": len(self.frame.p_owner)}
