"""The ``my_robot`` domain: a rover on a plane that can drive toward a target and stop.

Everything is vectorized over ``idx`` (the rows of the robots asked about, see
:mod:`swarm_agent.registry`); the context is hitab-swarm's
:class:`~swarm_agent.domains.robot_context.RobotContext`, which holds the newest sensor frame
(``ctx.frame``) and the actuator frame to fill (``ctx.act``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from swarm_agent.domains.robot_context import RobotContext, closest_percept
from swarm_agent.learning.model import FeatureKind
from swarm_agent.plugins import Domain
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues

__all__ = ["BEACON", "DOMAIN", "NO_TARGET_DISTANCE", "REGISTRY", "ROVER"]

#: Type codes: what ``SensorFrame.type`` and ``p_type`` hold (the index in ``DOMAIN.percepts``).
ROVER, BEACON = 0, 1
#: DistanceTo a missing target: far beyond the plane, so a tree can split on it.
NO_TARGET_DISTANCE = 1e6

REGISTRY = Registry("my_robot")
Targets = Mapping[str, TargetValues]


# -- targets: where things are ------------------------------------------------------------------
@REGISTRY.target("Beacon")
def beacon(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """The closest beacon the robot sees."""
    pc = ctx.percepts(idx)
    keep = ctx.frame.p_type[pc.flat] == BEACON
    return ctx.percept_targets(idx, closest_percept(ctx.frame, pc, keep))


@REGISTRY.target("Home")
def home(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Where the robot was when the agent first saw it."""
    pos = ctx.home[idx].copy()
    valid = np.isfinite(pos).all(axis=1)
    pos[~valid] = np.nan
    return TargetValues(pos, np.full(len(idx), -1, dtype=np.int64), valid)


# -- behaviors: what a robot does in one tick ---------------------------------------------------
@REGISTRY.behavior("Stop")
def stop(ctx: RobotContext, idx: np.ndarray, targets: Targets) -> None:
    """Stand still (also the watchdog's safe behavior)."""
    ctx.act.vel[idx] = 0.0


@REGISTRY.behavior("GoTo", params=("target",))
def go_to(ctx: RobotContext, idx: np.ndarray, targets: Targets) -> None:
    """Drive straight at the target at cruise speed; stop on it; stand still without one."""
    tv = targets["target"]
    d = np.where(tv.valid[:, None], tv.pos - ctx.frame.pos[idx], 0.0)
    d = np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0)
    dist = np.hypot(d[:, 0], d[:, 1])
    scale = np.minimum(dist, ctx.speed[idx]) / np.maximum(dist, 1e-12)
    ctx.act.vel[idx] = d * scale[:, None]


# -- features: what a trainer's decisions can depend on -----------------------------------------
def _distance(ctx: RobotContext, idx: np.ndarray, tv: TargetValues) -> np.ndarray:
    d = np.nan_to_num(tv.pos - ctx.frame.pos[idx], nan=0.0)
    return np.where(tv.valid, np.hypot(d[:, 0], d[:, 1]), NO_TARGET_DISTANCE)


@REGISTRY.feature("DistanceTo", params=("target",))
def distance_to(ctx: RobotContext, idx: np.ndarray, targets: Targets) -> np.ndarray:
    """Distance to the target (1e6 if there is none)."""
    return _distance(ctx, idx, targets["target"])


@REGISTRY.feature("Sees", kind=FeatureKind.CATEGORICAL, params=("target",))
def sees(ctx: RobotContext, idx: np.ndarray, targets: Targets) -> np.ndarray:
    """1 if the target exists for the robot now."""
    return targets["target"].valid.astype(np.float64)


#: The entry point ``my_robot`` of ``hitab_swarm.domains`` (pyproject.toml).
DOMAIN = Domain(
    name="my_robot",
    registry=REGISTRY,
    percepts=("rover", "beacon"),
    actions=("none",),
    agent_types=("rover",),
    context="robot",
    attributes={"speed": 1.0},
    safe_behavior="Stop",
    doc="point robots on a plane that see a beacon (examples/my_robot)",
)
