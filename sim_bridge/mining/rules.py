"""Rules of the mining world, vectorized over agents: combat, shielding, spotting, mining,
disabling, respawning and deposit relocation (paper §5, §7; mechanics ours where it is silent).

Everything here acts on a :class:`WorldState`, the plain-array state of the world; physics
lives in world.py. Actions of one tick are simultaneous: they are all judged on the state at
the start of the tick, in this order: recover, detach / attach, shield, attack, zero health,
mine, deposits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bridge.mining.constants import MiningConfig
from swarm_agent.domains.mining_types import ObjType
from swarm_agent.hardware import Action

__all__ = [
    "STATE_ARRAYS",
    "TypeTable",
    "WorldState",
    "recover",
    "resolve_actions",
    "spotting",
]

# Plain ints: IntEnum member lookups cost ~1 µs each in the hot path (Python 3.11).
_A_ATTACH = int(Action.ATTACH)
_A_ATTACK = int(Action.ATTACK)
_A_DETACH = int(Action.DETACH)
_A_MINE = int(Action.MINE)
_A_SHIELD = int(Action.SHIELD)
_T_INFANTRY = int(ObjType.INFANTRY)
_T_SHIELD = int(ObjType.SHIELD)
_T_SPOTTER = int(ObjType.SPOTTER)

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

    def __post_init__(self) -> None:
        self.table = TypeTable.build(self.config, self.type)

    @property
    def n(self) -> int:
        """Number of agents (mining agents and archers)."""
        return len(self.type)

    @property
    def spawn(self) -> np.ndarray:
        """(S, 2) archer spawn points."""
        return self.grid[self.spawn_cell]


def spotting(s: WorldState) -> np.ndarray:
    """(n_teams, n_archers): True where an active spotter of the team sees the archer."""
    n_arch = s.n - s.n_mining
    spot = np.nonzero((s.type == _T_SPOTTER) & ~s.disabled)[0]
    out = np.zeros((s.n_teams, n_arch), dtype=bool)
    if len(spot) == 0 or n_arch == 0:
        return out
    d2 = _dist2(s.pos[spot], s.pos[s.n_mining :])
    sees = d2 <= (s.table.vision_range[spot] ** 2)[:, None]
    for t in np.unique(s.team[spot]):  # loop over teams (<= 4), not agents
        out[t] = sees[s.team[spot] == t].any(axis=0)
    return out


def recover(s: WorldState) -> None:
    """Disabled mining agents whose time is up come back at full health."""
    back = s.disabled & (s.disabled_until <= s.tick)
    s.disabled[back] = False
    s.health[back] = s.table.max_health[back]


def resolve_actions(s: WorldState, action: np.ndarray, target: np.ndarray) -> None:
    """Apply one tick's discrete actions and their consequences (not movement)."""
    n = s.n
    alive = ~s.disabled
    s.mining[:] = False
    s.dep_mined[:] = False
    is_agent_target = (target >= 0) & (target < n)
    tgt = np.where(is_agent_target, target, 0)
    is_dep_target = (target >= n) & (target < n + len(s.dep_pos))
    dep = np.where(is_dep_target, target - n, 0)

    s.attached[(action == _A_DETACH) & alive] = -1
    _attach(s, action, alive, is_dep_target, dep)
    shielded = _shielding(s, action, alive, is_agent_target, tgt)
    _attack(s, action, alive, is_agent_target, tgt, shielded)
    _zero_health(s)
    _mine(s, action)


def _dist2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) squared distances."""
    d = a[:, None, :] - b[None, :, :]
    return np.einsum("ijk,ijk->ij", d, d)


def _rowdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise distances of two (k, 2) arrays."""
    d = a - b
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def _attach(
    s: WorldState, action: np.ndarray, alive: np.ndarray, is_dep: np.ndarray, dep: np.ndarray
) -> None:
    want = (action == _A_ATTACH) & alive & s.table.can_attach & is_dep
    rows = np.nonzero(want)[0]
    if len(rows):
        ok = _rowdist(s.pos[rows], s.dep_pos[dep[rows]]) <= s.config.attach_reach
        s.attached[rows[ok]] = dep[rows[ok]] + s.n


def _shielding(
    s: WorldState, action: np.ndarray, alive: np.ndarray, is_agent: np.ndarray, tgt: np.ndarray
) -> np.ndarray:
    """(n,) True for agents covered this tick by a shield that targets them and is close."""
    shielded = np.zeros(s.n, dtype=bool)
    rows = np.nonzero((action == _A_SHIELD) & alive & s.table.can_shield & is_agent)[0]
    if len(rows):
        t = tgt[rows]
        ok = (t != rows) & (t < s.n_mining)
        ok &= _rowdist(s.pos[rows], s.pos[t]) <= s.config.shield_radius
        shielded[t[ok]] = True
    return shielded


