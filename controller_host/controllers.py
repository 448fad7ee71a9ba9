"""Controller agents: joint behaviors, group features and composite features.

A controller is an agent of the same engine: a :class:`ControllerContext` holds every controller
of one type (rows), a :class:`ControllerRegistry` gives them their vocabulary, and a plain
:class:`~swarm_agent.engine.Runner` steps them. What differs is the vocabulary:

* **joint behaviors** (atomic behaviors of a controller): on entry, send each subordinate group
  the behavior chosen for it, once; then the subordinates run on their own. They are data in the
  library (kind ``joint``), so a trainer defines them without code.
* **group features** (``Group``): an aggregator over one subordinate group's feature, flag
  (``@done``, ``@failed``) or current behavior (``@behavior``);
* **composite features** (``Composite``): an aggregator over several of the controller's own
  features (group features or other composites).

Subordinates are reached through a :class:`Subordinates` source per group: a runner in batch
mode, the latest agent states in the distributed host.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from swarm_agent import accel
from swarm_agent.context import BatchContext
from swarm_agent.errors import HFAError, RegistryError
from swarm_agent.exports import sub_feature
from swarm_agent.hfa import FeatureSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.registry import AtomicBehavior, Registry
from swarm_agent.targets import Scalar, TargetRef, TargetValues

__all__ = [
    "AGGREGATORS",
    "CONTROLLER_BASE",
    "JOINT_SCHEMA",
    "ControllerContext",
    "ControllerRegistry",
    "JointBehavior",
    "JointGroup",
    "Subordinates",
    "aggregate",
    "composite_feature",
    "controller_library",
    "group_feature",
    "joint_validator",
]

JOINT_SCHEMA = "hitab-swarm/joint"
AGGREGATORS = ("any", "all", "count", "fraction", "min", "max", "mean", "sum")
_AGG_CODE = {a: i for i, a in enumerate(AGGREGATORS)}  # the kernel's aggregator codes
_K = accel.KernelSet("controller_host.controller_kernels")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.:-]{0,63}$")


# -- aggregation ------------------------------------------------------------------------------
def aggregate(values: np.ndarray, seg: np.ndarray, n: int, agg: str) -> np.ndarray:
    """Reduce ``values`` by segment ``seg`` (in [0, n)) with aggregator ``agg``; empty -> 0."""
    if agg not in AGGREGATORS:
        raise HFAError(f"unknown aggregator {agg!r} (known: {', '.join(AGGREGATORS)})")
    out = np.empty(n)
    seg = np.asarray(seg, dtype=np.int64)
    _K.aggregate(np.asarray(values, dtype=np.float64), seg, _AGG_CODE[agg], out)
    return out


# -- subordinates -----------------------------------------------------------------------------
class Subordinates(Protocol):
    """What a controller group sees of its members (rows of some runner or of the network)."""

    def feature(self, rows: np.ndarray, spec: FeatureSpec) -> np.ndarray:
        """Value of the members' feature ``spec`` (flags and ``@behavior`` included)."""
        ...

    def command(self, rows: np.ndarray, behavior: str, bindings: Mapping[str, TargetRef]) -> None:
        """Make members ``rows`` run ``behavior`` with ``bindings``."""
        ...


