"""Fleet specs: one TOML file describing every process of a fleet, for ``swarm up``.

A spec names the fleet and world, the router endpoint, the host (hierarchy, library), the sim
bridge and the agent processes. Every table is a frozen dataclass; unknown keys are rejected
with their name, so a typo never silently becomes a default. Relative paths are taken from the
directory ``swarm up`` runs in (the repository root in the examples). Example::

    fleet = "mining"
    world = "w1"
    [router]
    endpoint = "tcp/127.0.0.1:7447"
    [host]
    hierarchy = "deploy/hierarchies/mining.toml"
    library = "runs/lib"
    seed_library = "demo"
    [sim]
    map = "small"
    [[agents]]
    type = "infantry"
    count = 8

The hierarchy may instead be given inline as a top-level ``[hierarchy]`` table with the
hierarchy spec's own schema (``root`` plus ``[hierarchy.controllers.<Type>]``).

``domain = "NAME"`` (top level) names the robots' domain plugin (default mining); an agent
group's ``driver = "NAME"`` (or its older spelling ``hardware``) names a driver plugin
(``sim``, ``loopback``, any installed one: ``swarm plugins``) or a ``module:Class``. Unknown
plugin names are refused with the installed ones listed.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from controller_host.spec import HierarchySpec, SpecError, load_spec, spec_from_mapping
from swarm_agent.plugins import (
    DRIVER_GROUP,
    PluginError,
    installed,
    load_domain,
)
from swarm_agent.wire.keys import KeyFormatError, validate_name, validate_type

__all__ = [
    "AgentGroup",
    "FleetSpec",
    "FleetSpecError",
    "HostSpec",
    "RouterSpec",
    "SimSpec",
    "load_fleet",
    "parse_fleet",
]


class FleetSpecError(ValueError):
    """A fleet spec is malformed; the message names the file, table and key."""


@dataclass(frozen=True, slots=True)
class RouterSpec:
    """The fleet's Zenoh router (``swarm router``); every other process is its client."""

    endpoint: str = "tcp/127.0.0.1:7447"  # where the router listens and clients connect
    config: str | None = None  # optional zenoh JSON5 for the router (TLS/ACL profile)
    client_config: str | None = None  # optional zenoh JSON5 for every client (its certs)


@dataclass(frozen=True, slots=True)
class HostSpec:
    """The controller host (``swarm host``)."""

    hierarchy: str | None = None  # hierarchy spec file; or a top-level [hierarchy] table
    library: str = "runs/lib"  # behavior library folder (kept across runs)
    seed_library: str = "none"  # "demo": fill an empty library with the demo behaviors
    root_behavior: str | None = None  # top controller's behavior (None: the demo's default)
    rate: float = 10.0  # controller ticks per second
    clock: str = "realtime"  # "realtime" | "lockstep" (must match the sim and agents)
    debounce: float = 0.5  # roster quiet time before rescaling, seconds
    args: tuple[str, ...] = ()  # extra `swarm host` flags, passed through


@dataclass(frozen=True, slots=True)
class SimSpec:
    """The simulator bridge (``swarm sim serve``); absent for a fleet of real robots."""

    map: str = "small"  # "small" (580) or "large" (1080)
    teams: int = 1  # mining teams in the world
    allocation: str = "hierarchy"  # Table 1 column: "hierarchy" or "baseline"
    seed: int = 0  # world seed
    rate: float = 10.0  # world ticks per second
    clock: str = "realtime"  # "realtime" | "lockstep"
    args: tuple[str, ...] = ()  # extra `swarm sim serve` flags, passed through


