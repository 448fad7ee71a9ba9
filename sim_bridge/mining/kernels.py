"""Compiled (numba) kernels of the mining world's hot loops: perception, rules, movement and
the scripted policies.

Why compiled: a tick over ~650 agents is a few thousand small array operations, and numpy
costs 3-5 µs per call whatever the size, so the per-call overhead, not the arithmetic, set the
tick's cost. One loop per phase does the same work in a few µs.

Bit-identity with the numpy code these replace: kernels use only +, -, *, /, sqrt, hypot and
float ``%`` (exact or libm-identical); ``cos``, ``sin`` and ``arctan2`` stay in numpy in the
callers, since numpy's SIMD versions may differ from libm in the last bit. Random numbers are
drawn with numpy between kernel calls, in the same order and counts as before. Loops visit
rows in ascending order, which is the order numpy's ``add.at`` accumulated in.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "attack_mined",
    "bounded_u32",
    "changed_rows",
    "changed_values",
    "move_post",
    "move_pre",
    "perceive",
    "random_policy",
    "rules_damage",
    "rules_mine",
    "rules_start",
    "sanitize",
    "scatter_dirs",
    "stage_actuation",
    "stage_velocities",
    "unpack_bodies",
    "wander_plan",
    "wander_turn",
]

# Type, action and flag codes (plain ints: numba freezes module globals at compile time).
# They mirror ObjType, Action and PerceptFlag; tests/sim_bridge/test_kernels.py checks that.
T_INFANTRY, T_SHIELD, T_EXCAVATOR, T_SPOTTER, T_SEEKER, T_ARCHER, T_ORE = range(7)
A_NONE, A_ATTACK, A_SHIELD, A_ATTACH, A_MINE, A_DETACH = range(6)
F_MINED, F_ATTACHED, F_DISABLED, F_SPOTTED, F_FRIEND = 1, 2, 4, 8, 16

# Perception sweep: objects bucketed in CELL x CELL cells, column-major, each column sorted by
# y; each observer scans, in every column its circle touches, the cells the circle's chord
# there spans. The order within a column is that of the float KEY = column * KEY + y.
CELL = 40.0
INV_CELL = 1.0 / CELL
KEY = 1.0e5  # column stride of the key; larger than any y coordinate plus range
EPS = 1e-6  # widens the chords so rounding never drops a true pair

_jit = numba.njit(cache=True, nogil=True)


# ---- perception ----------------------------------------------------------------------------
@_jit
def _grid(pts, ox, oy):
    """Index points by CELL x CELL cells, column-major, sorted by KEY within a cell, so each
    column's points come sorted by y: (ids, cell starts, first column, first row, rows)."""
    k = len(pts)
    if k == 0:
        return pts.copy(), np.zeros(1, np.int64), 0, 0, 1
    cx = np.empty(k, np.int64)
    cy = np.empty(k, np.int64)
    key = np.empty(k)
    for j in range(k):
        p = pts[j]
        c = math.floor(ox[p] * INV_CELL)
        cx[j] = c
        cy[j] = math.floor(oy[p] * INV_CELL)
        key[j] = c * KEY + oy[p]
    cx0, cy0 = cx.min(), cy.min()
    nrow = cy.max() - cy0 + 1
    ncell = (cx.max() - cx0 + 1) * nrow
    start = np.zeros(ncell + 1, np.int64)
    cell = np.empty(k, np.int64)
    for j in range(k):
        cell[j] = (cx[j] - cx0) * nrow + cy[j] - cy0
        start[cell[j] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    s_pts = np.empty(k, np.int64)
    s_key = np.empty(k)
    for j in range(k):  # stable counting sort by cell, then insertion sort by key within
        c = cell[j]
        q = fill[c]
        fill[c] += 1
        kj = key[j]
        while q > start[c] and s_key[q - 1] > kj:
            s_key[q] = s_key[q - 1]
            s_pts[q] = s_pts[q - 1]
            q -= 1
        s_key[q] = kj
        s_pts[q] = pts[j]
    return s_pts, start, cx0, cy0, nrow


@_jit
def _subgrid(grid, lo, hi):
    """The grid of the points ``lo <= p < hi`` of ``grid``, on its cells and in its order
    (the order :func:`_grid` would give them on those cells)."""
    s_pts, start, cx0, cy0, nrow = grid
    ncell = len(start) - 1
    sub_start = np.zeros(ncell + 1, np.int64)
    sub_pts = np.empty(len(s_pts), np.int64)
    k = 0
    for c in range(ncell):
        for e in range(start[c], start[c + 1]):
            p = s_pts[e]
            if lo <= p < hi:
                sub_pts[k] = p
                k += 1
        sub_start[c + 1] = k
    return sub_pts[:k], sub_start, cx0, cy0, nrow


@_jit
def _plan(queries, radius, ox, oy, grid):
    """Candidate runs of every query: in each grid column that the query's circle touches,
    the cells that the circle's chord there spans (a contiguous run of sorted points).

    Returns (runs (R, 2) as [lo, hi), run offsets per query (Q + 1,), total candidates).
    """
    start, cx0, cy0, nrow = grid[1], grid[2], grid[3], grid[4]
    ncol = (len(start) - 1) // nrow
    runs = np.empty((len(queries) * ncol, 2), np.int64)
    q_off = np.zeros(len(queries) + 1, np.int64)
    k = 0
    total = 0
    for j in range(len(queries)):
        q, r = queries[j], radius[j]
        px, py = ox[q], oy[q]
        c_lo = max(math.floor((px - r) * INV_CELL), cx0)
        c_hi = min(math.floor((px + r) * INV_CELL), cx0 + ncol - 1)
        for c in range(c_lo, c_hi + 1):
            cf = float(c)
            gap = max(max(cf * CELL - px, px - (cf + 1.0) * CELL), 0.0)
            half = math.sqrt(max(r * r - gap * gap, 0.0)) + EPS
            r_lo = max(math.floor((py - half) * INV_CELL), cy0)
            r_hi = min(math.floor((py + half) * INV_CELL), cy0 + nrow - 1)
            if r_lo > r_hi:
                continue
            base = (c - cx0) * nrow - cy0
            lo, hi = start[base + r_lo], start[base + r_hi + 1]
            runs[k, 0], runs[k, 1] = lo, hi
            total += hi - lo
            k += 1
        q_off[j + 1] = k
    return runs, q_off, total


@_jit
def _sweep(queries, plan, s_pts, ox, oy, owner_is_query, hx, hy, vrange, cos_half):
    """The candidate points of each query object that pass the owner's vision range and
    field of view: (points, offsets per query (Q + 1,), and each pair's owner-to-object dx,
    dy and distance; arrays have room for every candidate).

    The owner of a pair is the query if ``owner_is_query``, else the point (archers observed
    from the target's side). The points' coordinates (and, when they own the pair, their
    vision) are first copied into grid order, so the inner loop reads memory sequentially;
    the float operations are the same, in the same order, as on the unsorted arrays.
    """
    runs, q_off, total = plan
    hit = np.empty(total, np.int64)
    h_dx = np.empty(total)
    h_dy = np.empty(total)
    h_dist = np.empty(total)
    h_off = np.zeros(len(queries) + 1, np.int64)
    k_pts = len(s_pts)
    sx = np.empty(k_pts)
    sy = np.empty(k_pts)
    for e in range(k_pts):
        sx[e], sy[e] = ox[s_pts[e]], oy[s_pts[e]]
    m = 0
    if owner_is_query:
        for j in range(len(queries)):
            own = queries[j]
            x0, y0 = ox[own], oy[own]
            vr = vrange[own]
            vr2 = vr * vr
            hxo, hyo, cho = hx[own], hy[own], cos_half[own]
            for k in range(q_off[j], q_off[j + 1]):
                for e in range(runs[k, 0], runs[k, 1]):
                    dx = sx[e] - x0
                    dy = sy[e] - y0
                    d2 = dx * dx + dy * dy
                    # Branch-free: about half the candidates fail, at random; write, then keep.
                    dist = math.sqrt(d2)
                    ok = (own != s_pts[e]) & (d2 <= vr2)
                    ok &= dx * hxo + dy * hyo >= cho * dist
                    hit[m], h_dx[m], h_dy[m], h_dist[m] = s_pts[e], dx, dy, dist
                    m += ok
            h_off[j + 1] = m
        return hit, h_off, h_dx, h_dy, h_dist
    svr2 = np.empty(k_pts)
    shx = np.empty(k_pts)
    shy = np.empty(k_pts)
    sch = np.empty(k_pts)
    for e in range(k_pts):
        p = s_pts[e]
        svr2[e] = vrange[p] * vrange[p]
        shx[e], shy[e], sch[e] = hx[p], hy[p], cos_half[p]
    for j in range(len(queries)):
        obj = queries[j]
        x1, y1 = ox[obj], oy[obj]
        for k in range(q_off[j], q_off[j + 1]):
            for e in range(runs[k, 0], runs[k, 1]):
                dx = x1 - sx[e]
                dy = y1 - sy[e]
                d2 = dx * dx + dy * dy
                dist = math.sqrt(d2)
                ok = (s_pts[e] != obj) & (d2 <= svr2[e])
                ok &= dx * shx[e] + dy * shy[e] >= sch[e] * dist
                hit[m], h_dx[m], h_dy[m], h_dist[m] = s_pts[e], dx, dy, dist
                m += ok
        h_off[j + 1] = m
    return hit, h_off, h_dx, h_dy, h_dist


@_jit
def perceive(
    pos,
    dep_pos,
    hx,
    hy,
    vrange,
    cos_half,
    n_mining,
    team,
    n_teams,
    obj_type,
    disabled,
    dep_mined,
    attached,
):
    """Observations of every agent, sorted by owner (see perception.perceive for the contract).

    ``cos_half`` is cos(fov / 2) per row, below -1 for all around (then every direction
    passes ``dot >= cos_half * dist``). Returns (owner, obj, rel, dist, flags, type,
    spotted). Within one mining observer, objects come in (40-unit column, y) order; within
    one archer, in ascending world id.
    """
    n = len(pos)
    n_obj = n + len(dep_pos)
    ox = np.empty(n_obj)
    oy = np.empty(n_obj)
    for i in range(n):
        ox[i], oy[i] = pos[i, 0], pos[i, 1]
    for k in range(len(dep_pos)):
        ox[n + k], oy[n + k] = dep_pos[k, 0], dep_pos[k, 1]
    # Per object: status flags, type code, and flags as a mining agent sees it (FRIEND).
    obj_flags = np.zeros(n_obj, np.int64)
    o_type = np.full(n_obj, T_ORE)
    for i in range(n):
        if disabled[i]:
            obj_flags[i] = F_DISABLED
        if attached[i] >= 0:
            obj_flags[attached[i]] |= F_ATTACHED
        o_type[i] = obj_type[i]
    for k in range(len(dep_pos)):
        if dep_mined[k]:
            obj_flags[n + k] |= F_MINED
    m_flags = obj_flags.copy()
    m_flags[:n_mining] |= F_FRIEND

    # Mining agents observe everything: sweep over all objects, owner = query, in row order.
    # Archers observe mining agents and deposits. Few targets, many archers: sweep from each
    # target (ascending id) over the archers, then a stable counting sort by owner.
    m_queries = np.arange(n_mining)
    m_grid = _grid(np.arange(n_obj), ox, oy)
    m_plan = _plan(m_queries, vrange[:n_mining], ox, oy, m_grid)
    n_arch = n - n_mining
    a_queries = np.concatenate(
        (np.arange(n_mining if n_arch else 0), np.arange(n if n_arch else n_obj, n_obj))
    )
    a_radius = np.full(len(a_queries), vrange[n_mining:].max() if n_arch else 0.0)
    a_grid = _subgrid(m_grid, n_mining, n)  # the archers, on the same cells
    a_plan = _plan(a_queries, a_radius, ox, oy, a_grid)
    m_hit, m_off, m_dx, m_dy, m_dist = _sweep(
        m_queries, m_plan, m_grid[0], ox, oy, True, hx, hy, vrange, cos_half
    )
    a_hit, a_off, a_dx, a_dy, a_dist = _sweep(
        a_queries, a_plan, a_grid[0], ox, oy, False, hx, hy, vrange, cos_half
    )
    m_mining = m_off[-1]
    m = m_mining + a_off[-1]
    # Spotting: an archer seen by an active spotter is SPOTTED for the spotter's whole team.
    # Branch-free: slot team * n_arch + archer, or the spare last slot for non-archers.
    spot = np.zeros(n_teams * n_arch + 1, np.bool_)
    for i in range(n_mining):
        if obj_type[i] == T_SPOTTER and not disabled[i]:
            base = team[i] * n_arch - n_mining
            for j in range(m_off[i], m_off[i + 1]):
                o = m_hit[j]
                spot[base + o if n_mining <= o < n else len(spot) - 1] = True
    spot[-1] = False
    owner = np.empty(m, np.int64)
    obj = np.empty(m, np.int64)
    rel = np.empty((m, 2))
    dist = np.empty(m)
    flags = np.empty(m, np.int64)
    ptype = np.empty(m, np.int64)
    # The mining observers' pairs stay where the sweep put them; rel and dist are those it
    # judged. Flags and types are gathered; the plain copies go in loops of their own, which
    # vectorize.
    for i in range(n_mining):
        base = team[i] * n_arch - n_mining
        for j in range(m_off[i], m_off[i + 1]):
            o = m_hit[j]
            owner[j] = i
            seen = spot[base + o if n_mining <= o < n else len(spot) - 1]
            flags[j] = m_flags[o] | F_SPOTTED * seen
            ptype[j] = o_type[o]
    for j in range(m_mining):
        obj[j] = m_hit[j]
        dist[j] = m_dist[j]
    for j in range(m_mining):
        rel[j, 0] = m_dx[j]
        rel[j, 1] = m_dy[j]
    if m > m_mining:  # stable counting sort of the archers' pairs by owner
        start = np.zeros(n_arch + 1, np.int64)
        for e in range(a_off[-1]):
            start[a_hit[e] - n_mining + 1] += 1
        start[0] = m_mining
        for a in range(n_arch):
            start[a + 1] += start[a]
        for t in range(len(a_queries)):
            o = a_queries[t]
            for e in range(a_off[t], a_off[t + 1]):
                p = a_hit[e]
                j = start[p - n_mining]
                start[p - n_mining] += 1
                owner[j], obj[j], rel[j, 0], rel[j, 1] = p, o, a_dx[e], a_dy[e]
                dist[j] = a_dist[e]
                flags[j] = obj_flags[o]  # archers see no archers: no FRIEND bits
                ptype[j] = o_type[o]

    spotted = spot[:-1].copy().reshape((n_teams, n_arch))
    return owner, obj, rel, dist, flags, ptype, spotted


# ---- rules ---------------------------------------------------------------------------------
@_jit
def _sq(ax, ay, bx, by):
    dx = ax - bx
    dy = ay - by
    return dx * dx + dy * dy


@_jit
def rules_start(
    tick,
    n_mining,
    action,
    target,
    typ,
    team,
    pos,
    dep_pos,
    disabled,
    disabled_until,
    health,
    max_health,
    attached,
    mining,
    dep_mined,
    next_attack,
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
):
    """Recover, detach / attach, shield, and the attacks that will roll for a hit.

    Returns (shielded (n,), attacker rows, their targets, their hit probabilities); the
    caller draws one uniform per attacker and passes them to :func:`rules_damage`.
    """
    n = len(typ)
    n_dep = len(dep_pos)
    for i in range(n):  # recover
        if disabled[i] and disabled_until[i] <= tick:
            disabled[i] = False
            health[i] = max_health[i]
    mining[:] = False
    dep_mined[:] = False
    shielded = np.zeros(n, np.bool_)
    rows = np.empty(n, np.int64)
    tgt = np.empty(n, np.int64)
    p_hit = np.empty(n)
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
    return shielded, rows[:k], tgt[:k], p_hit[:k]


@_jit
def rules_damage(
    u,
    rows,
    tgt,
    p_hit,
    shielded,
    tick,
    n_mining,
    typ,
    pos,
    vel,
    health,
    disabled,
    disabled_until,
    frozen_pos,
    attack_damage,
    disable_ticks,
    losses,
    splash_r2,
    splash_fraction,
):
    """Hits (``u < p_hit``), damage, splash, then zero health: mining agents get disabled in
    place; returns the rows of archers to respawn (the caller draws their spawn points)."""
    n = len(typ)
    damage = np.zeros(n)
    hits = np.empty(len(rows), np.int64)
    h = 0
    for j in range(len(rows)):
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
    archers = np.empty(n, np.int64)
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
    return archers[:a]


@_jit
def rules_mine(
    archers,
    spawn_pick,
    grid,
    spawn_cell,
    pos,
    vel,
    health,
    max_health,
    attached,
    action,
    disabled,
    can_mine,
    team,
    dep_ore,
    mine_rate,
    ore,
    ore_team,
    mining,
    dep_mined,
):
    """Respawn archers at ``grid[spawn_cell[spawn_pick]]``, then mine; returns the deposits
    that ran out (the caller relocates them)."""
    n = len(pos)
    for j in range(len(archers)):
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
        return np.zeros(0, np.int64)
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
    out = np.empty(n_dep, np.int64)
    e = 0
    for d in range(n_dep):
        left = dep_ore[d]
        dep_ore[d] = 0.0 if demand[d] >= left else left - demand[d]
        if dep_ore[d] <= 0.0:
            out[e] = d
            e += 1
    return out[:e]


# ---- movement ------------------------------------------------------------------------------
@_jit
def sanitize(vel):
    """A copy of (n, 2) velocities with NaN and infinities replaced by 0."""
    out = np.empty(vel.shape)
    for i in range(vel.shape[0]):
        for c in range(2):
            v = vel[i, c]
            out[i, c] = v if math.isfinite(v) else 0.0
    return out


@_jit
def stage_actuation(vel, face, action, target):
    """One tick's commands, copied: (velocities with NaN and infinities replaced by 0, faces,
    actions, actions as int8 for the replay log, targets)."""
    n = len(action)
    v = np.empty((n, 2))
    f = np.empty(n)
    a = np.empty(n, np.int64)
    a8 = np.empty(n, np.int8)
    t = np.empty(n, np.int64)
    for i in range(n):
        for c in range(2):
            x = vel[i, c]
            v[i, c] = x if math.isfinite(x) else 0.0
        f[i] = face[i]
        a[i] = action[i]
        a8[i] = action[i]  # wraps like numpy's astype(int8)
        t[i] = target[i]
    return v, f, a, a8, t


@_jit
def stage_velocities(pos, vel, known, vio, vcol, moved):
    """Copy ``vel`` into the batch records' velocity columns ``vcol, vcol + 1``; fill
    ``moved`` with the rows whose position differs from ``known`` (NaN counts as differing),
    copy those into ``known``, and return their count."""
    k = 0
    for i in range(len(pos)):
        vio[i, vcol] = vel[i, 0]
        vio[i, vcol + 1] = vel[i, 1]
        if not (pos[i, 0] == known[i, 0] and pos[i, 1] == known[i, 1]):
            known[i, 0], known[i, 1] = pos[i, 0], pos[i, 1]
            moved[k] = i
            k += 1
    return k


@_jit
def unpack_bodies(out, known, pcol, vcol):
    """From the first n = len(known) batch records: (positions, velocities), each (n, 2) and
    new; the positions are also copied into ``known``."""
    n = len(known)
    pos = np.empty((n, 2))
    vel = np.empty((n, 2))
    for i in range(n):
        known[i, 0], known[i, 1] = out[i, pcol], out[i, pcol + 1]
        pos[i, 0], pos[i, 1] = out[i, pcol], out[i, pcol + 1]
        vel[i, 0], vel[i, 1] = out[i, vcol], out[i, vcol + 1]
    return pos, vel


@_jit
def move_pre(vel, vmax, disabled, out, speed):
    """Fills ``out`` with the velocities clamped to max speed (zero while disabled) and
    ``speed`` with the requested speeds."""
    for i in range(len(vel)):
        s = math.hypot(vel[i, 0], vel[i, 1])
        speed[i] = s
        if disabled[i]:
            out[i, 0], out[i, 1] = 0.0, 0.0
        else:
            scale = vmax[i] / max(s, 1e-300) if s > vmax[i] else 1.0
            out[i, 0], out[i, 1] = vel[i, 0] * scale, vel[i, 1] * scale


@_jit
def move_post(
    pos, vel, heading, face, along_angle, speed, disabled, frozen_pos, attached, dep_pos, reach2
):
    """After the physics step: turn headings (to ``face`` if finite, else along a nonzero
    velocity), pin disabled agents, and detach agents out of reach of their deposit."""
    n = len(pos)
    for i in range(n):
        if disabled[i]:
            pos[i, 0], pos[i, 1] = frozen_pos[i, 0], frozen_pos[i, 1]
            vel[i, 0], vel[i, 1] = 0.0, 0.0
            continue
        f = face[i]
        if math.isfinite(f):
            heading[i] = (f + math.pi) % (2 * math.pi) - math.pi
        elif speed[i] > 1e-9:
            heading[i] = (along_angle[i] + math.pi) % (2 * math.pi) - math.pi
    for i in range(n):
        a = attached[i]
        if a >= 0 and _sq(pos[i, 0], pos[i, 1], dep_pos[a - n, 0], dep_pos[a - n, 1]) > reach2:
            attached[i] = -1


# ---- scripted policies ---------------------------------------------------------------------
@_jit
def _offsets(p_owner, n):
    off = np.zeros(n + 1, np.int64)
    for e in range(len(p_owner)):
        off[p_owner[e] + 1] += 1
    for i in range(n):
        off[i + 1] += off[i]
    return off


@_jit
def _head_to(vel, i, p_rel, g, vmax):
    rx, ry = p_rel[g, 0], p_rel[g, 1]
    norm = max(math.sqrt(rx * rx + ry * ry), 1e-9)
    vel[i, 0] = rx / norm * vmax
    vel[i, 1] = ry / norm * vmax


@_jit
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


@_jit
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


@_jit
def changed_rows(new, last, rows):
    """Fills ``rows`` with the rows where ``new`` differs from ``last`` (NaN counts as
    changed) and copies those over; returns their count."""
    k = 0
    for i in range(len(new)):
        if not new[i] == last[i]:
            last[i] = new[i]
            rows[k] = i
            k += 1
    return k


@_jit
def changed_values(new, last, rows, vals):
    """:func:`changed_rows`, also filling ``vals`` with the new values."""
    k = 0
    for i in range(len(new)):
        if not new[i] == last[i]:
            last[i] = new[i]
            rows[k], vals[k] = i, new[i]
            k += 1
    return k


@_jit
def wander_plan(next_change, tick, pos, lo, hi, centre, due, near, inward):
    """Fills ``due`` with the rows whose wander heading changes this tick
    (``next_change <= tick``), ``near`` with the rows with a coordinate below ``lo`` or above
    ``hi`` (near a wall, both ascending), and ``inward`` (n, 2) with the vectors from each of
    those to the map centre. Returns the counts (due, near). Buffers, not new arrays: each
    array a kernel returns costs a boxing, which in a tick costs more than this loop."""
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


@_jit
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


@_jit
def bounded_u32(raw, state, low, rng_excl, k):
    """Up to k draws of ``low + [0, rng_excl)`` exactly as numpy's ``Generator.integers``
    makes them for a range below 2**32 (Lemire's method on 32-bit halves of the 64-bit
    outputs ``raw``; the low half first, the high half kept for the next draw).

    ``state`` is (has a kept half, that half), updated in place. Returns the accepted values;
    fewer than k when ``raw`` ran out (only after a rejection, roughly one draw in 10**8).
    """
    mask = np.uint64(0xFFFFFFFF)
    n_ex = np.uint64(rng_excl)
    threshold = (mask - (n_ex - np.uint64(1))) % n_ex  # (UINT32_MAX - rng) % rng_excl
    out = np.empty(k, np.int64)
    r = 0
    i = 0
    while i < k:
        if state[0] != 0:
            v = state[1]
            state[0] = 0
        elif r < len(raw):
            x = raw[r]
            r += 1
            v = x & mask
            state[1] = x >> np.uint64(32)
            state[0] = 1
        else:
            break
        m = v * n_ex
        if (m & mask) >= threshold:  # numpy: leftover < rng_excl and leftover < threshold
            out[i] = low + np.int64(m >> np.uint64(32))
            i += 1
    return out[:i]


@_jit
def scatter_dirs(dir_x, dir_y, rows, cx, sy):
    """``dir_x[rows[j]] = cx[j]``; ``dir_y[rows[j]] = sy[j]`` for each entry of ``cx``
    (``rows`` may be a longer buffer)."""
    for j in range(len(cx)):
        dir_x[rows[j]] = cx[j]
        dir_y[rows[j]] = sy[j]
