"""Hierarchy spec: controller types with ordered groups and min / preferred / max counts, in TOML.

A spec names the controller type at the top (``root``) and, for every controller type, its ordered
groups. Each group is homogeneous: its ``of`` is either another controller type (a key of
``[controllers]``) or an individual agent type (any other name). Example::

    root = "Locating"
    [controllers.Locating]
    groups = [ { of = "Mining", min = 1, pref = 1, max = 1 },
               { of = "spotter", min = 1, pref = 3, max = 4 } ]

Group order matters twice: it is the index that hierarchy-context targets use (``1[*]`` is group 1)
and the order in which the scaler hands agents out.
"""

from __future__ import annotations

import enum
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

__all__ = [
    "ControllerSpec",
    "GroupKind",
    "GroupSpec",
    "HierarchySpec",
    "Mode",
    "SpecError",
    "load_spec",
    "parse_spec",
]

GroupKind = Literal["agent", "controller"]

# Names end up in controller ids ("Mining@0/0/0") and agent ids ("infantry-3"), so '@', '/', ','
# and brackets are kept out of them; 64 characters is plenty for a type name.
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]{0,63}")
_TOP_KEYS = frozenset({"root", "controllers"})
_CONTROLLER_KEYS = frozenset({"groups"})
_GROUP_KEYS = ("of", "min", "pref", "max")


class SpecError(ValueError):
    """A hierarchy spec that cannot be used; the message names the offending entry."""


class Mode(enum.IntEnum):
    """The three constraint modes of the scaler, in the order its passes run."""

    MIN = 0
    """Minimum: a controller cannot exist with fewer."""
    PREF = 1
    """Preferred: what the trainer designed the behavior for."""
    MAX = 2
    """Maximum: a group never holds more."""


@dataclass(frozen=True, slots=True)
class GroupSpec:
    """One homogeneous group of a controller type."""

    index: int  # position in the controller's groups: what `subpath` group numbers refer to
    of: str  # agent type or controller type held by the group
    kind: GroupKind  # "controller" when `of` is a controller type, else "agent"
    min: int  # fewest members the controller can run with
    pref: int  # members the behavior was trained for
    max: int  # most members the group accepts

    def count(self, mode: Mode) -> int:
        """The member count this group asks for in ``mode``."""
        return (self.min, self.pref, self.max)[mode]


@dataclass(frozen=True, slots=True)
class ControllerSpec:
    """A controller type: a name and its ordered groups."""

    name: str  # controller type name, the key under [controllers]
    groups: tuple[GroupSpec, ...]  # ordered; never empty


@dataclass(frozen=True, slots=True)
class HierarchySpec:
    """A validated hierarchy: the top controller type and every controller type below it."""

    root: str  # controller type at the top of the hierarchy (one instance of it is created)
    controllers: Mapping[str, ControllerSpec]  # read-only by convention; keyed by type name

    @property
    def agent_types(self) -> tuple[str, ...]:
        """Individual agent types in order of first appearance, depth first from the root."""
        seen: dict[str, None] = {}
        visited: set[str] = set()

        def walk(name: str) -> None:  # depth is bounded by the (acyclic) number of types
            visited.add(name)
            for g in self.controllers[name].groups:
                if g.kind == "agent":
                    seen.setdefault(g.of, None)
                elif g.of not in visited:
                    walk(g.of)

        walk(self.root)
        return tuple(seen)

    @property
    def controller_order(self) -> tuple[str, ...]:
        """Controller types in depth-first order of first appearance from the root."""
        order: dict[str, None] = {}
        stack = [self.root]
        while stack:
            name = stack.pop()
            if name in order:
                continue
            order[name] = None
            children = [g.of for g in self.controllers[name].groups if g.kind == "controller"]
            stack.extend(reversed(children))
        return tuple(order)

    def controller(self, name: str) -> ControllerSpec:
        """The controller type ``name``; raises :class:`SpecError` when the spec has none."""
        try:
            return self.controllers[name]
        except KeyError:
            raise SpecError(f"unknown controller type {name!r}") from None


def load_spec(path: str | Path) -> HierarchySpec:
    """Read and validate a hierarchy spec from a TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise SpecError(f"{p}: not UTF-8 text") from exc
    return parse_spec(text, source=str(p))


def parse_spec(text: str, *, source: str = "<spec>") -> HierarchySpec:
    """Parse and validate a hierarchy spec from TOML text; ``source`` prefixes error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: invalid TOML: {exc}") from exc
    try:
        return spec_from_mapping(data)
    except SpecError as exc:
        raise SpecError(f"{source}: {exc}") from None


