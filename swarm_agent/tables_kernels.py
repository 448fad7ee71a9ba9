"""Kernels of the table tick (:mod:`swarm_agent.tables`): the transition of every agent of a
runner in one call. Plain Python, compiled in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel
from swarm_agent.engine.features_kernels import finite_value
from swarm_agent.rng_kernels import _MASK32, _mix

# FeatureKind codes and state kinds (plain ints: numba freezes module globals at compile time).
_CAT, _CONT, _TOR = 0, 1, 2
_ATOMIC, _CHILD, _IDLE, _DONE, _FAILED = 0, 1, 2, 3, 4
# built-in feature op codes (registry features have op >= 0, filled by the domain's rows)
B_DONE, B_FAILED, B_COUNTER, B_TIME = -1, -2, -3, -4
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@kernel
def plan(root_of, root_ok, root_base, state, st_bop, st_model, st_slots, root_fslots, used, py):
    """The tick's plan: ``used[slot]`` for every target slot a current state's row behavior
    or (with a model) its node's features read, and the agents whose state's behavior the
    registry steps (op ``PY_STEP``) as (agent, global state) pairs into ``py``. Returns how
    many such agents."""
    used[:] = False
    j = 0
    for a in range(len(root_of)):
        r = root_of[a]
        if r < 0 or not root_ok[r]:
            continue
        g = root_base[r] + state[a]
        if st_bop[g] == -2:
            py[2 * j] = a
            py[2 * j + 1] = g
            j += 1
        for q in range(st_slots.shape[1]):
            if st_slots[g, q] >= 0:
                used[st_slots[g, q]] = True
        if st_model[g] >= 0:
            for q in range(root_fslots.shape[1]):
                if root_fslots[r, q] >= 0:
                    used[root_fslots[r, q]] = True
    return j


@kernel
def transitions(
    root_ok,
    X,
    rt,
    stt,
    f_op,
    root_of,
    ti,
    tf,
    th,
    uid,
    tick_key,
    tick,
    counter,
    state,
    entered,
    done,
    failed,
    top_done,
    top_failed,
    hooks,
):
    """Every transition of the tick for the agents on the tables whose state has a tree model
    (row ``a`` of X holds agent ``a``'s features), as :meth:`Runner._step_node` does them for
    a top-level node without children. The tables come packed: ``rt[r]`` = (first feature
    row, feature count, first global state, stream) per root, ``stt[g]`` = (model, kind,
    start hook) per global state, the trees as :func:`swarm_agent.tables.pack_trees` packs
    them (numba charges per argument and call).

    Per agent: the built-in feature columns (``@done``, ``@failed``, ``@counter``, ``@time``;
    the domain's rows filled the others), ``finite_matrix`` on its row, the tree leaf, the
    counter-based draw (``uniform(uid, draw_base(seed, tick, stream + state))``), inverse-CDF
    sampling (:func:`tree_next`), and if the agent moves: flags cleared, the new state and
    entry tick, ``@done`` / ``@failed`` raised in the runner's flags (the HFA returns to
    Start), and the start hooks to run (agent, global state) into ``hooks`` (2 per entry).
    Returns how many hooks."""
    nh = 0
    for a in range(len(root_of)):
        r = root_of[a]
        if r < 0 or not root_ok[r]:
            continue
        base = rt[r, 2]
        g = base + state[a]
        m = stt[g, 0]
        if m < 0:
            continue
        i = a
        fb = rt[r, 0]
        for j in range(rt[r, 1]):
            op = f_op[fb + j]
            if op == B_DONE:
                X[i, j] = 1.0 if done[a] else 0.0
            elif op == B_FAILED:
                X[i, j] = 1.0 if failed[a] else 0.0
            elif op == B_COUNTER:
                X[i, j] = counter[a]
            elif op == B_TIME:
                X[i, j] = float(tick - entered[a])
            X[i, j] = finite_value(X[i, j])
        s = g - base
        c = tree_next(X, i, m, ti, tf, th, draw_key(tick_key, rt[r, 3] + s), uid[a])
        if c == s:
            continue
        c = enter_state(a, c, stt[base + c, 1], tick, done, failed, state, entered, top_done,
                        top_failed)  # fmt: skip
        if stt[base + c, 2] >= 0:
            hooks[nh] = a
            hooks[nh + 1] = base + c
            nh += 2
    return nh


@kernel
def enter_state(a, c, kind, tick, done, failed, state, entered, top_done, top_failed):
    """Row ``a`` enters state ``c`` (of ``kind``) at ``tick``: its flags cleared, its entry tick
    set; a Done or Failed state raises the top-level flag and goes back to Start (0). Returns
    the state the row is in afterwards."""
    done[a] = False
    failed[a] = False
    state[a] = c
    entered[a] = tick
    if kind == _DONE or kind == _FAILED:
        if kind == _DONE:
            top_done[a] = True
        else:
            top_failed[a] = True
        state[a] = 0
        return 0
    return c


@kernel
def tree_next(X, i, m, ti, tf, th, key, uid_a):
    """The next state tree ``m`` of a packed pool (:func:`swarm_agent.tables.pack_trees`:
    ``th[m]`` = offsets of its kinds, feature, left, right in ``ti``, of its threshold,
    threshold2, cdf in ``tf``, and its class count) draws for row ``i`` of the finite feature
    matrix X: the leaf (as ``tree_leaves``), then inverse-CDF sampling of the counter-based
    draw ``uniform(uid_a, key)`` (``key``: the draw base of the tick and the node's stream +
    state), exactly as :func:`transitions` does it."""
    ko = th[m, 0]
    fo = th[m, 1]
    lo = th[m, 2]
    ro = th[m, 3]
    to = th[m, 4]
    t2o = th[m, 5]
    co = th[m, 6]
    k = th[m, 7]
    nd = 0
    while ti[fo + nd] >= 0:
        f = ti[fo + nd]
        x = X[i, f]
        t = tf[to + nd]
        kd = ti[ko + f]
        if kd == _CONT:
            passed = x <= t
        elif kd == _CAT:
            passed = x == t
        else:
            t2 = tf[t2o + nd]
            if t <= t2:
                passed = (x >= t) and (x < t2)
            else:
                passed = (x >= t) or (x < t2)
        nd = ti[lo + nd] if passed else ti[ro + nd]
    cb = co + nd * k
    u = float(_mix(uid_a ^ key) >> _S11) * _INV53
    target = u * tf[cb + k - 1]
    c = 0
    for q in range(k):
        if tf[cb + q] <= target:
            c += 1
    return min(c, k - 1)


@kernel
def draw_key(tick_key, stream):
    """The draw base of a node's ``stream`` + state in a tick (``rng.draw_base`` from the
    tick's key), as :func:`transitions` computes it."""
    return _mix(tick_key ^ (np.uint64(stream) & _MASK32))
