"""Targets with hierarchy context: the paper's ``level`` + ``subpath`` grammar and its resolution.

A target "some agents elsewhere in my hierarchy" is a *level* (0 = my immediate parent controller,
k = its k-th ancestor) and a *subpath* under that controller::

    subpath = item ("," item)*
    item    = group "[" agent (":" subpath)? "]"
    group, agent = non-negative integer | "*"

``1[*]`` is every member of group 1; ``0[*:1[*]]`` is, for every controller in group 0, every member
of its group 1; ``0[2],1[*]`` is member 2 of group 0 plus all of group 1. A selected controller
with no nested subpath stands for itself (its id is in the result).

The hierarchy arrives as the NODE dict the host publishes (the shape of ``swarm scale --json``)::

    {"type": str, "path": "0/1/2", "groups": [{"index": i, "of": str, "kind": "agent"|"controller",
      "min": m, "pref": p, "max": x, "members": [agent id str | NODE, ...]}, ...]}

The root's path is ``"0"``; member ``k`` of group ``g`` of a controller at path ``P`` has path
``f"{P}/{g}/{k}"``; a controller's id is ``f"{type}@{path}"`` (:func:`controller_id`).
This module is on the agent side and imports nothing from the host.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "MAX_DEPTH",
    "MAX_MEMBERS",
    "HierarchyError",
    "HierarchyView",
    "Item",
    "Subpath",
    "SubpathError",
    "child_path",
    "controller_id",
    "format_subpath",
    "iter_nodes",
    "parse_subpath",
    "resolve",
    "resolve_all",
    "validate_node",
]

MAX_DEPTH = 64  # controller nesting accepted from the wire; real hierarchies are 3-6 deep
MAX_MEMBERS = 2_000_000  # agents + controllers accepted from the wire in one hierarchy
_MAX_ID = 256  # longest agent id accepted
_MAX_TEXT = 4096  # longest subpath text accepted
_MAX_NEST = 32  # deepest subpath nesting accepted
_MAX_DIGITS = 9  # indices above 10^9 cannot exist in a hierarchy that fits in memory
_NODE_KEYS = frozenset({"type", "path", "groups"})
_GROUP_KEYS = frozenset({"index", "of", "kind", "min", "pref", "max", "members"})


# ----------------------------------------------------------------------------- subpath grammar


class SubpathError(ValueError):
    """A subpath string that does not parse; ``position`` is the 0-based offending offset."""

    def __init__(self, message: str, text: str, position: int) -> None:
        super().__init__(f"{message} at position {position}\n{text}\n{' ' * position}^")
        self.position = position


@dataclass(frozen=True, slots=True)
class Item:
    """``group[agent(:sub)]``; ``None`` stands for the wildcard ``*``."""

    group: int | None  # group index under the controller, None = every group
    agent: int | None  # member index within the group, None = every member
    sub: Subpath | None = None  # nested selection under a selected controller


@dataclass(frozen=True, slots=True)
class Subpath:
    """A comma-separated list of items, evaluated left to right."""

    items: tuple[Item, ...]  # never empty


_MAX_CACHED = 256  # target resolutions kept per view (the fleet's behaviors use a handful)


@functools.lru_cache(maxsize=1024)
def parse_subpath(text: str) -> Subpath:
    """Parse ``text`` (no whitespace) into a :class:`Subpath`; raises :class:`SubpathError`."""
    if not isinstance(text, str):
        raise TypeError("subpath must be a str")
    if len(text) > _MAX_TEXT:
        raise SubpathError(f"subpath longer than {_MAX_TEXT} characters", text[:40], 40)
    parser = _Parser(text)
    sp = parser.subpath(0)
    if parser.pos != len(text):
        parser.fail("expected ',' or end of subpath")
    return sp


def format_subpath(sp: Subpath) -> str:
    """Canonical text of ``sp``: ``parse_subpath(format_subpath(sp)) == sp``."""
    return ",".join(_format_item(it) for it in sp.items)


def _format_item(it: Item) -> str:
    g = "*" if it.group is None else str(it.group)
    a = "*" if it.agent is None else str(it.agent)
    sub = "" if it.sub is None else ":" + format_subpath(it.sub)
    return f"{g}[{a}{sub}]"


class _Parser:
    """Recursive descent over the grammar; ``pos`` is the next unread character."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.pos = 0

    def fail(self, message: str) -> None:
        raise SubpathError(message, self.text, self.pos)

    def peek(self) -> str:
        return self.text[self.pos] if self.pos < len(self.text) else ""

    def expect(self, ch: str) -> None:
        if self.peek() != ch:
            self.fail(f"expected {ch!r}")
        self.pos += 1

    def subpath(self, depth: int) -> Subpath:
        if depth > _MAX_NEST:
            self.fail(f"subpath nested deeper than {_MAX_NEST}")
        items = [self.item(depth)]
        while self.peek() == ",":
            self.pos += 1
            items.append(self.item(depth))
        return Subpath(tuple(items))

    def item(self, depth: int) -> Item:
        group = self.index("group number or '*'")
        self.expect("[")
        agent = self.index("member number or '*'")
        sub = None
        if self.peek() == ":":
            self.pos += 1
            sub = self.subpath(depth + 1)
        self.expect("]")
        return Item(group, agent, sub)

    def index(self, what: str) -> int | None:
        if self.peek() == "*":
            self.pos += 1
            return None
        start = self.pos
        while self.peek().isdigit() and self.peek().isascii():
            self.pos += 1
        if self.pos == start:
            self.fail(f"expected {what}")
        if self.pos - start > _MAX_DIGITS:
            self.pos = start
            self.fail(f"index longer than {_MAX_DIGITS} digits")
        return int(self.text[start : self.pos])


