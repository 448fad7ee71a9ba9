"""The paper's Algorithm 1, "Scale Hierarchy by Least Constrained Agent", and role assignment.

:func:`scale` turns a :class:`~controller_host.spec.HierarchySpec` and counts of available agents
per type into a :class:`ScaledHierarchy`: how many controllers of each type exist, where, and how
many agents each individual group holds. :func:`assign` then puts agent ids into those groups,
keeping agents where they were in a previous assignment wherever that slot still exists.

How the pseudocode is read (see also docs/decisions.md):

* One root controller: the dummy top controller's group is ``{of = root, min = pref = max = 1}``.
* The passes are cumulative. Pass MIN gives every group its minimum; passes PREF and MAX *top up*:
  a group is offered ``min(requirement(mode) - what it already holds, what is left)``
  (lines 11-12 and 36-37 with "requirement" read as "what is still missing").
* New controllers (line 18-27): ``n = min(max_t floor(offer_t / rqt(child, t, mode)),
  min_t floor(offer_t / rqt(child, t, MIN)))`` additional controllers, capped so the group stays
  within ``count(mode)``; line 26's ``tgtCnt`` is read as the running ``newControllerCnt``
  (the prose: the least constrained type decides, as long as every type's minimum is met).
  Division is floor division over the types the child needs at all.
* A new controller is filled to its minimum as it is created, then served (top-up) before the
  group's older controllers -- the paper's "new controllers at the head of the group" -- so every
  group always ends within ``[min, max]`` whatever the mode.
* Counts go down by what a group actually took, not by what it was offered (line 31).

The work happens on counts: identical sibling controllers are kept as runs ``(count, state)`` and
states are interned, so :func:`scale` costs O(distinct states) plus building the node tree,
which is linear in the number of controllers.

Paths: the root is ``"0"``; member ``k`` of group ``g`` under path ``P`` is ``f"{P}/{g}/{k}"``;
a controller's id is ``f"{type}@{path}"``. Siblings are laid out in creation order (the ones the
MIN pass made first, then PREF's, then MAX's) so existing paths stay put when the fleet grows.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from controller_host.spec import GroupKind, HierarchySpec, Mode
from swarm_agent.targets.hierarchy import (
    HierarchyError,
    child_path,
    controller_id,
    validate_node,
)

__all__ = [
    "ControllerNode",
    "GroupNode",
    "InsufficientAgents",
    "ScaledHierarchy",
    "UnknownAgentType",
    "assign",
    "compute_requirements",
    "scale",
]

Vec = tuple[int, ...]  # one count per agent type, in HierarchySpec.agent_types order


class InsufficientAgents(ValueError):
    """The agents available cannot meet the hierarchy's minimums; says which group lacks what."""


class UnknownAgentType(ValueError):
    """A count or id list names an agent type the hierarchy does not use."""


