"""The mining vocabulary's ground targets (what behaviors and features are bound to)."""

from __future__ import annotations

import numpy as np

from swarm_agent.domains.mining.common import (
    _ARCHER,
    _EXCAVATOR,
    _INFANTRY,
    _ORE,
    MINING,
    Seen,
    _agents_only,
    _closest,
    _flag_bits,
    _opt_bool,
    _seen,
    _type_rule,
)
from swarm_agent.domains.mining_types import PerceptFlag
from swarm_agent.domains.robot_context import RobotContext, closest_percept
from swarm_agent.targets import Scalar, TargetValues


# -- ground targets -----------------------------------------------------------------------------
@MINING.target("ClosestOre", args=("mined", "attached"))
def closest_ore(
    ctx: RobotContext, idx: np.ndarray, mined: Scalar | None = None, attached: Scalar | None = None
) -> TargetValues:
    """Closest perceived ore deposit; optional mined= / attached= booleans filter on its flags."""
    # (the types in the key: 1 == 1.0 == True, but only the first two are booleans)
    key = (type(mined), mined, type(attached), attached)
    try:
        seen = _ORE_SEEN.get(key)
    except TypeError:  # an unhashable argument: _opt_bool's error
        seen = _ore_seen(mined, attached)
    if seen is None:
        seen = _ore_seen(mined, attached)
        if len(_ORE_SEEN) < 64:
            _ORE_SEEN[key] = seen
    return _closest(ctx, idx, seen)


#: closest_ore's filters by argument values (every tick asks again with the same few values)
_ORE_SEEN: dict[tuple[type, Scalar | None, type, Scalar | None], Seen] = {}


def _ore_seen(mined: Scalar | None, attached: Scalar | None) -> Seen:
    m, a = _opt_bool(mined, "mined"), _opt_bool(attached, "attached")
    ms, mc = _flag_bits(m, PerceptFlag.MINED)
    as_, ac = _flag_bits(a, PerceptFlag.ATTACHED)
    return _seen((True, (_ORE,)), None, ms | as_, mc | ac)


@MINING.target("ClosestMinedOre")
def closest_mined_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived deposit that is being mined now."""
    return closest_ore(ctx, idx, mined=True)


@MINING.target("ClosestUnattachedOre")
def closest_unattached_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived deposit with no agent attached."""
    return closest_ore(ctx, idx, attached=False)


@MINING.target("ClosestAttachedOre")
def closest_attached_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived deposit with at least one agent attached."""
    return closest_ore(ctx, idx, attached=True)


@MINING.target("ClosestVisible", args=("type", "friend"))
def closest_visible(
    ctx: RobotContext, idx: np.ndarray, type: Scalar = "object", friend: Scalar | None = None
) -> TargetValues:
    """Closest perceived object of a type (name, 'any' agent or 'object'); friend= filters side."""
    ms, mc = _flag_bits(_opt_bool(friend, "friend"), PerceptFlag.FRIEND)
    return _closest(ctx, idx, _seen(_type_rule(ctx, type), None, ms, mc))


@MINING.target("ClosestAgent", args=("type", "friend", "enabled"))
def closest_agent(
    ctx: RobotContext,
    idx: np.ndarray,
    type: Scalar = "any",
    friend: Scalar | None = None,
    enabled: Scalar | None = None,
) -> TargetValues:
    """Closest perceived agent of a type; enabled=true skips disabled ones."""
    fr, en = _opt_bool(friend, "friend"), _opt_bool(enabled, "enabled")
    ms, mc = _flag_bits(fr, PerceptFlag.FRIEND)
    if en:  # enabled=true means "DISABLED bit not set"
        mc |= int(PerceptFlag.DISABLED)
    return _closest(ctx, idx, _seen(_agents_only(_type_rule(ctx, type)), None, ms, mc))


_DISABLED = int(PerceptFlag.DISABLED)
#: an archer's threat is the infantry; everyone else's is the archers
_THREAT = Seen((True, (_ARCHER,)), (True, (_INFANTRY,)), must_clear=_DISABLED)
_ATTACKABLE = Seen((True, (_ARCHER,)), (True, (_INFANTRY, _EXCAVATOR)), must_clear=_DISABLED)
_SPOTTED = Seen((True, (_ARCHER,)), must_set=int(PerceptFlag.SPOTTED), must_clear=_DISABLED)


@MINING.target("ClosestArcher")
def closest_archer(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived archer (disabled or not)."""
    return _closest(ctx, idx, _seen((True, (_ARCHER,))))


@MINING.target("ClosestThreat")
def closest_threat(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest enabled attacker of the other side (archers; infantry for an archer)."""
    return _closest(ctx, idx, _THREAT)


@MINING.target("ClosestAttackable")
def closest_attackable(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest enabled agent it may attack (archers; infantry or excavators for an archer)."""
    return _closest(ctx, idx, _ATTACKABLE)


@MINING.target("ClosestSpotted")
def closest_spotted(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest enabled archer that a spotter of this agent's team spots now."""
    return _closest(ctx, idx, _SPOTTED)


@MINING.target("AttachedOre")
def attached_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """The deposit this agent is attached to, if it perceives it."""
    idx = np.asarray(idx, dtype=np.int64)
    pc = ctx.percepts(idx)
    f = ctx.frame
    keep = f.p_id[pc.flat] == f.extra["attached"][idx][pc.seg]
    return ctx.percept_targets(idx, closest_percept(f, pc, keep))


@MINING.target("Self")
def self_(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """The agent itself."""
    idx = np.asarray(idx, dtype=np.int64)
    k = len(idx)
    return TargetValues(ctx.frame.pos[idx].copy(), ctx.frame.ids[idx].copy(), np.ones(k, bool))


@MINING.target("Home")
def home(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Where the agent started (its position in the first frame; the team's start square)."""
    idx = np.asarray(idx, dtype=np.int64)
    pos = ctx.home[idx].copy()
    valid = np.isfinite(pos).all(axis=1)
    return TargetValues(pos, np.full(len(idx), -1, dtype=np.int64), valid)