@dataclass(frozen=True, slots=True)
class AgentGroup:
    """Agents of one type: ``count`` robots with ids ``<type>-<first>``..., one process each."""

    type: str  # agent type (the sim's robot type for sim hardware)
    count: int  # how many robots
    first: int = 0  # index of the first id (ids are "<type>-<k>", as the sim names robots)
    per_process: int = 1  # robots per process; 1 = one process per robot (the real layout)
    hardware: str = "sim"  # a driver plugin ("sim": sim:<world>, "loopback", ...) or "module:Class"
    rate: float = 10.0  # agent ticks per second (realtime)
    clock: str = "realtime"  # "realtime" | "lockstep"
    args: tuple[str, ...] = ()  # extra `swarm agent` flags, passed through
    driver_args: tuple[str, ...] = ()  # `--driver-arg KEY=VALUE` items for the driver

    def ids(self) -> list[str]:
        """Every robot id of the group."""
        return [f"{self.type}-{k}" for k in range(self.first, self.first + self.count)]


@dataclass(frozen=True, slots=True)
class FleetSpec:
    """A whole fleet: what ``swarm up`` starts, in order router, host + sim, agents."""

    fleet: str  # fleet name: the swarm/<fleet>/ namespace
    world: str = "w1"  # sim world name: the sim/<world>/ namespace
    router: RouterSpec = field(default_factory=RouterSpec)
    host: HostSpec = field(default_factory=HostSpec)
    sim: SimSpec | None = None
    agents: tuple[AgentGroup, ...] = ()
    hierarchy_inline: Mapping[str, Any] | None = None  # a [hierarchy] table, if given
    source: str = "<fleet>"  # where the spec came from (error messages)
    domain: str | None = None  # the robots' domain plugin (None: the default, mining)

    def hierarchy_spec(self) -> HierarchySpec:
        """The host's hierarchy, from the file or the inline table."""
        try:
            if self.hierarchy_inline is not None:
                return spec_from_mapping(self.hierarchy_inline)
            assert self.host.hierarchy is not None
            return load_spec(self.host.hierarchy)
        except (SpecError, OSError) as exc:
            raise FleetSpecError(f"{self.source}: hierarchy: {exc}") from None

    @property
    def robot_count(self) -> int:
        """Robots over all agent groups."""
        return sum(g.count for g in self.agents)


_TOP = {"fleet", "world", "domain", "router", "host", "sim", "agents", "hierarchy"}
_CLOCKS = ("realtime", "lockstep")


def _unknown(where: str, unknown: list[str], allowed: set[str]) -> str:
    bad, ok = ", ".join(map(repr, unknown)), ", ".join(sorted(allowed))
    return f"{where}: unknown key {bad} (allowed: {ok})"


def _build(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, Mapping):
        raise FleetSpecError(f"{where}: must be a table")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise FleetSpecError(_unknown(where, unknown, names))
    kw: dict[str, Any] = {}
    for f in fields(cls):
        if f.name not in table:
            continue
        v = table[f.name]
        if f.name in ("args", "driver_args"):
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise FleetSpecError(f"{where}.{f.name}: must be an array of strings")
            v = tuple(v)
        kw[f.name] = v
    try:
        obj = cls(**kw)
    except TypeError as exc:
        raise FleetSpecError(f"{where}: {exc}") from None
    _check_types(obj, where)
    return obj


def _check_types(obj: Any, where: str) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        t = str(f.type)
        if t.startswith("int") and (not isinstance(v, int) or isinstance(v, bool)):
            raise FleetSpecError(f"{where}.{f.name}: must be an integer, got {v!r}")
        if t.startswith("float") and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise FleetSpecError(f"{where}.{f.name}: must be a number, got {v!r}")
        if t.startswith("str") and not (isinstance(v, str) or (v is None and "None" in t)):
            raise FleetSpecError(f"{where}.{f.name}: must be a string, got {v!r}")
    for name in ("clock",):
        if hasattr(obj, name) and getattr(obj, name) not in _CLOCKS:
            raise FleetSpecError(f"{where}.{name}: must be one of {_CLOCKS}")
    for name in ("rate", "debounce"):
        if hasattr(obj, name) and getattr(obj, name) <= 0 and name == "rate":
            raise FleetSpecError(f"{where}.{name}: must be > 0")


