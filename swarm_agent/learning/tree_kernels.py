"""Kernels of the decision trees (:mod:`swarm_agent.learning.tree`, :mod:`.model`): leaves,
sampling, and a node's whole transition. Plain Python, compiled in batch runners (see
:mod:`swarm_agent.accel`)."""

from __future__ import annotations

import math

import numpy as np

from swarm_agent.accel import kernel
from swarm_agent.engine.features_kernels import finite_matrix
from swarm_agent.rng_kernels import _MASK32, _mix, uniform

# FeatureKind codes (plain ints: numba freezes module globals at compile time).
_CAT, _CONT, _TOR = 0, 1, 2
_PI = math.pi


@kernel
def tree_leaves(X, kinds, feature, thr, thr2, left, right):
    """The leaf each row of X reaches; (leaves, ok). ``ok`` is False when a toroidal column
    holds a non-NaN value outside [-pi, pi): the caller wraps it (numpy) and asks again."""
    m = X.shape[0]
    out = np.empty(m, np.int64)
    for j in range(X.shape[1]):
        if kinds[j] == _TOR:
            for r in range(m):
                v = X[r, j]
                if not (v >= -_PI and v < _PI) and v == v:
                    return out, False
    for r in range(m):
        nd = 0
        while feature[nd] >= 0:
            f = feature[nd]
            x = X[r, f]
            t = thr[nd]
            k = kinds[f]
            if k == _CONT:
                passed = x <= t
            elif k == _CAT:
                passed = x == t
            else:
                t2 = thr2[nd]
                if t <= t2:
                    passed = (x >= t) and (x < t2)
                else:
                    passed = (x >= t) or (x < t2)
            nd = left[nd] if passed else right[nd]
        out[r] = nd
    return out, True


@kernel
def sample_leaves(leaves, cdf, u):
    """``sample_classes(proba[leaves], u)`` from the per-node cumulative sums ``cdf``."""
    m = len(leaves)
    k = cdf.shape[1]
    out = np.empty(m, np.int64)
    for r in range(m):
        row = cdf[leaves[r]]
        target = u[r] * row[k - 1]
        c = 0
        for j in range(k):
            if row[j] <= target:
                c += 1
        out[r] = min(c, k - 1)
    return out


@kernel
def tree_moves(
    X, kinds, feature, thr, thr2, left, right, cdf, uid, idx, tick_key, stream, state, out
):
    """A node's transition for agents ``idx`` in ``state`` with a tree model, in one call:
    ``finite_matrix(X)`` (in place), ``tree_leaves``, the draws ``uniform(uid[idx], base)``
    with ``base = rng.draw_base(seed, tick, stream)`` from ``tick_key = rng.tick_key(seed,
    tick)``, ``sample_leaves``, then the agents whose next state differs: their rows in
    ``out[:j]`` and next states in ``out[m:m + j]`` (``out``: at least 2m entries, m =
    len(idx)). Returns j, or -1 where ``tree_leaves`` is not ok (X is finite by then, nothing
    else done). (Into the caller's buffer: most calls move nobody.)"""
    finite_matrix(X)
    leaves, ok = tree_leaves(X, kinds, feature, thr, thr2, left, right)
    m = X.shape[0]
    if not ok:
        return -1
    base = _mix(tick_key ^ (np.uint64(stream) & _MASK32))
    u = uniform(uid[idx], base)
    k = cdf.shape[1]
    j = 0
    for r in range(m):
        a = idx[r]
        row = cdf[leaves[r]]
        target = u[r] * row[k - 1]
        c = 0
        for q in range(k):
            if row[q] <= target:
                c += 1
        c = min(c, k - 1)
        if c != state:
            out[j] = a
            out[m + j] = c
            j += 1
    return j


@kernel
def sample_classes(proba, u):
    """``model.sample_classes`` (cumulative sums in row order, then the inverse-CDF count)."""
    m, k = proba.shape
    out = np.empty(m, np.int64)
    cdf = np.empty(k)
    for r in range(m):
        acc = proba[r, 0]
        cdf[0] = acc
        for j in range(1, k):
            acc = acc + proba[r, j]
            cdf[j] = acc
        target = u[r] * cdf[k - 1]
        c = 0
        for j in range(k):
            if cdf[j] <= target:
                c += 1
        out[r] = min(c, k - 1)
    return out
