"""Domains and drivers as plugins, found through package entry points.

A *domain* is a robot world's vocabulary: the object types robots perceive, the actions they can
take, and the atomic behaviors, features and ground targets of its :class:`Registry`. A *driver*
builds the :class:`~swarm_agent.hardware.Hardware` ``swarm agent`` runs on. Both are published
by any installed distribution under an entry-point group, the shipped ones included (this
project's ``pyproject.toml``)::

    [project.entry-points."hitab_swarm.domains"]
    mining = "swarm_agent.domains.mining.plugin:DOMAIN"
    [project.entry-points."hitab_swarm.drivers"]
    sim = "sim_bridge.net_hardware:SimNetHardware"

A domain entry point names a :class:`Domain`; a driver entry point names a class (or factory)
called as ``factory(options: DriverOptions)``. Fleet specs and command lines name plugins
(``--domain my_robot``, ``--driver point_robot``); ``swarm plugins`` lists the installed ones.
An unknown name is a :class:`PluginError` naming it and the installed plugins of its group.
"""

from __future__ import annotations

import importlib.metadata as md
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from swarm_agent.hardware import FrameColumn
from swarm_agent.registry import Registry
from swarm_agent.wire.messages import ACTION_NAME_RE, NO_ACTION

__all__ = [
    "DEFAULT_DOMAIN",
    "DOMAIN_GROUP",
    "DRIVER_GROUP",
    "Domain",
    "PluginError",
    "PluginInfo",
    "installed",
    "load_domain",
    "load_driver_factory",
]

DOMAIN_GROUP = "hitab_swarm.domains"
DRIVER_GROUP = "hitab_swarm.drivers"
DEFAULT_DOMAIN = "mining"
"""The domain of commands and fleet specs that name none (the paper's mining world)."""

_KINDS = {DOMAIN_GROUP: "domain", DRIVER_GROUP: "driver"}
CONTEXTS = ("robot", "world")


class PluginError(ValueError):
    """A plugin that is not installed, cannot be imported, or is not what its group expects."""


@dataclass(frozen=True, slots=True)
class Domain:
    """What a domain declares: its types, actions and vocabulary.

    Attributes:
        name: the plugin name (the registry's name too, by convention).
        registry: atomic behaviors, features and ground targets.
        percepts: object type names by type code: what ``SensorFrame.type`` and ``p_type``
            codes mean (robot types and everything else a robot can perceive).
        actions: action names by ``ActuatorFrame.action`` code; code 0 is ``"none"`` (do
            nothing). Each is a wire action name (``ACTION_NAME_RE``: lower-case letters,
            digits, ``_``, at most 32): what ``Actuate.action.kind`` carries.
        agent_types: the robot types (each one of ``percepts``); the first is the default of
            drivers that create robots.
        context: ``"robot"`` when the behaviors run on a
            :class:`~swarm_agent.domains.robot_context.RobotContext` (``swarm agent`` can host it);
            ``"world"`` when they run inside the domain's own batch world (forage).
        columns: the per-robot readings the domain's robots report besides the generic frame's
            (``SensorFrame.extra``; :class:`~swarm_agent.hardware.FrameColumn`). A driver's
            frames carry exactly these; a ``Sensors`` message's ``extra`` may carry only these
            (and ``team``).
        attributes: the per-robot attributes the domain's behaviors read
            (``RobotContext.attributes``: an action's range, say), with their defaults for
            drivers that give none; ``speed`` (every robot's cruise speed,
            ``RobotContext.speed``) may be given here too, to default it (else 1.0).
        safe_behavior: the atomic behavior a robot runs when its watchdog trips (stand still).
        doc: one line for ``swarm plugins``.
    """

    name: str
    registry: Registry
    percepts: tuple[str, ...]
    actions: tuple[str, ...] = ("none",)
    agent_types: tuple[str, ...] = ()
    context: str = "robot"
    attributes: Mapping[str, float] = field(default_factory=dict)
    safe_behavior: str = "Stop"
    doc: str = ""
    columns: tuple[FrameColumn, ...] = ()  # last: positional construction keeps working

    def __post_init__(self) -> None:
        if not isinstance(self.registry, Registry):
            raise PluginError(f"domain {self.name!r}: registry is not a swarm_agent Registry")
        if self.context not in CONTEXTS:
            raise PluginError(f"domain {self.name!r}: context must be one of {CONTEXTS}")
        if not self.actions or self.actions[0] != NO_ACTION:
            raise PluginError(f"domain {self.name!r}: actions must start with {NO_ACTION!r} "
                              "(code 0, do nothing)")  # fmt: skip
        for what, names in (("percept", self.percepts), ("action", self.actions)):
            if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
                raise PluginError(f"domain {self.name!r}: {what} names must be unique strings")
        bad = [a for a in self.actions if not ACTION_NAME_RE.fullmatch(a)]
        if bad:
            raise PluginError(f"domain {self.name!r}: action names {bad} are not wire action "
                              f"names ({ACTION_NAME_RE.pattern})")  # fmt: skip
        if not self.registry.has_behavior(self.safe_behavior):
            raise PluginError(f"domain {self.name!r}: no safe behavior {self.safe_behavior!r} "
                              "(the watchdog's stand-still) in its registry")  # fmt: skip
        cols = [c.name for c in self.columns if isinstance(c, FrameColumn)]
        if len(cols) != len(self.columns) or len(set(cols)) != len(cols):
            raise PluginError(f"domain {self.name!r}: columns must be FrameColumns with "
                              "unique names")  # fmt: skip
        bad = [a for a in self.attributes if not (isinstance(a, str) and a.isidentifier())]
        if bad:
            raise PluginError(f"domain {self.name!r}: attribute names must be identifiers, "
                              f"got {bad}")  # fmt: skip
        stray = [t for t in self.agent_types if t not in self.percepts]
        if stray:
            raise PluginError(f"domain {self.name!r}: agent types {stray} are not percept types")

    @property
    def behaviors(self) -> list[str]:
        """Atomic behavior names, sorted."""
        return sorted(self.registry.behavior_names())

    @property
    def features(self) -> list[str]:
        """Feature names, sorted."""
        return sorted(self.registry.feature_names())

    @property
    def targets(self) -> list[str]:
        """Ground target names, sorted."""
        return sorted(self.registry.target_names())

    def type_code(self, name: str) -> int:
        """Code of a percept type name; ValueError naming the known ones."""
        try:
            return self.percepts.index(name)
        except ValueError:
            known = ", ".join(self.percepts)
            raise ValueError(
                f"unknown {self.name} object type {name!r} (known: {known})"
            ) from None

    def action_code(self, name: str) -> int:
        """Code of an action name; ValueError naming the known ones."""
        try:
            return self.actions.index(name)
        except ValueError:
            known = ", ".join(self.actions)
            raise ValueError(f"unknown {self.name} action {name!r} (known: {known})") from None

    def describe(self) -> dict[str, Any]:
        """A JSON-able summary (``swarm plugins --json``)."""
        return {
            "name": self.name,
            "context": self.context,
            "agent_types": list(self.agent_types),
            "percepts": list(self.percepts),
            "actions": list(self.actions),
            "columns": [
                {"name": c.name, "kind": c.kind, "default": c.default, "doc": c.doc}
                for c in self.columns
            ],
            "attributes": dict(self.attributes),
            "behaviors": self.behaviors,
            "features": self.features,
            "targets": self.targets,
            "safe_behavior": self.safe_behavior,
            "doc": self.doc,
        }


