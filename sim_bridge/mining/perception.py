"""Vectorized perception: who sees what, as the CSR arrays of a SensorFrame.

Pairs are generated with a sweep over x: objects are sorted by x once per group, and each
observer takes the contiguous run of objects with ``|dx| <= range`` (two ``searchsorted``
calls for all observers), which is then filtered by true distance and field of view. Mining
agents observe every agent and deposit; archers observe only mining agents and deposits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_agent.hardware import PerceptFlag

__all__ = ["Percepts", "expand_runs", "perceive"]

_FRIEND = int(PerceptFlag.FRIEND)
_SPOTTED = int(PerceptFlag.SPOTTED)
_COL = 40.0  # column width of the sweep: narrow columns follow the vision circle closely
_KEY = 1.0e5  # column stride of the sort key; larger than any y coordinate plus range
_EPS = 1e-6  # widens the y-runs so float rounding in the key never drops a true pair


@dataclass(frozen=True, slots=True)
class Percepts:
    """Observations sorted by owner (the p_* fields of a SensorFrame)."""

    owner: np.ndarray
    obj: np.ndarray
    rel: np.ndarray
    dist: np.ndarray
    flags: np.ndarray
    spotted: np.ndarray
    """(n_teams, n_archers) True where an active spotter of the team sees the archer."""


def expand_runs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For runs ``[lo[i], hi[i])``: (run index, element index) of every element, in order."""
    counts = hi - lo
    run = np.repeat(np.arange(len(lo)), counts)
    starts = np.cumsum(counts) - counts
    elem = np.arange(run.size) - np.repeat(starts - lo, counts)
    return run, elem


def _near_pairs(
    pts: np.ndarray, qs: np.ndarray, r: np.ndarray, ox: np.ndarray, oy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs (q, p), grouped by q in ``qs`` order: every p in ``pts`` within r[i] of
    query ``qs[i]`` is included (plus a few more near the column edges).

    Points are bucketed in columns of width ``_COL`` and sorted by (column, y); each query
    takes, in every column its circle touches, the y-run inside the circle's chord there.
    """
    key = np.floor(ox.take(pts) * (1.0 / _COL)) * _KEY + oy.take(pts)
    order = np.argsort(key, kind="stable")
    sorted_pts = pts.take(order)
    key = key.take(order)
    px, py = ox.take(qs), oy.take(qs)
    c_lo = np.floor((px - r) * (1.0 / _COL)).astype(np.int64)
    c_hi = np.floor((px + r) * (1.0 / _COL)).astype(np.int64)
    run, ci = expand_runs(c_lo, c_hi + 1)  # (query, column) pairs
    c = ci.astype(np.float64)
    pxr, rr = px.take(run), r.take(run)
    gap = np.maximum(np.maximum(c * _COL - pxr, pxr - (c + 1) * _COL), 0.0)
    half = np.sqrt(np.maximum(rr * rr - gap * gap, 0.0)) + _EPS
    base = c * _KEY + py.take(run)
    lo = np.searchsorted(key, base - half, side="left")
    hi = np.searchsorted(key, base + half, side="right")
    run2, elem = expand_runs(lo, hi)
    return qs.take(run.take(run2)), sorted_pts.take(elem)


def _filter(
    owner: np.ndarray,
    obj: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    hx: np.ndarray,
    hy: np.ndarray,
    vrange: np.ndarray,
    cos_half: np.ndarray,
    full_circle: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """Keep candidate pairs inside the owner's vision range and field of view (not itself)."""
    dx = ox.take(obj) - ox.take(owner)
    dy = oy.take(obj) - oy.take(owner)
    d2 = dx * dx + dy * dy
    rng2 = vrange.take(owner)
    k = np.flatnonzero((d2 <= rng2 * rng2) & (obj != owner))
    owner, obj, dx, dy = owner.take(k), obj.take(k), dx.take(k), dy.take(k)
    dist = np.sqrt(d2.take(k))
    dot = dx * hx.take(owner) + dy * hy.take(owner)
    k = np.flatnonzero(full_circle.take(owner) | (dot >= cos_half.take(owner) * dist))
    return owner.take(k), obj.take(k), dx.take(k), dy.take(k), dist.take(k)


def perceive(
    *,
    heading: np.ndarray,
    vrange: np.ndarray,
    fov_deg: np.ndarray,
    n_mining: int,
    team: np.ndarray,
    n_teams: int,
    spotter: np.ndarray,
    obj_pos: np.ndarray,
    obj_flags: np.ndarray,
) -> Percepts:
    """Observations of all n agents (rows ``0..n_mining-1`` mining, the rest archers).

    Args:
        heading, vrange, fov_deg: (n,) observer heading and vision.
        n_mining: rows below this are mining agents, the rest archers.
        team, n_teams: (n,) team of each row (archers -1) and the number of teams.
        spotter: (n,) rows that spot (active spotters); an archer a spotter sees is SPOTTED
            for every observer of the spotter's team.
        obj_pos: (n + D, 2) positions of every object by world id (agents, then deposits).
        obj_flags: (n + D,) status flags (DISABLED / MINED / ATTACHED) by world id.
    """
    n = len(heading)
    n_obj = len(obj_pos)
    ox = np.ascontiguousarray(obj_pos[:, 0])
    oy = np.ascontiguousarray(obj_pos[:, 1])
    hx, hy = np.cos(heading), np.sin(heading)
    full_circle = fov_deg >= 360.0
    cos_half = np.cos(np.radians(fov_deg) / 2.0)
    args = (ox, oy, hx, hy, vrange, cos_half, full_circle)
    mining_rows = np.arange(n_mining)
    spotted = np.zeros((n_teams, n - n_mining), dtype=bool)
    parts = []
    if n_mining:
        cand = _near_pairs(np.arange(n_obj), mining_rows, vrange[:n_mining], ox, oy)
        g = _filter(*cand, *args)
        owner, obj = g[0], g[1]
        flags = obj_flags.take(obj)
        flags[obj < n_mining] |= _FRIEND
        archer = np.flatnonzero((obj >= n_mining) & (obj < n))
        a_owner, a_obj = owner.take(archer), obj.take(archer) - n_mining
        a_team = team.take(a_owner)
        by_spotter = spotter.take(a_owner)
        spotted[a_team[by_spotter], a_obj[by_spotter]] = True
        flags[archer[spotted[a_team, a_obj]]] |= _SPOTTED
        parts.append((*g, flags))
    if n > n_mining:
        # Few objects, many archers: query from the objects' side (fewer runs), then sort.
        targets = np.concatenate([mining_rows, np.arange(n, n_obj)])
        archers = np.arange(n_mining, n)
        r = np.full(len(targets), vrange[n_mining:].max())
        obj, owner = _near_pairs(archers, targets, r, ox, oy)
        g = _filter(owner, obj, *args)
        # int16 keys make numpy's stable argsort a radix sort (rows fit up to 32767 agents).
        key = g[0].astype(np.int16) if n < 2**15 else g[0]
        order = np.argsort(key, kind="stable")
        g = tuple(a.take(order) for a in g)
        parts.append((*g, obj_flags.take(g[1])))  # archers see no archers: no FRIEND bits
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return Percepts(empty, empty, np.zeros((0, 2)), np.zeros(0), empty, spotted)
    cat = [np.concatenate([p[i] for p in parts]) for i in range(6)]
    return Percepts(cat[0], cat[1], np.stack([cat[2], cat[3]], 1), cat[4], cat[5], spotted)
