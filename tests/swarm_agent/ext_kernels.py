"""A user's kernel module for tests/swarm_agent/test_extensions.py: scalar loops marked
``@kernel``, never importing numba (see swarm_agent.accel)."""

from __future__ import annotations

import numpy as np

from swarm_agent.accel import kernel


@kernel
def _spin_row(vel, r, speed, sign):
    vel[r, 0] = -sign * speed[r]
    vel[r, 1] = sign * speed[r] * 0.5


@kernel
def spin(vel, idx, speed, sign):
    """Each agent of ``idx`` moves sideways at its speed (a toy behavior's per-agent loop)."""
    for i in range(len(idx)):
        _spin_row(vel, idx[i], speed, sign)


@kernel
def home_distance(pos, home, idx, out):
    """Distance from each agent of ``idx`` to its home position (0 when either is unknown)."""
    for i in range(len(idx)):
        r = idx[i]
        d = np.hypot(pos[r, 0] - home[r, 0], pos[r, 1] - home[r, 1])
        out[i] = d if d == d else 0.0