class ControllerContext(BatchContext):
    """Every controller of one type, with its groups' membership.

    Args:
        ids: controller ids (rows).
        ctype: controller type name.
        n_groups: number of groups of this controller type.
        sources: per group, how to reach its members.
        members: per controller row, per group, the members' rows in that group's source.
        seed: run seed.
    """

    def __init__(
        self,
        ids: Sequence[str],
        ctype: str,
        sources: Sequence[Subordinates],
        members: Sequence[Sequence[Sequence[int]]],
        *,
        seed: int,
        uid: np.ndarray | None = None,
    ) -> None:
        super().__init__(len(ids), seed=seed, uid=uid)
        self.ids = list(ids)
        self.ctype = ctype
        self.sources = list(sources)
        self.set_members(members)

    def set_members(self, members: Sequence[Sequence[Sequence[int]]]) -> None:
        """Install membership: ``members[c][g]`` are controller c's rows in group g's source."""
        g_count = len(self.sources)
        self._rows: list[np.ndarray] = []
        self._off: list[np.ndarray] = []
        for g in range(g_count):
            lens = [len(members[c][g]) for c in range(self.n)]
            flat = [r for c in range(self.n) for r in members[c][g]]
            self._rows.append(np.asarray(flat, dtype=np.int64))
            self._off.append(np.concatenate(([0], np.cumsum(lens))).astype(np.int64))
        #: group -> (the idx array asked, rows, seg) of the last call for every controller
        self._every: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def member_rows(self, idx: np.ndarray, group: int) -> tuple[np.ndarray, np.ndarray]:
        """(member rows, position in ``idx`` of their controller) for controllers ``idx``.

        For every controller (``idx`` an arange over the rows, as the engine's per-tick caches
        ask: the shared read-only ``engine.everyone``) the answer is fixed until
        :meth:`set_members`: it is kept, read-only, and served again for the same ``idx``
        object (a group feature asks once a tick).
        """
        e = self._every.get(group)
        if e is not None and e[0] is idx:
            return e[1], e[2]
        if not 0 <= group < len(self.sources):
            raise HFAError(f"{self.ctype} has no group {group} (it has {len(self.sources)})")
        rows, seg = self._member_rows(idx, group)
        if (
            isinstance(idx, np.ndarray)
            and not idx.flags.writeable
            and len(idx) == self.n
            and idx.dtype == np.int64
            and bool((idx == np.arange(self.n)).all())
        ):
            rows.flags.writeable = False
            seg.flags.writeable = False
            self._every[group] = (idx, rows, seg)
        return rows, seg

    def _member_rows(self, idx: np.ndarray, group: int) -> tuple[np.ndarray, np.ndarray]:
        off = self._off[group]
        return _K.csr_take(off, self._rows[group], np.asarray(idx, dtype=np.int64))

    def group_size(self, idx: np.ndarray, group: int) -> np.ndarray:
        """Number of members of ``group`` for controllers ``idx``."""
        off = self._off[group]
        return off[np.asarray(idx) + 1] - off[idx]


# -- joint behaviors --------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class JointGroup:
    """What one subordinate group is told to run."""

    group: int
    behavior: str
    bind: tuple[tuple[str, TargetRef], ...] = ()


