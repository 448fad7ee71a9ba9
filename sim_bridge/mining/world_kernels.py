"""Kernels of the world's step (world.py): staging commands, the physics' batch records,
movement before and after the physics step. See :mod:`sim_bridge.mining`.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.mining.rules_kernels import _sq
from swarm_agent.accel import kernel

__all__ = [
    "changed_rows",
    "move_post",
    "move_pre",
    "sanitize",
    "set_along",
    "stage_actuation",
    "stage_velocities",
    "unpack_bodies",
]


@kernel
def changed_rows(new, last, rows):
    """Fills ``rows`` with the rows where ``new`` differs from ``last`` (NaN counts as
    changed) and copies those over; returns their count."""
    k = 0
    for i in range(len(new)):
        if not new[i] == last[i]:
            last[i] = new[i]
            rows[k] = i
            k += 1
    return k


@kernel
def sanitize(vel):
    """A copy of (n, 2) velocities with NaN and infinities replaced by 0."""
    out = np.empty(vel.shape)
    for i in range(vel.shape[0]):
        for c in range(2):
            v = vel[i, c]
            out[i, c] = v if math.isfinite(v) else 0.0
    return out


@kernel
def stage_actuation(vel, face, action, target, v, f, a, a8, t):
    """One tick's commands, copied into ``v`` (velocities with NaN and infinities replaced by
    0), ``f`` (faces), ``a`` (actions), ``a8`` (actions as int8, for the replay log) and ``t``
    (targets). Outputs come from the caller (see :mod:`sim_bridge.mining`)."""
    n = len(action)
    for i in range(n):
        for c in range(2):
            x = vel[i, c]
            v[i, c] = x if math.isfinite(x) else 0.0
        f[i] = face[i]
        a[i] = action[i]
        a8[i] = ((action[i] + 128) & 255) - 128  # wraps as numpy's astype(int8) does
        t[i] = target[i]


@kernel
def stage_velocities(pos, vel, known, vio, vcol, moved):
    """Copy ``vel`` into the batch records' velocity columns ``vcol, vcol + 1``; fill
    ``moved`` with the rows whose position differs from ``known`` (NaN counts as differing),
    copy those into ``known``, and return their count."""
    k = 0
    for i in range(len(pos)):
        vio[i, vcol] = vel[i, 0]
        vio[i, vcol + 1] = vel[i, 1]
        if not (pos[i, 0] == known[i, 0] and pos[i, 1] == known[i, 1]):
            known[i, 0], known[i, 1] = pos[i, 0], pos[i, 1]
            moved[k] = i
            k += 1
    return k


@kernel
def unpack_bodies(out, known, pcol, vcol, pos, vel):
    """From the first n = len(known) batch records: positions into ``pos`` and ``known``,
    velocities into ``vel`` (each (n, 2))."""
    n = len(known)
    for i in range(n):
        known[i, 0], known[i, 1] = out[i, pcol], out[i, pcol + 1]
        pos[i, 0], pos[i, 1] = out[i, pcol], out[i, pcol + 1]
        vel[i, 0], vel[i, 1] = out[i, vcol], out[i, vcol + 1]


@kernel
def _same(a, b):
    """Whether floats ``a`` and ``b`` are the same value, signs of zero included (NaN never is)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


@kernel
def move_pre(vel, vmax, disabled, asked, out, speed, rows, turned):
    """Fills ``out`` with the velocities clamped to max speed (zero while disabled) and
    ``speed`` with the requested speeds. Returns k, having filled ``rows[:k]`` and
    ``turned[:k]`` with the rows whose clamped velocity changed and their new values.

    ``asked`` (the last requests), ``out`` and ``speed`` carry over between calls: most agents
    hold one course for tens of ticks, so a request equal to the last keeps its speed, and an
    unchanged clamped velocity keeps its heading (:func:`set_along`). Start them as NaN.
    """
    k = 0
    for i in range(len(vel)):
        vx, vy = vel[i, 0], vel[i, 1]
        if not (_same(vx, asked[i, 0]) and _same(vy, asked[i, 1])):
            asked[i, 0], asked[i, 1] = vx, vy
            speed[i] = np.hypot(vx, vy)
        s = speed[i]
        if disabled[i]:
            cx, cy = 0.0, 0.0
        else:
            scale = vmax[i] / max(s, 1e-300) if s > vmax[i] else 1.0
            cx, cy = vx * scale, vy * scale
        if not (_same(cx, out[i, 0]) and _same(cy, out[i, 1])):
            out[i, 0], out[i, 1] = cx, cy
            rows[k], turned[k, 0], turned[k, 1] = i, cx, cy
            k += 1
    return k


@kernel
def set_along(along, rows, angle):
    """``along[rows[j]]``: the heading along a velocity of angle ``angle[j]`` (``libm.arctan2``,
    computed by the caller), wrapped to [-pi, pi) as :func:`move_post` turns headings."""
    for j in range(len(angle)):
        along[rows[j]] = (angle[j] + math.pi) % (2 * math.pi) - math.pi


@kernel
def move_post(
    pos, vel, heading, face, along, speed, disabled, frozen_pos, attached, dep_pos, reach2
):
    """After the physics step: turn headings (to ``face`` if finite, else to ``along``, the
    wrapped heading along the clamped velocity, if that is nonzero), pin disabled agents, and
    detach agents out of reach of their deposit."""
    n = len(pos)
    for i in range(n):
        if disabled[i]:
            pos[i, 0], pos[i, 1] = frozen_pos[i, 0], frozen_pos[i, 1]
            vel[i, 0], vel[i, 1] = 0.0, 0.0
            continue
        f = face[i]
        if math.isfinite(f):
            heading[i] = (f + math.pi) % (2 * math.pi) - math.pi
        elif speed[i] > 1e-9:
            heading[i] = along[i]
    for i in range(n):
        a = attached[i]
        if a >= 0 and _sq(pos[i, 0], pos[i, 1], dep_pos[a - n, 0], dep_pos[a - n, 1]) > reach2:
            attached[i] = -1
