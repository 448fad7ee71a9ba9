"""Kernels of perception (perception.py, and the world's sense): the pair sweep and the
cached heading trigonometry's index work. See :mod:`sim_bridge.mining`.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.mining.codes import (
    F_ATTACHED,
    F_DISABLED,
    F_FRIEND,
    F_MINED,
    F_SPOTTED,
    T_ORE,
    T_SPOTTER,
)
from swarm_agent.accel import kernel

__all__ = [
    "changed_values",
    "perceive",
    "scatter_dirs",
]

# Perception sweep: objects bucketed in CELL x CELL cells, column-major, each column sorted by
# y; each observer scans, in every column its circle touches, the cells the circle's chord
# there spans. The order within a column is that of the float KEY = column * KEY + y.
CELL = 40.0
INV_CELL = 1.0 / CELL
KEY = 1.0e5  # column stride of the key; larger than any y coordinate plus range
EPS = 1e-6  # widens the chords so rounding never drops a true pair


@kernel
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


@kernel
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


@kernel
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


@kernel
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


@kernel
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
    owner,
    obj,
    rel,
    dist,
    flags,
    ptype,
    spotted,
):
    """Observations of every agent, sorted by owner (see perception.perceive for the contract).

    ``cos_half`` is cos(fov / 2) per row, below -1 for all around (then every direction
    passes ``dot >= cos_half * dist``). Fills the first m entries of ``owner``, ``obj``,
    ``rel``, ``dist``, ``flags`` and ``ptype`` and all of ``spotted`` (n_teams, n_archers),
    and returns m; when the buffers hold fewer than m pairs, fills nothing and returns -m
    (the caller retries with room). Buffers, not new arrays: see :mod:`sim_bridge.mining`.
    Within one mining observer, objects come in (40-unit column, y) order; within one archer,
    in ascending world id.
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
    if m > len(owner):
        return -m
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

    for t in range(n_teams):
        for a in range(n_arch):
            spotted[t, a] = spot[t * n_arch + a]
    return m


@kernel
def changed_values(new, last, rows, vals):
    """:func:`changed_rows`, also filling ``vals`` with the new values."""
    k = 0
    for i in range(len(new)):
        if not new[i] == last[i]:
            last[i] = new[i]
            rows[k], vals[k] = i, new[i]
            k += 1
    return k


@kernel
def scatter_dirs(dir_x, dir_y, rows, cx, sy):
    """``dir_x[rows[j]] = cx[j]``; ``dir_y[rows[j]] = sy[j]`` for each entry of ``cx``
    (``rows`` may be a longer buffer)."""
    for j in range(len(cx)):
        dir_x[rows[j]] = cx[j]
        dir_y[rows[j]] = sy[j]