def spec_from_mapping(data: Mapping[str, Any]) -> HierarchySpec:
    """Validate an already decoded spec (the TOML document as a mapping)."""
    _reject_unknown(data, _TOP_KEYS, "top level")
    if "root" not in data:
        raise SpecError("missing 'root' (the controller type at the top)")
    root = data["root"]
    if not isinstance(root, str):
        raise SpecError("root: must be a string naming a controller type")
    raw = data.get("controllers")
    if not isinstance(raw, Mapping) or not raw:
        raise SpecError("missing [controllers] table (at least one controller type)")
    for name in raw:
        _check_name(name, f"controllers.{name}")
    if root not in raw:
        raise SpecError(f"root: unknown controller type {root!r} (known: {', '.join(sorted(raw))})")
    controllers = {name: _controller(name, body, raw) for name, body in raw.items()}
    _check_cycles(root, controllers)
    spec = HierarchySpec(root=root, controllers=controllers)
    reachable = set(spec.controller_order)
    for name in controllers:
        if name not in reachable:
            raise SpecError(f"controllers.{name}: not reachable from root {root!r}")
    return spec


def _controller(name: str, body: Any, raw: Mapping[str, Any]) -> ControllerSpec:
    where = f"controllers.{name}"
    if not isinstance(body, Mapping):
        raise SpecError(f"{where}: must be a table with 'groups'")
    _reject_unknown(body, _CONTROLLER_KEYS, where)
    groups = body.get("groups")
    if not isinstance(groups, list) or not groups:
        raise SpecError(f"{where}.groups: must be a non-empty array of groups")
    return ControllerSpec(name, tuple(_group(where, i, g, raw) for i, g in enumerate(groups)))


def _group(where: str, index: int, g: Any, raw: Mapping[str, Any]) -> GroupSpec:
    at = f"{where}.groups[{index}]"
    if not isinstance(g, Mapping):
        raise SpecError(f"{at}: must be a table {{ of, min, pref, max }}")
    _reject_unknown(g, frozenset(_GROUP_KEYS), at)
    for key in _GROUP_KEYS:
        if key not in g:
            raise SpecError(f"{at}: missing '{key}'")
    of = g["of"]
    if not isinstance(of, str):
        raise SpecError(f"{at}: 'of' must be a string (agent type or controller type)")
    _check_name(of, at)
    counts = []
    for key in ("min", "pref", "max"):
        v = g[key]
        # bool is an int subclass; `min = true` is a mistake, not a 1.
        if not isinstance(v, int) or isinstance(v, bool):
            raise SpecError(f"{at}: {key} must be an integer, got {v!r}")
        if v < 0:
            raise SpecError(f"{at}: {key} must be >= 0, got {v}")
        counts.append(v)
    lo, pref, hi = counts
    if lo > pref:
        raise SpecError(f"{at}: min {lo} > pref {pref}")
    if pref > hi:
        raise SpecError(f"{at}: pref {pref} > max {hi}")
    if hi == 0:
        raise SpecError(f"{at}: max is 0, the group could never hold anything")
    kind: GroupKind = "controller" if of in raw else "agent"
    return GroupSpec(index=index, of=of, kind=kind, min=lo, pref=pref, max=hi)


def _check_cycles(root: str, controllers: Mapping[str, ControllerSpec]) -> None:
    # Iterative DFS with colours; a grey node met again closes a cycle. Every controller is a
    # start point so a cycle off the root's path is reported as a cycle, not as "unreachable".
    colour: dict[str, int] = {}
    for start in (root, *controllers):
        if colour.get(start):
            continue
        path = [start]
        colour[start] = 1
        stack = [iter(g.of for g in controllers[start].groups if g.kind == "controller")]
        while stack:
            child = next(stack[-1], None)
            if child is None:
                colour[path.pop()] = 2
                stack.pop()
                continue
            state = colour.get(child, 0)
            if state == 1:
                loop = [*path[path.index(child) :], child]
                raise SpecError(f"controllers.{child}: contains itself ({' -> '.join(loop)})")
            if state == 0:
                colour[child] = 1
                path.append(child)
                kids = controllers[child].groups
                stack.append(iter(g.of for g in kids if g.kind == "controller"))


def _reject_unknown(table: Mapping[str, Any], allowed: frozenset[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        names = ", ".join(repr(k) for k in unknown)
        raise SpecError(f"{where}: unknown key {names} (allowed: {', '.join(sorted(allowed))})")


def _check_name(name: str, where: str) -> None:
    if not _NAME.fullmatch(name):
        raise SpecError(
            f"{where}: bad type name {name!r} (letters, digits, '_' or '-', starting with a letter)"
        )
