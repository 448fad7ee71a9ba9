"""Hierarchical finite-state automata as data.

An :class:`HFA` holds its states (each an atomic behavior or another HFA, with target bindings
and scalar arguments), the features its transitions look at, the samples it was trained from and
one fitted transition model per state. It round-trips to plain data (``to_dict`` /
``from_dict``), and from there to msgpack and JSON, exactly; a saved HFA is a parameterized
behavior that a higher HFA binds per state.

State 0 is always *Start*. Flag states are the behaviors ``@done`` and ``@failed``: entering one
sets that flag in the parent HFA and returns the HFA to Start. The engine-provided features
``@done`` and ``@failed`` read those flags; ``@counter`` reads the agent's counter and ``@time``
the ticks spent in the current state.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import msgpack

from swarm_agent.errors import HFAError, TargetError
from swarm_agent.learning.model import FeatureKind, model_from_arrays
from swarm_agent.targets import Scalar, TargetRef

__all__ = [
    "BEHAVIOR_NAME_RE",
    "BUILTIN_FEATURES",
    "DONE",
    "FAILED",
    "FLAG_BEHAVIORS",
    "HFA",
    "SCHEMA",
    "SCHEMA_VERSION",
    "START",
    "FeatureSpec",
    "Sample",
    "StateSpec",
    "validate_behavior_name",
]

SCHEMA = "hitab-swarm/hfa"
SCHEMA_VERSION = 1
START = "start"
DONE = "@done"
FAILED = "@failed"
FLAG_BEHAVIORS = (DONE, FAILED)
#: Engine-provided features and their kinds.
BUILTIN_FEATURES: dict[str, FeatureKind] = {
    "@done": FeatureKind.CATEGORICAL,
    "@failed": FeatureKind.CATEGORICAL,
    "@counter": FeatureKind.CONTINUOUS,
    "@time": FeatureKind.CONTINUOUS,
}
LEARNERS = ("tree", "knn")

_NAME = re.compile(r"^[A-Za-z_@][A-Za-z0-9_.:-]{0,63}$")
MAX_STATES = 256
MAX_FEATURES = 128
MAX_SAMPLES = 100_000


BEHAVIOR_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]{0,63}")
"""Names of library behaviors (HFAs, joint behaviors): each is a key chunk
(``swarm/<fleet>/library/<name>``) and a ``Command.behavior``, so it follows the wire's id rule
(no ``:``, ``@``, ``/``) and starts like an identifier."""


def _name(where: str, v: Any) -> str:
    if not isinstance(v, str) or not _NAME.match(v):
        raise HFAError(f"{where}: {v!r} is not a valid name")
    return v


def validate_behavior_name(v: Any, where: str = "behavior name") -> str:
    """Return ``v`` if it can name a library behavior (:data:`BEHAVIOR_NAME_RE`).

    Raises:
        HFAError: naming the value and the rule.
    """
    if not isinstance(v, str) or not BEHAVIOR_NAME_RE.fullmatch(v):
        raise HFAError(
            f"{where}: {v!r} is not a valid behavior name (library keys allow "
            f"{BEHAVIOR_NAME_RE.pattern}: letters, digits, '_', '.', '-')"
        )
    return v


def _scalar(where: str, v: Any) -> Scalar:
    if isinstance(v, bool | int | str):
        if isinstance(v, str) and len(v) > 256:
            raise HFAError(f"{where}: string too long")
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 2**53:
            raise HFAError(f"{where}: integer out of range")
        return v
    if isinstance(v, float) and math.isfinite(v):
        return v
    raise HFAError(f"{where}: expected a finite scalar, got {v!r}")


def _map(where: str, v: Any, cap: int = 64) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise HFAError(f"{where}: expected a map, got {type(v).__name__}")
    if len(v) > cap:
        raise HFAError(f"{where}: more than {cap} entries")
    return v


def _list(where: str, v: Any, cap: int) -> Sequence[Any]:
    if not isinstance(v, list | tuple):
        raise HFAError(f"{where}: expected a list, got {type(v).__name__}")
    if len(v) > cap:
        raise HFAError(f"{where}: more than {cap} entries")
    return v


def _bind_from(where: str, d: Any) -> tuple[tuple[str, TargetRef], ...]:
    out = []
    for k, v in _map(where, d, 16).items():
        try:
            out.append((_name(f"{where} key", k), TargetRef.from_dict(v, f"{where}.{k}")))
        except TargetError as e:
            raise HFAError(str(e)) from None
    return tuple(sorted(out, key=lambda kv: kv[0]))


def _args_from(where: str, d: Any) -> tuple[tuple[str, Any], ...]:
    out: list[tuple[str, Any]] = []
    for k, v in _map(where, d, 32).items():
        key = _name(f"{where} key", k)
        if isinstance(v, list | tuple):
            vals = tuple(_scalar(f"{where}.{k}[]", x) for x in _list(f"{where}.{k}", v, 64))
            out.append((key, vals))
        else:
            out.append((key, _scalar(f"{where}.{k}", v)))
    return tuple(sorted(out, key=lambda kv: kv[0]))


def _args_to(args: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in args}


@dataclass(frozen=True, slots=True)
class StateSpec:
    """One state of an HFA.

    Attributes:
        name: unique within the HFA (state 0 is named ``start``).
        behavior: atomic behavior name, library HFA name, ``@done`` / ``@failed``, or ``""``
            (idle; only for Start).
        bind: behavior parameter -> target (a slot of this HFA, a ground target, ...).
        args: scalar behavior arguments (e.g. a radius).
    """

    name: str
    behavior: str = ""
    bind: tuple[tuple[str, TargetRef], ...] = ()
    args: tuple[tuple[str, Any], ...] = ()

    @property
    def is_flag(self) -> bool:
        """Whether this is a Done or Failed state."""
        return self.behavior in FLAG_BEHAVIORS

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "behavior": self.behavior}
        if self.bind:
            d["bind"] = {k: t.to_dict() for k, t in self.bind}
        if self.args:
            d["args"] = _args_to(self.args)
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str) -> StateSpec:
        m = _map(where, d, 8)
        extra = set(m) - {"name", "behavior", "bind", "args"}
        if extra:
            raise HFAError(f"{where}: unknown field(s) {sorted(map(str, extra))}")
        beh = m.get("behavior", "")
        if beh != "":
            _name(f"{where}.behavior", beh)
        return cls(
            name=_name(f"{where}.name", m.get("name")),
            behavior=beh,
            bind=_bind_from(f"{where}.bind", m.get("bind", {})),
            args=_args_from(f"{where}.args", m.get("args", {})),
        )


@dataclass(frozen=True, slots=True)
class FeatureSpec:
    """A feature the transitions of an HFA look at.

    Attributes:
        label: unique within the HFA (what the trainer sees, what group features refer to).
        name: registry feature name or a built-in (``@done``, ``@failed``, ``@counter``, ``@time``).
        kind: categorical, continuous or toroidal (decides how the tree splits it).
        bind: feature parameter -> target.
        args: scalar arguments (for group features: group, feature, aggregator, ...).
    """

    label: str
    name: str
    kind: FeatureKind = FeatureKind.CONTINUOUS
    bind: tuple[tuple[str, TargetRef], ...] = ()
    args: tuple[tuple[str, Any], ...] = ()
    #: the hash, computed on first use: specs key the engine's per-tick caches (tens of
    #: lookups a tick), and hashing the fields walks the bindings and the enum each time
    _hash: int | None = field(default=None, init=False, repr=False, compare=False)

    def __hash__(self) -> int:
        h = self._hash
        if h is None:  # the value the generated __hash__ gave
            h = hash((self.label, self.name, self.kind, self.bind, self.args))
            object.__setattr__(self, "_hash", h)
        return h

    def __reduce__(self) -> tuple[Any, ...]:
        # rebuilt from the fields: a string's hash differs from process to process
        return (type(self), (self.label, self.name, self.kind, self.bind, self.args))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"label": self.label, "name": self.name, "kind": int(self.kind)}
        if self.bind:
            d["bind"] = {k: t.to_dict() for k, t in self.bind}
        if self.args:
            d["args"] = _args_to(self.args)
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str) -> FeatureSpec:
        m = _map(where, d, 8)
        extra = set(m) - {"label", "name", "kind", "bind", "args"}
        if extra:
            raise HFAError(f"{where}: unknown field(s) {sorted(map(str, extra))}")
        kind = m.get("kind", int(FeatureKind.CONTINUOUS))
        if not isinstance(kind, int) or isinstance(kind, bool) or kind not in (0, 1, 2):
            raise HFAError(f"{where}.kind: {kind!r} is not 0, 1 or 2")
        return cls(
            label=_name(f"{where}.label", m.get("label")),
            name=_name(f"{where}.name", m.get("name")),
            kind=FeatureKind(kind),
            bind=_bind_from(f"{where}.bind", m.get("bind", {})),
            args=_args_from(f"{where}.args", m.get("args", {})),
        )


@dataclass(frozen=True, slots=True)
class Sample:
    """A training sample: in ``state`` with features ``x`` the trainer chose ``next``."""

    state: int
    next: int
    x: tuple[float, ...]
    default: bool = False

    def to_list(self) -> list[Any]:
        return [self.state, self.next, list(self.x), self.default]

    @classmethod
    def from_list(cls, v: Any, where: str, n_states: int, n_features: int) -> Sample:
        if not isinstance(v, list | tuple) or len(v) != 4:
            raise HFAError(f"{where}: expected [state, next, x, default]")
        s, nx, x, dflt = v
        for nm, i in (("state", s), ("next", nx)):
            if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n_states:
                raise HFAError(f"{where}.{nm}: {i!r} is not a state index in [0, {n_states})")
        xs = _list(f"{where}.x", x, MAX_FEATURES)
        if len(xs) != n_features:
            raise HFAError(f"{where}.x: {len(xs)} values for {n_features} features")
        vals = []
        for j, xv in enumerate(xs):
            if isinstance(xv, bool) or not isinstance(xv, int | float) or not math.isfinite(xv):
                raise HFAError(f"{where}.x[{j}]: not a finite number")
            vals.append(float(xv))
        if not isinstance(dflt, bool):
            raise HFAError(f"{where}.default: expected a boolean")
        return cls(s, nx, tuple(vals), dflt)


@dataclass(frozen=True, slots=True)
class HFA:
    """A hierarchical finite-state automaton (a trained or untrained behavior).

    Attributes:
        name: the behavior's name in the library.
        agent_type: the agent (or controller) type that runs it; ``*`` for any.
        params: parameter slots (``A``, ``B``, ...) a parent binds per state.
        states: state 0 is Start.
        features: what transitions look at.
        samples: the demonstration.
        models: one fitted transition model per state (plain arrays) or None (stays put).
        learner: ``tree`` (HiTAB's decision tree) or ``knn`` (1-nearest-neighbour).
        doc: what the behavior does, for people.
    """

    name: str
    states: tuple[StateSpec, ...]
    features: tuple[FeatureSpec, ...] = ()
    params: tuple[str, ...] = ()
    agent_type: str = "*"
    samples: tuple[Sample, ...] = ()
    models: tuple[Mapping[str, Any] | None, ...] = ()
    learner: str = "tree"
    doc: str = ""

    def __post_init__(self) -> None:
        validate_behavior_name(self.name, "hfa.name")
        if not self.states:
            raise HFAError(f"hfa {self.name}: has no states")
        if len(self.states) > MAX_STATES:
            raise HFAError(f"hfa {self.name}: more than {MAX_STATES} states")
        if self.states[0].name != START or self.states[0].is_flag:
            raise HFAError(f"hfa {self.name}: state 0 must be the Start state named {START!r}")
        names = [s.name for s in self.states]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise HFAError(f"hfa {self.name}: duplicate state name(s) {sorted(dup)}")
        for i, s in enumerate(self.states[1:], 1):
            if s.behavior == "":
                raise HFAError(f"hfa {self.name}: state {i} ({s.name}) has no behavior")
            if s.behavior == self.name:
                raise HFAError(f"hfa {self.name}: state {s.name} contains the HFA itself")
        labels = [f.label for f in self.features]
        dupf = {n for n in labels if labels.count(n) > 1}
        if dupf:
            raise HFAError(f"hfa {self.name}: duplicate feature label(s) {sorted(dupf)}")
        for f in self.features:
            if f.name.startswith("@") and f.name not in BUILTIN_FEATURES:
                raise HFAError(f"hfa {self.name}: unknown built-in feature {f.name!r}")
        for p in self.params:
            _name(f"hfa {self.name} param", p)
        slots = set(self.params)
        for where, binds in [(f"state {s.name}", s.bind) for s in self.states] + [
            (f"feature {f.label}", f.bind) for f in self.features
        ]:
            for k, t in binds:
                if t.kind == "param" and t.name not in slots:
                    raise HFAError(
                        f"hfa {self.name}: {where} binds {k} to slot {t.name}, "
                        f"which is not in params {list(self.params)}"
                    )
        n, d = len(self.states), len(self.features)
        for j, smp in enumerate(self.samples):
            if not (0 <= smp.state < n and 0 <= smp.next < n) or len(smp.x) != d:
                raise HFAError(f"hfa {self.name}: sample {j} does not fit the states/features")
            if self.states[smp.state].is_flag:
                raise HFAError(f"hfa {self.name}: sample {j} is recorded from a flag state")
            if smp.next == 0 and smp.state != 0:
                raise HFAError(f"hfa {self.name}: sample {j} transitions into Start")
        if self.models and len(self.models) != n:
            raise HFAError(f"hfa {self.name}: {len(self.models)} models for {n} states")
        if self.learner not in LEARNERS:
            raise HFAError(f"hfa {self.name}: learner {self.learner!r} not in {LEARNERS}")
        if self.agent_type != "*":
            _name("hfa.agent_type", self.agent_type)

    # -- queries ------------------------------------------------------------------------------
    def state_index(self, name: str) -> int:
        """Index of the state called ``name``; :class:`HFAError` if there is none."""
        for i, s in enumerate(self.states):
            if s.name == name:
                return i
        raise HFAError(
            f"hfa {self.name}: no state {name!r} (states: {[s.name for s in self.states]})"
        )

    def children(self) -> set[str]:
        """Names of the behaviors its states use (atomic or library)."""
        return {s.behavior for s in self.states if s.behavior and not s.is_flag}

    def with_samples(self, samples: Sequence[Sample]) -> HFA:
        """A copy with other samples and no models."""
        return replace(self, samples=tuple(samples), models=())

    # -- plain data ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The HFA as plain data (JSON / msgpack-able)."""
        return {
            "schema": SCHEMA,
            "v": SCHEMA_VERSION,
            "name": self.name,
            "agent_type": self.agent_type,
            "params": list(self.params),
            "states": [s.to_dict() for s in self.states],
            "features": [f.to_dict() for f in self.features],
            "samples": [s.to_list() for s in self.samples],
            "models": [None if m is None else dict(m) for m in self.models],
            "learner": self.learner,
            "doc": self.doc,
        }

    @classmethod
    def from_dict(cls, d: Any) -> HFA:
        """Validate plain data and build an HFA; :class:`HFAError` names what is wrong."""
        m = _map("hfa", d, 16)
        if m.get("schema") != SCHEMA:
            raise HFAError(f"hfa.schema: expected {SCHEMA!r}, got {m.get('schema')!r}")
        if m.get("v") != SCHEMA_VERSION:
            raise HFAError(f"hfa.v: unsupported schema version {m.get('v')!r}")
        allowed = {
            "schema",
            "v",
            "name",
            "agent_type",
            "params",
            "states",
            "features",
            "samples",
            "models",
            "learner",
            "doc",
        }
        extra = set(m) - allowed
        if extra:
            raise HFAError(f"hfa: unknown field(s) {sorted(map(str, extra))}")
        states = tuple(
            StateSpec.from_dict(s, f"hfa.states[{i}]")
            for i, s in enumerate(_list("hfa.states", m.get("states"), MAX_STATES))
        )
        feats = tuple(
            FeatureSpec.from_dict(f, f"hfa.features[{i}]")
            for i, f in enumerate(_list("hfa.features", m.get("features", []), MAX_FEATURES))
        )
        samples = tuple(
            Sample.from_list(s, f"hfa.samples[{i}]", len(states), len(feats))
            for i, s in enumerate(_list("hfa.samples", m.get("samples", []), MAX_SAMPLES))
        )
        models_in = _list("hfa.models", m.get("models", []), MAX_STATES)
        models: list[Mapping[str, Any] | None] = []
        for i, md in enumerate(models_in):
            if md is None:
                models.append(None)
                continue
            try:
                mdl = model_from_arrays(md)
            except ValueError as e:
                raise HFAError(f"hfa.models[{i}]: {e}") from None
            if mdl.n_classes != len(states) or mdl.n_features != len(feats):
                raise HFAError(f"hfa.models[{i}]: shape does not fit the states/features")
            models.append(dict(md))
        doc = m.get("doc", "")
        if not isinstance(doc, str) or len(doc) > 10_000:
            raise HFAError("hfa.doc: expected a string of at most 10,000 characters")
        learner = m.get("learner", "tree")
        if not isinstance(learner, str):
            raise HFAError("hfa.learner: expected a string")
        return cls(
            name=validate_behavior_name(m.get("name"), "hfa.name"),
            agent_type=_name("hfa.agent_type", m.get("agent_type", "*"))
            if m.get("agent_type", "*") != "*"
            else "*",
            params=tuple(
                _name("hfa.params[]", p) for p in _list("hfa.params", m.get("params", []), 16)
            ),
            states=states,
            features=feats,
            samples=samples,
            models=tuple(models),
            learner=learner,
            doc=doc,
        )

    def to_msgpack(self) -> bytes:
        """msgpack bytes of :meth:`to_dict`."""
        packed: bytes = msgpack.packb(self.to_dict(), use_bin_type=True)
        return packed

    @classmethod
    def from_msgpack(cls, data: bytes) -> HFA:
        """Decode and validate msgpack bytes (size-capped, no extension types)."""
        if not isinstance(data, bytes | bytearray | memoryview) or len(data) > 64 * 1024 * 1024:
            raise HFAError("hfa: expected at most 64 MiB of msgpack bytes")
        try:
            d = msgpack.unpackb(data, raw=False, strict_map_key=True)
        except Exception as e:  # msgpack raises several unrelated types on garbage
            raise HFAError(f"hfa: not valid msgpack ({type(e).__name__}: {e})") from None
        return cls.from_dict(d)

    def to_json(self, indent: int | None = None) -> str:
        """JSON text of :meth:`to_dict`."""
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> HFA:
        """Parse and validate JSON text."""
        try:
            d = json.loads(text)
        except (ValueError, RecursionError) as e:
            raise HFAError(f"hfa: not valid JSON ({e})") from None
        return cls.from_dict(d)
