"""Robot drivers for ``swarm agent``: the driver loader and a built-in loopback driver.

A driver is named by plugin (an entry point of the ``hitab_swarm.drivers`` group, see
:mod:`swarm_agent.plugins`), optionally with a target after a colon: ``--driver loopback``,
``--hardware sim:w1`` (the ``sim`` plugin on world ``w1``). A ``package.module:Class`` names a
driver class directly. The agent builds the driver as ``factory(options)`` with a
:class:`DriverOptions` and expects an object that implements
:class:`~swarm_agent.hardware.Hardware` (see docs/drivers.md for the interface and an example;
:func:`swarm_agent.hardware_conformance.check_driver` checks one).

:class:`LoopbackDriver` integrates velocity commands kinematically (no physics, no perception):
for robots without a simulator, for trying an agent on a laptop, and for tests.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from swarm_agent import libm
from swarm_agent.hardware import ActuatorFrame, Hardware, HardwareBase, Robot, SensorFrame
from swarm_agent.plugins import DRIVER_GROUP, Domain, PluginError, installed, load_domain
from swarm_agent.plugins import load_driver_factory as _plugin_factory
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.keys import KeyFormatError, validate_id, validate_type

__all__ = [
    "HARDWARE_MEMBERS",
    "DriverError",
    "DriverOptions",
    "LoopbackDriver",
    "Robot",
    "load_driver",
    "resolve_entry_point",
]

#: What the agent calls on a driver (the members of :class:`~swarm_agent.hardware.Hardware`).
HARDWARE_MEMBERS = (
    "clocked", "robots", "robot_ids", "read", "write", "close", "attributes", "world_size",
    "known_ids",
)  # fmt: skip


class DriverError(ValueError):
    """A driver name or spec that cannot be loaded, or a driver that breaks the interface."""


@dataclass(frozen=True, slots=True)
class DriverOptions:
    """What the agent tells a driver when it builds it (``factory(options)``)."""

    target: str = ""  # the text after "NAME:" (the sim's world name); "" if none
    session: Any = None  # the agent's zenoh session: one session per process, reuse it
    robot_ids: tuple[str, ...] = ()  # --id: the robots to host, by agent id
    count: int = 0  # --count: how many robots to host (when no ids are named)
    id_prefix: str = ""  # --id-prefix: only robots whose id starts with this
    skip: int = 0  # --skip: leave the first k matching robots to other processes
    agent_type: str | None = None  # --type: only robots of this type / the type to create
    lockstep: bool = False  # --clock lockstep
    seed: int = 0  # --seed (drivers that randomize start poses use it)
    counter: RejectCounter = field(default_factory=RejectCounter)  # count bad input here
    args: Mapping[str, str] = field(default_factory=dict)  # --driver-arg key=value pairs
    domain: Domain | None = None  # --domain: what the frames' type and action codes mean


def resolve_entry_point(spec: str) -> Any:
    """``package.module:Class`` -> the class (DriverError naming what is wrong)."""
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise DriverError(f"--hardware {spec!r}: expected an installed driver "
                          f"({_installed_names()}) or 'package.module:Class'")  # fmt: skip
    module_name, attr = spec.split(":")
    if not module_name or not attr:
        raise DriverError(f"--hardware {spec!r}: expected 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DriverError(f"--hardware {spec!r}: cannot import {module_name!r} ({exc}); "
                          f"installed drivers: {_installed_names()}") from None  # fmt: skip
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise DriverError(f"--hardware {spec!r}: {module_name} has no {attr!r}") from None
    if not callable(obj) or isinstance(obj, str):
        raise DriverError(f"--hardware {spec!r}: {attr!r} is not a class or factory")
    return obj


def _installed_names() -> str:
    return ", ".join(installed(DRIVER_GROUP)) or "none"


def resolve_driver(spec: str) -> tuple[Any, str]:
    """``NAME[:TARGET]`` (an installed driver plugin) or ``package.module:Class`` -> (the
    factory, the target text)."""
    if not isinstance(spec, str) or not spec:
        raise DriverError(f"driver {spec!r}: expected a driver name or 'package.module:Class'")
    name, _, target = spec.partition(":")
    if name in installed(DRIVER_GROUP):
        try:
            return _plugin_factory(name), target
        except PluginError as exc:
            raise DriverError(str(exc)) from None
    if "." not in name and ":" not in spec:
        raise DriverError(f"unknown driver {spec!r} (installed drivers: {_installed_names()}); "
                          "expected an installed driver or 'package.module:Class'")  # fmt: skip
    return resolve_entry_point(spec), ""


def load_driver(spec: str, options: DriverOptions) -> Hardware:
    """Build the driver ``spec`` names and check that it implements the interface.

    ``spec``: an installed driver ``NAME`` or ``NAME:TARGET`` (``sim:w1``), or
    ``package.module:Class``.
    """
    cls, target = resolve_driver(spec)
    if ":" in spec and not target and "." not in spec.partition(":")[0]:
        raise DriverError(f"--hardware {spec!r}: nothing after the colon (sim:<world> needs a "
                          "world name)")  # fmt: skip
    if target:
        options = replace(options, target=target)
    try:
        hw: Hardware = cls(options)
    except TypeError as exc:
        raise DriverError(
            f"--hardware {spec!r}: cannot build it from DriverOptions ({exc})"
        ) from None
    missing = [m for m in HARDWARE_MEMBERS if not hasattr(hw, m)]
    if missing:
        close = getattr(hw, "close", None)
        if callable(close):
            close()
        raise DriverError(f"--hardware {spec!r}: the driver lacks {missing} (subclass "
                          "swarm_agent.hardware.HardwareBase for the optional ones)")  # fmt: skip
    robots = list(hw.robots())
    if not robots:
        hw.close()
        raise DriverError(f"--hardware {spec!r}: the driver controls no robot")
    try:
        for r in robots:
            validate_id(r.id, "robot id")
            validate_type(r.type, "robot type")
    except (AttributeError, KeyFormatError) as exc:
        hw.close()
        raise DriverError(f"--hardware {spec!r}: bad robot description ({exc})") from None
    if len({r.id for r in robots}) != len(robots):
        hw.close()
        raise DriverError(f"--hardware {spec!r}: robot ids are not unique")
    domain = options.domain
    if domain is not None and domain.agent_types:
        stray = sorted({r.type for r in robots} - set(domain.agent_types))
        if stray:
            hw.close()
            known = ", ".join(domain.agent_types)
            raise DriverError(f"--hardware {spec!r}: robot type(s) {stray} are not robot types "
                              f"of domain {domain.name!r} ({known})")  # fmt: skip
    return hw


def _arg(args: Mapping[str, str], key: str, default: float) -> float:
    try:
        v = float(args.get(key, default))
    except ValueError:
        raise DriverError(f"--driver-arg {key}={args.get(key)!r} is not a number") from None
    if not math.isfinite(v):
        raise DriverError(f"--driver-arg {key} must be finite")
    return v


class LoopbackDriver(HardwareBase):
    """Kinematic robots: position += velocity (clamped to ``speed``) each tick, no perception.

    Options: ``--id`` or ``--count``/``--id-prefix``, ``--type`` (default: the domain's first
    robot type), and ``--driver-arg`` ``x0``, ``y0``, ``spacing`` (start grid), ``speed`` (units
    per tick), ``wid_base`` (first world id). The domain (``--domain``, default mining) says
    which type code the frames carry.
    """

    clocked = False  # the agent paces ticks at --rate

    def __init__(self, options: DriverOptions) -> None:
        domain = options.domain or load_domain()
        self.type = options.agent_type or (domain.agent_types or domain.percepts)[0]
        code = domain.type_code(self.type)  # ValueError naming the known types
        n = len(options.robot_ids) or max(1, options.count)
        prefix = options.id_prefix or f"{self.type}-"
        ids = list(options.robot_ids) or [f"{prefix}{k + options.skip}" for k in range(n)]
        base = int(_arg(options.args, "wid_base", 0))
        self._robots = [Robot(i, self.type, base + k) for k, i in enumerate(ids)]
        self.speed = _arg(options.args, "speed", 1.0)
        x0, y0 = _arg(options.args, "x0", 50.0), _arg(options.args, "y0", 50.0)
        spacing = _arg(options.args, "spacing", 10.0)
        self.frame = SensorFrame.empty(n, domain.columns)  # the domain's columns at defaults
        self.frame.ids = np.array([r.wid for r in self._robots], dtype=np.int64)
        self.frame.type[:] = code
        self.frame.pos = np.column_stack((x0 + spacing * np.arange(n), np.full(n, y0)))
        self.writes = 0
        self.closed = False

    def robots(self) -> list[Robot]:
        """The robots this driver controls."""
        return list(self._robots)

    def robot_ids(self) -> list[int]:
        """World ids, in row order."""
        return [r.wid for r in self._robots]

    def read(self, timeout: float) -> SensorFrame | None:
        """The current state (never blocks)."""
        return self.frame

    def write(self, tick: int, act: ActuatorFrame) -> None:
        """Integrate one tick of velocity commands."""
        if tick != self.frame.tick:
            return  # a command for another tick: latest wins, this one is late
        vel = np.nan_to_num(np.asarray(act.vel, dtype=np.float64))
        sp = np.hypot(vel[:, 0], vel[:, 1])
        vel = vel * np.where(sp > self.speed, self.speed / np.maximum(sp, 1e-300), 1.0)[:, None]
        moving = sp > 1e-9
        face = np.asarray(act.face, dtype=np.float64)
        heading = np.where(np.isfinite(face), face, libm.arctan2(vel[:, 1], vel[:, 0]))
        f = self.frame
        f.heading = np.where(moving | np.isfinite(face), heading, f.heading)
        f.pos = f.pos + vel
        f.vel = vel
        f.tick += 1
        self.writes += 1

    def close(self) -> None:
        """Nothing to release."""
        self.closed = True
