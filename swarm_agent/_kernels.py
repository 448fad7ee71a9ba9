"""Compiled (numba) kernels of the engine's hot loops; see :mod:`swarm_agent.accel` for when
they are used instead of the numpy code beside each caller.

Each kernel replaces a run of small numpy calls and must give bit-identical results: they use
only comparisons, integer arithmetic, +, -, *, / and hypot (exact or libm-identical, as numpy's),
and visit entries in the order numpy's reductions do (``bincount`` and ``ufunc.at`` add in
entry order). tests/swarm_agent/test_kernels.py checks each against its numpy counterpart.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)

# FeatureKind codes (plain ints: numba freezes module globals at compile time).
_CAT, _CONT, _TOR = 0, 1, 2
_PI = math.pi
_TWO_PI = 2.0 * math.pi

_GOLD = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


# ---- engine --------------------------------------------------------------------------------
@_jit
def group_by(values, idx, out):
    """Groups of ``idx`` by ``values`` (small ints, -1 allowed), ascending, stable within a
    group, packed into the caller's ``out`` (at least 2 + 3n entries; a returned array costs
    a Python-level call to hand back, an allocation by the caller does not): ``[g, keys (g),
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


@_jit
def group_rows(full, idx, out):
    """:func:`group_by` of ``full[idx]`` (an agent array read at the rows grouped), without
    the caller's gather: the usual single group is found reading ``full`` in place."""
    n = len(idx)
    lo = full[idx[0]]
    for i in range(1, n):
        if full[idx[i]] != lo:
            return group_by(full[idx], idx, out)
    out[0] = 1
    out[1] = lo
    return 1


@_jit
def finite_matrix(x):
    """In place, ``np.nan_to_num(x, nan=0.0, posinf=1e6, neginf=-1e6)`` of a 2-D array."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            v = x[i, j]
            if v != v:
                x[i, j] = 0.0
            elif v == np.inf:
                x[i, j] = 1e6
            elif v == -np.inf:
                x[i, j] = -1e6


@_jit
def _draw(key, base):
    """One of ``rng.uniform``'s draws: splitmix64 of ``key ^ base``, top 53 bits as a float."""
    z = (key ^ base) + _GOLD
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return np.float64(z >> _S11) * _INV53


@_jit
def uniform(uid, base):
    """``rng.uniform``'s draws: splitmix64 of ``uid ^ base``, top 53 bits as a float."""
    out = np.empty(len(uid))
    for i in range(len(uid)):
        out[i] = _draw(uid[i], base)
    return out


@_jit
def take_target(pos, ident, valid, idx, out_pos, out_ident, out_valid):
    """``pos[idx], ident[idx], valid[idx]`` into the ``out_`` arrays: a cached target's rows
    for a group (numpy's fancy indexing of the (n, 2) positions costs a few µs at a few
    hundred rows, this loop well under one)."""
    for j in range(len(idx)):
        r = idx[j]
        out_pos[j, 0] = pos[r, 0]
        out_pos[j, 1] = pos[r, 1]
        out_ident[j] = ident[r]
        out_valid[j] = valid[r]


# ---- decision trees ------------------------------------------------------------------------
@_jit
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


@_jit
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


_MASK32 = np.uint64(0xFFFFFFFF)


@_jit
def _mix(x):
    """``rng._mix`` (splitmix64) on one uint64."""
    z = x + _GOLD
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@_jit
def tree_moves(
    X, kinds, feature, thr, thr2, left, right, cdf, uid, idx, tick_key, stream, state, out
):
    """A node's transition for agents ``idx`` in ``state`` with a tree model, in one call:
    ``finite_matrix(X)`` (in place), ``tree_leaves``, the draws ``uniform(uid[idx], base)``
    with ``base = rng.draw_base(seed, tick, stream)`` from ``tick_key = rng.tick_key(seed,
    tick)``, ``sample_leaves``, then the agents whose next state differs: their rows in
    ``out[:j]`` and next states in ``out[m:m + j]`` (``out``: at least 2m entries, m =
    len(idx)). Returns j, or -1 where ``tree_leaves`` is not ok (X is finite by then, nothing
    else done). (The caller's buffer and an int: each returned array costs a Python-level
    call to hand back, and most calls move nobody.)"""
    finite_matrix(X)
    leaves, ok = tree_leaves(X, kinds, feature, thr, thr2, left, right)
    m = X.shape[0]
    if not ok:
        return -1
    base = _mix(tick_key ^ (np.uint64(stream) & _MASK32))
    k = cdf.shape[1]
    j = 0
    for r in range(m):
        a = idx[r]
        row = cdf[leaves[r]]
        target = _draw(uid[a], base) * row[k - 1]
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


@_jit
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


# ---- robots: perception, targets, motion ---------------------------------------------------
@_jit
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


@_jit
def _run_end(seg, a):
    """End (exclusive) of the run of equal values of ``seg`` that starts at ``a``."""
    b = a + 1
    while b < len(seg) and seg[b] == seg[a]:
        b += 1
    return b


@_jit
def seg_argmin(seg, key, tie, k):
    """``robot.seg_argmin``: per segment the first entry with the smallest key, then the
    smallest tie; -1 for empty segments and for segments holding a NaN key."""
    out = np.full(k, -1, np.int64)
    n = len(seg)
    a = 0
    while a < n:
        s = seg[a]
        b = _run_end(seg, a)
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


@_jit
def closest_kept(flat, seg, keep, key, key_by_percept, p_id, k):
    """``robot.closest_percept``: per agent of the batch the kept percept with the smallest
    key (``key[flat]`` when ``key_by_percept``, else ``key`` per entry), ties to the smaller
    id; -1 when none (or when a kept key of the agent is NaN)."""
    out = np.full(k, -1, np.int64)
    n = len(seg)
    a = 0
    while a < n:
        s = seg[a]
        b = _run_end(seg, a)
        best = -1
        bv = 0.0
        nan = False
        for i in range(a, b):
            if not keep[i]:
                continue
            p = flat[i]
            v = key[p] if key_by_percept else key[i]
            if v != v:
                nan = True
                break
            if best < 0 or v < bv or (v == bv and p_id[p] < p_id[best]):
                best = p
                bv = v
        if not nan and best >= 0:
            out[s] = best
        a = b
    return out


@_jit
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


#: Kernels that fill arrays the caller allocated (``v``, ``d``, ``out``...) rather than
#: return them: every array a kernel returns is boxed through a Python-level call (numba
#: unpickles its type, ~0.3-1 µs), an ``np.empty`` by the caller is a C call.


@_jit
def rel(tpos, valid, pos, idx, v, d):
    """``mining._rel`` into ``v`` (k, 2) and ``d`` (k,): vectors to the targets (zero where
    invalid or non-finite), lengths."""
    for i in range(len(idx)):
        v[i, 0], v[i, 1], d[i] = _rel_row(tpos, valid, pos, idx, i)


@_jit
def target_distance(tpos, valid, pos, idx, radius, use_radius, none_value, out):
    """``np.where(valid, d, none)`` (or ``|d - radius|`` for ``d``) of :func:`rel`'s lengths,
    into ``out`` (k,)."""
    for i in range(len(idx)):
        if not valid[i]:
            out[i] = none_value
            continue
        d = _rel_row(tpos, valid, pos, idx, i)[2]
        out[i] = abs(d - radius) if use_radius else d


_FMAX = np.finfo(np.float64).max


@_jit
def _finite(v):
    """``np.nan_to_num`` of one float: NaN -> 0, +-inf -> +-float max."""
    if v != v:
        return 0.0
    if v == np.inf:
        return _FMAX
    if v == -np.inf:
        return -_FMAX
    return v


@_jit
def finite_diff(a, b):
    """``np.nan_to_num(a - b)`` of two (k, 2) arrays: NaN -> 0, +-inf -> +-float max."""
    k = a.shape[0]
    out = np.empty((k, 2))
    for i in range(k):
        for j in range(2):
            out[i, j] = _finite(a[i, j] - b[i, j])
    return out


@_jit
def unit(v, d, fallback, has_fallback, u):
    """``mining._unit`` into ``u`` (k, 2): v / d where d > 1e-12, else the fallback row
    (default +x)."""
    k = len(d)
    for i in range(k):
        if d[i] > 1e-12:
            u[i, 0] = v[i, 0] / d[i]
            u[i, 1] = v[i, 1] / d[i]
        elif has_fallback:
            u[i, 0] = fallback[i, 0]
            u[i, 1] = fallback[i, 1]
        else:
            u[i, 0] = 1.0
            u[i, 1] = 0.0


@_jit
def move(vel, idx, disp, speed):
    """``mining._move``: ``vel[idx] = disp`` shortened to each agent's speed."""
    for i in range(len(idx)):
        _move_row(vel, idx[i], disp[i, 0], disp[i, 1], speed)


@_jit
def _move_row(vel, r, dx, dy, speed):
    """One row of :func:`move`."""
    dd = math.hypot(dx, dy)
    sp = speed[r]
    scale = sp / max(dd, 1e-12) if dd > sp else 1.0
    vel[r, 0] = dx * scale
    vel[r, 1] = dy * scale


@_jit
def _rel_row(tpos, valid, pos, idx, i):
    """One row of :func:`rel`: (x, y, length)."""
    x = 0.0
    y = 0.0
    if valid[i]:
        r = idx[i]
        x = tpos[i, 0] - pos[r, 0]
        y = tpos[i, 1] - pos[r, 1]
        if x - x != 0.0:  # NaN or infinite
            x = 0.0
        if y - y != 0.0:
            y = 0.0
    return x, y, math.hypot(x, y)


@_jit
def face_angles(ang, ok, idx, face):
    """``face[idx] = np.where(ok, wrap(ang), nan)`` with ``mining._angle``'s wrap,
    ``np.mod(ang + pi, 2 pi) - pi``: numpy's float remainder (``npy_divmod``: ``fmod``,
    exact, then ``+ 2 pi`` where negative, +0 for a zero remainder), not numba's ``np.mod``.
    The angles themselves come from numpy's ``arctan2`` (SIMD code numba would not match)."""
    for i in range(len(idx)):
        if ok[i]:
            m = np.fmod(ang[i] + _PI, _TWO_PI)
            if m != 0.0:
                if m < 0.0:  # (the divisor is positive: the signs differ)
                    m += _TWO_PI
            else:
                m = 0.0
            face[idx[i]] = m - _PI
        else:
            face[idx[i]] = np.nan


@_jit
def claim(valid, d, radius, idx, ident, code, action, target, near):
    """``near = valid & (d <= radius[idx])``, then ``action[idx]`` / ``target[idx]`` ``code``
    / ``ident`` where near, NONE (0) / -1 elsewhere (Shield's and Attach's np.where chain)."""
    for i in range(len(idx)):
        r = idx[i]
        on = valid[i] and d[i] <= radius[r]
        near[i] = on
        action[r] = code if on else 0
        target[r] = ident[i] if on else -1


@_jit
def approach(
    tpos,
    valid,
    ident,
    pos,
    idx,
    distance,
    ranges,
    inside,
    vel,
    speed,
    v,
    face_ok,
    action,
    target,
    code,
):
    """``mining.follow`` (``inside`` < 0) and ``mining.attack`` but their facing angle, fused.

    Writes :func:`rel`'s vectors into ``v``, moves each agent by ``unit(v) * gap`` (as
    :func:`unit` then :func:`move`) and sets ``face_ok`` where the agent is to face its target;
    the caller turns ``v`` into angles with numpy's ``arctan2`` (kept: numba's may round
    differently). Follow: ``gap = max(d - distance, 0)``, face where ``gap == 0 and d > 0``
    (``ranges``, ``action`` and ``target`` unused). Attack (``inside`` >= 0): in range
    ``d <= ranges[r]``, ``gap`` 0 there and ``max(d - inside * ranges[r], 0)`` elsewhere,
    face where in range and ``d > 0``, and ``action[r] = code`` / ``target[r] = ident`` in
    range, NONE (0) / -1 elsewhere.
    """
    for i in range(len(idx)):
        r = idx[i]
        x, y, d = _rel_row(tpos, valid, pos, idx, i)
        v[i, 0] = x
        v[i, 1] = y
        if inside < 0.0:
            g = d - distance
            if not (g >= 0.0 or g != g):  # np.maximum(g, 0.0)
                g = 0.0
            face_ok[i] = valid[i] and g == 0.0 and d > 0
        else:
            rng = ranges[r]
            inr = valid[i] and d <= rng
            if inr:
                g = 0.0
            else:
                g = d - inside * rng
                if not (g >= 0.0 or g != g):
                    g = 0.0
            face_ok[i] = inr and d > 0
            action[r] = code if inr else 0
            target[r] = ident[i] if inr else -1
        if d > 1e-12:
            ux = x / d
            uy = y / d
        else:
            ux = 1.0
            uy = 0.0
        _move_row(vel, r, ux * g, uy * g, speed)


@_jit
def guard(tpos, tvalid, hpos, hvalid, pos, idx, dist, sign, vel, speed, v, d):
    """``mining._guard_point`` then ``mining._move``, fused: :func:`rel`'s vectors and lengths
    into ``v`` / ``d``, and each agent moved to the point ``dist`` from its target towards
    (``sign`` +1) or away from (-1) its threat, or on its own side without a threat."""
    for i in range(len(idx)):
        r = idx[i]
        x, y, dd = _rel_row(tpos, tvalid, pos, idx, i)
        v[i, 0] = x
        v[i, 1] = y
        d[i] = dd
        tx = _finite(hpos[i, 0] - tpos[i, 0]) * sign
        ty = _finite(hpos[i, 1] - tpos[i, 1]) * sign
        td = math.hypot(tx, ty)
        if tvalid[i] and hvalid[i] and td > 1e-12:
            sx = tx / td
            sy = ty / td
        elif dd > 1e-12:
            sx = -(x / dd)
            sy = -(y / dd)
        else:
            sx = -1.0
            sy = -0.0
        on = 1.0 if tvalid[i] else 0.0
        _move_row(vel, r, (x + sx * dist) * on, (y + sy * dist) * on, speed)


# ---- controllers ---------------------------------------------------------------------------
@_jit
def csr_take(off, rows, idx):
    """``rows`` entries of CSR rows ``idx`` (offsets ``off``) and the position in ``idx`` of
    each entry's row."""
    flat, seg = csr_gather(off, idx)
    out = np.empty(len(flat), np.int64)
    for i in range(len(flat)):
        out[i] = rows[flat[i]]
    return out, seg


# aggregator codes, in controllers.AGGREGATORS order
_ANY, _ALL, _COUNT, _FRACTION, _MIN, _MAX, _MEAN, _SUM = range(8)


@_jit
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


@_jit
def aggregate_rows(x, agg, out):
    """``controllers.aggregate(x.reshape(-1), np.repeat(np.arange(k), m), k, agg)`` of a
    (k, m) C-contiguous array into ``out`` (k,): per row, the aggregate of its m columns (what
    a composite feature computes), without the Python-level stacking and repeat."""
    k, m = x.shape
    seg = np.empty(k * m, np.int64)
    for r in range(k):
        for j in range(m):
            seg[r * m + j] = r
    aggregate(x.reshape(k * m), seg, agg, out)


# ---- mining: percept filters ---------------------------------------------------------------
_ARCHER = 5  # ObjType.ARCHER (tests/swarm_agent/test_engine_kernels.py checks it)


@_jit
def _seen(t, fl, obs, tab_other, tab_archer, must_set, must_clear):
    """Whether a percept of type ``t`` and flags ``fl`` passes a filter for an observer of
    type ``obs``; a type table's last entry answers for codes beyond the table."""
    tab = tab_archer if obs == _ARCHER else tab_other
    last = len(tab) - 1
    if not tab[t if 0 <= t < last else last]:
        return False
    return (fl & must_set) == must_set and (fl & must_clear) == 0


@_jit
def closest_seen(
    off,
    idx,
    obs_type,
    p_type,
    p_flags,
    p_dist,
    p_id,
    filt,
    must_set,
    must_clear,
    pos,
    p_rel,
    tpos,
    ident,
    valid,
):
    """Per agent ``idx[i]``, the closest percept passing the filter (ties to the smaller id;
    none if a passing percept's distance is NaN), into (positions (k, 2), ids, valid): NaN,
    -1, False where none."""
    tab_other = filt[0]
    tab_archer = filt[1]
    k = len(idx)
    for i in range(k):
        tpos[i, 0] = np.nan
        tpos[i, 1] = np.nan
        ident[i] = -1
        valid[i] = False
    for i in range(k):
        r = idx[i]
        obs = obs_type[r]
        best = -1
        bv = 0.0
        nan = False
        for p in range(off[r], off[r + 1]):
            if not _seen(p_type[p], p_flags[p], obs, tab_other, tab_archer, must_set, must_clear):
                continue
            v = p_dist[p]
            if v != v:
                nan = True
                break
            if best < 0 or v < bv or (v == bv and p_id[p] < p_id[best]):
                best = p
                bv = v
        if best >= 0 and not nan:
            tpos[i, 0] = pos[r, 0] + p_rel[best, 0]
            tpos[i, 1] = pos[r, 1] + p_rel[best, 1]
            ident[i] = p_id[best]
            valid[i] = True


@_jit
def count_seen(off, idx, obs_type, p_type, p_flags, p_dist, filt, must_set, must_clear, within):
    """Per agent ``idx[i]``, how many percepts pass the filter (and, unless ``within`` is NaN,
    lie within that distance), as float64."""
    tab_other = filt[0]
    tab_archer = filt[1]
    out = np.zeros(len(idx))
    use_d = within == within
    for i in range(len(idx)):
        r = idx[i]
        obs = obs_type[r]
        c = 0
        for p in range(off[r], off[r + 1]):
            if not _seen(p_type[p], p_flags[p], obs, tab_other, tab_archer, must_set, must_clear):
                continue
            if use_d and not p_dist[p] <= within:
                continue
            c += 1
        out[i] = c
    return out


@_jit
def wander_due(idx, tick, wander_next, heading):
    """Rows of ``idx`` due for a new random-walk heading (``tick >= next`` or no heading)."""
    out = np.empty(len(idx), np.int64)
    j = 0
    for i in range(len(idx)):
        r = idx[i]
        if tick >= wander_next[r] or heading[r] != heading[r]:
            out[j] = r
            j += 1
    return out[:j]


@_jit
def wander_walls(c, s, pos, idx, margin, width, height, speed, vel):
    """``Wander``'s wall rule: the heading vectors (c, s), a component negated where the agent
    is within ``margin`` of a wall and heading into it; ``vel[idx] = u * speed``. Returns
    (u, whether any component was negated)."""
    k = len(idx)
    u = np.empty((k, 2))
    hi_x = width - margin
    hi_y = height - margin
    flipped = False
    for i in range(k):
        r = idx[i]
        x = c[i]
        y = s[i]
        if (pos[r, 0] < margin and x < 0) or (pos[r, 0] > hi_x and x > 0):
            x = -x
            flipped = True
        if (pos[r, 1] < margin and y < 0) or (pos[r, 1] > hi_y and y > 0):
            y = -y
            flipped = True
        u[i, 0] = x
        u[i, 1] = y
    for i in range(k):
        r = idx[i]
        vel[r, 0] = u[i, 0] * speed[r]
        vel[r, 1] = u[i, 1] * speed[r]
    return u, flipped


# ---- robots: hierarchy targets -------------------------------------------------------------
@_jit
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


@_jit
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


@_jit
def select_nearest(ids, seg, pos, my_pos, farthest):
    """``select_among``'s closest / farthest: per asker the candidate at the smallest
    (largest) distance from ``my_pos``, ties to the smaller id, none if a candidate's distance
    is NaN. ``seg`` ascending."""
    k = len(my_pos)
    tpos = np.full((k, 2), np.nan)
    ident = np.full(k, -1, np.int64)
    valid = np.zeros(k, np.bool_)
    n = len(seg)
    a = 0
    while a < n:
        s = seg[a]
        b = _run_end(seg, a)
        best = -1
        bv = 0.0
        nan = False
        for i in range(a, b):
            d = math.hypot(pos[i, 0] - my_pos[s, 0], pos[i, 1] - my_pos[s, 1])
            v = -d if farthest else d
            if v != v:
                nan = True
                break
            if best < 0 or v < bv or (v == bv and ids[i] < ids[best]):
                best = i
                bv = v
        if best >= 0 and not nan:
            tpos[s, 0] = pos[best, 0]
            tpos[s, 1] = pos[best, 1]
            ident[s] = ids[best]
            valid[s] = True
        a = b
    return tpos, ident, valid