@dataclass(frozen=True, slots=True)
class JointBehavior:
    """A controller's atomic behavior: one behavior per subordinate group, sent on entry."""

    name: str
    controller_type: str
    groups: tuple[JointGroup, ...]
    doc: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Plain data (library kind ``joint``)."""
        return {
            "schema": JOINT_SCHEMA,
            "v": 1,
            "name": self.name,
            "controller_type": self.controller_type,
            "groups": [
                {
                    "group": g.group,
                    "behavior": g.behavior,
                    "bind": {k: t.to_dict() for k, t in g.bind},
                }
                for g in self.groups
            ],
            "doc": self.doc,
        }

    @classmethod
    def from_dict(cls, d: Any) -> JointBehavior:
        """Validate plain data; :class:`HFAError` names the problem."""
        if not isinstance(d, Mapping):
            raise HFAError("joint: expected a map")
        if d.get("schema") != JOINT_SCHEMA or d.get("v") != 1:
            raise HFAError(f"joint: expected schema {JOINT_SCHEMA!r} version 1")
        extra = set(d) - {"schema", "v", "name", "controller_type", "groups", "doc"}
        if extra:
            raise HFAError(f"joint: unknown field(s) {sorted(map(str, extra))}")
        name, ctype = d.get("name"), d.get("controller_type")
        for where, v in (("joint.name", name), ("joint.controller_type", ctype)):
            if not isinstance(v, str) or not _NAME.match(v):
                raise HFAError(f"{where}: {v!r} is not a valid name")
        gs = d.get("groups")
        if not isinstance(gs, list) or len(gs) > 64:
            raise HFAError("joint.groups: expected a list of at most 64 entries")
        groups = []
        seen = set()
        for i, g in enumerate(gs):
            w = f"joint.groups[{i}]"
            if not isinstance(g, Mapping) or set(g) - {"group", "behavior", "bind"}:
                raise HFAError(f"{w}: expected a map of group, behavior, bind")
            gi, beh = g.get("group"), g.get("behavior")
            if not isinstance(gi, int) or isinstance(gi, bool) or not 0 <= gi < 64:
                raise HFAError(f"{w}.group: {gi!r} is not a group index")
            if gi in seen:
                raise HFAError(f"{w}.group: group {gi} given twice")
            seen.add(gi)
            if not isinstance(beh, str) or not _NAME.match(beh):
                raise HFAError(f"{w}.behavior: {beh!r} is not a valid name")
            b = g.get("bind", {})
            if not isinstance(b, Mapping) or len(b) > 16:
                raise HFAError(f"{w}.bind: expected a map")
            bind = tuple(
                sorted(((str(k), TargetRef.from_dict(v, f"{w}.bind.{k}")) for k, v in b.items()))
            )
            groups.append(JointGroup(gi, beh, bind))
        doc = d.get("doc", "")
        if not isinstance(doc, str):
            raise HFAError("joint.doc: expected a string")
        return cls(name, ctype, tuple(groups), doc)  # type: ignore[arg-type]


class _JointAtomic(AtomicBehavior[ControllerContext]):
    steps = False  # (step does nothing: the subordinates run what they were sent)

    def __init__(self, joint: JointBehavior) -> None:
        self.name = joint.name
        self.joint = joint
        self.doc = joint.doc

    def start(
        self,
        ctx: ControllerContext,
        idx: np.ndarray,
        targets: Mapping[str, TargetValues],
        args: Mapping[str, Scalar],
    ) -> None:
        for g in self.joint.groups:
            rows, _ = ctx.member_rows(idx, g.group)
            if len(rows):
                ctx.sources[g.group].command(rows, g.behavior, dict(g.bind))

    def step(
        self,
        ctx: ControllerContext,
        idx: np.ndarray,
        targets: Mapping[str, TargetValues],
        args: Mapping[str, Scalar],
    ) -> None:
        """Nothing: the subordinates run what they were sent."""


# -- group and composite features -------------------------------------------------------------
CONTROLLER_BASE = Registry("controller-base")


def _arg(spec: FeatureSpec, key: str, default: Any = None) -> Any:
    for k, v in spec.args:
        if k == key:
            return v
    if default is None:
        raise HFAError(f"feature {spec.label}: {spec.name} needs argument {key!r}")
    return default


#: id(spec) -> (spec, group, aggregator, sub-feature) of Group specs seen; holding the spec
#: keeps its id from being reused while the entry lives
_GROUP_ARGS: dict[int, tuple[FeatureSpec, int, str, FeatureSpec]] = {}
#: one object per distinct sub-feature: they key the subordinates' per-tick caches, and a dict
#: finds an identical key without calling the dataclass __eq__ (Group features of different
#: controllers aggregating the same sub-feature otherwise hold equal, distinct specs)
_SUBS: dict[FeatureSpec, FeatureSpec] = {}


def _group_args(spec: FeatureSpec) -> tuple[int, str, FeatureSpec]:
    """A Group spec's group, aggregator and sub-feature, parsed once per spec object."""
    e = _GROUP_ARGS.get(id(spec))
    if e is None or e[0] is not spec:
        g = int(_arg(spec, "group"))
        agg = str(_arg(spec, "agg"))
        _arg(spec, "feature")
        if len(_GROUP_ARGS) >= 4096:
            _GROUP_ARGS.clear()
        sub = sub_feature(spec)
        if len(_SUBS) >= 4096:
            _SUBS.clear()
        e = _GROUP_ARGS[id(spec)] = (spec, g, agg, _SUBS.setdefault(sub, sub))
    return e[1], e[2], e[3]


#: id(spec) -> (spec, labels, aggregator) of Composite specs seen (as _GROUP_ARGS)
_COMPOSITE_ARGS: dict[int, tuple[FeatureSpec, tuple[str, ...], str]] = {}


def _composite_args(spec: FeatureSpec) -> tuple[tuple[str, ...], str]:
    """A Composite spec's labels and aggregator, parsed once per spec object."""
    e = _COMPOSITE_ARGS.get(id(spec))
    if e is None or e[0] is not spec:
        of = _arg(spec, "of")
        agg = str(_arg(spec, "agg"))
        labels = (of,) if isinstance(of, str) else tuple(of)
        if len(_COMPOSITE_ARGS) >= 4096:
            _COMPOSITE_ARGS.clear()
        e = _COMPOSITE_ARGS[id(spec)] = (spec, labels, agg)
    return e[1], e[2]


