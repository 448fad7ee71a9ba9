"""One engine over n robots: sensor frame in, actuator frame out, once per tick.

The same object runs inside ``swarm agent`` (rows are the robots the process hosts) and inside
the batch runner (rows are every robot of the world), which is what makes the two run modes
produce the same trajectory.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from swarm_agent.domains.robot_context import HierResolver, Lookup, RobotContext
from swarm_agent.engine import BehaviorSource, Runner
from swarm_agent.hardware import ActuatorFrame, SensorFrame
from swarm_agent.plugins import Domain, load_domain
from swarm_agent.registry import Registry

__all__ = ["ROBOT_ATTRIBUTES", "RobotRuntime", "attribute_names"]

#: The per-robot attribute every robot has (RobotContext keyword); a domain adds its own
#: (``Domain.attributes``).
ROBOT_ATTRIBUTES = ("speed",)


def attribute_names(domain: Domain | None) -> tuple[str, ...]:
    """The per-robot attributes a driver may supply for robots of ``domain``."""
    own = () if domain is None else tuple(a for a in domain.attributes if a not in ROBOT_ATTRIBUTES)
    return ROBOT_ATTRIBUTES + own


class RobotRuntime:
    """The HFA engine over ``n`` robots.

    Args:
        uid: (n,) world ids of the robots (their random streams are keyed by these).
        seed: run seed.
        library: where behaviors come from.
        domain: the robots' domain (:mod:`swarm_agent.plugins`; default: the installed
            default domain): its type names, frame columns and attribute defaults.
        registry: the vocabulary, if not the domain's own (e.g. a layered registry).
        attributes: per-robot arrays of :func:`attribute_names` (defaults: the domain's).
        world_size: (width, height), so random walks turn back at the walls.
        hier_resolver / lookup: hierarchy-context targets (see :class:`RobotContext`).
    """

    def __init__(
        self,
        uid: np.ndarray,
        *,
        seed: int,
        library: BehaviorSource | None,
        domain: Domain | None = None,
        registry: Registry | None = None,
        attributes: Mapping[str, np.ndarray] | None = None,
        world_size: tuple[float, float] | None = None,
        hier_resolver: HierResolver | None = None,
        lookup: Lookup | None = None,
    ) -> None:
        uid = np.asarray(uid, dtype=np.int64)
        domain = domain or load_domain()
        if domain.context != "robot":
            raise ValueError(f"domain {domain.name!r} runs in its own batch world, not on robots' "
                             "sensor frames")  # fmt: skip
        self.domain = domain
        attrs: dict[str, float | np.ndarray] = {**domain.attributes, **(attributes or {})}
        unknown = set(attrs) - set(attribute_names(domain))
        if unknown:
            raise ValueError(f"unknown robot attribute(s) {sorted(unknown)} of domain "
                             f"{domain.name!r} (known: {attribute_names(domain)})")  # fmt: skip
        speed = attrs.pop("speed", 1.0)
        self.ctx = RobotContext(
            len(uid),
            seed=seed,
            uid=uid.astype(np.uint64),
            type_names=domain.percepts,
            columns=domain.columns,
            speed=speed,
            attributes=attrs,
            world_size=world_size,
            hier_resolver=hier_resolver,
            lookup=lookup,
        )
        self.runner = Runner(self.ctx, registry or domain.registry, library)
        self.act = ActuatorFrame.zeros(len(uid))

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.ctx.n

    def observe(self, frame: SensorFrame) -> None:
        """Install ``frame`` and clear the actuators, without stepping.

        Between ``observe`` and ``step`` controllers read the robots' features (of this tick)
        and send commands, so that controllers tick before their subordinates.
        """
        self.act.clear()
        self.ctx.set_frame(frame, self.act)

    def step(self) -> ActuatorFrame:
        """Step the engine on the installed frame; returns the actuator frame (reused)."""
        self.runner.step()
        return self.act

    def tick(self, frame: SensorFrame) -> ActuatorFrame:
        """``observe`` then ``step``: one tick with no controllers in between."""
        self.observe(frame)
        return self.step()
