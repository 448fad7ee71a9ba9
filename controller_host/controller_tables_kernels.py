"""Kernels of :mod:`controller_host.controller_tables`: one root of a controller runner in one
call (its features, tree leaf, draw and transition for every controller running it). Plain
Python, compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel
from swarm_agent.engine.features_kernels import finite_value
from swarm_agent.tables_kernels import draw_key, enter_state, tree_next

# state kinds, built-in feature ops (as swarm_agent.tables_kernels), feature ops of the tables
_ATOMIC, _CHILD, _IDLE, _DONE, _FAILED = 0, 1, 2, 3, 4
B_DONE, B_FAILED, B_COUNTER, B_TIME = -1, -2, -3, -4
F_MEMO, F_COMPOSITE = 0, 1
# aggregator codes, in controllers.AGGREGATORS order
_ANY, _ALL, _COUNT, _FRACTION, _MIN, _MAX, _MEAN, _SUM = range(8)


@kernel
def aggregate_cols(X, a, cols, d0, nd, agg):
    """``controllers.aggregate`` of one segment: the values ``X[a, cols[d0:d0 + nd]]`` in that
    order, with the same accumulation (what a composite feature computes for one row)."""
    cnt = 0.0
    acc = 0.0
    if agg == _MIN:
        acc = np.inf
    elif agg == _MAX:
        acc = -np.inf
    for q in range(nd):
        v = X[a, cols[d0 + q]]
        cnt += 1.0
        if agg == _SUM or agg == _MEAN:
            acc += v
        elif agg == _MIN:
            if not (acc < v or acc != acc):
                acc = v
        elif agg == _MAX:
            if not (acc > v or acc != acc):
                acc = v
        elif v != 0:
            acc += 1.0
    if agg == _ANY:
        return 1.0 if acc > 0 else 0.0
    if agg == _ALL:
        return 1.0 if (acc == cnt and cnt > 0) else 0.0
    if agg == _COUNT or agg == _SUM:
        return acc
    if agg == _FRACTION or agg == _MEAN:
        return acc / max(cnt, 1.0)
    return acc if cnt > 0 else 0.0


@kernel
def root_pass(
    step,
    u,
    key,
    ri,
    si,
    fi,
    fd,
    V,
    ti,
    tf,
    th,
    sel,
    state,
    entered,
    done,
    failed,
    top_done,
    top_failed,
    counter,
    uid,
    tick,
    tick_key,
    X,
    mv,
):
    """Node ``u`` of the tables for every controller running it (``sel[a] == key``: a root's
    controllers are ``root_of == r``, a child HFA's those in its parent's state).

    ``ri[u]`` = (first global state, first feature row, feature count, stream); ``si[g]`` =
    (kind, model or -1); ``fi[j]`` = (op, V row, aggregator, first dependency in ``fd``,
    dependency count); ``V`` the root's memoised feature values (k, n); the trees packed
    (``ti``, ``tf``, ``th``); ``state``, ``entered``, ``done``, ``failed`` the node's arrays,
    ``top_done`` / ``top_failed`` the flags its Done / Failed states raise (its parent node's,
    or the runner's for a root); ``tick_key`` = ``rng.tick_key(seed, tick)`` as uint64.

    Each controller's feature row of X: built-ins, memoised values, composites over earlier
    columns (raw values, as the interpreter's ``cols``), then made finite. With ``step``: only
    controllers whose state has a model, and the transition as the interpreter's
    ``_step_node``: the leaf, the draw, and for a controller that moves: flags cleared, state
    and entry tick, Done/Failed raised in the runner's flags (the HFA returns to Start); the
    moves (controller, old state, drawn state) into ``mv``, 3 per move. Returns how many."""
    base = ri[u, 0]
    fb = ri[u, 1]
    nf = ri[u, 2]
    stream = ri[u, 3]
    nm = 0
    for a in range(len(sel)):
        if sel[a] != key:
            continue
        s = state[a]
        m = si[base + s, 1]
        if step and m < 0:
            continue
        for j in range(nf):
            op = fi[fb + j, 0]
            if op == B_DONE:
                v = 1.0 if done[a] else 0.0
            elif op == B_FAILED:
                v = 1.0 if failed[a] else 0.0
            elif op == B_COUNTER:
                v = float(counter[a])
            elif op == B_TIME:
                v = float(tick - entered[a])
            elif op == F_MEMO:
                v = V[fi[fb + j, 1], a]
            else:
                v = aggregate_cols(X, a, fd, fi[fb + j, 3], fi[fb + j, 4], fi[fb + j, 2])
            X[a, j] = v
        for j in range(nf):  # finite_features
            X[a, j] = finite_value(X[a, j])
        if not step:
            continue
        c = tree_next(X, a, m, ti, tf, th, draw_key(tick_key, stream + s), uid[a])
        if c == s:
            continue
        mv[3 * nm] = a
        mv[3 * nm + 1] = s
        mv[3 * nm + 2] = c
        nm += 1
        enter_state(a, c, si[base + c, 0], tick, done, failed, state, entered, top_done,
                    top_failed)  # fmt: skip
    return nm