def parse_fleet(text: str, *, source: str = "<fleet>") -> FleetSpec:
    """Parse fleet-spec TOML text.

    Raises:
        FleetSpecError: bad TOML, an unknown key (named), a wrong type or an impossible value.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FleetSpecError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise FleetSpecError(_unknown(source, unknown, _TOP))
    if "fleet" not in data:
        raise FleetSpecError(f"{source}: missing 'fleet' (the fleet name)")
    try:
        fleet = validate_name(data["fleet"], "fleet name")
        world = validate_name(data.get("world", "w1"), "world name")
    except KeyFormatError as exc:
        raise FleetSpecError(f"{source}: {exc}") from None
    router = _build(RouterSpec, data.get("router", {}), f"{source}: router")
    host = _build(HostSpec, data.get("host", {}), f"{source}: host")
    if host.seed_library not in ("none", "demo"):
        raise FleetSpecError(f"{source}: host.seed_library must be 'none' or 'demo'")
    sim = _build(SimSpec, data["sim"], f"{source}: sim") if "sim" in data else None
    if sim is not None:
        if sim.map not in ("small", "large"):
            raise FleetSpecError(f"{source}: sim.map must be 'small' or 'large'")
        if sim.teams < 1:
            raise FleetSpecError(f"{source}: sim.teams must be >= 1")
    raw_agents = data.get("agents", [])
    if not isinstance(raw_agents, list):
        raise FleetSpecError(f"{source}: agents must be an array of tables ([[agents]])")
    domain = data.get("domain")
    if domain is not None:
        if not isinstance(domain, str):
            raise FleetSpecError(f"{source}: domain must be a string (a domain plugin's name)")
        try:
            dom = load_domain(domain)
        except PluginError as exc:
            raise FleetSpecError(f"{source}: domain: {exc}") from None
        if dom.context != "robot":
            raise FleetSpecError(f"{source}: domain {domain!r} runs in its own batch world, "
                                 "not on robots: a fleet needs a robot domain")  # fmt: skip
    agents = []
    seen: set[str] = set()
    for i, a in enumerate(raw_agents):
        where = f"{source}: agents[{i}]"
        if isinstance(a, Mapping) and "driver" in a:
            if "hardware" in a:
                raise FleetSpecError(f"{where}: give driver or hardware (its older name), not both")
            a = {("hardware" if k == "driver" else k): v for k, v in a.items()}
        g = _build(AgentGroup, a, where)
        try:
            validate_type(g.type)
        except KeyFormatError as exc:
            raise FleetSpecError(f"{where}: {exc}") from None
        if g.count < 1 or g.first < 0 or g.per_process < 1:
            raise FleetSpecError(f"{where}: count and per_process must be >= 1, first >= 0")
        if ":" not in g.hardware and g.hardware not in installed(DRIVER_GROUP):
            names = ", ".join(installed(DRIVER_GROUP)) or "none"
            raise FleetSpecError(f"{where}.driver: unknown driver {g.hardware!r} (installed "
                                 f"drivers: {names}; or a 'module:Class')")  # fmt: skip
        if g.hardware == "sim" and sim is None:
            raise FleetSpecError(f"{where}: sim hardware but the spec has no [sim] table")
        dup = seen & set(g.ids())
        if dup:
            raise FleetSpecError(f"{where}: robot id(s) {sorted(dup)[:3]} given twice")
        seen |= set(g.ids())
        agents.append(g)
    inline = data.get("hierarchy")
    if (inline is None) == (host.hierarchy is None):
        raise FleetSpecError(
            f"{source}: give the hierarchy once: host.hierarchy = FILE or a [hierarchy] table"
        )
    spec = FleetSpec(fleet, world, router, host, sim, tuple(agents), inline, source, domain)
    spec.hierarchy_spec()  # fail now, not when the host starts
    return spec


def load_fleet(path: str | Path) -> FleetSpec:
    """Read and parse a fleet spec file."""
    p = Path(path)
    try:
        text = p.read_text("utf-8")
    except OSError as exc:
        raise FleetSpecError(f"cannot read fleet spec {p}: {exc}") from None
    return parse_fleet(text, source=str(p))
