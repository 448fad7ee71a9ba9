"""Perception: who sees what, as the CSR arrays of a SensorFrame.

Mining agents observe every agent and deposit; archers observe only mining agents and
deposits. The pair search is the sweep in :func:`sim_bridge.mining.perception_kernels.perceive`
(compiled, see :mod:`sim_bridge.mining`): objects are bucketed in 40-unit columns and sorted
by (column, y), and each observer scans, in every column its vision circle touches, the y-run
inside the circle's chord there, so the cost follows the observations, not n². Within one
observer, a mining agent's observations come in (column, y) order and an archer's in ascending
world id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_agent import accel

PK = accel.KernelSet("sim_bridge.mining.perception_kernels", prefer_compiled=True)

__all__ = ["HeadingTrig", "PairRoom", "Percepts", "cos_half_fov", "expand_runs", "perceive"]


@dataclass(frozen=True, slots=True)
class Percepts:
    """Observations sorted by owner (the p_* fields of a SensorFrame)."""

    owner: np.ndarray
    obj: np.ndarray
    type: np.ndarray
    rel: np.ndarray
    dist: np.ndarray
    flags: np.ndarray
    spotted: np.ndarray
    """(n_teams, n_archers) True where an active spotter of the team sees the archer."""


def expand_runs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For runs ``[lo[i], hi[i])``: (run index, element index) of every element, in order."""
    counts = hi - lo
    run = np.repeat(np.arange(len(lo)), counts)
    starts = np.cumsum(counts) - counts
    elem = np.arange(run.size) - np.repeat(starts - lo, counts)
    return run, elem


#: The perception kernel's first 13 arguments, in its order (see :meth:`PairRoom.perceive`).
PerceiveInputs = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
    int, np.ndarray, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
]


def perceive(
    *,
    pos: np.ndarray,
    dep_pos: np.ndarray,
    heading_cos: np.ndarray,
    heading_sin: np.ndarray,
    vrange: np.ndarray,
    cos_half_fov: np.ndarray,
    n_mining: int,
    type: np.ndarray,
    team: np.ndarray,
    n_teams: int,
    disabled: np.ndarray,
    attached: np.ndarray,
    dep_mined: np.ndarray,
) -> Percepts:
    """Observations of all n agents (rows ``0..n_mining-1`` mining, the rest archers).

    Args:
        pos, dep_pos: (n, 2) agent and (D, 2) deposit positions; world ids are agent rows,
            then ``n + k`` for deposit k.
        heading_cos, heading_sin: (n,) cos and sin of the observers' headings (see
            :class:`HeadingTrig`).
        vrange: (n,) observers' vision range.
        cos_half_fov: (n,) cosine of half the field of view; below -1 means all around
            (see :func:`cos_half_fov`).
        n_mining: rows below this are mining agents, the rest archers.
        type, team, n_teams: (n,) type code and team of each row (archers -1), team count.
        disabled, attached, dep_mined: status that becomes the DISABLED / ATTACHED / MINED
            flags. Active spotters (type SPOTTER, not disabled) make archers they see SPOTTED
            for every observer of their team.
    """
    spotted = np.empty((n_teams, len(pos) - n_mining), dtype=bool)
    inputs: PerceiveInputs = (
        pos, dep_pos, heading_cos, heading_sin, vrange, cos_half_fov, n_mining, team, n_teams,
        type, disabled, dep_mined, attached,
    )
    owner, obj, rel, dist, flags, ptype = PairRoom().perceive(inputs, spotted)
    return Percepts(owner, obj, ptype, rel, dist, flags, spotted)


class PairRoom:
    """Runs the perception kernel into fresh arrays with room for this tick's pairs, sized
    from the last tick's count (the kernel says when they are too small, and it runs again).

    The pair arrays returned are views of the first m entries.
    """

    __slots__ = ("room",)

    def __init__(self, room: int = 256) -> None:
        self.room = room

    def perceive(self, inputs: PerceiveInputs, spotted: np.ndarray) -> tuple[np.ndarray, ...]:
        """(owner, obj, rel, dist, flags, type) of every pair, sorted by owner; fills
        ``spotted`` (n_teams, n_archers). ``inputs``: the kernel's first 13 arguments, in its
        order (those of :func:`perceive`: pos, dep_pos, heading cos, heading sin, vision
        range, cos of half the field of view, n_mining, team, n_teams, type, disabled,
        dep_mined, attached)."""
        room = self.room
        while True:
            owner, obj = np.empty(room, np.int64), np.empty(room, np.int64)
            rel, dist = np.empty((room, 2)), np.empty(room)
            flags, ptype = np.empty(room, np.int64), np.empty(room, np.int64)
            m = PK.perceive(*inputs, owner, obj, rel, dist, flags, ptype, spotted)
            if m >= 0:
                return owner[:m], obj[:m], rel[:m], dist[:m], flags[:m], ptype[:m]
            room = self.room = -m + (-m >> 2) + 64  # a quarter more than needed now


def cos_half_fov(fov_deg: np.ndarray) -> np.ndarray:
    """Per-row FOV test constant for :func:`perceive`: cos(fov / 2), or -2 for 360°."""
    return np.where(fov_deg >= 360.0, -2.0, np.cos(np.radians(fov_deg) / 2.0))


class HeadingTrig:
    """cos and sin of a heading array, recomputed only for the rows whose heading changed
    since the last call (a few percent per tick: agents keep their course between turns).

    numpy's cos / sin, not libm's through numba, so values match a full recomputation.
    """

    def __init__(self, heading: np.ndarray) -> None:
        self.last = np.array(heading, dtype=np.float64)
        self.cos, self.sin = np.cos(self.last), np.sin(self.last)
        self._rows = np.empty(len(self.last), np.int64)
        self._vals = np.empty(len(self.last))

    def update(self, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cos, sin) of ``heading``; the arrays are reused across calls."""
        k = PK.changed_values(heading, self.last, self._rows, self._vals)  # copies too
        if k:
            h = self._vals[:k]
            PK.scatter_dirs(self.cos, self.sin, self._rows, np.cos(h), np.sin(h))
        return self.cos, self.sin
