"""Grouping a runner's agents by a per-agent value (state, root), and the shared "every
agent" index array the engine's per-tick memos recognise by identity."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from swarm_agent import accel

_K = accel.KernelSet("swarm_agent.engine.grouping_kernels")


_EVERYONE: dict[int, np.ndarray] = {}


def everyone(n: int) -> np.ndarray:
    """The shared, read-only ``np.arange(n)`` the engine passes for "every agent".

    Being one object per size lets per-tick memos recognise it by identity (``idx is
    everyone(n)``) and serve a whole-batch result without comparing or gathering rows.
    """
    a = _EVERYONE.get(n)
    if a is None:
        if len(_EVERYONE) > 256:
            _EVERYONE.clear()
        a = np.arange(n, dtype=np.int64)
        a.flags.writeable = False
        _EVERYONE[n] = a
    return a


def group_by(values: np.ndarray, idx: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(value, idx[values == value])`` for each distinct value, in ascending order."""
    yield from groups(values, idx)


def groups(values: np.ndarray, idx: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """:func:`group_by` as a list (what the engine's loops use)."""
    if len(idx) == 0:
        return []
    if len(idx) == 1:
        return [(int(values[0]), idx)]
    values = np.asarray(values, dtype=np.int64)
    idx = np.asarray(idx, dtype=np.int64)
    packed = np.empty(2 + 3 * len(idx), dtype=np.int64)  # [g, keys, bounds, members]
    return _unpack(_K.group_by(values, idx, packed), packed, idx)


def _unpack(g: int, packed: np.ndarray, idx: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """The groups of a ``group_by`` / ``group_rows`` result packed into ``packed``."""
    if g == 1:
        return [(int(packed[1]), idx)]
    head = packed[1 : 2 * g + 2].tolist()
    members = packed[2 * g + 2 : 2 * g + 2 + len(idx)]
    out = []
    for j in range(g):
        out.append((head[j], members[head[g + j] : head[g + j + 1]]))
    return out


def groups_at(full: np.ndarray, idx: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """:func:`groups` of ``(full[idx], idx)``: the engine groups agents by per-agent arrays
    (states, roots); the kernel reads ``full`` at the rows itself."""
    if len(idx) == 0:
        return []
    if len(idx) == 1:
        return [(int(full[idx[0]]), idx)]
    full = np.asarray(full, dtype=np.int64)
    idx = np.asarray(idx, dtype=np.int64)
    packed = np.empty(2 + 3 * len(idx), dtype=np.int64)  # as in groups
    return _unpack(_K.group_rows(full, idx, packed), packed, idx)
