"""Object type codes of the mining scenario, shared by the world and the agents' domain."""

from __future__ import annotations

import enum

__all__ = ["MINING_AGENT_TYPES", "ObjType", "type_code", "type_name"]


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