def _attack(
    s: WorldState,
    action: np.ndarray,
    alive: np.ndarray,
    is_agent: np.ndarray,
    tgt: np.ndarray,
    shielded: np.ndarray,
) -> None:
    tb = s.table
    cand = (action == _A_ATTACK) & alive & (tb.attack_damage > 0) & is_agent
    cand &= s.next_attack <= s.tick
    rows = np.nonzero(cand)[0]
    if len(rows) == 0:
        return
    t = tgt[rows]
    attacker_side = rows >= s.n_mining
    ok = tb.attackable[t] & ~s.disabled[t] & (attacker_side != (t >= s.n_mining))
    ok &= _rowdist(s.pos[rows], s.pos[t]) <= tb.attack_range[rows]
    rows, t = rows[ok], t[ok]
    if len(rows) == 0:
        return
    s.next_attack[rows] = s.tick + tb.attack_cooldown[rows]
    p_hit = tb.attack_accuracy[rows].copy()
    infantry = s.type[rows] == _T_INFANTRY
    if infantry.any():
        p_hit[_associated_spotted(s, rows, t) & infantry] = s.config.spotted_accuracy
    hit = s.rng.random(len(rows)) < p_hit
    rows, t = rows[hit], t[hit]
    if len(rows) == 0:
        return
    dmg = tb.attack_damage[rows]
    damage = np.zeros(s.n)
    through = ~shielded[t]
    np.add.at(damage, t[through], dmg[through])
    # Splash: shields and spotters are not attackable but get hurt near a hit (absorbed or not).
    splash = np.nonzero(((s.type == _T_SHIELD) | (s.type == _T_SPOTTER)) & alive)[0]
    if len(splash):
        near = _dist2(s.pos[t], s.pos[splash]) <= s.config.splash_radius**2
        damage[splash] += s.config.splash_fraction * (near * dmg[:, None]).sum(axis=0)
    s.health -= damage


def _associated_spotted(s: WorldState, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(k,) True where attacker rows[k] has a same-team spotter within the association radius
    that sees (is within vision range of) its target t[k]."""
    spot = np.nonzero((s.type == _T_SPOTTER) & ~s.disabled)[0]
    if len(spot) == 0:
        return np.zeros(len(rows), dtype=bool)
    same_team = s.team[rows][:, None] == s.team[spot][None, :]
    assoc = _dist2(s.pos[rows], s.pos[spot]) <= s.config.spotter_assoc_radius**2
    sees = _dist2(s.pos[t], s.pos[spot]) <= (s.table.vision_range[spot] ** 2)[None, :]
    return (same_team & assoc & sees).any(axis=1)


def _zero_health(s: WorldState) -> None:
    """Mining agents at zero health get disabled in place; archers respawn at a spawn point."""
    dead = (s.health <= 0.0) & ~s.disabled
    if not dead.any():
        return
    rows = np.nonzero(dead)[0]
    mining = rows[rows < s.n_mining]
    if len(mining):
        s.health[mining] = 0.0
        s.disabled[mining] = True
        s.disabled_until[mining] = s.tick + s.table.disable_ticks[mining]
        s.frozen_pos[mining] = s.pos[mining]
        s.vel[mining] = 0.0
        np.add.at(s.losses, s.type[mining], 1)
    archers = rows[rows >= s.n_mining]
    if len(archers):
        spawn = s.spawn
        s.pos[archers] = spawn[s.rng.integers(0, len(spawn), size=len(archers))]
        s.vel[archers] = 0.0
        s.health[archers] = s.table.max_health[archers]
        s.attached[archers] = -1
        np.add.at(s.losses, s.type[archers], 1)


def _mine(s: WorldState, action: np.ndarray) -> None:
    """Excavators attached to a deposit and told to MINE extract ore; depleted deposits move."""
    att = s.attached - s.n
    rows = np.nonzero((action == _A_MINE) & ~s.disabled & s.table.can_mine & (s.attached >= 0))[0]
    if len(rows):
        d = att[rows]
        rows, d = rows[s.dep_ore[d] > 0], d[s.dep_ore[d] > 0]
    if len(rows) == 0:
        return
    rate = s.config.mine_rate
    demand = np.bincount(d, minlength=len(s.dep_ore)) * rate
    left = s.dep_ore
    scale = np.where(demand > left, left / np.maximum(demand, 1e-300), 1.0)
    got = rate * scale[d]
    s.ore[rows] += got
    np.add.at(s.ore_team, s.team[rows], got)
    s.mining[rows] = True
    s.dep_mined[d] = True
    s.dep_ore = np.where(demand >= left, 0.0, left - demand)
    for k in np.nonzero(s.dep_ore <= 0.0)[0]:  # at most a few deposits a tick
        _relocate(s, int(k))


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
