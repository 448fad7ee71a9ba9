"""Kernels of :mod:`swarm_agent.domains.robot_context`: percept gathering and selection, hierarchy
members. Plain Python, compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel


@kernel
def csr_gather(off, idx):
    """Entries of rows ``idx`` of a CSR layout with row offsets ``off``: (flat entry indices,
    position in ``idx`` of each entry's row), rows in ``idx`` order."""
    k = len(idx)
    total = 0
    for i in range(k):
        total += off[idx[i] + 1] - off[idx[i]]
    flat = np.empty(total, np.int64)
    seg = np.empty(total, np.int64)
    j = 0
    for i in range(k):
        for e in range(off[idx[i]], off[idx[i] + 1]):
            flat[j] = e
            seg[j] = i
            j += 1
    return flat, seg


@kernel
def seg_argmin(seg, key, tie, k):
    """``robot.seg_argmin``: per segment the first entry with the smallest key, then the
    smallest tie; -1 for empty segments and for segments holding a NaN key."""
    out = np.full(k, -1, np.int64)
    n = len(seg)
    a = 0
    while a < n:
        s = seg[a]
        b = a + 1  # the end of the run of equal segments (inline: a numba call passing an
        while b < n and seg[b] == s:  # array costs ~80 ns, its reference counts)
            b += 1
        best = -1
        nan = False
        for i in range(a, b):
            v = key[i]
            if v != v:
                nan = True
                break
            if best < 0 or v < key[best] or (v == key[best] and tie[i] < tie[best]):
                best = i
        if not nan and best >= 0:
            out[s] = best
        a = b
    return out


@kernel
def percept_targets(best, idx, pos, p_rel, p_id):
    """Target positions, ids and validity of chosen percepts (``best`` -1: no target)."""
    k = len(idx)
    tpos = np.full((k, 2), np.nan)
    ident = np.full(k, -1, np.int64)
    valid = np.zeros(k, np.bool_)
    for i in range(k):
        b = best[i]
        if b >= 0:
            r = idx[i]
            tpos[i, 0] = pos[r, 0] + p_rel[b, 0]
            tpos[i, 1] = pos[r, 1] + p_rel[b, 1]
            ident[i] = p_id[b]
            valid[i] = True
    return tpos, ident, valid


@kernel
def hier_keep(ids, lens, idx, frame_ids, sorted_ids, order, pos):
    """``RobotContext.hier_members`` after the resolver, with the frame as the lookup: each
    id's row (binary search over the frame's sorted ids), kept when it is a robot of the
    frame other than the asker with a finite position. Returns (ids, seg, positions)."""
    m = len(ids)
    out_ids = np.empty(m, np.int64)
    out_seg = np.empty(m, np.int64)
    out_pos = np.empty((m, 2))
    nsort = len(sorted_ids)
    j = 0
    e = 0
    for i in range(len(lens)):
        me = frame_ids[idx[i]]
        for _ in range(lens[i]):
            x = ids[e]
            e += 1
            if nsort == 0:
                continue
            lo = np.searchsorted(sorted_ids, x)
            if lo > nsort - 1:
                lo = nsort - 1
            if sorted_ids[lo] != x:
                continue
            r = order[lo]
            px = pos[r, 0]
            py = pos[r, 1]
            if x == me or px - px != 0.0 or py - py != 0.0:
                continue
            out_ids[j] = x
            out_seg[j] = i
            out_pos[j, 0] = px
            out_pos[j, 1] = py
            j += 1
    return out_ids[:j], out_seg[:j], out_pos[:j]


@kernel
def hier_keep_csr(off, flat, idx, frame_ids, sorted_ids, order, pos):
    """``hier_keep`` with row ``idx[i]``'s ids ``flat[off[idx[i]]:off[idx[i] + 1]]``."""
    k = len(idx)
    lens = np.empty(k, np.int64)
    total = 0
    for i in range(k):
        lens[i] = off[idx[i] + 1] - off[idx[i]]
        total += lens[i]
    ids = np.empty(total, np.int64)
    j = 0
    for i in range(k):
        for e in range(off[idx[i]], off[idx[i] + 1]):
            ids[j] = flat[e]
            j += 1
    return hier_keep(ids, lens, idx, frame_ids, sorted_ids, order, pos)


@kernel
def select_nearest(ids, seg, pos, my_pos, farthest):
    """``select_among``'s closest / farthest: per asker the candidate at the smallest
    (largest) distance from ``my_pos``, ties to the smaller id, none if a candidate's distance
    is NaN. ``seg`` ascending."""
    k = len(my_pos)
    n = len(seg)
    key = np.empty(n)
    for i in range(n):
        s = seg[i]
        d = np.hypot(pos[i, 0] - my_pos[s, 0], pos[i, 1] - my_pos[s, 1])
        key[i] = -d if farthest else d
    best = seg_argmin(seg, key, ids, k)
    tpos = np.full((k, 2), np.nan)
    ident = np.full(k, -1, np.int64)
    valid = np.zeros(k, np.bool_)
    for s in range(k):
        b = best[s]
        if b >= 0:
            tpos[s, 0] = pos[b, 0]
            tpos[s, 1] = pos[b, 1]
            ident[s] = ids[b]
            valid[s] = True
    return tpos, ident, valid
