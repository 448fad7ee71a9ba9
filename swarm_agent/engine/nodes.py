"""Compiled behaviors: a :class:`Node` per bound use of an HFA, with its states, features,
fitted models and per-agent arrays (state, entry tick, Done/Failed flags)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_agent import rng
from swarm_agent.hfa import HFA, FeatureSpec
from swarm_agent.learning.model import Model, model_from_arrays
from swarm_agent.registry import AtomicBehavior, FeatureDef
from swarm_agent.targets import TargetRef

_ATOMIC, _CHILD, _IDLE, _DONE, _FAILED = range(5)


#: A bound target parameter: (parameter name, target, the target's memo slot in its runner).
_Bound = tuple[str, TargetRef, int]


@dataclass(frozen=True, slots=True)
class _Feature:
    label: str
    builtin: str  # "" for registry features
    fdef: FeatureDef | None
    targets: tuple[_Bound, ...]
    args: dict[str, Any]
    spec: FeatureSpec
    slot: int = -1  # the feature's memo slot in its runner (registry features)


class _State:
    __slots__ = ("args", "behavior", "child", "kind", "name", "targets")

    def __init__(self, name: str, kind: int) -> None:
        self.name = name
        self.kind = kind
        self.behavior: AtomicBehavior[Any] | None = None
        self.child: Node | None = None
        self.targets: tuple[_Bound, ...] = ()
        self.args: dict[str, Any] = {}


def _only_stays(model: Model, state: int) -> bool:
    """Whether every leaf of ``model`` puts all its probability on ``state``."""
    proba = getattr(model, "proba", None)
    feature = getattr(model, "feature", None)
    if proba is None or feature is None:
        return False
    leaves = proba[np.asarray(feature) < 0]
    return bool(np.all(leaves[:, state] == 1.0))


class _TopState:
    """Per-agent state of a runner's top-level nodes (shared by all of them)."""

    __slots__ = ("done", "entered", "failed", "state")

    def __init__(self, n: int) -> None:
        self.state = np.zeros(n, dtype=np.int64)
        self.entered = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.failed = np.zeros(n, dtype=bool)

    def install(self, node: Node) -> Node:
        """Make top-level node ``node`` use these arrays."""
        node.state = self.state
        node.entered = self.entered
        node.done = self.done
        node.failed = self.failed
        return node


class Node:
    """One bound use of an HFA, with per-agent arrays over the runner's agents."""

    def __init__(self, hfa: HFA, path: str, parent: Node | None, n: int) -> None:
        self.hfa = hfa
        self.path = path
        self.parent = parent
        self.stream = rng.stream_id(path)
        self.states: list[_State] = []
        self.features: list[_Feature] = []
        self.models: list[Model | None] = [None] * len(hfa.states)
        self.state = np.zeros(n, dtype=np.int64)
        self.entered = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.failed = np.zeros(n, dtype=bool)
        self.set_models(hfa)

    def set_models(self, hfa: HFA) -> None:
        """Install (new) fitted models; states without one, or whose model can only answer
        "stay", never evaluate features (the common case for a controller's joint states)."""
        self.hfa = hfa
        models: list[Model | None] = []
        for i in range(len(hfa.states)):
            md = hfa.models[i] if i < len(hfa.models) else None
            m = None if md is None else model_from_arrays(md)
            models.append(None if m is None or _only_stays(m, i) else m)
        self.models = models

    def walk(self) -> Iterator[Node]:
        """This node and every node below it."""
        yield self
        for st in self.states:
            if st.child is not None:
                yield from st.child.walk()


def _same_shape(a: HFA, b: HFA) -> bool:
    """Whether ``b`` compiles to the same nodes as ``a`` (only models or samples differ)."""
    return a.states == b.states and a.features == b.features and a.params == b.params
