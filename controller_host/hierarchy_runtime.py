"""Batch-mode hierarchy runtime: every controller and agent of a scaled hierarchy in one process.

One :class:`~swarm_agent.engine.Runner` per controller type (its rows are the controllers of
that type) plus the agents' runner, wired as the hierarchy says. Each tick the controllers step
top-down (a controller before its subordinates, so commands arrive without delay), then the
agents. The distributed host runs the same controller runners, with subordinates reached over
the network instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from controller_host import controller_tables
from controller_host.controllers import ControllerContext, ControllerRegistry, Subordinates
from swarm_agent.engine import Node, Runner, groups
from swarm_agent.errors import HFAError
from swarm_agent.hfa import FeatureSpec
from swarm_agent.library import Library
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetRef
from swarm_agent.targets.hierarchy import HierarchyView, controller_id, iter_nodes

__all__ = ["AgentRunnerSource", "ControllerRunnerSource", "HierarchyRuntime"]


class AgentRunnerSource:
    """Subordinates that are rows of an agent runner (batch mode)."""

    def __init__(self, runner: Runner) -> None:
        self.runner = runner

    def feature(self, rows: np.ndarray, spec: FeatureSpec) -> np.ndarray:
        if spec.name == "@behavior":
            want = dict(spec.args).get("behavior")
            names = self.runner.current_behavior(rows)
            return np.array([float(n == want) for n in names])
        if spec.name in ("@done", "@failed"):
            return self.runner.feature_values(spec, rows)
        # Controllers read agents' features before the agents step: the tick's inputs only.
        return self.runner.feature_values(spec, rows, memo=True)

    def command(self, rows: np.ndarray, behavior: str, bindings: Mapping[str, TargetRef]) -> None:
        self.runner.command(rows, behavior, bindings)


class ControllerRunnerSource:
    """Subordinates that are controllers of another type (their features by label)."""

    def __init__(self, runtime: HierarchyRuntime, ctype: str) -> None:
        self.runtime = runtime
        self.ctype = ctype
        #: (id(node), label) -> (node, column, whether the column is fixed within a tick)
        self._cols: dict[tuple[int, str], tuple[Node, int, bool]] = {}
        #: per tick of the runner: (id(node), column) -> (node, values, which rows have one)
        self._memo: dict[tuple[int, int], tuple[Node, np.ndarray, np.ndarray]] = {}
        self._memo_tick: int | None = None

    def feature(self, rows: np.ndarray, spec: FeatureSpec) -> np.ndarray:
        runner = self.runtime.controller_runners[self.ctype]
        if spec.name in ("@done", "@failed", "@behavior"):
            return AgentRunnerSource(runner).feature(rows, spec)
        if runner.ctx.tick != self._memo_tick:
            self._memo.clear()
            self._memo_tick = runner.ctx.tick
        out = np.zeros(len(rows))
        t = self.runtime._controller_tables(self.ctype)
        if t is not None:  # the table tick's kernel reads the columns (controller_tables)
            for r, sel in controller_tables.root_groups(runner, rows):
                if r < 0:
                    continue
                if t.root_ok[r]:
                    col = t.labels[r].get(spec.name, -1)
                    if col >= 0:
                        out[sel] = controller_tables.column(runner, t, r, col, rows[sel])
                else:
                    self._root_column(runner, r, spec.name, rows, sel, out)
            return out
        roots = runner.root_of[rows]
        for r, sel in groups(roots, np.arange(len(rows))):
            if r >= 0:
                self._root_column(runner, r, spec.name, rows, sel, out)
        return out

    def _root_column(
        self, runner: Runner, r: int, label: str, rows: np.ndarray, sel: np.ndarray, out: np.ndarray
    ) -> None:
        """Column ``label`` of root ``r`` for ``rows[sel]`` (which run it) into ``out[sel]``,
        through the interpreter."""
        node = runner.roots[r]
        c = self._cols.get((id(node), label))  # (_column's hit path, inline)
        if c is None or c[0] is not node:
            self._column(runner, node, label)
            c = self._cols[(id(node), label)]
        _, col, fixed = c
        if col < 0:
            return
        sub = rows if len(sel) == len(rows) else rows[sel]
        if not fixed:
            out[sel] = runner.features(node, sub)[:, col]
            return
        # A column that only reads the runner's per-tick caches has one value per row and
        # tick: compute it once for the rows asked, not the node's every feature per ask.
        e = self._memo.get((id(node), col))
        if e is None or e[0] is not node:
            n = runner.ctx.n
            e = self._memo[(id(node), col)] = (node, np.zeros(n), np.zeros(n, dtype=bool))
        _, vals, have = e
        missing = sub[~have[sub]]
        if len(missing):
            vals[missing] = runner.features(node, missing)[:, col]
            have[missing] = True
        out[sel] = vals[sub]

    def _column(self, runner: Runner, node: Node, label: str) -> tuple[int, bool]:
        e = self._cols.get((id(node), label))
        if e is None or e[0] is not node:
            labels = [f.label for f in node.features]
            col = labels.index(label) if label in labels else -1
            fixed = col >= 0 and runner.cache_features and _fixed(node, col, labels)
            e = self._cols[(id(node), label)] = (node, col, fixed)
        return e[1], e[2]

    def command(self, rows: np.ndarray, behavior: str, bindings: Mapping[str, TargetRef]) -> None:
        held = self.runtime.held
        if held:  # controllers under training: their parent's command waits for the session end
            keep = []
            for r in np.asarray(rows).tolist():
                if (self.ctype, r) in held:
                    held[(self.ctype, r)] = (behavior, dict(bindings))
                else:
                    keep.append(r)
            if not keep:
                return
            rows = np.asarray(keep, dtype=np.int64)
        self.runtime.controller_runners[self.ctype].command(rows, behavior, bindings)


class HierarchyRuntime:
    """Controllers of a scaled hierarchy over an agent runner, stepped in lockstep.

    Args:
        hierarchy: the NODE dict (``swarm scale --json``'s ``root``) with agent ids filled in.
        agents: the agents' runner.
        agent_rows: agent id -> row in ``agents``.
        library: behaviors (HFAs and joint behaviors).
        seed: run seed.
        extra: extra controller vocabulary (a registry layered under the joint behaviors).
    """

    def __init__(
        self,
        hierarchy: Mapping[str, Any],
        agents: Runner | None,
        agent_rows: Mapping[str, int],
        library: Library,
        *,
        seed: int,
        extra: Registry | None = None,
        agent_source: Subordinates | None = None,
    ) -> None:
        if agent_source is None:
            if agents is None:
                raise ValueError("HierarchyRuntime needs an agents runner or an agent_source")
            agent_source = AgentRunnerSource(agents)
        self.view = HierarchyView(hierarchy)
        self.agents = agents
        self.tick = 0
        self.agent_rows = dict(agent_rows)
        self.library = library
        self.registry = ControllerRegistry(library, extra)
        # controller types ordered by depth (top first), controllers of a type in view order
        depth: dict[str, int] = {}
        nodes = list(iter_nodes(hierarchy))
        for n in nodes:
            d = n["path"].count("/") // 2
            depth[n["type"]] = min(depth.get(n["type"], d), d)
        self.order = sorted(depth, key=lambda t: (depth[t], t))
        self.ids: dict[str, list[str]] = {t: [] for t in self.order}
        self.row_of: dict[str, tuple[str, int]] = {}
        by_id: dict[str, Mapping[str, Any]] = {}
        for n in nodes:
            cid = controller_id(n["type"], n["path"])
            self.row_of[cid] = (n["type"], len(self.ids[n["type"]]))
            self.ids[n["type"]].append(cid)
            by_id[cid] = n
        missing = [a for a in self.view.agents if a not in self.agent_rows]
        if missing:
            raise HFAError(f"hierarchy names agents the runner does not have: {missing[:5]}")
        self.controller_runners: dict[str, Runner] = {}
        for t in self.order:
            first = by_id[self.ids[t][0]]
            sources: list[Subordinates] = []
            for g in first["groups"]:
                if g["kind"] == "agent":
                    sources.append(agent_source)
                else:
                    sources.append(ControllerRunnerSource(self, g["of"]))
            members = []
            for cid in self.ids[t]:
                per_group = []
                for g in by_id[cid]["groups"]:
                    if g["kind"] == "agent":
                        per_group.append([self.agent_rows[m] for m in g["members"]])
                    else:
                        per_group.append(
                            [
                                self.row_of[controller_id(m["type"], m["path"])][1]
                                for m in g["members"]
                            ]
                        )
                members.append(per_group)
            uid = np.array([hash_id(c) for c in self.ids[t]], dtype=np.uint64)
            ctx = ControllerContext(self.ids[t], t, sources, members, seed=seed, uid=uid)
            self.controller_runners[t] = Runner(ctx, self.registry, library, cache_features=True)
        #: step the controllers with the table tick (controller_tables): True, False, or None
        #: (the default: when its kernels are compiled, i.e. where numba is loaded anyway)
        self.use_tables: bool | None = None
        self._tables: dict[str, controller_tables.ControllerTables] = {}
        self.root_type = hierarchy["type"]
        #: (controller type, row) under a training session -> the command its parent sent
        #: meanwhile (behavior, bindings), or None; run when the session hands it back
        self.held: dict[tuple[str, int], tuple[str, dict[str, TargetRef]] | None] = {}

    def command_root(self, behavior: str, bindings: Mapping[str, TargetRef] | None = None) -> None:
        """Make the top controller run ``behavior``."""
        self.controller_runners[self.root_type].command([0], behavior, bindings)

    def step_controllers(self, tick: int | None = None) -> None:
        """One tick of every controller, top-down (``tick`` defaults to the agents' tick)."""
        if tick is None:
            tick = self.agents.ctx.tick if self.agents is not None else self.tick + 1
        self.tick = int(tick)
        for t in self.order:
            r = self.controller_runners[t]
            r.ctx.tick = self.tick
            ct = self._controller_tables(t)
            if ct is not None:
                controller_tables.tick(r, ct)
            else:
                r.step()

    def _controller_tables(self, ctype: str) -> controller_tables.ControllerTables | None:
        """The table tick's tables of controller type ``ctype`` (rebuilt when its roots or
        models changed), or None when this tick runs through the interpreter."""
        use = self.use_tables
        if use is False:
            return None
        r = self.controller_runners[ctype]
        if not controller_tables.usable(r):
            return None
        if use is None and not controller_tables._K.is_compiled:
            return None
        t = self._tables.get(ctype)
        if t is None or not t.current(r):
            t = self._tables[ctype] = controller_tables.ControllerTables(r)
        return t

    def step(self) -> None:
        """Controllers top-down, then the agents."""
        self.step_controllers()
        if self.agents is not None:
            self.agents.step()


def _fixed(node: Node, col: int, labels: list[str]) -> bool:
    """Whether column ``col`` of ``node`` is fixed within a tick in a runner that caches its
    features per tick: a registry feature (cached), or a composite of such columns; built-in
    flags and times read the node's live state."""
    f = node.features[col]
    if f.builtin or f.fdef is None:
        return False
    if f.fdef.columns is None:
        return True
    deps = f.fdef.columns(f.spec)
    return all(
        d in labels and labels.index(d) < col and _fixed(node, labels.index(d), labels)
        for d in deps
    )


def hash_id(text: str) -> int:
    """A stable 64-bit key for a string id (random streams of controllers)."""
    import zlib

    return (zlib.crc32(text.encode()) << 32) | zlib.crc32(text[::-1].encode())
