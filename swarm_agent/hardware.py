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

import enum
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Action",
    "ActuatorFrame",
    "Hardware",
    "PerceptFlag",
    "SensorFrame",
]


class Action(enum.IntEnum):
    """Discrete actions a robot can take in a tick (besides moving)."""

    NONE = 0
    """Do nothing besides moving."""
    ATTACK = 1
    """Attack the object ``action_target`` (must be in attack range)."""
    SHIELD = 2
    """Shield the agent ``action_target`` (absorb attacks aimed at it while in shield radius)."""
    ATTACH = 3
    """Attach to the ore deposit ``action_target`` (must be within reach)."""
    MINE = 4
    """Mine the deposit the robot is attached to."""
    DETACH = 5
    """Let go of the attached deposit."""


class PerceptFlag(enum.IntFlag):
    """Status bits of a perceived object."""

    NONE = 0
    MINED = 1
    """A deposit that is being mined now."""
    ATTACHED = 2
    """A deposit with at least one agent attached."""
    DISABLED = 4
    """An agent at zero health (disabled or waiting to respawn)."""
    SPOTTED = 8
    """An adversary that a spotter of the observer's team currently spots."""
    FRIEND = 16
    """An agent of the observer's side (mining agents for mining agents, archers for archers)."""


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
        self.action.fill(int(Action.NONE))
        self.target.fill(-1)


@runtime_checkable
class Hardware(Protocol):
    """What a robot driver implements so that ``swarm agent`` can run on it.

    A driver may stand for one robot (n = 1) or several. ``read`` blocks at most ``timeout``
    seconds and returns the latest readings; ``write`` sends one tick's commands.
    """

    def robot_ids(self) -> list[int]:
        """World ids of the robots this driver controls, in row order."""
        ...

    def read(self, timeout: float) -> SensorFrame | None:
        """The newest sensor frame, or None if none arrived within ``timeout`` seconds."""
        ...

    def write(self, tick: int, act: ActuatorFrame) -> None:
        """Send the commands for ``tick``."""
        ...

    def close(self) -> None:
        """Release the hardware (stop motors)."""
        ...
