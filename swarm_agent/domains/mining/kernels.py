"""The mining vocabulary's per-agent operations (:mod:`swarm_agent.domains.mining`): target
vectors, motion, facing, claims, percept filters. Plain Python, compiled in batch runners (see
:mod:`swarm_agent.accel`)."""

from __future__ import annotations

import math

import numpy as np

from swarm_agent.accel import kernel

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_FMAX = np.finfo(np.float64).max
_ARCHER = 5  # ObjType.ARCHER (tests/swarm_agent/test_engine_kernels.py checks it)


@kernel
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
    return x, y, np.hypot(x, y)


@kernel
def _move_row(vel, r, dx, dy, speed):
    """One row of :func:`move`."""
    dd = np.hypot(dx, dy)
    sp = speed[r]
    scale = sp / max(dd, 1e-12) if dd > sp else 1.0
    vel[r, 0] = dx * scale
    vel[r, 1] = dy * scale


@kernel
def _finite(v):
    """``np.nan_to_num`` of one float: NaN -> 0, +-inf -> +-float max."""
    if v != v:
        return 0.0
    if v == np.inf:
        return _FMAX
    if v == -np.inf:
        return -_FMAX
    return v


@kernel
def rel(tpos, valid, pos, idx, v, d):
    """Vectors from agents ``idx`` to their targets into ``v`` (k, 2) (zero where invalid or
    non-finite) and their lengths into ``d`` (k,)."""
    for i in range(len(idx)):
        v[i, 0], v[i, 1], d[i] = _rel_row(tpos, valid, pos, idx, i)


@kernel
def target_distance(tpos, valid, pos, idx, radius, use_radius, none_value, out):
    """``np.where(valid, d, none)`` (or ``|d - radius|`` for ``d``) of :func:`rel`'s lengths,
    into ``out`` (k,)."""
    for i in range(len(idx)):
        if not valid[i]:
            out[i] = none_value
            continue
        d = _rel_row(tpos, valid, pos, idx, i)[2]
        out[i] = abs(d - radius) if use_radius else d


@kernel
def finite_diff(a, b):
    """``np.nan_to_num(a - b)`` of two (k, 2) arrays: NaN -> 0, +-inf -> +-float max."""
    k = a.shape[0]
    out = np.empty((k, 2))
    for i in range(k):
        for j in range(2):
            out[i, j] = _finite(a[i, j] - b[i, j])
    return out


@kernel
def unit(v, d, fallback, has_fallback, u):
    """Unit vectors into ``u`` (k, 2): v / d where d > 1e-12, else the fallback row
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


@kernel
def move(vel, idx, disp, speed):
    """``vel[idx] = disp``, each row shortened to the agent's speed."""
    for i in range(len(idx)):
        _move_row(vel, idx[i], disp[i, 0], disp[i, 1], speed)


@kernel
def claim(valid, d, radius, idx, ident, code, action, target, near):
    """``near = valid & (d <= radius[idx])``, then ``action[idx]`` / ``target[idx]`` ``code``
    / ``ident`` where near, NONE (0) / -1 elsewhere (Shield's and Attach's np.where chain)."""
    for i in range(len(idx)):
        r = idx[i]
        on = valid[i] and d[i] <= radius[r]
        near[i] = on
        action[r] = code if on else 0
        target[r] = ident[i] if on else -1


@kernel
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
    """Follow (``inside`` < 0) and Attack but their facing angle.

    Writes :func:`rel`'s vectors into ``v``, moves each agent by ``unit(v) * gap`` (as
    :func:`unit` then :func:`move`) and sets ``face_ok`` where the agent is to face its target;
    the caller turns ``v`` into angles with numpy's ``arctan2`` (numpy's may be SIMD code that
    numba's libm call would not match bit for bit).

    Follow: ``gap = max(d - distance, 0)``, face where ``gap == 0 and d > 0`` (``ranges``,
    ``action`` and ``target`` unused). Attack (``inside`` >= 0): in range ``d <= ranges[r]``,
    ``gap`` 0 there and ``max(d - inside * ranges[r], 0)`` elsewhere, face where in range and
    ``d > 0``, and ``action[r] = code`` / ``target[r] = ident`` in range, NONE (0) / -1
    elsewhere.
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


@kernel
def guard(tpos, tvalid, hpos, hvalid, pos, idx, dist, sign, vel, speed, v, d):
    """KeepBetween / KeepBehind / Shield's motion: :func:`rel`'s vectors and lengths into
    ``v`` / ``d``, and each agent moved to the point ``dist`` from its target towards
    (``sign`` +1) or away from (-1) its threat, or on its own side without a threat."""
    for i in range(len(idx)):
        r = idx[i]
        x, y, dd = _rel_row(tpos, tvalid, pos, idx, i)
        v[i, 0] = x
        v[i, 1] = y
        d[i] = dd
        tx = _finite(hpos[i, 0] - tpos[i, 0]) * sign
        ty = _finite(hpos[i, 1] - tpos[i, 1]) * sign
        td = np.hypot(tx, ty)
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


@kernel
def _seen(t, fl, obs, tab_other, tab_archer, must_set, must_clear):
    """Whether a percept of type ``t`` and flags ``fl`` passes a filter for an observer of
    type ``obs``; a type table's last entry answers for codes beyond the table."""
    tab = tab_archer if obs == _ARCHER else tab_other
    last = len(tab) - 1
    if not tab[t if 0 <= t < last else last]:
        return False
    return (fl & must_set) == must_set and (fl & must_clear) == 0


@kernel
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


@kernel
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


@kernel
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


@kernel
def wander_walls(c, s, pos, idx, walls, margin, width, height, speed, vel):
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
        if walls and ((pos[r, 0] < margin and x < 0) or (pos[r, 0] > hi_x and x > 0)):
            x = -x
            flipped = True
        if walls and ((pos[r, 1] < margin and y < 0) or (pos[r, 1] > hi_y and y > 0)):
            y = -y
            flipped = True
        u[i, 0] = x
        u[i, 1] = y
    for i in range(k):
        r = idx[i]
        vel[r, 0] = u[i, 0] * speed[r]
        vel[r, 1] = u[i, 1] * speed[r]
    return u, flipped
