"""The mining robots' context: the generic :class:`RobotContext` with mining's type names, frame
columns and attribute defaults.

The generic context names no domain; these are what the mining domain declares
(``swarm_agent.domains.mining.plugin.DOMAIN``) and what its behaviors read:

* frame columns (``ctx.frame.extra``): :data:`~swarm_agent.domains.mining_types.MINING_COLUMNS`
  (``attached``, ``mining``, ``ore``);
* attributes (``ctx.attributes``): ``mining_types.MINING_ATTRIBUTES`` (``attack_range``,
  ``reach``, ``shield_radius``), defaults from the mining world (sim_bridge/mining/constants.py: the
  infantry's attack range, the attach reach, the shield radius); a runner passes per-robot
  arrays by type (the simulator's info reply does).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from swarm_agent.domains.mining_types import MINING_ATTRIBUTES, MINING_COLUMNS, MINING_TYPE_NAMES
from swarm_agent.domains.robot_context import HierResolver, Lookup, RobotContext, make_frame
from swarm_agent.hardware import SensorFrame

__all__ = ["MINING_ATTRIBUTES", "MINING_TYPE_NAMES", "mining_context", "mining_frame"]
# (MINING_ATTRIBUTES and MINING_TYPE_NAMES live in mining_types, which the robot process loads
# anyway; this module is for tests and tools that build mining contexts by hand)


def mining_context(
    n: int,
    *,
    seed: int,
    uid: np.ndarray | None = None,
    speed: float | np.ndarray = 1.0,
    world_size: tuple[float, float] | None = None,
    hier_resolver: HierResolver | None = None,
    lookup: Lookup | None = None,
    **attributes: float | np.ndarray,
) -> RobotContext:
    """A :class:`RobotContext` of ``n`` mining robots; ``attributes`` override
    :data:`MINING_ATTRIBUTES` (a name mining does not declare is a ValueError)."""
    unknown = sorted(set(attributes) - set(MINING_ATTRIBUTES))
    if unknown:
        raise ValueError(f"unknown mining attribute(s) {unknown} (known: "
                         f"{', '.join(MINING_ATTRIBUTES)})")  # fmt: skip
    return RobotContext(
        n,
        seed=seed,
        uid=uid,
        type_names=MINING_TYPE_NAMES,
        columns=MINING_COLUMNS,
        speed=speed,
        attributes={**MINING_ATTRIBUTES, **attributes},
        world_size=world_size,
        hier_resolver=hier_resolver,
        lookup=lookup,
    )


def mining_frame(pos: Sequence[Sequence[float]] | np.ndarray, **fields: Any) -> SensorFrame:
    """:func:`~swarm_agent.domains.robot_context.make_frame` with mining's columns (so
    ``attached=``, ``mining=``, ``ore=`` may be given as keywords)."""
    return make_frame(pos, columns=MINING_COLUMNS, **fields)