# ----------------------------------------------------------------------------- the NODE dict


class HierarchyError(ValueError):
    """A hierarchy NODE dict that does not have the published shape."""


def controller_id(ctype: str, path: str) -> str:
    """The stable id of the controller of type ``ctype`` at ``path``."""
    return f"{ctype}@{path}"


def child_path(parent: str, group: int, member: int) -> str:
    """Path of member ``member`` of group ``group`` under the controller at ``parent``."""
    return f"{parent}/{group}/{member}"


def iter_nodes(node: Mapping[str, Any]) -> Iterator[Mapping[str, Any]]:
    """Every controller NODE under (and including) ``node``, depth first, pre-order."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        kids = [m for g in n["groups"] if g["kind"] == "controller" for m in g["members"]]
        stack.extend(reversed(kids))


def validate_node(
    node: Any, *, root_path: str = "0", max_members: int = MAX_MEMBERS
) -> tuple[int, int]:
    """Check a NODE dict's shape, ranges, paths and id uniqueness; returns (controllers, agents).

    Raises:
        HierarchyError: naming the path of the offending entry.
    """
    seen: set[str] = set()
    n_ctrl = n_agents = 0
    stack: list[tuple[Any, str, int]] = [(node, root_path, 0)]
    while stack:
        n, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise HierarchyError(f"{path}: hierarchy deeper than {MAX_DEPTH}")
        if not isinstance(n, dict):
            raise HierarchyError(f"{path}: a controller node must be a map")
        if set(n) != _NODE_KEYS:
            raise HierarchyError(f"{path}: node keys must be {sorted(_NODE_KEYS)}, got {sorted(n)}")
        ctype, groups = n["type"], n["groups"]
        if not _is_name(ctype):
            raise HierarchyError(f"{path}: bad controller type {ctype!r}")
        if n["path"] != path:
            raise HierarchyError(f"{path}: node says path {n['path']!r}")
        if not isinstance(groups, list) or not groups:
            raise HierarchyError(f"{path}: groups must be a non-empty list")
        cid = controller_id(ctype, path)
        if cid in seen:
            raise HierarchyError(f"{path}: duplicate id {cid!r}")
        seen.add(cid)
        n_ctrl += 1
        for gi, g in enumerate(groups):
            kids = _check_group(g, gi, path)
            n_members = len(kids)
            if g["kind"] == "agent":
                for aid in kids:
                    if not isinstance(aid, str) or not 0 < len(aid) <= _MAX_ID:
                        raise HierarchyError(f"{path}/{gi}: bad agent id {aid!r:.40}")
                    if aid in seen:
                        raise HierarchyError(f"{path}/{gi}: duplicate id {aid!r}")
                    seen.add(aid)
                n_agents += n_members
            else:
                for k in range(n_members - 1, -1, -1):
                    kid = kids[k]
                    if isinstance(kid, dict) and kid.get("type") != g["of"]:
                        raise HierarchyError(
                            f"{path}/{gi}/{k}: type {kid.get('type')!r} in a group of {g['of']!r}"
                        )
                    stack.append((kid, child_path(path, gi, k), depth + 1))
            if n_ctrl + n_agents + len(stack) > max_members:
                raise HierarchyError(f"hierarchy larger than {max_members} members")
    return n_ctrl, n_agents


def _check_group(g: Any, gi: int, path: str) -> list[Any]:
    at = f"{path}/{gi}"
    if not isinstance(g, dict) or set(g) != _GROUP_KEYS:
        raise HierarchyError(f"{at}: group must be a map with keys {sorted(_GROUP_KEYS)}")
    if g["index"] != gi or isinstance(g["index"], bool):
        raise HierarchyError(f"{at}: group index {g['index']!r} out of order")
    if g["kind"] not in ("agent", "controller"):
        raise HierarchyError(f"{at}: kind must be 'agent' or 'controller'")
    if not _is_name(g["of"]):
        raise HierarchyError(f"{at}: bad type {g['of']!r}")
    lo, pref, hi = g["min"], g["pref"], g["max"]
    for v in (lo, pref, hi):
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= MAX_MEMBERS:
            raise HierarchyError(f"{at}: counts must be integers in [0, {MAX_MEMBERS}]")
    if not lo <= pref <= hi or hi == 0:
        raise HierarchyError(f"{at}: need min <= pref <= max and max > 0")
    members = g["members"]
    if not isinstance(members, list):
        raise HierarchyError(f"{at}: members must be a list")
    if not lo <= len(members) <= hi:
        raise HierarchyError(f"{at}: {len(members)} members outside [{lo}, {hi}]")
    return members


def _is_name(v: Any) -> bool:
    return isinstance(v, str) and 0 < len(v) <= 64 and all(c not in "@/,[]:*" for c in v)


# ----------------------------------------------------------------------------- resolution


class HierarchyView:
    """An indexed, read-only hierarchy: where every member sits, and cached target resolution."""

    __slots__ = ("_all_cache", "_groups", "_kinds", "_parent", "_sel_cache", "_types", "root_id")

    def __init__(self, node: Mapping[str, Any], *, validate: bool = True) -> None:
        """Index ``node`` (the published NODE dict); ``validate=False`` only for trusted input."""
        if validate:
            validate_node(node)
        # member id -> (parent controller id, group index, member index)
        self._parent: dict[str, tuple[str, int, int]] = {}
        self._groups: dict[str, tuple[tuple[str, ...], ...]] = {}  # controller -> member ids
        self._kinds: dict[str, tuple[bool, ...]] = {}  # controller -> group is a controller group
        self._types: dict[str, str] = {}  # controller id -> controller type
        self._sel_cache: dict[tuple[str, Subpath], tuple[str, ...]] = {}
        self._all_cache: dict[tuple[int, Subpath], dict[str, tuple[str, ...]]] = {}
        self.root_id = controller_id(node["type"], node["path"])
        for n in iter_nodes(node):
            cid = controller_id(n["type"], n["path"])
            self._types[cid] = n["type"]
            groups, kinds = [], []
            for gi, g in enumerate(n["groups"]):
                is_ctrl = g["kind"] == "controller"
                if is_ctrl:
                    ids = tuple(controller_id(m["type"], m["path"]) for m in g["members"])
                else:
                    ids = tuple(g["members"])
                for k, mid in enumerate(ids):
                    self._parent[mid] = (cid, gi, k)
                groups.append(ids)
                kinds.append(is_ctrl)
            self._groups[cid] = tuple(groups)
            self._kinds[cid] = tuple(kinds)

    @property
    def controllers(self) -> tuple[str, ...]:
        """Every controller id, root first, depth first."""
        return tuple(self._types)

    @property
    def agents(self) -> tuple[str, ...]:
        """Every individual agent id, depth first."""
        return tuple(m for m in self._parent if m not in self._types)

    def __contains__(self, member_id: object) -> bool:
        return member_id in self._parent or member_id == self.root_id

    def position(self, member_id: str) -> tuple[str, int, int] | None:
        """(parent controller id, group index, member index), or None for the root."""
        if member_id == self.root_id:
            return None
        try:
            return self._parent[member_id]
        except KeyError:
            raise KeyError(f"{member_id!r} is not in this hierarchy") from None

    def controller_type(self, cid: str) -> str:
        """The type of controller ``cid``."""
        return self._types[cid]

    def members(self, cid: str, group: int) -> tuple[str, ...]:
        """Member ids of group ``group`` of controller ``cid``."""
        return self._groups[cid][group]

    def ancestor(self, member_id: str, level: int) -> str | None:
        """Controller at ``level`` above ``member_id`` (0 = parent), or None past the top."""
        if level < 0:
            raise ValueError(f"level must be >= 0, got {level}")
        pos = self.position(member_id)
        for _ in range(level):
            if pos is None:
                return None
            pos = self._parent.get(pos[0])
        return None if pos is None else pos[0]

    def select(self, cid: str, subpath: Subpath) -> tuple[str, ...]:
        """Ids that ``subpath`` selects under controller ``cid`` (deduplicated, in order)."""
        key = (cid, subpath)
        hit = self._sel_cache.get(key)
        if hit is None:
            if len(self._sel_cache) >= _MAX_CACHED:  # subpaths come from commands (network)
                self._sel_cache.clear()
            out: dict[str, None] = {}
            self._select_into(cid, subpath, out)
            hit = self._sel_cache[key] = tuple(out)
        return hit

    def _select_into(self, cid: str, sp: Subpath, out: dict[str, None]) -> None:
        groups, kinds = self._groups[cid], self._kinds[cid]
        for it in sp.items:
            if it.group is None:
                gis: range | tuple[int, ...] = range(len(groups))
            else:
                gis = (it.group,) if it.group < len(groups) else ()
            for gi in gis:
                ids = groups[gi]
                if it.agent is not None:
                    ids = ids[it.agent : it.agent + 1]
                if it.sub is None:
                    out.update(dict.fromkeys(ids))
                elif kinds[gi]:
                    for kid in ids:
                        self._select_into(kid, it.sub, out)
                # An agent has nothing under it, so a nested subpath on an agent selects nothing.


def _as_subpath(subpath: Subpath | str) -> Subpath:
    return parse_subpath(subpath) if isinstance(subpath, str) else subpath


def resolve(
    view: HierarchyView, member_id: str, level: int, subpath: Subpath | str
) -> tuple[str, ...]:
    """Ids the target (``level``, ``subpath``) names for ``member_id``, without itself.

    ``member_id`` may be an agent or a controller. Past the top of the hierarchy the result is
    empty (a target that names nobody), as is a subpath whose indices do not exist.

    Raises:
        KeyError: ``member_id`` is not in the hierarchy.
    """
    sp = _as_subpath(subpath)
    anchor = view.ancestor(member_id, level)
    if anchor is None:
        return ()
    sel = view.select(anchor, sp)
    return tuple(m for m in sel if m != member_id) if member_id in sel else sel


def resolve_all(
    view: HierarchyView, level: int, subpath: Subpath | str
) -> dict[str, tuple[str, ...]]:
    """:func:`resolve` for every agent and controller at once, cached on ``view``.

    Members that share an anchor controller share one selection; only members that select
    themselves get a tuple of their own. The returned dict is shared: do not mutate it.
    """
    sp = _as_subpath(subpath)
    key = (level, sp)
    hit = view._all_cache.get(key)
    if hit is not None:
        return hit
    if level < 0:
        raise ValueError(f"level must be >= 0, got {level}")
    # Walk up `level` times for all members at once: anchor of a member = anchor-1 of its parent.
    anchor: dict[str, str | None] = {m: p[0] for m, p in view._parent.items()}
    anchor[view.root_id] = None
    for _ in range(level):
        up: dict[str, str | None] = {c: p[0] for c, p in view._parent.items() if c in view._types}
        anchor = {m: (None if a is None else up.get(a)) for m, a in anchor.items()}
    out: dict[str, tuple[str, ...]] = {}
    sets: dict[str, frozenset[str]] = {}
    for m, a in anchor.items():
        if a is None:
            out[m] = ()
            continue
        sel = view.select(a, sp)
        members = sets.get(a)
        if members is None:
            members = sets[a] = frozenset(sel)
        out[m] = tuple(x for x in sel if x != m) if m in members else sel
    if len(view._all_cache) >= _MAX_CACHED:  # subpaths come from commands (network)
        view._all_cache.clear()
    view._all_cache[key] = out
    return out
