"""Kernels of the scripted policies (policies.py): RandomPolicy, AttackMined and the wander's
index work. See :mod:`sim_bridge.mining`.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.mining.codes import (
    A_ATTACH,
    A_ATTACK,
    A_MINE,
    A_NONE,
    A_SHIELD,
    F_ATTACHED,
    F_DISABLED,
    F_FRIEND,
    F_MINED,
    T_ARCHER,
    T_EXCAVATOR,
    T_INFANTRY,
    T_ORE,
    T_SEEKER,
    T_SHIELD,
)
from swarm_agent.accel import kernel

__all__ = [
    "attack_mined",
    "random_policy",
    "wander_plan",
    "wander_turn",
]


@kernel
def _offsets(p_owner, n):
    off = np.zeros(n + 1, np.int64)
    for e in range(len(p_owner)):
        off[p_owner[e] + 1] += 1
    for i in range(n):
        off[i + 1] += off[i]
    return off


@kernel
def _head_to(vel, i, p_rel, g, vmax):
    rx, ry = p_rel[g, 0], p_rel[g, 1]
    norm = max(math.sqrt(rx * rx + ry * ry), 1e-9)
    vel[i, 0] = rx / norm * vmax
    vel[i, 1] = ry / norm * vmax


@kernel
def random_policy(
    p_owner,
    p_type,
    p_id,
    p_rel,
    p_dist,
    p_flags,
    typ,
    attached,
    dir_x,
    dir_y,
    vmax,
    close_dist,
    infantry_range,
    shield_radius,
    vel,
    action,
    target,
):
    """RandomPolicy.act for every row (see policies.RandomPolicy)."""
    n = len(typ)
    off = _offsets(p_owner, n)
    for i in range(n):
        ti = typ[i]
        vel[i, 0], vel[i, 1] = dir_x[i] * vmax[i], dir_y[i] * vmax[i]
        if ti != T_EXCAVATOR and ti != T_SEEKER and ti != T_INFANTRY and ti != T_SHIELD:
            continue  # spotters just wander: no observation is of use to them
        best = -1
        bd = np.inf
        for e in range(off[i], off[i + 1]):  # closest of the observations this type wants
            pt, fl, d = p_type[e], p_flags[e], p_dist[e]
            if ti == T_EXCAVATOR:
                ok = pt == T_ORE
            elif ti == T_SEEKER:
                ok = pt == T_ORE and (fl & F_ATTACHED) == 0
            elif ti == T_INFANTRY:
                ok = pt == T_ARCHER and (fl & F_DISABLED) == 0 and d <= infantry_range
            elif ti == T_SHIELD:
                ok = (pt == T_INFANTRY or pt == T_EXCAVATOR) and (fl & F_FRIEND) != 0
                ok = ok and d <= shield_radius
            else:
                ok = False
            if ok and d < bd:
                best, bd = e, d
        if best >= 0 and (ti == T_EXCAVATOR or ti == T_SEEKER):
            _head_to(vel, i, p_rel, best, vmax[i])
            if p_dist[best] <= close_dist:
                vel[i, 0], vel[i, 1] = 0.0, 0.0
                dep = p_id[best]
                action[i] = A_MINE if attached[i] == dep else A_ATTACH
                target[i] = dep
                if ti == T_SEEKER and attached[i] >= 0:
                    action[i] = A_NONE
        if ti == T_EXCAVATOR and attached[i] >= 0:
            vel[i, 0], vel[i, 1] = 0.0, 0.0
            action[i] = A_MINE
            target[i] = attached[i]
        if best >= 0 and ti == T_INFANTRY:
            action[i] = A_ATTACK
            target[i] = p_id[best]
        if best >= 0 and ti == T_SHIELD:
            action[i] = A_SHIELD
            target[i] = p_id[best]


@kernel
def attack_mined(
    p_owner,
    p_type,
    p_id,
    p_rel,
    p_dist,
    p_flags,
    dir_x,
    dir_y,
    vmax,
    trigger_range,
    attack_range,
    vel,
    action,
    target,
):
    """AttackMined.act for every row (see policies.AttackMined)."""
    n = len(vmax)
    off = _offsets(p_owner, n)
    for i in range(n):
        vel[i, 0], vel[i, 1] = dir_x[i] * vmax[i], dir_y[i] * vmax[i]
        goal, prey = -1, -1
        gd, pd = np.inf, np.inf
        for e in range(off[i], off[i + 1]):
            pt, fl, d = p_type[e], p_flags[e], p_dist[e]
            if pt == T_ORE and (fl & F_MINED) != 0 and d <= trigger_range and d < gd:
                goal, gd = e, d
            if (pt == T_INFANTRY or pt == T_EXCAVATOR) and (fl & F_DISABLED) == 0:
                if d <= attack_range and d < pd:
                    prey, pd = e, d
        if goal >= 0:
            _head_to(vel, i, p_rel, goal, vmax[i])
        if prey >= 0:
            action[i] = A_ATTACK
            target[i] = p_id[prey]


@kernel
def wander_plan(next_change, tick, pos, lo, hi, centre, due, near, inward):
    """Fills ``due`` with the rows whose wander heading changes this tick
    (``next_change <= tick``), ``near`` with the rows with a coordinate below ``lo`` or above
    ``hi`` (near a wall, both ascending), and ``inward`` (n, 2) with the vectors from each of
    those to the map centre. Returns the counts (due, near). Buffers, not new arrays: each
    array a kernel returns is boxed into a new numpy object."""
    kd = 0
    kn = 0
    for i in range(len(next_change)):
        if next_change[i] <= tick:
            due[kd] = i
            kd += 1
        if pos[i, 0] < lo or pos[i, 1] < lo or pos[i, 0] > hi or pos[i, 1] > hi:
            near[kn] = i
            inward[kn, 0] = centre - pos[i, 0]
            inward[kn, 1] = centre - pos[i, 1]
            kn += 1
    return kd, kn


@kernel
def wander_turn(
    heading, next_change, tick, due, kd, unit, low, span, wait, near, kn, angle, rows, h
):
    """``heading[due] = low + span * unit`` (numpy's uniform from its unit draws),
    ``next_change[due] = tick + wait``, then ``heading[near] = angle`` (the first ``kd`` /
    ``kn`` entries). Fills ``rows`` / ``h`` with the turned rows and their new headings, due
    then near (a row in both appears twice, its last entry its final heading); returns their
    count."""
    for j in range(kd):
        i = due[j]
        v = low + span * unit[j]
        heading[i] = v
        next_change[i] = tick + wait[j]
        rows[j], h[j] = i, v
    for j in range(kn):
        i = near[j]
        heading[i] = angle[j]
        rows[kd + j], h[kd + j] = i, angle[j]
    return kd + kn
