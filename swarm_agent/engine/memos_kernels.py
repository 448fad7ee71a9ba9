"""Kernels of :mod:`swarm_agent.engine.memos`: gathering cached targets. Plain Python, compiled
in batch runners (see :mod:`swarm_agent.accel`)."""

from __future__ import annotations

from swarm_agent.accel import kernel


@kernel
def take_target(pos, ident, valid, idx, out_pos, out_ident, out_valid):
    """``pos[idx], ident[idx], valid[idx]`` into the ``out_`` arrays: a cached target's rows
    for a group."""
    out_pos[:] = pos[idx]
    out_ident[:] = ident[idx]
    out_valid[:] = valid[idx]