@contextlib.contextmanager
def _no_gc() -> Iterator[None]:
    """Pause the cycle collector while building big acyclic trees.

    Building 10^5 nodes otherwise triggers repeated full collections that make the cost grow
    faster than linearly; node trees hold no reference cycles, so nothing is missed.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


# ----------------------------------------------------------------------------- nodes


@dataclass(frozen=True, slots=True)
class GroupNode:
    """One group of a placed controller."""

    index: int  # group index within the controller (what subpaths count)
    of: str  # agent type or controller type
    kind: GroupKind  # "agent" or "controller"
    min: int  # the spec's counts, carried so agents can reason about their group
    pref: int
    max: int
    size: int  # members placed: agents allocated, or child controllers
    members: tuple[Any, ...]  # agent ids (empty until assign) or ControllerNode children


@dataclass(frozen=True, slots=True)
class ControllerNode:
    """A placed controller: its type, path and groups."""

    type: str  # controller type
    path: str  # "0" for the root, parent path + "/group/member" below
    groups: tuple[GroupNode, ...]

    @property
    def id(self) -> str:
        """Stable controller id, ``type@path``."""
        return controller_id(self.type, self.path)

    def walk(self) -> Iterator[ControllerNode]:
        """This controller and every controller below it, depth first, pre-order."""
        stack = [self]
        while stack:
            n = stack.pop()
            yield n
            kids = [m for g in n.groups if g.kind == "controller" for m in g.members]
            stack.extend(reversed(kids))

    def to_dict(self) -> dict[str, Any]:
        """The NODE dict (the wire and ``swarm scale --json`` shape); needs assigned ids."""
        groups = []
        for g in self.groups:
            if g.kind == "agent":
                if len(g.members) != g.size:
                    raise ValueError(f"{self.id} group {g.index}: ids not assigned; call assign()")
                members: list[Any] = list(g.members)
            else:
                members = [m.to_dict() for m in g.members]
            groups.append(
                {
                    "index": g.index,
                    "of": g.of,
                    "kind": g.kind,
                    "min": g.min,
                    "pref": g.pref,
                    "max": g.max,
                    "members": members,
                }
            )
        return {"type": self.type, "path": self.path, "groups": groups}

    @classmethod
    def from_dict(cls, d: Any) -> ControllerNode:
        """Validate a NODE dict (shape, ranges, paths, unique ids) and build the node tree.

        Raises:
            HierarchyError: a ValueError naming the offending entry.
        """
        validate_node(d)
        return _node_from_valid(d)


def _node_from_valid(d: Mapping[str, Any]) -> ControllerNode:
    groups = []
    for g in d["groups"]:
        if g["kind"] == "agent":
            members: tuple[Any, ...] = tuple(g["members"])
        else:
            members = tuple(_node_from_valid(m) for m in g["members"])
        groups.append(
            GroupNode(g["index"], g["of"], g["kind"], g["min"], g["pref"], g["max"],
                      len(members), members)
        )  # fmt: skip
    return ControllerNode(d["type"], d["path"], tuple(groups))


@dataclass(frozen=True, slots=True)
class ScaledHierarchy:
    """The scaler's answer: the controller tree, and what was and was not placed per type."""

    root: ControllerNode  # the one root controller
    allocated: Mapping[str, int]  # agents placed per type
    unallocated: Mapping[str, int]  # agents left over per type
    spec: HierarchySpec | None = None  # the spec it came from (None when decoded from a dict)

    @property
    def assigned(self) -> bool:
        """True once every individual group holds ids (see :func:`assign`)."""
        return all(
            len(g.members) == g.size
            for n in self.root.walk()
            for g in n.groups
            if g.kind == "agent"
        )

    def controllers(self) -> Iterator[ControllerNode]:
        """Every controller, root first, depth first."""
        return self.root.walk()

    def controller_counts(self) -> dict[str, int]:
        """Number of controllers per controller type."""
        out: dict[str, int] = {}
        for n in self.root.walk():
            out[n.type] = out.get(n.type, 0) + 1
        return out

    def placement(self) -> dict[str, tuple[str, int]]:
        """Agent id -> (controller path, group index) of its slot."""
        return {
            aid: (n.path, g.index)
            for n in self.root.walk()
            for g in n.groups
            if g.kind == "agent"
            for aid in g.members
        }

    def to_dict(self) -> dict[str, Any]:
        """``{"root": NODE, "allocated": {...}, "unallocated": {...}}``."""
        with _no_gc():
            root = self.root.to_dict()
        return {
            "root": root,
            "allocated": dict(self.allocated),
            "unallocated": dict(self.unallocated),
        }

    @classmethod
    def from_dict(cls, d: Any, *, spec: HierarchySpec | None = None) -> ScaledHierarchy:
        """Validate and decode :meth:`to_dict` output; ``allocated`` must match the tree."""
        if not isinstance(d, dict) or set(d) != {"root", "allocated", "unallocated"}:
            raise HierarchyError("scaled hierarchy must be a map with root, allocated, unallocated")
        counts = []
        for key in ("allocated", "unallocated"):
            m = d[key]
            ok = isinstance(m, dict) and all(
                isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) and v >= 0
                for k, v in m.items()
            )
            if not ok:
                raise HierarchyError(f"{key}: must map type names to non-negative integers")
            counts.append(dict(m))
        with _no_gc():
            root = ControllerNode.from_dict(d["root"])
        placed: dict[str, int] = {}
        for n in root.walk():
            for g in n.groups:
                if g.kind == "agent":
                    placed[g.of] = placed.get(g.of, 0) + g.size
        claimed = {k: v for k, v in counts[0].items() if v}
        if {k: v for k, v in placed.items() if v} != claimed:
            raise HierarchyError(f"allocated {claimed} does not match the tree's {placed}")
        return cls(root, counts[0], counts[1], spec)


