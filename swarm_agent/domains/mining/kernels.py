"""The mining vocabulary's per-agent operations (:mod:`swarm_agent.domains.mining`): target
vectors, motion, facing, claims, percept filters. Plain Python, compiled in batch runners (see
:mod:`swarm_agent.accel`)."""

from __future__ import annotations

import math

import numpy as np

from swarm_agent.accel import kernel
from swarm_agent.rng_kernels import _mix

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_S11 = np.uint64(11)  # rng.uniform's draw: the top 53 bits of splitmix64, as a float
_INV53 = 1.0 / 9007199254740992.0
_FMAX = np.finfo(np.float64).max
_ARCHER = 5  # ObjType.ARCHER (tests/swarm_agent/test_engine_kernels.py checks it)


# Helpers take and return scalars: a numba call passing arrays costs ~80 ns (the arrays'
# reference counts), more than the arithmetic of a row.
@kernel
def _rel_xy(ok, tx, ty, px, py):
    """One row of :func:`rel` (target ``(tx, ty)`` valid when ``ok``, agent at ``(px, py)``):
    (x, y, length)."""
    x = 0.0
    y = 0.0
    if ok:
        x = tx - px
        y = ty - py
        if x - x != 0.0:  # NaN or infinite
            x = 0.0
        if y - y != 0.0:
            y = 0.0
    return x, y, np.hypot(x, y)


@kernel
def _scaled(dx, dy, sp):
    """One row of :func:`move`: displacement ``(dx, dy)`` shortened to speed ``sp``."""
    dd = np.hypot(dx, dy)
    scale = sp / max(dd, 1e-12) if dd > sp else 1.0
    return dx * scale, dy * scale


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
        r = idx[i]
        v[i, 0], v[i, 1], d[i] = _rel_xy(valid[i], tpos[i, 0], tpos[i, 1], pos[r, 0], pos[r, 1])


@kernel
def target_distance(tpos, valid, pos, idx, radius, use_radius, none_value, out):
    """``np.where(valid, d, none)`` (or ``|d - radius|`` for ``d``) of :func:`rel`'s lengths,
    into ``out`` (k,)."""
    for i in range(len(idx)):
        if not valid[i]:
            out[i] = none_value
            continue
        r = idx[i]
        d = _rel_xy(True, tpos[i, 0], tpos[i, 1], pos[r, 0], pos[r, 1])[2]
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
        r = idx[i]
        vel[r, 0], vel[r, 1] = _scaled(disp[i, 0], disp[i, 1], speed[r])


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
    the caller turns ``v`` into angles with :func:`swarm_agent.libm.arctan2`.

    Follow: ``gap = max(d - distance, 0)``, face where ``gap == 0 and d > 0`` (``ranges``,
    ``action`` and ``target`` unused). Attack (``inside`` >= 0): in range ``d <= ranges[r]``,
    ``gap`` 0 there and ``max(d - inside * ranges[r], 0)`` elsewhere, face where in range and
    ``d > 0``, and ``action[r] = code`` / ``target[r] = ident`` in range, NONE (0) / -1
    elsewhere.
    """
    for i in range(len(idx)):
        r = idx[i]
        x, y, d = _rel_xy(valid[i], tpos[i, 0], tpos[i, 1], pos[r, 0], pos[r, 1])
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
        vel[r, 0], vel[r, 1] = _scaled(ux * g, uy * g, speed[r])


@kernel
def guard(tpos, tvalid, hpos, hvalid, pos, idx, dist, sign, vel, speed, v, d):
    """KeepBetween / KeepBehind / Shield's motion: :func:`rel`'s vectors and lengths into
    ``v`` / ``d``, and each agent moved to the point ``dist`` from its target towards
    (``sign`` +1) or away from (-1) its threat, or on its own side without a threat."""
    for i in range(len(idx)):
        r = idx[i]
        x, y, dd = _rel_xy(tvalid[i], tpos[i, 0], tpos[i, 1], pos[r, 0], pos[r, 1])
        v[i, 0] = x
        v[i, 1] = y
        d[i] = dd
        vel[r, 0], vel[r, 1] = _guard_xy(
            x, y, dd, tvalid[i], hvalid[i], tpos[i, 0], tpos[i, 1], hpos[i, 0], hpos[i, 1],
            dist, sign, speed[r],
        )  # fmt: skip


@kernel
def _flags_pass(fl, must_set, must_clear):
    """Whether percept flags ``fl`` pass a filter's flag bits."""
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
        tab = tab_archer if obs_type[r] == _ARCHER else tab_other  # a type table's last entry
        last = len(tab) - 1  # answers for the codes beyond it
        best = -1
        bv = 0.0
        nan = False
        for p in range(off[r], off[r + 1]):
            t = p_type[p]
            if not tab[t if 0 <= t < last else last]:
                continue
            if not _flags_pass(p_flags[p], must_set, must_clear):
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
        tab = tab_archer if obs_type[r] == _ARCHER else tab_other
        last = len(tab) - 1
        c = 0
        for p in range(off[r], off[r + 1]):
            t = p_type[p]
            if not tab[t if 0 <= t < last else last]:
                continue
            if not _flags_pass(p_flags[p], must_set, must_clear):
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


