"""Kernels of the world's rules (rules.py): recover, attach, shield, attack, damage, respawn,
mine. See :mod:`sim_bridge.mining`.

Each kernel takes the state arrays of the tick first, then what is fixed for a WorldState's
life (types, teams, the type table, constants, scratch buffers), which rules.py passes as one
prepared tuple.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.mining.codes import (
    A_ATTACH,
    A_ATTACK,
    A_DETACH,
    A_MINE,
    A_SHIELD,
    T_INFANTRY,
    T_SHIELD,
    T_SPOTTER,
)
from swarm_agent.accel import kernel

__all__ = [
    "rules_damage",
    "rules_mine",
    "rules_start",
]


@kernel
def _sq(ax, ay, bx, by):
    dx = ax - bx
    dy = ay - by
    return dx * dx + dy * dy


@kernel
def rules_start(
    tick,
    action,
    target,
    pos,
    dep_pos,
    disabled,
    disabled_until,
    health,
    attached,
    mining,
    dep_mined,
    next_attack,
    n_mining,
    typ,
    team,
    max_health,
    can_attach,
    can_shield,
    attack_damage,
    attack_range,
    attack_accuracy,
    attack_cooldown,
    attackable,
    vision_range,
    attach_reach,
    shield_radius,
    assoc_r2,
    spotted_accuracy,
    shielded,
    rows,
    tgt,
    p_hit,
):
    """Recover, detach / attach, shield, and the attacks that will roll for a hit.

    Fills ``shielded`` (n,) and, for the k attacks, ``rows``, ``tgt`` and ``p_hit`` (attacker
    rows, their targets, their hit probabilities; buffers of n); returns k. The caller draws
    one uniform per attack and passes them to :func:`rules_damage`.
    """
    n = len(typ)
    n_dep = len(dep_pos)
    for i in range(n):  # recover
        if disabled[i] and disabled_until[i] <= tick:
            disabled[i] = False
            health[i] = max_health[i]
    mining[:] = False
    dep_mined[:] = False
    shielded[:] = False
    k = 0
    for i in range(n):
        if disabled[i]:
            continue
        a = action[i]
        t = target[i]
        if a == A_DETACH:
            attached[i] = -1
        elif a == A_ATTACH:
            if can_attach[i] and n <= t < n + n_dep:
                d2 = _sq(pos[i, 0], pos[i, 1], dep_pos[t - n, 0], dep_pos[t - n, 1])
                if math.sqrt(d2) <= attach_reach:
                    attached[i] = t
        elif a == A_SHIELD:
            if can_shield[i] and 0 <= t < n_mining and t != i:
                d2 = _sq(pos[i, 0], pos[i, 1], pos[t, 0], pos[t, 1])
                if math.sqrt(d2) <= shield_radius:
                    shielded[t] = True
        elif a == A_ATTACK:
            if not (attack_damage[i] > 0 and 0 <= t < n and next_attack[i] <= tick):
                continue
            if not attackable[t] or disabled[t] or (i >= n_mining) == (t >= n_mining):
                continue
            d2 = _sq(pos[i, 0], pos[i, 1], pos[t, 0], pos[t, 1])
            if not math.sqrt(d2) <= attack_range[i]:
                continue
            next_attack[i] = tick + attack_cooldown[i]
            p = attack_accuracy[i]
            if typ[i] == T_INFANTRY:
                # Associated: a same-team active spotter within assoc radius sees the target.
                for s in range(n_mining):
                    if typ[s] != T_SPOTTER or disabled[s] or team[s] != team[i]:
                        continue
                    if _sq(pos[i, 0], pos[i, 1], pos[s, 0], pos[s, 1]) > assoc_r2:
                        continue
                    vr = vision_range[s]
                    if _sq(pos[t, 0], pos[t, 1], pos[s, 0], pos[s, 1]) <= vr * vr:
                        p = spotted_accuracy
                        break
            rows[k], tgt[k], p_hit[k] = i, t, p
            k += 1
    return k


@kernel
def rules_damage(
    u,
    tick,
    pos,
    vel,
    health,
    disabled,
    disabled_until,
    frozen_pos,
    losses,
    rows,
    tgt,
    p_hit,
    shielded,
    n_mining,
    typ,
    attack_damage,
    disable_ticks,
    splash_r2,
    splash_fraction,
    archers,
):
    """Hits (``u < p_hit``, for the first ``len(u)`` attacks), damage, splash, then zero
    health: mining agents get disabled in place. Fills ``archers`` with the rows of archers to
    respawn and returns their count (the caller draws their spawn points)."""
    n = len(typ)
    damage = np.zeros(n)
    hits = np.empty(len(u), np.int64)
    h = 0
    for j in range(len(u)):
        if u[j] < p_hit[j]:
            hits[h] = j
            h += 1
    if h:
        for j in hits[:h]:
            t = tgt[j]
            if not shielded[t]:
                damage[t] += attack_damage[rows[j]]
        # Splash: active shields and spotters near a hit (absorbed or not), summed in attacker
        # order (numpy summed the same column sequentially).
        for s in range(n):
            if (typ[s] != T_SHIELD and typ[s] != T_SPOTTER) or disabled[s]:
                continue
            acc = 0.0
            for j in hits[:h]:
                t = tgt[j]
                if _sq(pos[t, 0], pos[t, 1], pos[s, 0], pos[s, 1]) <= splash_r2:
                    acc += attack_damage[rows[j]]
            damage[s] += splash_fraction * acc
        for i in range(n):
            health[i] -= damage[i]
    a = 0
    for i in range(n):
        if health[i] <= 0.0 and not disabled[i]:
            if i < n_mining:
                health[i] = 0.0
                disabled[i] = True
                disabled_until[i] = tick + disable_ticks[i]
                frozen_pos[i, 0], frozen_pos[i, 1] = pos[i, 0], pos[i, 1]
                vel[i, 0], vel[i, 1] = 0.0, 0.0
            else:
                archers[a] = i
                a += 1
            losses[typ[i]] += 1
    return a


@kernel
def rules_mine(
    spawn_pick,
    spawn_cell,
    pos,
    vel,
    health,
    attached,
    action,
    disabled,
    dep_ore,
    ore,
    ore_team,
    mining,
    dep_mined,
    archers,
    grid,
    max_health,
    can_mine,
    team,
    mine_rate,
    depleted,
):
    """Respawn the first ``len(spawn_pick)`` of ``archers`` at
    ``grid[spawn_cell[spawn_pick]]``, then mine. Fills ``depleted`` with the deposits that ran
    out and returns their count (the caller relocates them)."""
    n = len(pos)
    for j in range(len(spawn_pick)):
        i = archers[j]
        c = spawn_cell[spawn_pick[j]]
        pos[i, 0], pos[i, 1] = grid[c, 0], grid[c, 1]
        vel[i, 0], vel[i, 1] = 0.0, 0.0
        health[i] = max_health[i]
        attached[i] = -1
    n_dep = len(dep_ore)
    rows = np.empty(n, np.int64)
    k = 0
    demand = np.zeros(n_dep)
    count = np.zeros(n_dep, np.int64)
    for i in range(n):
        if action[i] == A_MINE and not disabled[i] and can_mine[i] and attached[i] >= 0:
            if dep_ore[attached[i] - n] > 0:
                rows[k] = i
                k += 1
                count[attached[i] - n] += 1
    if k == 0:
        return 0
    scale = np.empty(n_dep)
    for d in range(n_dep):
        demand[d] = count[d] * mine_rate
        left = dep_ore[d]
        scale[d] = left / max(demand[d], 1e-300) if demand[d] > left else 1.0
    for i in rows[:k]:
        d = attached[i] - n
        got = mine_rate * scale[d]
        ore[i] += got
        ore_team[team[i]] += got
        mining[i] = True
        dep_mined[d] = True
    e = 0
    for d in range(n_dep):
        left = dep_ore[d]
        dep_ore[d] = 0.0 if demand[d] >= left else left - demand[d]
        if dep_ore[d] <= 0.0:
            depleted[e] = d
            e += 1
    return e