# ----------------------------------------------------------------------------- requirements


def compute_requirements(spec: HierarchySpec) -> dict[str, dict[Mode, dict[str, int]]]:
    """Per controller type and mode, how many of each agent type one such controller needs."""
    types = spec.agent_types
    vecs = _requirement_vectors(spec, types)
    return {c: {m: dict(zip(types, vecs[c][m])) for m in Mode} for c in spec.controller_order}


def _requirement_vectors(spec: HierarchySpec, types: tuple[str, ...]) -> dict[str, list[Vec]]:
    tindex = {t: i for i, t in enumerate(types)}
    out: dict[str, list[Vec]] = {}

    def visit(name: str) -> list[Vec]:  # children first; depth <= number of types (no cycles)
        hit = out.get(name)
        if hit is not None:
            return hit
        per_mode = []
        for mode in Mode:
            v = [0] * len(types)
            for g in spec.controllers[name].groups:
                n = g.count(mode)
                if g.kind == "agent":
                    v[tindex[g.of]] += n
                else:
                    for i, x in enumerate(visit(g.of)[mode]):
                        v[i] += n * x
            per_mode.append(tuple(v))
        out[name] = per_mode
        return per_mode

    for name in spec.controller_order:
        visit(name)
    return out


# ----------------------------------------------------------------------------- the algorithm


