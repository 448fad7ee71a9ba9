"""Registries of atomic behaviors, features and ground targets, selected by name from data.

A domain creates one :class:`Registry` and registers its parts with decorators::

    FORAGE = Registry("forage")

    @FORAGE.behavior("GoTo", params=("target",))
    def go_to(ctx: ForageWorld, idx: np.ndarray, targets: Targets) -> None:  # write actuation
        ...

    @FORAGE.feature("DistanceTo", kind=FeatureKind.CONTINUOUS, params=("target",))
    def distance_to(ctx: ForageWorld, idx: np.ndarray, targets: Targets) -> np.ndarray:
        ...                                  # -> (len(idx),) float64

    @FORAGE.target("ClosestFood")
    def closest_food(ctx: ForageWorld, idx: np.ndarray) -> TargetValues:  # for agents idx
        ...

Everything is vectorized: one call handles every agent of ``idx`` (an int array into the
context). ``ctx`` is the domain's context, a :class:`swarm_agent.context.BatchContext` subclass
(``ForageWorld``, ``RobotContext``, ``ControllerContext``); a part names its domain's class, and
the decorators return the function unchanged, its signature kept for its callers. Behaviors with
per-agent state keep it in arrays on the context. A behavior that needs entry or exit hooks
subclasses :class:`AtomicBehavior` (start / step / stop, py_trees style). Registries can be
layered: ``Registry("mining", parent=BASE)`` sees ``BASE``'s entries.

Extensions. A registered part is ordinary Python: the engine calls it once per state group with
numpy arrays, in a robot process and in a batch runner alike, so a user's behavior or feature
needs nothing beyond this API (the slower, open path). A part whose per-agent work is a loop may
put that loop in its own kernel module (functions marked :func:`swarm_agent.accel.kernel`, read
through :class:`swarm_agent.accel.KernelSet`): it then runs as plain Python where numba is not
loaded and compiled where it is, from the same source, as the shipped vocabulary does. Either
way, run :func:`swarm_agent.domains.conformance.check_domain` on the registry: it checks the
shapes, values, batch invariance and locality the engine relies on (its per-tick memos serve
one resolution of a target or feature to every state group of the tick).
tests/swarm_agent/test_extensions.py is a worked example.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np

from swarm_agent.context import BatchContext
from swarm_agent.errors import RegistryError
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import Scalar, TargetValues

if TYPE_CHECKING:
    from swarm_agent.hfa import FeatureSpec

__all__ = [
    "AtomicBehavior",
    "FeatureDef",
    "FunctionBehavior",
    "Registry",
    "TargetDef",
    "Targets",
]

Targets = Mapping[str, TargetValues]
#: ``fn(ctx, idx, targets, **args)``: one tick of a behavior for agents ``idx`` (and its start
#: hook; a stop hook is ``fn(ctx, idx)``). ``ctx`` is the domain's BatchContext subclass.
StepFn = Callable[..., None]
#: ``fn(ctx, idx, targets, **args) -> (len(idx),) float64``
FeatureFn = Callable[..., np.ndarray]
#: ``fn(ctx, idx, **args) -> TargetValues``
TargetFn = Callable[..., TargetValues]

#: The context type a behavior class is written for (its domain's BatchContext subclass).
C = TypeVar("C", bound=BatchContext, contravariant=True)
_Step = TypeVar("_Step", bound=StepFn)
_Feature = TypeVar("_Feature", bound=FeatureFn)
_Target = TypeVar("_Target", bound=TargetFn)


class AtomicBehavior(Generic[C]):
    """A hand-coded behavior over a batch of agents.

    Lifecycle (all vectorized over ``idx``):
        ``start``: the agents just entered this behavior's state.
        ``step``: one tick of the behavior; write actuation into the context.
        ``stop``: the agents are leaving the state.

    ``C`` is the domain's context class (``class Count(AtomicBehavior[LineWorld])``).

    Attributes:
        name: registry name.
        params: target parameter names the behavior takes (bound per HFA state).
        args: names of scalar arguments it accepts (bound per HFA state, e.g. a radius).
    """

    name: str = ""
    params: tuple[str, ...] = ()
    args: tuple[str, ...] = ()
    doc: str = ""
    #: False when ``step`` does nothing (a joint behavior acts on entry only): the engine then
    #: neither calls it nor resolves its targets each tick
    steps: bool = True

    def start(
        self, ctx: C, idx: np.ndarray, targets: Targets, args: Mapping[str, Scalar]
    ) -> None:
        """Agents ``idx`` entered the state. Default: nothing."""

    def step(self, ctx: C, idx: np.ndarray, targets: Targets, args: Mapping[str, Scalar]) -> None:
        """One tick for agents ``idx``."""
        raise NotImplementedError

    def stop(self, ctx: C, idx: np.ndarray) -> None:
        """Agents ``idx`` leave the state. Default: nothing."""


class FunctionBehavior(AtomicBehavior[BatchContext]):
    """An atomic behavior made of a step function (and optional start/stop functions)."""

    def __init__(
        self,
        name: str,
        step: StepFn,
        *,
        params: tuple[str, ...] = (),
        args: tuple[str, ...] = (),
        start: StepFn | None = None,
        stop: Callable[..., None] | None = None,
        doc: str = "",
    ) -> None:
        self.name = name
        self.params = params
        self.args = args
        self._step = step
        self._start = start
        self._stop = stop
        self.doc = doc or (step.__doc__ or "").strip().split("\n")[0]

    def start(
        self, ctx: BatchContext, idx: np.ndarray, targets: Targets, args: Mapping[str, Scalar]
    ) -> None:
        if self._start is not None:
            self._start(ctx, idx, targets, **args) if self.args else self._start(ctx, idx, targets)

    def step(
        self, ctx: BatchContext, idx: np.ndarray, targets: Targets, args: Mapping[str, Scalar]
    ) -> None:
        if self.args:
            self._step(ctx, idx, targets, **args)
        else:
            self._step(ctx, idx, targets)

    def stop(self, ctx: BatchContext, idx: np.ndarray) -> None:
        if self._stop is not None:
            self._stop(ctx, idx)


@dataclass(frozen=True, slots=True)
class FeatureDef:
    """A feature: a vectorized function of the agents' situation.

    Attributes:
        name: registry name.
        fn: ``fn(ctx, idx, targets, **args) -> (len(idx),) float64``.
        kind: categorical (booleans as 0/1), continuous, or toroidal (radians).
        params: target parameter names.
        args: names of scalar arguments.
        doc: one line for the trainer's menu.
    """

    name: str
    fn: FeatureFn
    kind: FeatureKind
    params: tuple[str, ...] = ()
    args: tuple[str, ...] = ()
    doc: str = ""
    #: The feature reads its own spec instead of resolved targets: it is called as
    #: ``fn(ctx, idx, spec=FeatureSpec, cols={label: values so far})`` (group and composite
    #: features of controllers, whose bindings are meant for subordinates).
    passthrough: bool = False
    #: For a feature computed from other columns of the node asking (``cols``; a controller's
    #: composite of its own features): ``columns(spec)`` names them. Such a value depends on
    #: the node, not only on the tick's inputs, so the engine never shares it between nodes
    #: through its per-tick memo. None: the feature reads no column.
    columns: Callable[[FeatureSpec], tuple[str, ...]] | None = None


@dataclass(frozen=True, slots=True)
class TargetDef:
    """A ground target resolver: ``fn(ctx, idx, **args) -> TargetValues``."""

    name: str
    fn: TargetFn
    args: tuple[str, ...] = ()
    doc: str = ""


@dataclass
class Registry:
    """Named atomic behaviors, features and ground targets of one domain."""

    name: str
    parent: Registry | None = None
    behaviors: dict[str, AtomicBehavior[Any]] = field(default_factory=dict)
    features: dict[str, FeatureDef] = field(default_factory=dict)
    targets: dict[str, TargetDef] = field(default_factory=dict)

    # -- registration -------------------------------------------------------------------------
    def add_behavior(self, b: AtomicBehavior[Any]) -> AtomicBehavior[Any]:
        """Register an :class:`AtomicBehavior` instance."""
        if not b.name:
            raise RegistryError("behavior has no name")
        if b.name in self.behaviors:
            raise RegistryError(f"{self.name}: behavior {b.name!r} registered twice")
        self.behaviors[b.name] = b
        return b

    def behavior(
        self,
        name: str,
        *,
        params: tuple[str, ...] = (),
        args: tuple[str, ...] = (),
        start: StepFn | None = None,
        stop: Callable[..., None] | None = None,
    ) -> Callable[[_Step], _Step]:
        """Decorator registering a step function as an atomic behavior."""

        def deco(fn: _Step) -> _Step:
            self.add_behavior(
                FunctionBehavior(name, fn, params=params, args=args, start=start, stop=stop)
            )
            return fn

        return deco

    def feature(
        self,
        name: str,
        *,
        kind: FeatureKind = FeatureKind.CONTINUOUS,
        params: tuple[str, ...] = (),
        args: tuple[str, ...] = (),
        passthrough: bool = False,
        columns: Callable[[FeatureSpec], tuple[str, ...]] | None = None,
    ) -> Callable[[_Feature], _Feature]:
        """Decorator registering a feature function (``columns`` implies ``passthrough``; see
        :class:`FeatureDef`)."""

        def deco(fn: _Feature) -> _Feature:
            if name in self.features:
                raise RegistryError(f"{self.name}: feature {name!r} registered twice")
            doc = (fn.__doc__ or "").strip().split("\n")[0]
            self.features[name] = FeatureDef(
                name,
                fn,
                FeatureKind(kind),
                params,
                args,
                doc,
                passthrough or columns is not None,
                columns,
            )
            return fn

        return deco

    def target(self, name: str, *, args: tuple[str, ...] = ()) -> Callable[[_Target], _Target]:
        """Decorator registering a ground target resolver."""

        def deco(fn: _Target) -> _Target:
            if name in self.targets:
                raise RegistryError(f"{self.name}: target {name!r} registered twice")
            doc = (fn.__doc__ or "").strip().split("\n")[0]
            self.targets[name] = TargetDef(name, fn, args, doc)
            return fn

        return deco

    # -- lookup -------------------------------------------------------------------------------
    def _chain(self) -> Iterator[Registry]:
        r: Registry | None = self
        while r is not None:
            yield r
            r = r.parent

    def _get(self, table: str, what: str, name: str) -> Any:
        r: Registry | None = self
        while r is not None:  # (_chain's order, without a generator resume per registry)
            entries = getattr(r, table)
            if name in entries:
                return entries[name]
            r = r.parent
        known = ", ".join(sorted(self._names(table))) or "none"
        raise RegistryError(f"unknown {what} {name!r} in domain {self.name!r} (known: {known})")

    def _names(self, table: str) -> set[str]:
        return {n for r in self._chain() for n in getattr(r, table)}

    def get_behavior(self, name: str) -> AtomicBehavior[Any]:
        """The atomic behavior called ``name``; :class:`RegistryError` if unknown."""
        b: AtomicBehavior[Any] = self._get("behaviors", "behavior", name)
        return b

    def get_feature(self, name: str) -> FeatureDef:
        """The feature called ``name``; :class:`RegistryError` if unknown."""
        f: FeatureDef = self._get("features", "feature", name)
        return f

    def get_target(self, name: str) -> TargetDef:
        """The ground target called ``name``; :class:`RegistryError` if unknown."""
        t: TargetDef = self._get("targets", "target", name)
        return t

    def has_behavior(self, name: str) -> bool:
        """Whether an atomic behavior ``name`` exists in this registry chain."""
        return any(name in r.behaviors for r in self._chain())

    def behavior_names(self) -> set[str]:
        """Every atomic behavior name visible from this registry."""
        return self._names("behaviors")

    def feature_names(self) -> set[str]:
        """Every feature name visible from this registry."""
        return self._names("features")

    def target_names(self) -> set[str]:
        """Every ground target name visible from this registry."""
        return self._names("targets")
