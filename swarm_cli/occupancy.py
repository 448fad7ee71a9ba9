"""Where a mining run spends its time: per role, the share of ticks in each behavior path.

A *role* is a robot type (formation leaders, the infantry of Defense group 1, apart from the
other infantry) or a controller type. A *path* names the running behavior from the top of the
agent's own runner down to the atomic behavior, alternating state and behavior:
``DefendPost/post/FaceAway`` for a leader guarding its post, ``MineOre/work/Excavate/surround/
SurroundExcavators/align/AlignILeaders/spread/SpreadILeader`` for the Mining controller. An
agent that runs nothing is ``(idle)``.

It answers "did the formation ever form, did the gate open?" without a viewer: the Mining
controller's share in ``AlignDefensive`` and in ``M_Mine``, the leaders' in ``DefendPost``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from swarm_agent.domains.mining_types import type_name
from swarm_agent.engine import Node, Runner, groups_at

__all__ = ["IDLE", "LEADER_ROLE", "Occupancy", "aggregate", "share_of"]

#: Role name of the formation leaders (the infantry of each Defense controller's group 1).
LEADER_ROLE = "infantry (formation leader)"
#: Path of an agent that runs no behavior.
IDLE = "(idle)"


class Occupancy:
    """Counts, tick by tick, the behavior path of every robot and controller of a batch.

    Args:
        batch: a :class:`swarm_cli.mining_batch.MiningBatch` (with or without a hierarchy).
    """

    def __init__(self, batch: Any) -> None:
        types = batch.world.sense().type[: batch.m]
        roles = [type_name(int(t)) for t in types]
        h = batch.hierarchy
        if h is not None and "Defense" in h.ids:
            for d in h.ids["Defense"]:
                for a in h.view.members(d, 1):
                    roles[batch.world_id[a]] = LEADER_ROLE
        self._runners: list[tuple[Runner, np.ndarray, list[str]]] = []
        #: agents per role
        self.agents: Counter[str] = Counter()
        self._add(batch.robots.runner, roles)
        if h is not None:
            for ctype, runner in h.controller_runners.items():
                self._add(runner, [ctype] * len(h.ids[ctype]))
        self.counts: Counter[tuple[str, str]] = Counter()
        self.ticks = 0

    def _add(self, runner: Runner, roles: Sequence[str]) -> None:
        names = sorted(set(roles))
        self.agents.update(roles)
        code = np.array([names.index(r) for r in roles], dtype=np.int64)
        self._runners.append((runner, code, names))

    def tick(self) -> None:
        """Count the current path of every agent (call once per tick, after the step)."""
        self.ticks += 1
        for runner, code, names in self._runners:
            idx = np.arange(len(code), dtype=np.int64)
            for r, sub in groups_at(runner.root_of, idx):
                if r < 0:
                    self._count(IDLE, sub, code, names)
                else:
                    node = runner.roots[r]
                    self._walk(node, sub, node.hfa.name, code, names)

    def _walk(
        self, node: Node, idx: np.ndarray, prefix: str, code: np.ndarray, names: list[str]
    ) -> None:
        for s, sub in groups_at(node.state, idx):
            spec = node.hfa.states[s]
            path = f"{prefix}/{spec.name}"
            if spec.behavior and spec.behavior != spec.name:
                path += f"/{spec.behavior}"
            child = node.states[s].child
            if child is not None:
                self._walk(child, sub, path, code, names)
            else:
                self._count(path, sub, code, names)

    def _count(self, path: str, idx: np.ndarray, code: np.ndarray, names: list[str]) -> None:
        for c, k in zip(*np.unique(code[idx], return_counts=True)):
            self.counts[(names[int(c)], path)] += int(k)

    def shares(self) -> dict[str, dict[str, float]]:
        """``{role: {path: share of the role's agent-ticks}}``, largest share first."""
        out: dict[str, dict[str, float]] = {}
        for (role, path), k in sorted(self.counts.items(), key=lambda kv: (kv[0][0], -kv[1])):
            denom = self.ticks * self.agents[role]
            out.setdefault(role, {})[path] = round(k / denom, 6) if denom else 0.0
        return out


def share_of(occ: Mapping[str, Mapping[str, float]], role: str, behavior: str) -> float:
    """Share of ``role``'s ticks in any path that passes through ``behavior`` (a path segment)."""
    return float(sum(v for p, v in occ.get(role, {}).items() if behavior in p.split("/")))


def aggregate(runs: Iterable[Mapping[str, Mapping[str, float]]]) -> dict[str, dict[str, float]]:
    """Mean occupancy over runs (a path missing from a run counts 0 there)."""
    runs = list(runs)
    total: dict[str, dict[str, float]] = {}
    for occ in runs:
        for role, paths in occ.items():
            c = total.setdefault(role, {})
            for p, v in paths.items():
                c[p] = c.get(p, 0) + v
    return {
        role: {p: round(v / len(runs), 6) for p, v in sorted(c.items(), key=lambda kv: -kv[1])}
        for role, c in sorted(total.items())
    }
