"""Robot drivers for ``swarm agent``: the ``--hardware`` loader and a built-in loopback driver.

``--hardware`` names a driver class by entry point, ``package.module:Class``; ``sim:<world>``
is short for ``sim_bridge.net_hardware:SimNetHardware`` on world ``<world>``. The agent builds
the driver as ``Class(options)`` with a :class:`DriverOptions` and expects an object that
implements :class:`~swarm_agent.hardware.Hardware` plus ``robots()`` (see docs/drivers.md for
the whole interface, its optional parts and an example).

:class:`LoopbackDriver` integrates velocity commands kinematically (no physics, no perception):
for robots without a simulator, for trying an agent on a laptop, and for tests.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_agent.domains.mining_types import type_code
from swarm_agent.hardware import ActuatorFrame, Hardware, SensorFrame
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.keys import KeyFormatError, validate_id, validate_type

__all__ = [
    "SIM_DRIVER",
    "DriverError",
    "DriverOptions",
    "LoopbackDriver",
    "Robot",
    "load_driver",
    "resolve_entry_point",
]

SIM_DRIVER = "sim_bridge.net_hardware:SimNetHardware"
"""The driver ``--hardware sim:<world>`` stands for."""


class DriverError(ValueError):
    """A ``--hardware`` spec that cannot be loaded, or a driver that breaks the interface."""


@dataclass(frozen=True, slots=True)
class Robot:
    """One robot a driver controls: agent id (wire id), agent type and world id."""

    id: str
    type: str
    wid: int


@dataclass(frozen=True, slots=True)
class DriverOptions:
    """What the agent tells a driver when it builds it (``Class(options)``)."""

    target: str = ""  # the text after "sim:" (the world name); "" for module:Class drivers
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


def resolve_entry_point(spec: str) -> Any:
    """``package.module:Class`` -> the class (DriverError naming what is wrong)."""
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise DriverError(f"--hardware {spec!r}: expected 'sim:<world>' or 'package.module:Class'")
    module_name, attr = spec.split(":")
    if not module_name or not attr:
        raise DriverError(f"--hardware {spec!r}: expected 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DriverError(f"--hardware {spec!r}: cannot import {module_name!r} ({exc})") from None
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise DriverError(f"--hardware {spec!r}: {module_name} has no {attr!r}") from None
    if not callable(obj):
        raise DriverError(f"--hardware {spec!r}: {attr!r} is not a class or factory")
    return obj


def load_driver(spec: str, options: DriverOptions) -> Any:
    """Build the driver ``spec`` names and check that it implements the interface."""
    if isinstance(spec, str) and spec.startswith("sim:"):
        world = spec[4:]
        if not world:
            raise DriverError("--hardware sim:<world> needs a world name")
        cls, options = resolve_entry_point(SIM_DRIVER), _with_target(options, world)
    else:
        cls = resolve_entry_point(spec)
    try:
        hw: Any = cls(options)
    except TypeError as exc:
        raise DriverError(
            f"--hardware {spec!r}: cannot build it from DriverOptions ({exc})"
        ) from None
    missing = [m for m in ("robot_ids", "read", "write", "close", "robots") if not hasattr(hw, m)]
    implements = isinstance(hw, Hardware)  # kept apart: narrowing would hide robots()
    if missing or not implements:
        raise DriverError(f"--hardware {spec!r}: the driver lacks {missing or 'Hardware methods'}")
    robots = hw.robots()
    if not robots:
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
    return hw


def _with_target(options: DriverOptions, target: str) -> DriverOptions:
    fields = {f: getattr(options, f) for f in DriverOptions.__dataclass_fields__}
    fields["target"] = target
    return DriverOptions(**fields)


def _arg(args: Mapping[str, str], key: str, default: float) -> float:
    try:
        v = float(args.get(key, default))
    except ValueError:
        raise DriverError(f"--driver-arg {key}={args.get(key)!r} is not a number") from None
    if not math.isfinite(v):
        raise DriverError(f"--driver-arg {key} must be finite")
    return v


class LoopbackDriver:
    """Kinematic robots: position += velocity (clamped to ``speed``) each tick, no perception.

    Options: ``--id`` or ``--count``/``--id-prefix``, ``--type`` (default ``infantry``), and
    ``--driver-arg`` ``x0``, ``y0``, ``spacing`` (start grid), ``speed`` (units per tick),
    ``wid_base`` (first world id).
    """

    clocked = False  # the agent paces ticks at --rate

    def __init__(self, options: DriverOptions) -> None:
        self.type = options.agent_type or "infantry"
        type_code(self.type)  # ValueError naming the known types
        n = len(options.robot_ids) or max(1, options.count)
        prefix = options.id_prefix or f"{self.type}-"
        ids = list(options.robot_ids) or [f"{prefix}{k + options.skip}" for k in range(n)]
        base = int(_arg(options.args, "wid_base", 0))
        self._robots = [Robot(i, self.type, base + k) for k, i in enumerate(ids)]
        self.speed = _arg(options.args, "speed", 1.0)
        x0, y0 = _arg(options.args, "x0", 50.0), _arg(options.args, "y0", 50.0)
        spacing = _arg(options.args, "spacing", 10.0)
        self.frame = SensorFrame.empty(n)
        self.frame.ids = np.array([r.wid for r in self._robots], dtype=np.int64)
        self.frame.type[:] = type_code(self.type)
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
        heading = np.where(np.isfinite(face), face, np.arctan2(vel[:, 1], vel[:, 0]))
        f = self.frame
        f.heading = np.where(moving | np.isfinite(face), heading, f.heading)
        f.pos = f.pos + vel
        f.vel = vel
        f.tick += 1
        self.writes += 1

    def close(self) -> None:
        """Nothing to release."""
        self.closed = True
