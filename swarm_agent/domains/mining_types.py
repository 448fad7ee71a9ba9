"""Object types, actions, percept flags and per-robot frame columns of the mining scenario, shared
by the world and the agents' domain (the codes of its SensorFrame / ActuatorFrame columns)."""

from __future__ import annotations

import enum

from swarm_agent.hardware import FrameColumn

__all__ = [
    "MINING_AGENT_TYPES",
    "MINING_ATTRIBUTES",
    "MINING_COLUMNS",
    "MINING_TYPE_NAMES",
    "Action",
    "ObjType",
    "PerceptFlag",
    "type_code",
    "type_name",
]


class ObjType(enum.IntEnum):
    """What a body or perceived object is."""

    INFANTRY = 0
    """Attacks; cannot shield."""
    SHIELD = 1
    """Shields other agents; cannot attack; not attackable."""
    EXCAVATOR = 2
    """Mines ore when attached to a deposit; more health; no defense."""
    SPOTTER = 3
    """Large 360-degree vision; spots targets for associated infantry; not attackable."""
    SEEKER = 4
    """Baseline only: seeks ore and attaches to it to mark it for excavators."""
    ARCHER = 5
    """The adversary: attacks mining agents; respawns at a spawn point."""
    ORE = 6
    """An ore deposit."""


MINING_AGENT_TYPES = ("infantry", "shield", "excavator", "spotter", "seeker", "archer")


def type_name(code: int) -> str:
    """Lower-case name of a type code (``ObjType.EXCAVATOR`` -> ``"excavator"``)."""
    return ObjType(code).name.lower()


def type_code(name: str) -> int:
    """Type code of a lower-case name; ``ValueError`` naming the known types if unknown."""
    try:
        return int(ObjType[name.upper()])
    except KeyError:
        known = ", ".join(t.name.lower() for t in ObjType)
        raise ValueError(f"unknown mining object type {name!r} (known: {known})") from None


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


MINING_COLUMNS = (
    FrameColumn("attached", "int", -1, lo=-1, hi=1 << 31,
                doc="world id of the deposit the robot is attached to, -1 if none"),
    FrameColumn("mining", "bool", False, doc="the robot mined ore this tick"),
    FrameColumn("ore", "float", 0.0, lo=0.0, hi=1e15, doc="ore this robot has mined in total"),
)  # fmt: skip
"""The mining robots' readings besides the generic frame's (``SensorFrame.extra``)."""

MINING_TYPE_NAMES = tuple(t.name.lower() for t in ObjType)
"""Mining's type names by code (``SensorFrame.type`` / ``p_type``)."""

MINING_ATTRIBUTES = {
    "attack_range": 40.0,  # distance within which an attack lands (the infantry's)
    "reach": 12.0,  # distance within which a robot can attach to a deposit
    "shield_radius": 15.0,  # distance within which a shield covers its protégé
}
"""The per-robot attributes mining's behaviors read (``ctx.attributes``), with their defaults
(the mining world's, sim_bridge/mining/constants.py; the sim's info reply gives them per robot)."""
