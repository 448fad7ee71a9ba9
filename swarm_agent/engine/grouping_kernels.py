"""Kernels of :mod:`swarm_agent.engine.grouping`: grouping agents by a per-agent value. Plain
Python, compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel


@kernel
def group_by(values, idx, out):
    """Groups of ``idx`` by ``values`` (small ints, -1 allowed), ascending, stable within a
    group, packed into the caller's ``out`` (at least 2 + 3n entries): ``[g, keys (g),
    bounds (g + 1), members (n)]`` with group j's members ``members[bounds[j]:bounds[j +
    1]]``, or ``[1, key]`` when every value is the same (the members are ``idx``). Returns g.
    The order equals a stable argsort's."""
    n = len(values)
    lo = values[0]
    hi = values[0]
    for i in range(1, n):
        v = values[i]
        if v < lo:
            lo = v
        elif v > hi:
            hi = v
    if lo == hi:  # one group, whose members are idx as given: just [1, key]
        out[0] = 1
        out[1] = lo
        return 1
    span = hi - lo + 1
    if span > 4 * n + 64:  # sparse values: sort instead of counting
        order = np.argsort(values, kind="mergesort")
        sv = values[order]
        g = 1
        for i in range(1, n):
            if sv[i] != sv[i - 1]:
                g += 1
        out[0] = g
        out[1] = sv[0]
        out[1 + g] = 0
        j = 1
        for i in range(1, n):
            if sv[i] != sv[i - 1]:
                out[1 + j] = sv[i]
                out[1 + g + j] = i
                j += 1
        out[1 + 2 * g] = n
        m0 = 2 + 2 * g
        for i in range(n):
            out[m0 + i] = idx[order[i]]
        return g
    counts = np.zeros(span + 1, np.int64)
    for i in range(n):
        counts[values[i] - lo + 1] += 1
    g = 0
    for c in range(1, span + 1):
        if counts[c] > 0:
            g += 1
    out[0] = g
    j = 0
    for c in range(1, span + 1):
        if counts[c] > 0:
            out[1 + j] = c - 1 + lo
            out[1 + g + j] = counts[c - 1]
            j += 1
        counts[c] += counts[c - 1]
    out[1 + 2 * g] = n
    m0 = 2 + 2 * g
    for i in range(n):
        c = values[i] - lo
        out[m0 + counts[c]] = idx[i]
        counts[c] += 1
    return g


@kernel
def group_rows(full, idx, out):
    """:func:`group_by` of ``full[idx]`` (an agent array read at the rows grouped); the usual
    single group is told by one array comparison."""
    v = full[idx]
    lo = v[0]
    if not np.all(v == lo):
        return group_by(v, idx, out)
    out[0] = 1
    out[1] = lo
    return 1