# -- the table tick's rows (swarm_agent.tables; registered by name in .rows) ------------------
# Behavior and feature op codes, in the order rows.py registers them.
(
    B_STOP,
    B_GOTO,
    B_FOLLOW,
    B_ATTACK,
    B_ATTACH,
    B_MINE,
    B_DETACH,
    B_SHIELD,
    B_KEEP_BEHIND,
    B_KEEP_BETWEEN,
    B_MOVE_AWAY,
    B_INCREMENT,
    B_RESET,
    B_WANDER,
) = range(14)
(
    F_DISTANCE,
    F_VISIBLE,
    F_WITHIN,
    F_ATTACHED,
    F_MINED_ORE_WITHIN,
    F_DISABLED,
    F_MINING,
    F_CARRYING,
) = range(8)
# Action codes (domains.mining_types.Action; tests/swarm_agent/test_tables.py checks them)
_A_ATTACK, _A_SHIELD, _A_ATTACH, _A_MINE, _A_DETACH = 1, 2, 3, 4, 5


@kernel
def _guard_xy(x, y, dd, tok, hok, tx, ty, hx, hy, dist, sign, sp):
    """One row of :func:`guard` from the agent's :func:`_rel_xy` ``(x, y, dd)``, the target's
    and threat's validity and positions: the agent's velocity."""
    gx = _finite(hx - tx) * sign
    gy = _finite(hy - ty) * sign
    td = np.hypot(gx, gy)
    if tok and hok and td > 1e-12:
        sx = gx / td
        sy = gy / td
    elif dd > 1e-12:
        sx = -(x / dd)
        sy = -(y / dd)
    else:
        sx = -1.0
        sy = -0.0
    on = 1.0 if tok else 0.0
    return _scaled((x + sx * dist) * on, (y + sy * dist) * on, sp)


