"""Rules of the mining world: combat, shielding, spotting, mining, disabling, respawning and
deposit relocation (paper §5, §7; mechanics ours where it is silent).

Everything here acts on a :class:`WorldState`, the plain-array state of the world; physics
lives in world.py, the loops over agents in rules_kernels.py. Actions of one tick are simultaneous:
they are all judged on the state at the start of the tick, in this order: recover, detach /
attach, shield, attack, zero health, mine, deposits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_bridge.mining.constants import MiningConfig
from swarm_agent import accel

RK = accel.KernelSet("sim_bridge.mining.rules_kernels", prefer_compiled=True)

__all__ = [
    "STATE_ARRAYS",
    "TypeTable",
    "WorldState",
    "resolve_actions",
]

_NONE_F = np.zeros(0)
_NONE_I = np.zeros(0, dtype=np.int64)

# Dynamic arrays of WorldState, in snapshot order (everything else is derived or static).
STATE_ARRAYS = (
    "pos",
    "vel",
    "heading",
    "health",
    "disabled",
    "disabled_until",
    "frozen_pos",
    "attached",
    "mining",
    "ore",
    "next_attack",
    "dep_pos",
    "dep_ore",
    "dep_cell",
    "dep_mined",
    "spawn_cell",
    "losses",
    "ore_team",
)


@dataclass(frozen=True, slots=True)
class TypeTable:
    """Per-row copies of the AgentSpec attributes (so rules index arrays, not objects)."""

    max_health: np.ndarray
    max_speed: np.ndarray
    vision_range: np.ndarray
    fov_deg: np.ndarray
    attack_damage: np.ndarray
    attack_range: np.ndarray
    attack_accuracy: np.ndarray
    attack_cooldown: np.ndarray
    attackable: np.ndarray
    can_shield: np.ndarray
    can_attach: np.ndarray
    can_mine: np.ndarray
    disable_ticks: np.ndarray

    @classmethod
    def build(cls, config: MiningConfig, types: np.ndarray) -> TypeTable:
        """Table for rows of the given type codes."""
        cols = {}
        for name in cls.__dataclass_fields__:
            per_type = np.array([getattr(s, name) for s in config.specs])
            cols[name] = per_type[types]
        return cls(**cols)


class _Scratch:
    """What the rule kernels take besides the tick's state arrays, fixed for a WorldState's
    life: buffers they fill each tick (kernels return no arrays: see
    :mod:`sim_bridge.mining`) and, per kernel, its fixed arguments in one tuple.

    Only arrays outside STATE_ARRAYS go in the tuples: a restore replaces those.
    """

    __slots__ = ("damage", "depleted", "mine", "start")

    def __init__(self, s: WorldState) -> None:
        n, tb, cfg = len(s.type), s.table, s.config
        shielded, rows = np.zeros(n, dtype=bool), np.empty(n, dtype=np.int64)
        tgt, p_hit = np.empty(n, dtype=np.int64), np.empty(n)
        archers = np.empty(n, dtype=np.int64)
        self.depleted = np.empty(len(s.dep_pos), dtype=np.int64)
        self.start = (
            s.n_mining,
            s.type,
            s.team,
            tb.max_health,
            tb.can_attach,
            tb.can_shield,
            tb.attack_damage,
            tb.attack_range,
            tb.attack_accuracy,
            tb.attack_cooldown,
            tb.attackable,
            tb.vision_range,
            cfg.attach_reach,
            cfg.shield_radius,
            cfg.spotter_assoc_radius**2,
            cfg.spotted_accuracy,
            shielded,
            rows,
            tgt,
            p_hit,
        )
        self.damage = (
            rows,
            tgt,
            p_hit,
            shielded,
            s.n_mining,
            s.type,
            tb.attack_damage,
            tb.disable_ticks,
            cfg.splash_radius**2,
            cfg.splash_fraction,
            archers,
        )
        self.mine: tuple[Any, ...]
        self.mine = (archers, s.grid, tb.max_health, tb.can_mine, s.team, cfg.mine_rate)
        self.mine += (self.depleted,)


@dataclass(slots=True)
class WorldState:
    """All of the world except physics: static layout, dynamic arrays, counters, rng."""

    config: MiningConfig
    type: np.ndarray
    team: np.ndarray
    n_mining: int
    n_teams: int
    grid: np.ndarray
    """(G, 2) grid locations for deposits and spawn points."""
    tick: int
    pos: np.ndarray
    vel: np.ndarray
    heading: np.ndarray
    health: np.ndarray
    disabled: np.ndarray
    disabled_until: np.ndarray
    frozen_pos: np.ndarray
    attached: np.ndarray
    mining: np.ndarray
    ore: np.ndarray
    next_attack: np.ndarray
    dep_pos: np.ndarray
    dep_ore: np.ndarray
    dep_cell: np.ndarray
    dep_mined: np.ndarray
    spawn_cell: np.ndarray
    losses: np.ndarray
    """(len(ObjType) - 1,) times an agent of each type reached zero health."""
    ore_team: np.ndarray
    rng: np.random.Generator
    table: TypeTable = field(init=False)
    scratch: _Scratch = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.table = TypeTable.build(self.config, self.type)
        self.scratch = _Scratch(self)

    @property
    def n(self) -> int:
        """Number of agents (mining agents and archers)."""
        return len(self.type)

    @property
    def spawn(self) -> np.ndarray:
        """(S, 2) archer spawn points."""
        return self.grid[self.spawn_cell]


def resolve_actions(s: WorldState, action: np.ndarray, target: np.ndarray) -> None:
    """One tick of rules (not movement): recover, detach / attach, shield, attack, zero
    health, mine, deposits. Random draws, in this order: one uniform per attack that rolls,
    one spawn point per archer to respawn, one free cell per depleted deposit."""
    b = s.scratch
    k = RK.rules_start(
        s.tick,
        action,
        target,
        s.pos,
        s.dep_pos,
        s.disabled,
        s.disabled_until,
        s.health,
        s.attached,
        s.mining,
        s.dep_mined,
        s.next_attack,
        *b.start,
    )
    u = s.rng.random(k) if k else _NONE_F
    a = RK.rules_damage(
        u,
        s.tick,
        s.pos,
        s.vel,
        s.health,
        s.disabled,
        s.disabled_until,
        s.frozen_pos,
        s.losses,
        *b.damage,
    )
    pick = s.rng.integers(0, len(s.spawn_cell), size=a) if a else _NONE_I
    e = RK.rules_mine(
        pick,
        s.spawn_cell,
        s.pos,
        s.vel,
        s.health,
        s.attached,
        action,
        s.disabled,
        s.dep_ore,
        s.ore,
        s.ore_team,
        s.mining,
        s.dep_mined,
        *b.mine,
    )
    for d in b.depleted[:e].tolist() if e else ():  # at most a few deposits a tick
        _relocate(s, d)


def _relocate(s: WorldState, k: int) -> None:
    """Deposit k reappears full at a random open grid location; its attachments drop."""
    taken = np.zeros(len(s.grid), dtype=bool)
    taken[s.dep_cell] = True
    taken[s.spawn_cell] = True
    free = np.nonzero(~taken)[0]
    cell = int(s.rng.choice(free))
    s.dep_cell[k] = cell
    s.dep_pos[k] = s.grid[cell]
    s.dep_ore[k] = s.config.deposit_ore
    s.attached[s.attached == k + s.n] = -1
