"""The paper's adversarial mining world (§5, §7) as simulated hardware."""

from __future__ import annotations

from sim_bridge.mining.constants import AgentSpec, MiningConfig
from sim_bridge.mining.world import MiningWorld, SimHardware

__all__ = ["AgentSpec", "MiningConfig", "MiningWorld", "SimHardware"]