@kernel
def step_rows(
    root_of,
    root_ok,
    root_base,
    state,
    remap,
    bop,
    st_t,
    st_arg,
    tp,
    ti,
    tv,
    pos,
    vel,
    face,
    action,
    target,
    speed,
    ranges,
    reach,
    shield_radius,
    attached,
    counter,
    face_rows,
    face_v,
    face_ok,
    st_arg2,
    wander,
    uid,
    wander_key,
    w_rows,
    w_u,
):
    """One tick of the row behaviors of every agent on the tables (global state
    ``root_base[root_of[r]] + state[r]`` of a root with ``root_ok``): each does what its
    registered function does for it (GoTo, Follow, Attack, ...). Targets are stacked in rows
    ``remap[slot]`` (``tp[remap[slot], r]``...). The agents that face along a vector are
    written to ``face_rows`` / ``face_v`` / ``face_ok``; the caller turns the vectors into
    angles with numpy.

    ``Wander`` (period ``st_arg``, margin ``st_arg2``): ``wander`` = (tick, walls, width,
    height, heading (n,), next (n,)) and ``wander_key`` the draw base of its stream this tick;
    as ``behaviors.wander`` does for the agents of one state (the registry steps a state's
    agents together): the due agents draw a new heading, every agent moves along it, turned
    back at the walls, and where any agent of the state turned, every agent of that state gets
    its heading rewritten from its (turned) vector: those rows and vectors go to ``w_rows`` /
    ``w_u`` for the caller's ``_angle``. Returns (how many face, how many rewrite)."""
    tick, walls, width, height, heading, wnext = wander
    wflip = np.zeros(len(bop), np.bool_)
    nwander = 0
    nf = 0
    for r in range(len(root_of)):
        q = root_of[r]
        if q < 0 or not root_ok[q]:
            continue
        g = root_base[q] + state[r]
        op = bop[g]
        if op < 0:
            continue
        s = st_t[g, 0]
        h = st_t[g, 1]
        if s >= 0:
            s = remap[s]
        if h >= 0:
            h = remap[h]
        a = st_arg[g]
        px = pos[r, 0]
        py = pos[r, 1]
        sp = speed[r]
        ok = False
        facing = False
        x = 0.0
        y = 0.0
        d = 0.0
        if s >= 0:
            x, y, d = _rel_xy(tv[s, r], tp[s, r, 0], tp[s, r, 1], px, py)
        if op == B_STOP:
            vel[r, 0] = 0.0
            vel[r, 1] = 0.0
            face[r] = np.nan
            action[r] = 0
            target[r] = -1
        elif op == B_GOTO:
            vel[r, 0], vel[r, 1] = _scaled(x, y, sp)
        elif op == B_FOLLOW or op == B_ATTACK:
            if op == B_FOLLOW:
                gap = d - a
                if not (gap >= 0.0 or gap != gap):
                    gap = 0.0
                ok = tv[s, r] and gap == 0.0 and d > 0
            else:
                rng = ranges[r]
                inr = tv[s, r] and d <= rng
                if inr:
                    gap = 0.0
                else:
                    gap = d - 0.8 * rng
                    if not (gap >= 0.0 or gap != gap):
                        gap = 0.0
                ok = inr and d > 0
                action[r] = _A_ATTACK if inr else 0
                target[r] = ti[s, r] if inr else -1
            if d > 1e-12:
                ux = x / d
                uy = y / d
            else:
                ux = 1.0
                uy = 0.0
            vel[r, 0], vel[r, 1] = _scaled(ux * gap, uy * gap, sp)
            facing = True
        elif op == B_ATTACH:
            near = tv[s, r] and d <= reach[r]
            action[r] = _A_ATTACH if near else 0
            target[r] = ti[s, r] if near else -1
            m = 0.0 if near else 1.0
            vel[r, 0], vel[r, 1] = _scaled(x * m, y * m, sp)
        elif op == B_MINE or op == B_DETACH:
            vel[r, 0] = 0.0
            vel[r, 1] = 0.0
            action[r] = _A_MINE if op == B_MINE else _A_DETACH
            target[r] = attached[r]
        elif op == B_SHIELD or op == B_KEEP_BEHIND or op == B_KEEP_BETWEEN:
            sign = -1.0 if op == B_KEEP_BEHIND else 1.0
            vel[r, 0], vel[r, 1] = _guard_xy(
                x,
                y,
                d,
                tv[s, r],
                tv[h, r],
                tp[s, r, 0],
                tp[s, r, 1],
                tp[h, r, 0],
                tp[h, r, 1],
                a,
                sign,
                sp,
            )
            if op == B_SHIELD:
                on = tv[s, r] and d <= shield_radius[r]
                action[r] = _A_SHIELD if on else 0
                target[r] = ti[s, r] if on else -1
            elif op == B_KEEP_BEHIND:
                ok = tv[s, r]
                facing = True
            else:
                x = _finite(tp[h, r, 0] - px)
                y = _finite(tp[h, r, 1] - py)
                ok = tv[h, r]
                facing = True
        elif op == B_MOVE_AWAY:
            if d > 1e-12:
                ux = x / d
                uy = y / d
            else:
                ux = 1.0
                uy = 0.0
            on = 1.0 if tv[s, r] else 0.0
            vel[r, 0] = (-ux * on) * sp
            vel[r, 1] = (-uy * on) * sp
        elif op == B_INCREMENT or op == B_RESET:
            vel[r, 0] = 0.0
            vel[r, 1] = 0.0
            if op == B_INCREMENT:
                counter[r] += 1.0
            else:
                counter[r] = 0.0
        elif op == B_WANDER:
            if tick >= wnext[r] or heading[r] != heading[r]:  # wander_due
                u = float(_mix(uid[r] ^ wander_key) >> _S11) * _INV53
                heading[r] = u * _TWO_PI - math.pi
                wnext[r] = tick + max(1, int(a))
            hd = heading[r]
            x, flip = _wall_turn(np.cos(hd), px, walls, st_arg2[g], width)
            y, flip_y = _wall_turn(np.sin(hd), py, walls, st_arg2[g], height)
            if flip or flip_y:
                wflip[g] = True
            w_u[r, 0] = x
            w_u[r, 1] = y
            nwander += 1
        if facing:
            face_rows[nf] = r
            face_v[nf, 0] = x
            face_v[nf, 1] = y
            face_ok[nf] = ok
            nf += 1
    nw = 0
    for r in range(len(root_of) if nwander else 0):  # wander_walls' velocities, then rewrites
        q = root_of[r]
        if q < 0 or not root_ok[q]:
            continue
        g = root_base[q] + state[r]
        if bop[g] != B_WANDER:
            continue
        vel[r, 0] = w_u[r, 0] * speed[r]
        vel[r, 1] = w_u[r, 1] * speed[r]
        if wflip[g]:
            w_rows[nw] = r
            w_u[nw, 0] = w_u[r, 0]
            w_u[nw, 1] = w_u[r, 1]
            nw += 1
    return nf, nw


