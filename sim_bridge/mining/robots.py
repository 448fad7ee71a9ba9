"""Names and attributes of the mining world's robots, shared by the batch runner and the bridge."""

from __future__ import annotations

import numpy as np

from sim_bridge.mining.constants import MiningConfig
from swarm_agent.domains.mining_types import ObjType, type_name

__all__ = ["robot_attributes", "robot_ids"]


def robot_ids(types: np.ndarray) -> list[str]:
    """Fleet ids of robots by world row: ``f"{type}-{k}"``, k counting per type in row order."""
    count: dict[int, int] = {}
    out = []
    for t in np.asarray(types, dtype=np.int64):
        k = count.get(int(t), 0)
        count[int(t)] = k + 1
        out.append(f"{type_name(int(t))}-{k}")
    return out


def robot_attributes(config: MiningConfig, types: np.ndarray) -> dict[str, np.ndarray]:
    """Per-robot RobotContext attributes (speed, attack range, reach, shield radius) by type."""
    t = np.asarray(types, dtype=np.int64)
    specs = config.specs
    if len(t) and (t.min() < 0 or t.max() >= len(specs) or (t == ObjType.ORE).any()):
        raise ValueError("robot types must be agent type codes")
    return {
        "speed": np.array([specs[c].max_speed for c in t], dtype=np.float64),
        "attack_range": np.array([specs[c].attack_range for c in t], dtype=np.float64),
        "reach": np.full(len(t), float(config.attach_reach)),
        "shield_radius": np.full(len(t), float(config.shield_radius)),
    }
