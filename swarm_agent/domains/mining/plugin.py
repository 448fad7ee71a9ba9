"""The mining domain as a plugin (entry point ``mining`` of ``hitab_swarm.domains``).

Registered in this project's pyproject.toml exactly as a third party registers its own domain.
"""

from __future__ import annotations

from swarm_agent.domains.mining import MINING
from swarm_agent.domains.mining_types import (
    MINING_AGENT_TYPES,
    MINING_ATTRIBUTES,
    MINING_COLUMNS,
    MINING_TYPE_NAMES,
    Action,
)
from swarm_agent.plugins import Domain

__all__ = ["DOMAIN"]

DOMAIN = Domain(
    name="mining",
    registry=MINING,
    percepts=MINING_TYPE_NAMES,
    actions=tuple(a.name.lower() for a in Action),
    agent_types=MINING_AGENT_TYPES,
    context="robot",
    columns=MINING_COLUMNS,
    attributes=MINING_ATTRIBUTES,
    doc="the paper's mining world: excavators mine ore, infantry and shields defend, spotters "
    "look ahead, archers attack",
)
