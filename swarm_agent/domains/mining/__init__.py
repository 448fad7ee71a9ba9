"""The mining agents' vocabulary: atomic behaviors, features and ground targets (paper §6-7).

Everything here is an atomic primitive over a
:class:`~swarm_agent.domains.robot_context.RobotContext`;
sequences such as "wander until within 150 of mined ore, then go there and attack" are what a
trainer teaches as HFAs from these parts (see docs/mining.md for the vocabulary table).

Conventions:

* Motion behaviors write ``ctx.act.vel`` rows of ``idx`` only, never longer than ``ctx.speed``
  (units per tick); goal-seeking ones ask for exactly the remaining displacement when it is shorter,
  so they stop on the goal instead of oscillating. A behavior whose target is missing stands still.
* Headings are world angles in radians; ``face`` NaN means "face along the velocity".
* Features return float64 and are always finite, so trees can split on them: a distance to a
  missing target is :data:`NO_TARGET_DISTANCE` (1e6), a bearing to one is :data:`NO_TARGET_BEARING`
  (-pi, straight behind).
"""

from __future__ import annotations

# Each module registers its parts into MINING on import; none imports this package's own
# namespace, so there is no cycle (common <- targets <- features, common <- behaviors).
from swarm_agent.domains.mining import behaviors, features, rows, targets
from swarm_agent.domains.mining.common import (
    MINING,
    NO_TARGET_BEARING,
    NO_TARGET_DISTANCE,
    WANDER_STREAM,
    Seen,
    count_seen,
)

__all__ = [
    "MINING",
    "NO_TARGET_BEARING",
    "NO_TARGET_DISTANCE",
    "WANDER_STREAM",
    "Seen",
    "behaviors",
    "count_seen",
    "features",
    "rows",
    "targets",
]