@kernel
def _wall_turn(x, p, walls, margin, size):
    """One component of ``wander_walls``' rule: negated where the agent is within ``margin``
    of a wall (at 0 or ``size``) and heading into it; (component, whether negated)."""
    if walls and ((p < margin and x < 0) or (p > size - margin and x > 0)):
        return -x, True
    return x, False


@kernel
def feature_rows(
    root_of,
    root_ok,
    root_base,
    state,
    remap,
    st_model,
    f_base,
    f_count,
    f_op,
    f_slot,
    f_arg,
    tp,
    tv,
    pos,
    attached,
    disabled,
    mining,
    ore,
    off,
    obs_type,
    p_type,
    p_flags,
    p_dist,
    mined_filt,
    mined_set,
    mined_clear,
    none_value,
    X,
):
    """The row features' columns of X (row ``r``: agent ``r``) for every agent on the tables
    whose state has a model, each as its registered function computes it; built-in columns
    (op < 0) are left to the engine."""
    for r in range(len(root_of)):
        q = root_of[r]
        if q < 0 or not root_ok[q]:
            continue
        if st_model[root_base[q] + state[r]] < 0:
            continue
        fb = f_base[q]
        for j in range(f_count[q]):
            op = f_op[fb + j]
            if op < 0:
                continue
            s = f_slot[fb + j]
            if s >= 0:
                s = remap[s]
            if op == F_DISTANCE or op == F_WITHIN:
                d = none_value
                if tv[s, r]:
                    d = _rel_xy(True, tp[s, r, 0], tp[s, r, 1], pos[r, 0], pos[r, 1])[2]
                if op == F_DISTANCE:
                    X[r, j] = d
                else:
                    X[r, j] = 1.0 if tv[s, r] and d <= f_arg[fb + j] else 0.0
            elif op == F_VISIBLE:
                X[r, j] = 1.0 if tv[s, r] else 0.0
            elif op == F_ATTACHED:
                X[r, j] = 1.0 if attached[r] >= 0 else 0.0
            elif op == F_MINED_ORE_WITHIN:  # count_seen(..., within) > 0
                w = f_arg[fb + j]
                tab = mined_filt[1] if obs_type[r] == _ARCHER else mined_filt[0]
                last = len(tab) - 1
                hit = False
                for p in range(off[r], off[r + 1]):
                    t = p_type[p]
                    if not tab[t if 0 <= t < last else last]:
                        continue
                    if not _flags_pass(p_flags[p], mined_set, mined_clear):
                        continue
                    if w != w or p_dist[p] <= w:  # (NaN: count_seen's no distance test)
                        hit = True
                        break
                X[r, j] = 1.0 if hit else 0.0
            elif op == F_DISABLED:
                X[r, j] = 1.0 if disabled[r] else 0.0
            elif op == F_MINING:
                X[r, j] = 1.0 if mining[r] else 0.0
            elif op == F_CARRYING:
                X[r, j] = 1.0 if ore[r] > 0 else 0.0