@CONTROLLER_BASE.feature("Group", passthrough=True)
def _group_feature(
    ctx: ControllerContext, idx: np.ndarray, *, spec: FeatureSpec, cols: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Aggregate of one subordinate group's feature, flag or current behavior."""
    g, agg, sub = _group_args(spec)
    rows, seg = ctx.member_rows(idx, g)
    vals = ctx.sources[g].feature(rows, sub) if len(rows) else np.zeros(0)
    return aggregate(np.asarray(vals, dtype=np.float64), seg, len(idx), agg)


def _composite_columns(spec: FeatureSpec) -> tuple[str, ...]:
    return _composite_args(spec)[0]


@CONTROLLER_BASE.feature("Composite", columns=_composite_columns)
def _composite_feature(
    ctx: ControllerContext, idx: np.ndarray, *, spec: FeatureSpec, cols: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Aggregate over several of this controller's features (given by label)."""
    labels, agg = _composite_args(spec)
    missing = [lb for lb in labels if lb not in cols]
    if missing:
        raise HFAError(
            f"composite {spec.label}: features {missing} must be defined before it in the HFA"
        )
    if agg not in _AGG_CODE:
        raise HFAError(f"unknown aggregator {agg!r} (known: {', '.join(AGGREGATORS)})")
    if not labels:
        raise HFAError(f"composite {spec.label}: 'of' names no feature")
    k, m = (len(cols[labels[0]]) if labels else 0), len(labels)
    x = np.empty((k, m))  # (k, m): one row per agent, the aggregate runs along it
    for j, lb in enumerate(labels):
        x[:, j] = cols[lb]
    out = np.empty(k)
    _K.aggregate_rows(x, _AGG_CODE[agg], out)
    return out


@CONTROLLER_BASE.feature("GroupSize", args=("group",))
def _group_size(
    ctx: ControllerContext, idx: np.ndarray, targets: Mapping[str, TargetValues], *, group: int
) -> np.ndarray:
    """Number of members in a group."""
    return ctx.group_size(idx, int(group)).astype(np.float64)


def group_feature(
    label: str,
    group: int,
    feature: str,
    agg: str,
    *,
    kind: FeatureKind = FeatureKind.CONTINUOUS,
    bind: Mapping[str, TargetRef] | None = None,
    **args: Any,
) -> FeatureSpec:
    """A group feature spec: ``agg`` over group ``group``'s ``feature`` (bound by ``bind``)."""
    if agg not in AGGREGATORS:
        raise HFAError(f"unknown aggregator {agg!r} (known: {', '.join(AGGREGATORS)})")
    a = {"group": group, "feature": feature, "agg": agg, **args}
    return FeatureSpec(
        label,
        "Group",
        kind,
        bind=tuple(sorted((bind or {}).items())),
        args=tuple(sorted(a.items())),
    )


def composite_feature(
    label: str, of: Sequence[str], agg: str, *, kind: FeatureKind = FeatureKind.CONTINUOUS
) -> FeatureSpec:
    """A composite feature spec: ``agg`` over this HFA's features ``of`` (by label)."""
    if agg not in AGGREGATORS:
        raise HFAError(f"unknown aggregator {agg!r} (known: {', '.join(AGGREGATORS)})")
    return FeatureSpec(label, "Composite", kind, args=(("agg", agg), ("of", tuple(of))))


class ControllerRegistry(Registry):
    """The vocabulary of controllers: the base features plus the library's joint behaviors."""

    def __init__(self, library: Library, extra: Registry | None = None) -> None:
        super().__init__("controller", parent=extra or CONTROLLER_BASE)
        self.library = library
        self._joint_cache: dict[tuple[str, int], _JointAtomic] = {}

    def _joint(self, name: str) -> _JointAtomic | None:
        e = self.library.entry(name)
        if e is None or e.kind != "joint":
            return None
        key = (e.name, e.version)
        if key not in self._joint_cache:
            self._joint_cache[key] = _JointAtomic(JointBehavior.from_dict(e.doc))
        return self._joint_cache[key]

    def has_behavior(self, name: str) -> bool:
        return super().has_behavior(name) or self._joint(name) is not None

    def get_behavior(self, name: str) -> AtomicBehavior:
        j = self._joint(name)
        if j is not None:
            return j
        try:
            return super().get_behavior(name)
        except RegistryError:
            raise RegistryError(
                f"unknown joint behavior {name!r} (library joint behaviors: "
                f"{[e.name for e in self.library.entries() if e.kind == 'joint']})"
            ) from None

    def behavior_names(self) -> set[str]:
        return super().behavior_names() | {
            e.name for e in self.library.entries() if e.kind == "joint"
        }


def joint_validator(doc: Mapping[str, Any]) -> JointBehavior:
    """Library validator for kind ``joint``."""
    return JointBehavior.from_dict(doc)


def controller_library(root: Any = None, **kw: Callable[..., Any]) -> Library:
    """A library that accepts HFAs and joint behaviors."""
    return Library(root, validators={"joint": joint_validator, **kw})
