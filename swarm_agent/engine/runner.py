"""The runner: compiles commanded behaviors into :class:`~swarm_agent.engine.nodes.Node` trees
and steps them for its N agents each tick (the engine's overview: :mod:`swarm_agent.engine`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from swarm_agent import accel, rng, tables
from swarm_agent.context import BatchContext
from swarm_agent.engine.features import finite_features
from swarm_agent.engine.grouping import _EVERYONE, everyone, groups, groups_at
from swarm_agent.engine.memos import _FeatureMemo, _take_target, _TargetMemo
from swarm_agent.engine.nodes import (
    _ATOMIC,
    _CHILD,
    _DONE,
    _FAILED,
    _IDLE,
    Node,
    _Bound,
    _Feature,
    _same_shape,
    _State,
    _TopState,
)
from swarm_agent.errors import HFAError, RegistryError, TargetError
from swarm_agent.hfa import BUILTIN_FEATURES, DONE, FAILED, HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import next_states
from swarm_agent.learning.tree import TreeModel
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetRef, TargetValues

__all__ = ["MAX_IDLE_ROOTS", "BehaviorSource", "Runner"]

MAX_DEPTH = 16
#: Up to this many agents, a per-tick memo miss computes a target or feature for every agent at
#: once, so one resolver call serves every state group of the tick. Results are the same
#: (resolvers and features are per-agent functions).
WHOLE_BATCH = 2048

_T = accel.KernelSet("swarm_agent.learning.tree_kernels")
_TK = accel.KernelSet("swarm_agent.tables_kernels")


class BehaviorSource(Protocol):
    """Where trained behaviors come from (a :class:`~swarm_agent.library.Library`)."""

    def get_hfa(self, name: str) -> HFA | None:
        """The newest HFA called ``name``, or None."""
        ...


MAX_IDLE_ROOTS = 64
"""Compiled roots kept beyond one per agent: past ``n + MAX_IDLE_ROOTS`` a new (behavior,
bindings) pair reuses the slot of a root no agent runs, so commands with ever new bindings
(they come from the network) cannot grow a runner without bound."""


class Runner:
    """Runs commanded behaviors for the N agents of one context.

    Args:
        ctx: the domain context (its ``n`` agents are the runner's agents).
        registry: the domain's atomic behaviors, features and targets.
        library: where named HFAs come from.
    """

    def __init__(
        self,
        ctx: BatchContext,
        registry: Registry,
        library: BehaviorSource | None = None,
        *,
        cache_features: bool = False,
    ) -> None:
        self.ctx = ctx
        #: cache registry features per tick (safe when features depend only on the tick's
        #: inputs: controllers' group features, and robots' features read by controllers)
        self.cache_features = cache_features
        #: Per-tick memos, one per distinct target and registry feature spec compiled: the
        #: compiled nodes carry their slot numbers, so a lookup is a list index.
        self._target_slots: dict[TargetRef, int] = {}
        self._target_memos: list[_TargetMemo] = []
        self._feature_slots: dict[FeatureSpec, int] = {}
        self._feature_memos: list[_FeatureMemo] = []
        #: slots no compiled node refers to any more, handed out again (see _collect_slots)
        self._free_target_slots: list[int] = []
        self._free_feature_slots: list[int] = []
        self.registry = registry
        self.library = library
        n = ctx.n
        self.roots: list[Node] = []
        self._root_keys: dict[tuple[str, tuple[tuple[str, TargetRef], ...]], int] = {}
        #: per root, the key it was compiled for (kept when a trainer drops it from _root_keys)
        self._key_of_root: list[tuple[str, tuple[tuple[str, TargetRef], ...]]] = []
        self.root_of = np.full(n, -1, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.failed = np.zeros(n, dtype=bool)
        #: agents under manual control (training): their top-level HFA does not transition.
        self.manual = np.zeros(n, dtype=bool)
        #: feature_values' specs, compiled on first use
        self._loose: dict[FeatureSpec, _Feature] = {}
        #: the context draws as BatchContext does (uid as uint64), so the compiled transition
        #: may make the draws itself
        self._fused_draws = type(ctx).uniform is BatchContext.uniform and ctx.uid.dtype == np.uint64
        #: tree_moves' output buffer (rows, next states), copied out before anything else runs
        self._moves = np.empty(0, dtype=np.int64)
        #: rng.tick_key(seed, tick) as uint64, set by step (once a tick, not per transition)
        self._tkey = np.uint64(0)
        #: the per-agent arrays every top-level node shares (an agent runs one root at a time;
        #: rows of agents that do not run a root are never read through it)
        self._top = _TopState(n)
        #: step with the table tick (swarm_agent.tables): True, False, or None (the default:
        #: when the kernels are compiled, i.e. in a batch runner, not in a robot process)
        self.use_tables: bool | None = None
        self._tables: tables.Tables | None = None
        self._rows: Any = False  # the domain's row vocabulary (False: not looked up yet)
        self._hooks = np.empty(0, dtype=np.int64)
        self._py = np.empty(0, dtype=np.int64)
        self._used = np.zeros(0, dtype=bool)
        self._remap = np.zeros(0, dtype=np.int64)
        self._X = np.zeros((n, 0))
        self._tstack: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # -- compiling ----------------------------------------------------------------------------
    def _resolve_hfa(self, name: str) -> HFA | None:
        return None if self.library is None else self.library.get_hfa(name)

    def behavior_hfa(self, name: str) -> HFA:
        """The HFA a command for ``name`` runs: a library HFA, or a one-state wrapper."""
        if self.registry.has_behavior(name):
            b = self.registry.get_behavior(name)
            binds = tuple((p, TargetRef("param", name=p)) for p in b.params)
            return HFA(
                name=name,
                params=tuple(b.params),
                states=(StateSpec("start", name, bind=binds),),
                doc=f"atomic behavior {name}",
            )
        hfa = self._resolve_hfa(name)
        if hfa is None:
            raise RegistryError(
                f"unknown behavior {name!r}: not an atomic behavior of domain "
                f"{self.registry.name!r} nor an HFA in the library "
                f"(atomic: {', '.join(sorted(self.registry.behavior_names())) or 'none'})"
            )
        return hfa

    def compile(
        self,
        hfa: HFA,
        bindings: Mapping[str, TargetRef],
        *,
        path: str,
        parent: Node | None = None,
        ancestry: tuple[str, ...] = (),
    ) -> Node:
        """Compile ``hfa`` with its parameter slots bound, recursively."""
        if hfa.name in ancestry:
            chain = " > ".join((*ancestry, hfa.name))
            raise HFAError(f"HFA {hfa.name!r} contains itself: {chain}")
        if len(ancestry) >= MAX_DEPTH:
            raise HFAError(f"HFA nesting deeper than {MAX_DEPTH}: {' > '.join(ancestry)}")
        missing = [p for p in hfa.params if p not in bindings]
        if missing:
            raise TargetError(f"behavior {hfa.name!r}: parameter(s) {missing} are not bound")
        env = dict(bindings)
        node = Node(hfa, path, parent, self.ctx.n)
        anc = (*ancestry, hfa.name)
        for i, s in enumerate(hfa.states):
            node.states.append(self._compile_state(node, i, s, env, anc))
        for f in hfa.features:
            node.features.append(self._compile_feature(hfa, f, env))
        return node

    def _target_slot(self, t: TargetRef) -> int:
        """The memo slot of target ``t`` (a new or freed one on its first use)."""
        slot = self._target_slots.get(t)
        if slot is None:
            if self._free_target_slots:
                slot = self._free_target_slots.pop()
                self._target_memos[slot].tick = -1
            else:
                slot = len(self._target_memos)
                self._target_memos.append(_TargetMemo(self.ctx.n))
            self._target_slots[t] = slot
        return slot

    def _feature_slot(self, f: FeatureSpec) -> int:
        """The memo slot of feature spec ``f`` (a new or freed one on its first use)."""
        slot = self._feature_slots.get(f)
        if slot is None:
            if self._free_feature_slots:
                slot = self._free_feature_slots.pop()
                self._feature_memos[slot].tick = -1
            else:
                slot = len(self._feature_memos)
                self._feature_memos.append(_FeatureMemo(self.ctx.n))
            self._feature_slots[f] = slot
        return slot

    def _collect_slots(self) -> None:
        """Free the memo slots no compiled root or loose feature refers to: commands with ever
        new bindings (they come from the network) cannot grow the memo tables without bound."""
        used_t: set[int] = set()
        used_f: set[int] = set()

        def feature(f: _Feature) -> None:
            used_t.update(s for _, _, s in f.targets)
            if f.slot >= 0:
                used_f.add(f.slot)

        for root in self.roots:
            for node in root.walk():
                for st in node.states:
                    used_t.update(s for _, _, s in st.targets)
                for f in node.features:
                    feature(f)
        for f in self._loose.values():
            feature(f)
        self._target_slots = {t: s for t, s in self._target_slots.items() if s in used_t}
        self._feature_slots = {f: s for f, s in self._feature_slots.items() if s in used_f}
        self._free_target_slots = sorted(set(range(len(self._target_memos))) - used_t)
        self._free_feature_slots = sorted(set(range(len(self._feature_memos))) - used_f)

    def _subst(
        self, owner: str, binds: tuple[tuple[str, TargetRef], ...], env: Mapping[str, TargetRef]
    ) -> tuple[_Bound, ...]:
        out = []
        for k, t in binds:
            if t.kind == "param":
                if t.name not in env:
                    raise TargetError(f"{owner}: slot {t.name} is not bound")
                t = env[t.name]
            elif t.kind == "ground":
                self.registry.get_target(t.name)  # fail early on unknown names
            out.append((k, t, self._target_slot(t)))
        return tuple(out)

    def _compile_state(
        self, node: Node, i: int, s: StateSpec, env: Mapping[str, TargetRef], anc: tuple[str, ...]
    ) -> _State:
        where = f"{node.hfa.name}.{s.name}"
        if s.behavior == "":
            return _State(s.name, _IDLE)
        if s.behavior == DONE:
            return _State(s.name, _DONE)
        if s.behavior == FAILED:
            return _State(s.name, _FAILED)
        targets = self._subst(where, s.bind, env)
        if self.registry.has_behavior(s.behavior):
            st = _State(s.name, _ATOMIC)
            st.behavior = self.registry.get_behavior(s.behavior)
            need = set(st.behavior.params)
            have = {k for k, _, _ in targets}
            if need - have:
                raise TargetError(f"{where}: {s.behavior} needs target(s) {sorted(need - have)}")
            if have - need:
                raise TargetError(f"{where}: {s.behavior} takes no target(s) {sorted(have - need)}")
            bad = {k for k, _ in s.args} - set(st.behavior.args)
            if bad:
                raise HFAError(f"{where}: {s.behavior} takes no argument(s) {sorted(bad)}")
            st.targets = targets
            st.args = dict(s.args)
            return st
        child = self._resolve_hfa(s.behavior)
        if child is None:
            raise RegistryError(
                f"{where}: unknown behavior {s.behavior!r} (not atomic in domain "
                f"{self.registry.name!r}, not in the library; atomic: "
                f"{', '.join(sorted(self.registry.behavior_names())) or 'none'})"
            )
        st = _State(s.name, _CHILD)
        st.child = self.compile(
            child, {k: t for k, t, _ in targets}, path=f"{node.path}/{i}", parent=node, ancestry=anc
        )
        return st

    def _compile_feature(self, hfa: HFA, f: FeatureSpec, env: Mapping[str, TargetRef]) -> _Feature:
        if f.name in BUILTIN_FEATURES:
            return _Feature(f.label, f.name, None, (), dict(f.args), f)
        fdef = self.registry.get_feature(f.name)
        slot = self._feature_slot(f)
        if fdef.passthrough:
            return _Feature(f.label, "", fdef, (), dict(f.args), f, slot)
        targets = self._subst(f"{hfa.name}.feature {f.label}", f.bind, env)
        need = set(fdef.params)
        have = {k for k, _, _ in targets}
        if need != have:
            raise TargetError(
                f"{hfa.name}.feature {f.label}: {f.name} takes targets {sorted(need)}, "
                f"bound {sorted(have)}"
            )
        return _Feature(f.label, "", fdef, targets, dict(f.args), f, slot)

    # -- commanding ---------------------------------------------------------------------------
    def root_for(self, behavior: str, bindings: Mapping[str, TargetRef] | None = None) -> int:
        """Index of the compiled root for (behavior, bindings), compiling it on first use."""
        key = (behavior, tuple(sorted((bindings or {}).items(), key=lambda kv: kv[0])))
        if key not in self._root_keys:
            hfa = self.behavior_hfa(behavior)
            # The path keys the random streams: it names what runs, never the compile order.
            path = f"{behavior}({', '.join(f'{k}={t}' for k, t in key[1])})"
            node = self._top.install(self.compile(hfa, dict(bindings or {}), path=path))
            free = self._free_root() if len(self.roots) >= MAX_IDLE_ROOTS + self.ctx.n else -1
            if free < 0:
                self.roots.append(node)
                self._key_of_root.append(key)
                free = len(self.roots) - 1
            else:  # bindings come from the network: reuse a root nobody runs (issue 16 item 15)
                old = self._key_of_root[free]
                if self._root_keys.get(old) == free:
                    del self._root_keys[old]
                self.roots[free] = node
                self._key_of_root[free] = key
            self._root_keys[key] = free
            if len(self._target_memos) + len(self._feature_memos) > 16 * MAX_IDLE_ROOTS:
                self._collect_slots()  # memos of targets no compiled node binds any more
        return self._root_keys[key]

    def _free_root(self) -> int:
        """A compiled root no agent runs (-1 if every one is in use)."""
        used = np.zeros(len(self.roots), dtype=bool)
        used[self.root_of[self.root_of >= 0]] = True
        free = np.flatnonzero(~used)
        return int(free[0]) if len(free) else -1

    def command(
        self,
        idx: np.ndarray | list[int],
        behavior: str,
        bindings: Mapping[str, TargetRef] | None = None,
    ) -> None:
        """Make agents ``idx`` run ``behavior`` from its Start state (a controller's command)."""
        idx = np.asarray(idx, dtype=np.int64)
        r = self.root_for(behavior, bindings)
        self.stop(idx)
        self.root_of[idx] = r
        self.done[idx] = False
        self.failed[idx] = False
        self.roots[r].done[idx] = False  # a fresh start: no flag left from an earlier run
        self.roots[r].failed[idx] = False
        self._enter(self.roots[r], idx, np.zeros(len(idx), dtype=np.int64))

    def stop(self, idx: np.ndarray) -> None:
        """Stop whatever agents ``idx`` run (exit hooks), leaving them idle."""
        idx = np.asarray(idx, dtype=np.int64)
        for r, sub in groups_at(self.root_of, idx):
            if r >= 0:
                self._exit(self.roots[r], sub)
        self.root_of[idx] = -1

    def refresh(self, hfa: HFA) -> None:
        """Install a new version of ``hfa`` in every compiled node that runs it.

        Same states, features and params (a refit): the new models go in place and agents keep
        their states. Otherwise (a hot push that changed the automaton) every root containing it
        is recompiled first -- a version that cannot be compiled raises and changes nothing --
        and the agents running such a root restart it from Start with the same bindings: the
        old state indices, timers and child nodes mean nothing in the new automaton.
        """
        stale = [
            r
            for r, root in enumerate(self.roots)
            if any(n.hfa.name == hfa.name and not _same_shape(n.hfa, hfa) for n in root.walk())
        ]
        fresh: dict[int, Node] = {}
        for r in stale:
            name, binds = self._key_of_root[r]
            top = hfa if name == hfa.name else self.behavior_hfa(name)
            fresh[r] = self._top.install(self.compile(top, dict(binds), path=self.roots[r].path))
        for r, root in enumerate(self.roots):
            if r not in fresh:
                for node in root.walk():
                    if node.hfa.name == hfa.name:
                        node.set_models(hfa)
        for r, node in fresh.items():
            idx = np.flatnonzero(self.root_of == r)
            if len(idx):
                self._exit(self.roots[r], idx)
            self.roots[r] = node
            if len(idx):
                self.done[idx] = False
                self.failed[idx] = False
                self._enter(node, idx, np.zeros(len(idx), dtype=np.int64))

    # -- stepping -----------------------------------------------------------------------------
    def step(self, idx: np.ndarray | None = None) -> None:
        """One tick for agents ``idx`` (default: all): behaviors, then transitions."""
        manual = bool(self.manual.any())  # any agent under manual control?
        if self._fused_draws:  # the compiled transitions' draws add each node's stream to it
            self._tkey = np.uint64(rng.tick_key(self.ctx.seed, self.ctx.tick))
        if idx is None and not manual and self._tables_on():
            tables.tick(self, self._current_tables())
            return
        idx = everyone(self.ctx.n) if idx is None else np.asarray(idx, dtype=np.int64)
        for r, sub in groups_at(self.root_of, idx):
            if r >= 0:
                # agents under manual control hold still at the top level (only)
                self._step_node(self.roots[r], sub, skip_manual=manual)

    def _tables_on(self) -> bool:
        """Whether this tick runs on the table tick (see :attr:`use_tables`)."""
        use = self.use_tables
        if use is False or not self._fused_draws:
            return False
        if self._rows is False:
            self._rows = tables.rows_for(self.registry)
        if self._rows is None:
            return False
        return True if use else _TK.is_compiled

    def _current_tables(self) -> tables.Tables:
        """The tables of the current roots and models (rebuilt when either changed)."""
        t = self._tables
        roots = self.roots
        if (
            t is None
            or len(t.built_from) != len(roots)
            or any(a is not n or b is not n.models for (a, b), n in zip(t.built_from, roots))
        ):
            t = self._tables = tables.Tables(self, self._rows)
            t.built_from = [(n, n.models) for n in roots]
        return t

    def _target_arrays(
        self, need: list[tuple[int, TargetRef]]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, ids and validity of the targets in ``need`` ((slot, target) pairs) for
        every agent, through the per-tick memos, stacked in that order: (len(need), n, ...)."""
        n = self.ctx.n
        k = len(need)
        st = self._tstack
        if st is None or st[1].shape[0] < k:
            k2 = max(k, 4)
            st = self._tstack = (
                np.zeros((k2, n, 2)),
                np.zeros((k2, n), dtype=np.int64),
                np.zeros((k2, n), dtype=bool),
            )
        ev = everyone(n)
        for j, (slot, t) in enumerate(need):
            self._resolve_at(slot, t, ev)
            m = self._target_memos[slot]
            st[0][j] = m.pos
            st[1][j] = m.ident
            st[2][j] = m.valid
        return st

    def _remap_buffer(self, size: int) -> np.ndarray:
        """The table tick's slot -> stacked-target row map (-1: not resolved this tick)."""
        if len(self._remap) != size:
            self._remap = np.full(size, -1, dtype=np.int64)
        else:
            self._remap[:] = -1
        return self._remap

    def _hook_buffer(self, size: int) -> np.ndarray:
        """The table tick's buffer of start hooks to run (reused from tick to tick)."""
        if len(self._hooks) < size:
            self._hooks = np.empty(max(size, 16), dtype=np.int64)
        return self._hooks

    def _py_buffer(self, size: int) -> np.ndarray:
        """The table tick's buffer of agents whose behavior the registry steps."""
        if len(self._py) < size:
            self._py = np.empty(max(size, 16), dtype=np.int64)
        return self._py

    def _used_buffer(self, size: int) -> np.ndarray:
        """The table tick's "slot used this tick" flags."""
        if len(self._used) != size:
            self._used = np.zeros(size, dtype=bool)
        return self._used

    def _feature_buffer(self, width: int) -> np.ndarray:
        """The table tick's (n, width) feature matrix (row per agent)."""
        if self._X.shape[1] != width:
            self._X = np.zeros((self.ctx.n, width))
        return self._X

    def _step_node(self, node: Node, idx: np.ndarray, *, skip_manual: bool = False) -> None:
        if len(node.states) == 1 and len(idx):  # (one state: everyone is in state 0)
            by_state: list[tuple[int, np.ndarray]] = [(0, idx)]
        else:
            by_state = groups_at(node.state, idx)
        for s, sub in by_state:
            st = node.states[s]
            if st.kind == _ATOMIC:
                assert st.behavior is not None
                if st.behavior.steps:
                    st.behavior.step(self.ctx, sub, self._targets(st.targets, sub), st.args)
            elif st.kind == _CHILD:
                assert st.child is not None
                self._step_node(st.child, sub)
        fused = self._fused_draws
        for s, sub in by_state:
            model = node.models[s]
            if model is None:
                continue
            if skip_manual:
                sub = sub[~self.manual[sub]]
                if len(sub) == 0:
                    continue
            x = self._feature_matrix(node, sub)
            if fused and type(model) is TreeModel and x.shape[1] == model.n_features:
                # finite features, tree, draws, sampling and "who moves" in one compiled call
                m = len(sub)
                out = self._moves
                if len(out) < 2 * m:
                    out = self._moves = np.empty(2 * m, dtype=np.int64)
                j = _T.tree_moves(
                    x,
                    model.kinds,
                    model.feature,
                    model.threshold,
                    model.threshold2,
                    model.left,
                    model.right,
                    model.cdf,
                    self.ctx.uid,
                    sub,
                    self._tkey,
                    node.stream + s,
                    s,
                    out,
                )
                if j >= 0:  # rows out[:j], next states out[m:m + j]
                    if j:  # (copied: the buffer is the next call's)
                        self.transition(node, out[:j].copy(), out[m : m + j].copy())
                    continue
            finite_features(x)  # (other models and contexts, and toroidal values to wrap)
            nxt = next_states(model, x, self.ctx.uniform(sub, node.stream + s))
            moving = nxt != s
            if moving.any():
                self.transition(node, sub[moving], nxt[moving])

    def transition(self, node: Node, idx: np.ndarray, nxt: np.ndarray) -> None:
        """Move agents ``idx`` of ``node`` to states ``nxt`` (exit, clear flags, enter)."""
        for s, sub in groups_at(node.state, idx):
            self._exit_state(node, s, sub)
        node.done[idx] = False
        node.failed[idx] = False
        self._enter(node, idx, nxt)

    def _enter(self, node: Node, idx: np.ndarray, nxt: np.ndarray) -> None:
        node.state[idx] = nxt
        node.entered[idx] = self.ctx.tick
        for s, sub in groups(nxt, idx):
            st = node.states[s]
            if st.kind == _ATOMIC:
                assert st.behavior is not None
                st.behavior.start(self.ctx, sub, self._targets(st.targets, sub), st.args)
            elif st.kind == _CHILD:
                assert st.child is not None
                st.child.done[sub] = False
                st.child.failed[sub] = False
                self._enter(st.child, sub, np.zeros(len(sub), dtype=np.int64))
            elif st.kind in (_DONE, _FAILED):
                flag = "done" if st.kind == _DONE else "failed"
                if node.parent is not None:
                    getattr(node.parent, flag)[sub] = True
                else:
                    getattr(self, flag)[sub] = True
                # the HFA returns to Start; the raised flag stays until the parent moves on
                node.state[sub] = 0
                self._enter_start(node, sub)

    def _enter_start(self, node: Node, idx: np.ndarray) -> None:
        st = node.states[0]
        if st.kind == _ATOMIC:
            assert st.behavior is not None
            st.behavior.start(self.ctx, idx, self._targets(st.targets, idx), st.args)
        elif st.kind == _CHILD:
            assert st.child is not None
            self._enter(st.child, idx, np.zeros(len(idx), dtype=np.int64))

    def _exit_state(self, node: Node, s: int, idx: np.ndarray) -> None:
        st = node.states[s]
        if st.kind == _ATOMIC:
            assert st.behavior is not None
            st.behavior.stop(self.ctx, idx)
        elif st.kind == _CHILD:
            assert st.child is not None
            self._exit(st.child, idx)

    def _exit(self, node: Node, idx: np.ndarray) -> None:
        for s, sub in groups_at(node.state, idx):
            self._exit_state(node, s, sub)

    # -- features and targets -----------------------------------------------------------------
    def _targets(self, targets: tuple[_Bound, ...], idx: np.ndarray) -> dict[str, TargetValues]:
        out: dict[str, TargetValues] = {}
        for k, t, slot in targets:
            out[k] = self._resolve_at(slot, t, idx)
        return out

    def resolve(self, t: TargetRef, idx: np.ndarray) -> TargetValues:
        """Resolve a (ground, hier or self) target for agents ``idx``, once per agent and tick.

        Resolvers are per-agent functions of the tick's inputs (the conformance suite checks
        batch invariance), so the first resolution in a tick serves every later use.
        """
        return self._resolve_at(self._target_slot(t), t, np.asarray(idx, dtype=np.int64))

    def _resolve_at(self, slot: int, t: TargetRef, idx: np.ndarray) -> TargetValues:
        """:meth:`resolve` through the memo in ``slot``. Up to :data:`WHOLE_BATCH` agents, the
        first use in a tick resolves for every agent at once (one resolver call serves every
        state group); beyond, only the agents asked for are resolved."""
        m = self._target_memos[slot]
        n = self.ctx.n
        if m.tick != self.ctx.tick:
            if len(idx) == 0:
                return TargetValues.empty(0)
            m.tick = self.ctx.tick
            m.every = n <= WHOLE_BATCH
            if m.every:
                tv = self._resolve(t, everyone(n))
                m.pos[:] = tv.pos
                m.ident[:] = tv.ident
                m.valid[:] = tv.valid
            else:
                m.have[:] = False
        if not m.every:
            missing = idx[~m.have[idx]]
            if len(missing):
                tv = self._resolve(t, missing)
                m.pos[missing] = tv.pos
                m.ident[missing] = tv.ident
                m.valid[missing] = tv.valid
                m.have[missing] = True
        if idx is _EVERYONE.get(n):
            return TargetValues(m.pos.copy(), m.ident.copy(), m.valid.copy())
        return _take_target(m.pos, m.ident, m.valid, idx)

    def _resolve(self, t: TargetRef, idx: np.ndarray) -> TargetValues:
        if t.kind == "ground":
            return self.registry.get_target(t.name).fn(self.ctx, idx, **dict(t.args))
        if t.kind == "hier":
            return self.ctx.resolve_hier(idx, t.level, t.subpath, t.select)
        if t.kind == "self":
            return TargetValues(
                self.ctx.positions(idx), idx.astype(np.int64), np.ones(len(idx), dtype=bool)
            )
        raise TargetError(f"unbound parameter slot {t.name}")

    def features(self, node: Node, idx: np.ndarray) -> np.ndarray:
        """(len(idx), n_features) feature matrix of ``node`` for agents ``idx``."""
        x = self._feature_matrix(node, idx)
        finite_features(x)
        return x

    def _feature_matrix(self, node: Node, idx: np.ndarray) -> np.ndarray:
        """:meth:`features` before :func:`finite_features`."""
        if not node.features:
            return np.zeros((len(idx), 0))
        cols: dict[str, np.ndarray] = {}
        x = np.empty((len(idx), len(node.features)))
        for j, f in enumerate(node.features):
            cols[f.label] = x[:, j] = self._feature(f, node, idx, cols)
        return x

    def _feature(
        self, f: _Feature, node: Node | None, idx: np.ndarray, cols: Mapping[str, np.ndarray]
    ) -> np.ndarray:
        if f.builtin:
            if f.builtin == "@done":
                src = self.done if node is None else node.done
                return np.asarray(src[idx].astype(np.float64))
            if f.builtin == "@failed":
                src = self.failed if node is None else node.failed
                return np.asarray(src[idx].astype(np.float64))
            if f.builtin == "@counter":
                return np.asarray(self.ctx.counter[idx].astype(np.float64))
            if f.builtin == "@time":
                if node is None:
                    return np.zeros(len(idx))
                return np.asarray((self.ctx.tick - node.entered[idx]).astype(np.float64))
        assert f.fdef is not None
        # a feature computed from this node's other columns depends on the node: never shared
        if not self.cache_features or f.fdef.columns is not None:
            return self._compute_feature(f, idx, cols)
        return self._memo_feature(f, idx, cols)

    def _memo_feature(
        self, f: _Feature, idx: np.ndarray, cols: Mapping[str, np.ndarray]
    ) -> np.ndarray:
        """A registry feature through its per-tick memo (as targets: every agent at once up to
        :data:`WHOLE_BATCH` agents, else the agents asked for)."""
        m = self._feature_memos[f.slot]
        n = self.ctx.n
        if m.tick != self.ctx.tick:
            if len(idx) == 0:
                return np.zeros(0)
            m.tick = self.ctx.tick
            m.every = n <= WHOLE_BATCH
            if m.every:
                m.vals[:] = self._compute_feature(f, everyone(n), cols)
            else:
                m.have[:] = False
        if not m.every:
            missing = idx[~m.have[idx]]
            if len(missing):
                m.vals[missing] = self._compute_feature(f, missing, cols)
                m.have[missing] = True
        return m.vals.copy() if idx is _EVERYONE.get(n) else m.vals[idx]

    def _compute_feature(
        self, f: _Feature, idx: np.ndarray, cols: Mapping[str, np.ndarray]
    ) -> np.ndarray:
        fdef = f.fdef
        assert fdef is not None
        if fdef.passthrough:
            return np.asarray(fdef.fn(self.ctx, idx, spec=f.spec, cols=cols), np.float64)
        v = fdef.fn(self.ctx, idx, self._targets(f.targets, idx), **f.args)
        return np.asarray(v, dtype=np.float64)

    def feature_values(
        self, spec: FeatureSpec, idx: np.ndarray, *, memo: bool = False
    ) -> np.ndarray:
        """One feature, outside any HFA, for agents ``idx`` (what controllers ask of agents).

        Built-in flags read the agents' top-level flags (``@done``: the commanded behavior
        finished). ``memo``: a registry feature is computed once per agent and tick, through
        the runner's per-tick memo (for values of the tick's inputs only, such as what
        controllers read before the agents step).
        """
        f = self._loose.get(spec)
        if f is None:
            if len(self._loose) >= 1024:  # specs come from commands' report lists
                self._loose.clear()
                self._collect_slots()
            holder = HFA(name="_loose", states=(StateSpec("start"),), features=(spec,))
            f = self._loose[spec] = self._compile_feature(holder, spec, {})
        if memo and f.fdef is not None and f.fdef.columns is None:
            return self._memo_feature(f, np.asarray(idx, dtype=np.int64), {})
        return self._feature(f, None, np.asarray(idx, dtype=np.int64), {})

    # -- introspection ------------------------------------------------------------------------
    def stack(self, i: int) -> list[str]:
        """Agent ``i``'s behavior stack, top level first (behavior names and state names)."""
        r = int(self.root_of[i])
        if r < 0:
            return []
        out: list[str] = []
        node: Node | None = self.roots[r]
        out.append(self.roots[r].hfa.name)
        while node is not None:
            st = node.states[int(node.state[i])]
            out.append(st.name)
            node = st.child
        return out

    def current_behavior(self, idx: np.ndarray) -> list[str]:
        """Name of the top-level behavior each agent of ``idx`` runs ("" if idle)."""
        return ["" if r < 0 else self.roots[r].hfa.name for r in self.root_of[idx]]

    def state_of(self, i: int) -> tuple[Node, int] | None:
        """The top-level node and its current state index for agent ``i``."""
        r = int(self.root_of[i])
        if r < 0:
            return None
        node = self.roots[r]
        return node, int(node.state[i])

    def describe(self) -> dict[str, Any]:
        """Compiled roots and how many agents run each."""
        counts = np.bincount(self.root_of[self.root_of >= 0], minlength=len(self.roots))
        return {
            "roots": [
                {"behavior": n.hfa.name, "path": n.path, "agents": int(c)}
                for n, c in zip(self.roots, counts)
            ]
        }