class _Scaler:
    """Algorithm 1 on interned states; a state is (ctype, per-group count or runs of children)."""

    def __init__(self, spec: HierarchySpec) -> None:
        self.spec = spec
        self.types = spec.agent_types
        self.t = len(self.types)
        self.tindex = {t: i for i, t in enumerate(self.types)}
        self.rqt = _requirement_vectors(spec, self.types)
        self.states: list[tuple[str, tuple[Any, ...]]] = []
        self.held: list[Vec] = []
        self._ids: dict[tuple[str, tuple[Any, ...]], int] = {}
        self._min: dict[str, int] = {}
        self._topup: dict[tuple[int, Vec, Mode], tuple[int, Vec]] = {}

    def intern(self, ctype: str, groups: tuple[Any, ...]) -> int:
        key = (ctype, groups)
        sid = self._ids.get(key)
        if sid is None:
            held = [0] * self.t
            for g, gs in zip(self.spec.controllers[ctype].groups, groups):
                if g.kind == "agent":
                    held[self.tindex[g.of]] += gs
                else:
                    for count, child in gs:
                        for i, x in enumerate(self.held[child]):
                            held[i] += count * x
            sid = self._ids[key] = len(self.states)
            self.states.append(key)
            self.held.append(tuple(held))
        return sid

    def fill_min(self, ctype: str) -> int:
        """A fresh controller holding exactly its minimum everywhere."""
        sid = self._min.get(ctype)
        if sid is None:
            groups: list[Any] = []
            for g in self.spec.controllers[ctype].groups:
                if g.kind == "agent":
                    groups.append(g.min)
                else:
                    groups.append(((g.min, self.fill_min(g.of)),) if g.min else ())
            sid = self._min[ctype] = self.intern(ctype, tuple(groups))
        return sid

    def deficit(self, sid: int, mode: Mode) -> Vec:
        need = self.rqt[self.states[sid][0]][mode]
        return tuple(max(0, n - h) for n, h in zip(need, self.held[sid]))

    def topup(self, sid: int, offer: Vec, mode: Mode) -> tuple[int, Vec]:
        """AllocToController: offer ``offer`` to controller state ``sid``; (new state, used)."""
        key = (sid, offer, mode)
        hit = self._topup.get(key)
        if hit is not None:
            return hit
        ctype, groups = self.states[sid]
        budget = list(offer)
        new_groups: list[Any] = []
        for g, gs in zip(self.spec.controllers[ctype].groups, groups):
            if g.kind == "agent":
                i = self.tindex[g.of]
                take = max(0, min(g.count(mode) - gs, budget[i]))
                budget[i] -= take
                new_groups.append(gs + take)
            else:
                new_groups.append(self._alloc_to_group(g.of, g.count(mode), gs, budget, mode))
        used = tuple(o - b for o, b in zip(offer, budget))
        result = self._topup[key] = (self.intern(ctype, tuple(new_groups)), used)
        return result

    def _alloc_to_group(
        self, child: str, target: int, runs: tuple[tuple[int, int], ...], budget: list[int],
        mode: Mode,
    ) -> tuple[tuple[int, int], ...]:  # fmt: skip
        """AllocToGroup for a controller group; takes from ``budget`` in place."""
        rq, rmin = self.rqt[child][mode], self.rqt[child][Mode.MIN]
        n_children = 0
        held = [0] * self.t
        for count, csid in runs:
            n_children += count
            for i, x in enumerate(self.held[csid]):
                held[i] += count * x
        # Lines 11-12: the group is offered what its mode requirement still lacks.
        gb = [max(0, min(target * r - h, b)) for r, h, b in zip(rq, held, budget)]
        offered = list(gb)
        # Lines 18-26: least constrained type, as long as every type's minimum is met.
        k = max(0, target - n_children)
        per_mode = [b // r for b, r in zip(gb, rq) if r > 0]
        if per_mode:
            k = min(k, max(per_mode))
        per_min = [b // r for b, r in zip(gb, rmin) if r > 0]
        if per_min:
            k = min(k, min(per_min))
        fresh: list[tuple[int, int]] = []
        if k > 0:
            fresh = [(k, self.fill_min(child))]
            for i, r in enumerate(rmin):
                gb[i] -= k * r
        # New controllers are served first (the paper's "head of the group"), stored last.
        served_new = self._serve(fresh, gb, mode)
        served_old = self._serve(list(runs), gb, mode)
        for i in range(self.t):
            budget[i] -= offered[i] - gb[i]
        return _merge(served_old + served_new)

    def _serve(
        self, runs: list[tuple[int, int]], gb: list[int], mode: Mode
    ) -> list[tuple[int, int]]:
        """Lines 28-31 over runs of identical controllers, many siblings per step."""
        out: list[tuple[int, int]] = []
        for count, csid in runs:
            d = self.deficit(csid, mode)
            left = count
            while left:
                o = tuple(min(x, b) for x, b in zip(d, gb))
                nsid, u = self.topup(csid, o, mode)
                # How many consecutive siblings get this same offer (so the same result)?
                j = left
                for i in range(self.t):
                    if u[i]:
                        j = min(j, (gb[i] - d[i]) // u[i] + 1 if o[i] == d[i] else 1)
                out.append((j, nsid))
                for i in range(self.t):
                    gb[i] -= j * u[i]
                left -= j
        return out

    def shortfall(self, counts: Vec) -> str | None:
        """The MIN check (line 4): None when met, else which group lacks which type."""
        need = self.rqt[self.spec.root][Mode.MIN]
        short = [i for i in range(self.t) if counts[i] < need[i]]
        if not short:
            return None
        i = short[0]
        t = self.types[i]
        where, want, have = self._walk_short(self.spec.root, i, counts[i])
        msg = f"{where} ({t}) needs {want} {t}, {have} available"
        msg += f" (the hierarchy needs at least {need[i]} {t}, {counts[i]} given)"
        if len(short) > 1:
            msg += "; also short of " + ", ".join(self.types[j] for j in short[1:])
        return msg

    def _walk_short(self, ctype: str, i: int, left: int) -> tuple[str, int, int]:
        # Replays the MIN pass for type i alone, in group order, to the first group it starves.
        for g in self.spec.controllers[ctype].groups:
            if g.kind == "agent":
                if self.tindex[g.of] == i:
                    if left < g.min:
                        return f"{ctype}.groups[{g.index}]", g.min, left
                    left -= g.min
                continue
            per = self.rqt[g.of][Mode.MIN][i]
            if per == 0:
                continue
            if left >= g.min * per:
                left -= g.min * per
                continue
            return self._walk_short(g.of, i, left - (left // per) * per)
        raise AssertionError("minimum check and walk disagree")  # pragma: no cover

    def build(self, sid: int, path: str) -> ControllerNode:
        """Materialize state ``sid`` as a node tree rooted at ``path`` (ids not yet assigned)."""
        ctype, groups = self.states[sid]
        out = []
        for g, gs in zip(self.spec.controllers[ctype].groups, groups):
            if g.kind == "agent":
                out.append(GroupNode(g.index, g.of, "agent", g.min, g.pref, g.max, gs, ()))
                continue
            kids: list[ControllerNode] = []
            for count, csid in gs:
                for _ in range(count):
                    kids.append(self.build(csid, child_path(path, g.index, len(kids))))
            out.append(
                GroupNode(g.index, g.of, "controller", g.min, g.pref, g.max, len(kids),
                          tuple(kids))
            )  # fmt: skip
        return ControllerNode(ctype, path, tuple(out))


def _merge(runs: list[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    out: list[tuple[int, int]] = []
    for count, sid in runs:
        if out and out[-1][1] == sid:
            out[-1] = (out[-1][0] + count, sid)
        elif count:
            out.append((count, sid))
    return tuple(out)


def scale(spec: HierarchySpec, counts: Mapping[str, int]) -> ScaledHierarchy:
    """Scale ``spec`` to the available agents (Algorithm 1); ids are placed later by :func:`assign`.

    Args:
        spec: the hierarchy.
        counts: available agents per agent type; missing types count as 0.

    Raises:
        UnknownAgentType: ``counts`` names a type the spec does not use.
        InsufficientAgents: the minimums cannot be met (message names the group and type).
    """
    s = _Scaler(spec)
    for t, n in counts.items():
        if t not in s.tindex:
            raise UnknownAgentType(
                f"unknown agent type {t!r} (the hierarchy uses: {', '.join(s.types)})"
            )
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ValueError(f"count of {t!r} must be a non-negative integer, got {n!r}")
    have = tuple(int(counts.get(t, 0)) for t in s.types)
    problem = s.shortfall(have)
    if problem:
        raise InsufficientAgents(problem)
    sid = s.fill_min(spec.root)
    left = [h - r for h, r in zip(have, s.rqt[spec.root][Mode.MIN])]
    for mode in (Mode.PREF, Mode.MAX):
        offer = tuple(min(d, x) for d, x in zip(s.deficit(sid, mode), left))
        sid, used = s.topup(sid, offer, mode)
        left = [x - u for x, u in zip(left, used)]
    with _no_gc():
        root = s.build(sid, "0")
    allocated = {t: h - x for t, h, x in zip(s.types, have, left)}
    return ScaledHierarchy(root, allocated, dict(zip(s.types, left)), spec)


# ----------------------------------------------------------------------------- assignment


def assign(
    scaled: ScaledHierarchy,
    ids_by_type: Mapping[str, Sequence[str]],
    previous: ScaledHierarchy | None = None,
) -> ScaledHierarchy:
    """Put agent ids into the individual groups of ``scaled``.

    With ``previous``, every agent that is still available keeps its slot (same controller path,
    same group) as far as the slot still exists and has room; the rest fill the free places in
    the order given. Ids beyond what the hierarchy holds stay unallocated.

    Raises:
        UnknownAgentType: a type the hierarchy does not use.
        ValueError: fewer ids than allocated for a type, or an id given twice.
    """
    with _no_gc():
        return _assign(scaled, ids_by_type, previous)


def _assign(
    scaled: ScaledHierarchy,
    ids_by_type: Mapping[str, Sequence[str]],
    previous: ScaledHierarchy | None,
) -> ScaledHierarchy:
    known = set(scaled.allocated) | set(scaled.unallocated)
    seen: set[str] = set()
    avail: dict[str, set[str]] = {}
    for t, ids in ids_by_type.items():
        if t not in known:
            raise UnknownAgentType(
                f"unknown agent type {t!r} (the hierarchy uses: {sorted(known)})"
            )
        for aid in ids:
            if not isinstance(aid, str) or not aid:
                raise ValueError(f"agent ids must be non-empty strings, got {aid!r}")
            if aid in seen:
                raise ValueError(f"agent id {aid!r} given twice")
            seen.add(aid)
        avail[t] = set(ids)
    for t, n in scaled.allocated.items():
        if len(avail.get(t, ())) < n:
            raise ValueError(f"{n} {t} allocated but only {len(avail.get(t, ()))} ids given")

    slots = [
        (node.path, g.index, g.of, g.size)
        for node in scaled.root.walk()
        for g in node.groups
        if g.kind == "agent"
    ]
    before: dict[tuple[str, int], tuple[str, tuple[str, ...]]] = {}
    if previous is not None:
        for node in previous.root.walk():
            for g in node.groups:
                if g.kind == "agent":
                    before[(node.path, g.index)] = (g.of, g.members)
    placed: set[str] = set()
    fills: dict[tuple[str, int], list[str]] = {}
    for path, gi, t, size in slots:  # stay where you were
        keep: list[str] = []
        of, old = before.get((path, gi), (t, ()))
        if of == t:
            pool = avail.get(t, set())
            for aid in old:
                if len(keep) == size:
                    break
                if aid in pool and aid not in placed:
                    keep.append(aid)
                    placed.add(aid)
        fills[(path, gi)] = keep
    queues = {t: iter([a for a in ids if a not in placed]) for t, ids in ids_by_type.items()}
    for path, gi, t, size in slots:  # newcomers and the displaced fill the gaps, in order
        keep = fills[(path, gi)]
        q = queues.get(t)
        while len(keep) < size and q is not None:
            nxt = next(q, None)
            if nxt is None:
                break
            keep.append(nxt)
    root = _with_members(scaled.root, fills)
    unallocated = {t: len(avail.get(t, ())) - n for t, n in scaled.allocated.items()}
    return ScaledHierarchy(root, dict(scaled.allocated), unallocated, scaled.spec)


def _with_members(
    node: ControllerNode, fills: Mapping[tuple[str, int], list[str]]
) -> ControllerNode:
    groups = []
    for g in node.groups:
        if g.kind == "agent":
            members: tuple[Any, ...] = tuple(fills[(node.path, g.index)])
        else:
            members = tuple(_with_members(m, fills) for m in g.members)
        groups.append(GroupNode(g.index, g.of, g.kind, g.min, g.pref, g.max, g.size, members))
    return ControllerNode(node.type, node.path, tuple(groups))