@dataclass(frozen=True, slots=True)
class PluginInfo:
    """One installed plugin: its name, entry point and the distribution that ships it."""

    name: str
    group: str
    value: str  # "module:attr"
    dist: str  # distribution name ("" if unknown)


def installed(group: str) -> dict[str, PluginInfo]:
    """Installed plugins of ``group`` by name (one per name: the first distribution's)."""
    if group not in _KINDS:
        raise PluginError(f"unknown plugin group {group!r} (known: {', '.join(_KINDS)})")
    out: dict[str, PluginInfo] = {}
    for ep in md.entry_points(group=group):
        dist = getattr(getattr(ep, "dist", None), "name", "") or ""
        out.setdefault(ep.name, PluginInfo(ep.name, group, ep.value, dist))
    return dict(sorted(out.items()))


def _load(group: str, name: str) -> Any:
    kind = _KINDS[group]
    if not isinstance(name, str) or not name:
        raise PluginError(f"a {kind} plugin name must be a non-empty string, got {name!r}")
    eps = [ep for ep in md.entry_points(group=group) if ep.name == name]
    if not eps:
        names = ", ".join(installed(group)) or "none"
        hint = (
            ""
            if names != "none"
            else " (is hitab-swarm installed? `pip install -e .` registers the shipped ones)"
        )
        raise PluginError(f"unknown {kind} {name!r} (installed {kind}s: {names}){hint}")
    ep = eps[0]
    try:
        return ep.load()
    except Exception as exc:  # an import error of the plugin's own module, named
        raise PluginError(
            f"{kind} {name!r} ({ep.value}) cannot be loaded: {type(exc).__name__}: {exc}"
        ) from exc


_DOMAINS: dict[str, Domain] = {}  # loaded domains by name (a domain is a module's singleton)


def load_domain(name: str = DEFAULT_DOMAIN) -> Domain:
    """The installed domain ``name``; :class:`PluginError` if unknown or not a Domain."""
    got = _DOMAINS.get(name)
    if got is not None:
        return got
    obj = _load(DOMAIN_GROUP, name)
    if not isinstance(obj, Domain):
        raise PluginError(f"domain {name!r}: its entry point names a {type(obj).__name__}, "
                          "not a swarm_agent.plugins.Domain")  # fmt: skip
    _DOMAINS[name] = obj
    return obj


def load_driver_factory(name: str) -> Callable[..., Any]:
    """The installed driver ``name`` (a class or factory taking DriverOptions)."""
    obj = _load(DRIVER_GROUP, name)
    if not callable(obj):
        raise PluginError(f"driver {name!r}: its entry point names no class or factory")
    factory: Callable[..., Any] = obj
    return factory
