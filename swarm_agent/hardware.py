"""The hardware interface: what a robot driver (or the simulator) gives the engine, as arrays.

Defined once and used in both run modes:

* batch: the simulator fills one :class:`SensorFrame` for every robot and reads one
  :class:`ActuatorFrame` back, each step;
* distributed: an agent process assembles the same frames from its robots' sensor messages (or
  from a real driver implementing :class:`Hardware`) and sends the actuator rows back.

Perception is variable-length per robot, so it is stored CSR-style: flat arrays of observations
with ``p_owner`` telling which robot (row of the frame) made each observation, sorted by owner.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "NO_ACTION",
    "ActuatorFrame",
    "Hardware",
    "HardwareBase",
    "Robot",
    "SensorFrame",
]


NO_ACTION = 0
"""The action code every domain reserves for "do nothing besides moving"."""


@dataclass(slots=True)
class SensorFrame:
    """Sensor readings of n robots at one tick (rows are robots).

    Attributes:
        tick: the world tick the readings belong to.
        ids: (n,) world object id of each robot.
        type: (n,) agent type code (the domain's table maps codes to names).
        team: (n,) team number (-1 for none, e.g. adversaries).
        pos: (n, 2) position, world units.
        heading: (n,) heading, radians in [-pi, pi).
        vel: (n, 2) velocity, units per tick.
        health, max_health: (n,) current and maximum health.
        disabled: (n,) True while at zero health (disabled / waiting to respawn).
        attached: (n,) id of the deposit the robot is attached to, -1 if none.
        mining: (n,) True if the robot mined ore this tick.
        ore: (n,) ore this robot has mined in total.
        p_owner: (m,) row of the robot that made each observation (sorted ascending).
        p_type: (m,) type code of the observed object.
        p_id: (m,) world id of the observed object.
        p_rel: (m, 2) observed position relative to the observer, world axes.
        p_dist: (m,) distance to it.
        p_flags: (m,) :class:`PerceptFlag` bits.
    """

    tick: int
    ids: np.ndarray
    type: np.ndarray
    team: np.ndarray
    pos: np.ndarray
    heading: np.ndarray
    vel: np.ndarray
    health: np.ndarray
    max_health: np.ndarray
    disabled: np.ndarray
    attached: np.ndarray
    mining: np.ndarray
    ore: np.ndarray
    p_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p_type: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p_rel: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    p_dist: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p_flags: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.ids)

    @classmethod
    def empty(cls, n: int) -> SensorFrame:
        """A frame of n robots with zeroed readings and no perception."""
        return cls(
            tick=0,
            ids=np.arange(n, dtype=np.int64),
            type=np.zeros(n, dtype=np.int64),
            team=np.full(n, -1, dtype=np.int64),
            pos=np.zeros((n, 2)),
            heading=np.zeros(n),
            vel=np.zeros((n, 2)),
            health=np.ones(n),
            max_health=np.ones(n),
            disabled=np.zeros(n, dtype=bool),
            attached=np.full(n, -1, dtype=np.int64),
            mining=np.zeros(n, dtype=bool),
            ore=np.zeros(n),
        )

    def percept_slices(self) -> np.ndarray:
        """(n + 1,) offsets: observations of robot i are ``[off[i], off[i+1])``."""
        return np.searchsorted(self.p_owner, np.arange(self.n + 1))


@dataclass(slots=True)
class ActuatorFrame:
    """Commands for n robots for one tick.

    Attributes:
        vel: (n, 2) desired velocity, world units per tick (the world clamps to the robot's max).
        face: (n,) desired heading in radians, NaN to face along the velocity.
        action: (n,) :class:`Action` code.
        target: (n,) world id the action applies to (-1 if none).
    """

    vel: np.ndarray
    face: np.ndarray
    action: np.ndarray
    target: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> ActuatorFrame:
        """Stand still, face along velocity, no action."""
        return cls(
            vel=np.zeros((n, 2)),
            face=np.full(n, np.nan),
            action=np.zeros(n, dtype=np.int64),
            target=np.full(n, -1, dtype=np.int64),
        )

    def clear(self) -> None:
        """Reset to 'stand still, no action' in place (done before each tick's behaviors)."""
        self.vel.fill(0.0)  # fill: a third cheaper than slice assignment, same values
        self.face.fill(np.nan)
        self.action.fill(NO_ACTION)
        self.target.fill(-1)


@dataclass(frozen=True, slots=True)
class Robot:
    """One robot a driver controls: agent id (its wire id), agent type and world id."""

    id: str
    type: str
    wid: int


@runtime_checkable
class Hardware(Protocol):
    """What a robot driver implements so that ``swarm agent`` can run on it: everything the
    agent process calls, nothing else (docs/drivers.md; :class:`HardwareBase` gives the
    defaults of the last four members).

    A driver may stand for one robot (n = 1) or several; rows of its frames are its robots in
    the order of :meth:`robots`. ``read`` blocks at most ``timeout`` seconds and returns the
    latest readings; ``write`` sends one tick's commands. Run
    :func:`swarm_agent.hardware_conformance.check_driver` on a driver to check it.
    """

    clocked: bool
    """True if ``read`` waits for the hardware's own ticks (a simulator); False: the agent
    paces itself at ``--rate`` and calls ``read(0)`` once a period."""

    def robots(self) -> Sequence[Robot]:
        """The robots this driver controls (agent id, type, world id), in row order."""
        ...

    def robot_ids(self) -> list[int]:
        """World ids of the robots this driver controls, in row order."""
        ...

    def read(self, timeout: float) -> SensorFrame | None:
        """The newest sensor frame, or None if none arrived within ``timeout`` seconds."""
        ...

    def write(self, tick: int, act: ActuatorFrame) -> None:
        """Send the commands for ``tick`` (computed from the frame of that tick)."""
        ...

    def close(self) -> None:
        """Release the hardware (stop motors)."""
        ...

    def attributes(self) -> Mapping[str, np.ndarray] | None:
        """Per-robot RobotContext attributes (``robot_runtime.ROBOT_ATTRIBUTES``), (n,) each;
        None: the domain's defaults."""
        ...

    def world_size(self) -> tuple[float, float] | None:
        """(width, height) of the world, so random walks turn back at the walls; None: open."""
        ...

    def known_ids(self) -> Mapping[str, int]:
        """Agent id -> world id of robots this driver can name besides its own (hierarchy
        targets); may be empty."""
        ...


class HardwareBase:
    """Defaults of the optional part of :class:`Hardware`, for drivers to subclass: unclocked,
    the domain's attributes, no world size, no other robots known."""

    clocked: bool = False

    def attributes(self) -> Mapping[str, np.ndarray] | None:
        """None: the domain's default attributes."""
        return None

    def world_size(self) -> tuple[float, float] | None:
        """None: an open plane."""
        return None

    def known_ids(self) -> Mapping[str, int]:
        """No robots besides the driver's own."""
        return {}


def __getattr__(name: str) -> Any:
    """``hardware.Action`` / ``hardware.PerceptFlag``: the mining domain's codes, which lived
    here before domains were plugins; kept so existing imports work. New code imports them from
    :mod:`swarm_agent.domains.mining_types` (or its own domain)."""
    if name in ("Action", "PerceptFlag"):
        from swarm_agent.domains import mining_types

        return getattr(mining_types, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
