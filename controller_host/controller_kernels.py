"""Kernels of :mod:`controller_host.controllers`: member gathering and aggregation. Plain
Python, compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel
from swarm_agent.domains.robot_context_kernels import csr_gather

# aggregator codes, in controllers.AGGREGATORS order
_ANY, _ALL, _COUNT, _FRACTION, _MIN, _MAX, _MEAN, _SUM = range(8)


@kernel
def csr_take(off, rows, idx):
    """``rows`` entries of CSR rows ``idx`` (offsets ``off``) and the position in ``idx`` of
    each entry's row."""
    flat, seg = csr_gather(off, idx)
    out = np.empty(len(flat), np.int64)
    for i in range(len(flat)):
        out[i] = rows[flat[i]]
    return out, seg


@kernel
def aggregate(values, seg, agg, out):
    """``controllers.aggregate`` into ``out`` (n,): per segment any/all/count/fraction/min/
    max/mean/sum, with bincount's and ufunc.at's accumulation order (entry order); empty
    segments give 0."""
    n = len(out)
    cnt = np.zeros(n)
    acc = np.zeros(n)
    m = len(seg)
    if agg == _MIN or agg == _MAX:
        acc[:] = np.inf if agg == _MIN else -np.inf
    for i in range(m):
        s = seg[i]
        v = values[i]
        cnt[s] += 1.0
        if agg == _SUM or agg == _MEAN:
            acc[s] += v
        elif agg == _MIN:  # np.minimum: the new value unless the old is smaller or NaN
            a = acc[s]
            if not (a < v or a != a):
                acc[s] = v
        elif agg == _MAX:
            a = acc[s]
            if not (a > v or a != a):
                acc[s] = v
        elif v != 0:
            acc[s] += 1.0
    for s in range(n):
        c = cnt[s]
        a = acc[s]
        if agg == _ANY:
            out[s] = 1.0 if a > 0 else 0.0
        elif agg == _ALL:
            out[s] = 1.0 if (a == c and c > 0) else 0.0
        elif agg == _COUNT or agg == _SUM:
            out[s] = a
        elif agg == _FRACTION or agg == _MEAN:
            out[s] = a / max(c, 1.0)
        else:
            out[s] = a if c > 0 else 0.0


@kernel
def aggregate_rows(x, agg, out):
    """``controllers.aggregate(x.reshape(-1), np.repeat(np.arange(k), m), k, agg)`` of a
    (k, m) C-contiguous array into ``out`` (k,): per row, the aggregate of its m columns (what
    a composite feature computes)."""
    k, m = x.shape
    seg = np.empty(k * m, np.int64)
    for r in range(k):
        for j in range(m):
            seg[r * m + j] = r
    aggregate(x.reshape(k * m), seg, agg, out)
