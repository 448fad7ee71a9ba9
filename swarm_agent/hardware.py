"""The hardware interface: what a robot driver (or the simulator) gives the engine, as arrays.

Defined once and used in both run modes:

* batch: the simulator fills one :class:`SensorFrame` for every robot and reads one
  :class:`ActuatorFrame` back, each step;
* distributed: an agent process assembles the same frames from its robots' sensor messages (or
  from a real driver implementing :class:`Hardware`) and sends the actuator rows back.

Perception is variable-length per robot, so it is stored CSR-style: flat arrays of observations
with ``p_owner`` telling which robot (row of the frame) made each observation, sorted by owner.

A frame's fixed fields are what every robot has (ids, type, team, pose, velocity, health). What a
domain's robots sense besides (a mining robot's deposit, a carried load) is a per-robot column
the domain declares (:class:`FrameColumn`, ``Domain.columns``) and the frame carries in
``extra``; this module names no domain.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "COLUMN_DTYPES",
    "NO_ACTION",
    "ActuatorFrame",
    "FrameColumn",
    "FrameError",
    "Hardware",
    "HardwareBase",
    "Robot",
    "SensorFrame",
]


NO_ACTION = 0
"""The action code every domain reserves for "do nothing besides moving"."""

COLUMN_DTYPES = {
    "int": np.dtype(np.int64),
    "bool": np.dtype(np.bool_),
    "float": np.dtype(np.float64),
}
"""The kinds of a per-robot frame column and the numpy dtype each is stored as."""

_INT_BOUND = 1 << 53  # ints travel as float64 on the wire (Sensors.extra): exact up to 2**53


class FrameError(ValueError):
    """A sensor frame (or a reading for it) that does not match its domain's columns."""


@dataclass(frozen=True, slots=True)
class FrameColumn:
    """One per-robot reading a domain adds to the generic :class:`SensorFrame` (``frame.extra``).

    Attributes:
        name: the column's key in ``SensorFrame.extra`` and in a ``Sensors`` message's ``extra``.
        kind: ``"int"``, ``"bool"`` or ``"float"`` (stored as int64, bool, float64).
        default: the value of a robot that does not report it (``SensorFrame.empty``, a
            ``Sensors`` message without the key).
        lo, hi: the accepted range (ints: inclusive bounds; floats: finite and within them).
        doc: one line for the domain's documentation.
    """

    name: str
    kind: str
    default: float = 0.0
    lo: float = -float(_INT_BOUND)
    hi: float = float(_INT_BOUND)
    doc: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"frame column name {self.name!r} must be an identifier")
        if self.name in _FIXED_NAMES:
            raise ValueError(f"frame column {self.name!r} is a fixed SensorFrame field")
        if self.kind not in COLUMN_DTYPES:
            raise ValueError(f"frame column {self.name!r}: kind {self.kind!r} is not one of "
                             f"{sorted(COLUMN_DTYPES)}")  # fmt: skip
        if not self.lo <= self.hi:
            raise ValueError(f"frame column {self.name!r}: lo {self.lo} > hi {self.hi}")
        why = self.problem(self.default)
        if why is not None:
            raise ValueError(f"frame column {self.name!r}: default {why}")

    @property
    def dtype(self) -> np.dtype[Any]:
        """The numpy dtype of the column."""
        return COLUMN_DTYPES[self.kind]

    def full(self, n: int) -> np.ndarray:
        """(n,) of the default."""
        return np.full(n, self.default, dtype=self.dtype)

    def problem(self, v: object) -> str | None:
        """Why ``v`` (a wire float) is not a reading of this column, or None if it is."""
        if not isinstance(v, int | float) or not math.isfinite(v):
            return f"{v!r} is not a finite number"
        if self.kind == "bool":
            return None if v in (0, 1) else f"{v!r} is not a boolean (0 or 1)"
        if not self.lo <= v <= self.hi:
            return f"{v!r} is outside [{self.lo:g}, {self.hi:g}]"
        if self.kind == "int" and not float(v).is_integer():
            return f"{v!r} is not an integer"
        return None

    def value(self, v: float) -> float | int | bool:
        """One reading (a wire float) as the column's Python value; :class:`FrameError` naming
        the column if it is not of the column's kind or outside its range."""
        why = self.problem(v)
        if why is not None:
            raise FrameError(f"{self.name}: {why}")
        if self.kind == "bool":
            return bool(v)
        return int(v) if self.kind == "int" else float(v)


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
        p_owner: (m,) row of the robot that made each observation (sorted ascending).
        p_type: (m,) type code of the observed object.
        p_id: (m,) world id of the observed object.
        p_rel: (m, 2) observed position relative to the observer, world axes.
        p_dist: (m,) distance to it.
        p_flags: (m,) the domain's percept flag bits.
        extra: the domain's per-robot columns (:class:`FrameColumn`) by name, (n,) each; empty
            for a domain that declares none.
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
    p_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p_type: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    p_rel: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    p_dist: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p_flags: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.ids)

    @classmethod
    def empty(cls, n: int, columns: Sequence[FrameColumn] = ()) -> SensorFrame:
        """A frame of n robots with zeroed readings, no perception, and the declared ``columns``
        at their defaults."""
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
            extra={c.name: c.full(n) for c in columns},
        )

    def percept_slices(self) -> np.ndarray:
        """(n + 1,) offsets: observations of robot i are ``[off[i], off[i+1])``."""
        return np.searchsorted(self.p_owner, np.arange(self.n + 1))

    def check_columns(self, columns: Sequence[FrameColumn]) -> None:
        """:class:`FrameError` unless ``extra`` holds exactly ``columns``, each (n,) of its
        kind's dtype (what a driver's frame must satisfy before behaviors read it)."""
        want = {c.name: c for c in columns}
        stray = sorted(set(self.extra) - set(want))
        if stray:
            raise FrameError(f"sensor frame has undeclared column(s) {stray} (the domain "
                             f"declares {sorted(want) or 'none'})")  # fmt: skip
        for name, c in want.items():
            col = self.extra.get(name)
            if col is None:
                raise FrameError(f"sensor frame lacks the domain's column {name!r}")
            if not isinstance(col, np.ndarray) or col.shape != (self.n,):
                shape = getattr(col, "shape", type(col).__name__)
                raise FrameError(f"sensor frame column {name!r} has shape {shape}, "
                                 f"expected ({self.n},)")  # fmt: skip
            if col.dtype != c.dtype:
                raise FrameError(f"sensor frame column {name!r} is {col.dtype}, expected "
                                 f"{c.dtype} ({c.kind})")  # fmt: skip


_FIXED_NAMES = frozenset(f.name for f in fields(SensorFrame))
"""Names a domain's column cannot take (``team`` also travels in ``Sensors.extra``)."""


@dataclass(slots=True)
class ActuatorFrame:
    """Commands for n robots for one tick.

    Attributes:
        vel: (n, 2) desired velocity, world units per tick (the world clamps to the robot's max).
        face: (n,) desired heading in radians, NaN to face along the velocity.
        action: (n,) action code (the domain's ``actions``; 0 is :data:`NO_ACTION`).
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
        """Per-robot RobotContext attributes, (n,) each: ``speed`` and the domain's own
        (``robot_runtime.attribute_names(domain)``); None: the domain's defaults."""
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
