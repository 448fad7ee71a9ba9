"""The table tick of controllers: one controller type's roots as flat arrays, one kernel call
per root and tick.

A controller runner (:mod:`controller_host.controllers`) interprets its compiled roots like any
:class:`~swarm_agent.engine.Runner`: per root and state group a feature matrix built feature by
feature (a registry call per group feature, a composite through a dict of columns), a tree call,
a transition. With ~40 controllers of 5 types that was ~1,700 Python-level calls a tick, the
largest part of the decision layer. Here each root of the runner becomes rows of small arrays:

* per root: its first global state, first feature row, feature count, random stream;
* per state: its kind and model (the fitted trees pooled with :func:`swarm_agent.tables.
  pack_trees`);
* per feature: a built-in (``@done``, ``@failed``, ``@counter``, ``@time``, read from the
  runner's state arrays), a *memoised* feature (a group feature, ``GroupSize``, or any registry
  feature without columns: the runner's per-tick memo of it, which the interpreter fills for
  every controller on first use in a tick) or a *composite* (an aggregator over earlier
  columns by label, computed in the kernel from the raw columns).

A tick of a controller type is then, per root that a controller runs in a state with a model:
the root's memo slots filled where they are not yet this tick (the interpreter's own
``_memo_feature``: one group-feature call per slot, the aggregate itself a kernel), one
:func:`~controller_host.controller_tables_kernels.root_pass` (features, finite values, tree
leaf, counter-based draw, transition for every controller of the root), and the start hooks of
the controllers that moved (a joint behavior's commands to its subordinates: Python, rare), in
the interpreter's order (old state, new state, row). A parent's group feature over these
controllers' columns (``ControllerRunnerSource``) reads them through the same kernel
(:func:`column`).

Results are bit-identical to the interpreter's, including when each memo is filled: a slot is
filled at the first use of any root containing it, before that root's transitions, as in
``Runner._step_node``, and a parent's read fills the slots of the roots its members run.
Roots the tables cannot express (a child HFA, a behavior that steps or has an exit hook, a
feature with columns other than ``Composite`` or a passthrough feature other than ``Group``, a
model that is not a tree of the node's width or has toroidal features) run through the
interpreter in the same tick, in root order (the documented slower path): the compiled
vocabulary is an acceleration, never a closed set. tests/controller_host/test_controller_tables.py
compares both tick by tick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np

from controller_host import controllers as cc
from swarm_agent import accel, rng, tables
from swarm_agent.engine import everyone, groups, groups_at
from swarm_agent.learning.tree import TreeModel
from swarm_agent.registry import AtomicBehavior

if TYPE_CHECKING:
    from swarm_agent.engine import Node, Runner
    from swarm_agent.engine.nodes import _Feature
    from swarm_agent.learning.model import Model

__all__ = ["ControllerTables", "column", "tick", "usable"]

_K = accel.KernelSet("controller_host.controller_tables_kernels")

_ATOMIC, _CHILD, _IDLE, _DONE, _FAILED = range(5)
_BUILTIN_OPS = {"@done": -1, "@failed": -2, "@counter": -3, "@time": -4}
_TOR = 2
F_MEMO, F_COMPOSITE = 0, 1
#: beyond this many controllers of one type the interpreter resolves memos per asked row
#: (``engine.runner.WHOLE_BATCH``); the tables assume every memo fill covers everyone
_WHOLE_BATCH = 2048


class ControllerTables:
    """The compiled roots of one controller runner as flat arrays (see the module doc).

    ``root_ok[r]``: root ``r`` runs on the tables; ``labels[r]``: its column of each label (the
    first with that label, as a parent reads it).
    """

    def __init__(self, runner: Runner) -> None:
        roots = runner.roots
        nr = len(roots)
        self.built_from: list[tuple[Node, list[Model | None]]] = [(n, n.models) for n in roots]
        self.root_ok = np.zeros(nr, dtype=bool)
        #: per root, its node's unit (-1: the interpreter runs it); a unit is a root or a child
        #: HFA below one, with its own rows of ``ri`` / ``si`` / ``fi`` and its own memo list
        self.root_unit = np.full(nr, -1, dtype=np.int64)
        self.unit_of: dict[int, int] = {}  # id(node) -> unit
        self.has_child: list[bool] = []
        ri: list[tuple[int, int, int, int]] = []
        si: list[tuple[int, int]] = []
        fi: list[tuple[int, int, int, int, int]] = []
        fd: list[int] = []
        trees: list[TreeModel] = []
        #: per unit, its memoised features (in column order) and how each is filled
        self.memo: list[list[tuple[_Feature, Any]]] = []
        self.labels: list[dict[str, int]] = []
        for r, root in enumerate(roots):
            self.labels.append({})
            plans: list[tuple[Node, Any]] = []
            for node in root.walk():
                plan = _plan(runner, node, len(fd) + sum(len(p[2]) for _, p in plans))
                if plan is None:
                    break
                plans.append((node, plan))
            else:
                self.root_ok[r] = True
                self.root_unit[r] = len(ri)
                for node, (states, feats, deps, memo) in plans:
                    self.unit_of[id(node)] = len(ri)
                    self.has_child.append(any(st.kind == _CHILD for st in node.states))
                    ri.append((len(si), len(fi), len(feats), node.stream))
                    for kind, model in states:
                        si.append((kind, -1 if model is None else len(trees)))
                        if model is not None:
                            trees.append(model)
                    fi.extend((op, memo[x].slot if op == F_MEMO else x, *y) for op, x, *y in feats)
                    fd.extend(deps)
                    self.memo.append([(f, _how(runner, f)) for f in memo])
                for j, f in enumerate(root.features):
                    self.labels[r].setdefault(f.label, j)
        self.ri = np.array(ri, dtype=np.int64).reshape(-1, 4)
        self._members = _cctx(runner)._rows
        self._views(runner)
        self.si = np.array(si, dtype=np.int64).reshape(-1, 2)
        self.fi = np.array(fi, dtype=np.int64).reshape(-1, 5)
        self.fd = np.array([*fd, 0], dtype=np.int64)
        self.pool = tables.pack_trees(trees)
        n = runner.ctx.n
        width = int(self.ri[:, 2].max()) if len(ri) else 0
        self.X = np.zeros((n, max(width, 1)))
        self.mv = np.empty(3 * max(n, 1), dtype=np.int64)

    def _views(self, runner: Runner) -> None:
        """One (slots, n) array ``V`` holding the per-tick memo of every feature slot the
        roots read: each memo's values become a row of it (its current values kept), so the
        kernel reads every memoised column from one argument. The engine only ever writes a
        memo's values in place, so the memo and the row stay one array."""
        memos = runner._feature_memos
        n = runner.ctx.n
        self.V = np.zeros((max(len(memos), 1), n))
        for slot, m in enumerate(memos):
            self.V[slot] = m.vals
            m.vals = self.V[slot]

    def current(self, runner: Runner) -> bool:
        """Whether these tables were built from the runner's current roots, models, memo
        slots and group membership."""
        roots = runner.roots
        b = self.built_from
        memos = runner._feature_memos
        return (
            len(b) == len(roots)
            and all(x is node and m is node.models for (x, m), node in zip(b, roots))
            and self._members is _cctx(runner)._rows
            and len(memos) <= len(self.V)
            and (not memos or memos[-1].vals.base is self.V)
        )


def _cctx(runner: Runner) -> cc.ControllerContext:
    """The controller runner's context (its type, for the checker)."""
    return cast(cc.ControllerContext, runner.ctx)


def _plan(runner: Runner, node: Node, d0: int) -> Any:
    """Root ``node``'s rows (states, features, composite dependencies, memoised features), or
    None when it runs through the interpreter."""
    if not runner._fused_draws or not runner.cache_features:
        return None
    states: list[tuple[int, TreeModel | None]] = []
    for i, st in enumerate(node.states):
        model = node.models[i]
        if model is not None:
            if type(model) is not TreeModel or model.n_features != len(node.features):
                return None
            if np.any(np.asarray(model.kinds) == _TOR):
                return None
        if st.kind == _ATOMIC:
            b = st.behavior
            assert b is not None
            if b.steps or tables._has_exit(b):
                return None
        states.append((st.kind, model if isinstance(model, TreeModel) else None))
    feats: list[tuple[int, int, int, int, int]] = []
    deps: list[int] = []
    memo: list[_Feature] = []
    cols: dict[str, int] = {}  # label -> its latest column so far (the interpreter's cols)
    for j, f in enumerate(node.features):
        if f.builtin:
            if f.builtin not in _BUILTIN_OPS:
                return None
            feats.append((_BUILTIN_OPS[f.builtin], 0, 0, 0, 0))
        else:
            fdef = f.fdef
            assert fdef is not None
            if fdef.fn is cc._composite_feature:
                labels, agg = cc._composite_args(f.spec)
                if not labels or agg not in cc._AGG_CODE or any(lb not in cols for lb in labels):
                    return None  # (the interpreter raises the error)
                feats.append((F_COMPOSITE, 0, cc._AGG_CODE[agg], d0 + len(deps), len(labels)))
                deps.extend(cols[lb] for lb in labels)
            elif fdef.columns is None and (not fdef.passthrough or fdef.fn is cc._group_feature):
                feats.append((F_MEMO, len(memo), 0, 0, 0))
                memo.append(f)
            else:
                return None
        cols[f.label] = j
    return states, feats, deps, memo


def usable(runner: Runner) -> bool:
    """Whether the runner's tick may run on the tables: draws the compiled transition can make,
    nobody under manual control (training holds a controller), memos that cover everyone."""
    return (
        runner._fused_draws
        and runner.cache_features
        and runner.ctx.n <= _WHOLE_BATCH
        and not runner.manual.any()
    )


def _how(runner: Runner, f: _Feature) -> Any:
    """How the tables fill memoised feature ``f``: ``(members' runner, sub-feature or
    flag name, member rows, their controller, aggregator code)`` for a group feature over
    agent rows of a runner whose memo covers everyone (a registry feature without columns, or
    ``@done`` / ``@failed``), else None (the interpreter's ``_memo_feature``)."""
    from controller_host.hierarchy_runtime import AgentRunnerSource

    if f.fdef is None or f.fdef.fn is not cc._group_feature:
        return None
    g, agg, sub = cc._group_args(f.spec)
    ctx = _cctx(runner)
    if not 0 <= g < len(ctx.sources) or type(ctx.sources[g]) is not AgentRunnerSource:
        return None
    src = ctx.sources[g].runner  # type: ignore[attr-defined]
    if src.ctx.n > _WHOLE_BATCH or agg not in cc._AGG_CODE:
        return None
    if sub.name in ("@done", "@failed"):
        what: Any = sub.name
    elif sub.name.startswith("@") or sub.name not in src.registry.feature_names():
        return None
    elif src.registry.get_feature(sub.name).columns is not None:
        return None
    else:
        what = sub
    rows, seg = ctx._member_rows(everyone(ctx.n), g)
    return src, what, rows, seg, cc._AGG_CODE[agg]


def _fill(runner: Runner, t: ControllerTables, u: int) -> None:
    """Unit ``u``'s memoised features, filled where they are not yet this tick (for every
    controller, as the interpreter's first use fills them). A group feature over agents: the
    members' values from their runner (its own per-tick memo, or its flags) and the aggregate
    straight into the memo, as ``_memo_feature`` / ``Group`` / ``AgentRunnerSource`` compute
    them."""
    memos = runner._feature_memos
    now = runner.ctx.tick
    for f, how in t.memo[u]:
        m = memos[f.slot]
        if m.tick == now:
            continue
        if how is None:
            runner._memo_feature(f, everyone(runner.ctx.n), {})
            continue
        src, what, rows, seg, code = how
        m.tick = now
        m.every = True
        if what == "@done":
            vals = src.done[rows].astype(np.float64)
        elif what == "@failed":
            vals = src.failed[rows].astype(np.float64)
        else:
            vals = src.feature_values(what, everyone(src.ctx.n), memo=True)[rows]
        cc._K.aggregate(vals, seg, code, m.vals)


def _pass(
    runner: Runner,
    t: ControllerTables,
    u: int,
    node: Node,
    sel: np.ndarray,
    key: int,
    step: bool,
) -> int:
    """The kernel on unit ``u`` (node ``node``) for the controllers with ``sel == key``."""
    up = node.parent
    p = t.pool
    return int(
        _K.root_pass(
            step,
            u,
            key,
            t.ri,
            t.si,
            t.fi,
            t.fd,
            t.V,
            p.ti,
            p.tf,
            p.th,
            sel,
            node.state,
            node.entered,
            node.done,
            node.failed,
            runner.done if up is None else up.done,
            runner.failed if up is None else up.failed,
            runner.ctx.counter,
            runner.ctx.uid,
            runner.ctx.tick,
            runner._tkey,
            t.X,
            t.mv,
        )
    )


def tick(runner: Runner, t: ControllerTables) -> None:
    """One tick of every controller of ``runner`` (what ``runner.step()`` does; see the
    module doc). The caller checked :func:`usable` and that ``t`` is current."""
    ctx = runner.ctx
    runner._tkey = np.uint64(rng.tick_key(ctx.seed, ctx.tick))
    for r, sub in groups_at(runner.root_of, everyone(ctx.n)):
        if r < 0:
            continue
        node = runner.roots[r]
        if not t.root_ok[r]:
            runner._step_node(node, sub)
            continue
        _step_unit(runner, t, int(t.root_unit[r]), node, sub, runner.root_of, r)


def _step_unit(
    runner: Runner,
    t: ControllerTables,
    u: int,
    node: Node,
    sub: np.ndarray,
    sel: np.ndarray,
    key: int,
) -> None:
    """``Runner._step_node`` on the tables: the child HFAs of the controllers ``sub`` first
    (per state, in state order), then this node's features, transitions and hooks."""
    base = t.ri[u, 0]
    if t.has_child[u]:
        for s, ssub in groups_at(node.state, sub):
            child = node.states[s].child
            if child is not None:
                csel = np.full(len(sel), -1, dtype=np.int64)
                csel[ssub] = 0
                _step_unit(runner, t, t.unit_of[id(child)], child, ssub, csel, 0)
    if not (t.si[base + node.state[sub], 1] >= 0).any():
        return  # nobody in a state with a model: no features, no transition
    _fill(runner, t, u)
    nm = _pass(runner, t, u, node, sel, key, True)
    if nm:
        _hooks(runner, node, t, base, t.mv[: 3 * nm].reshape(-1, 3).copy())


def _hooks(runner: Runner, node: Node, t: ControllerTables, base: int, mv: np.ndarray) -> None:
    """What entering the drawn states does beyond the kernel's state, entry tick and flags
    (``Runner._enter``: start hooks, a child HFA entered at its Start, Start's hook after Done
    / Failed) for the moves ``mv`` (controller, old state, drawn state), in the interpreter's
    order: by old state (its state groups), drawn state (``_enter``'s groups), then row."""
    ctx = runner.ctx
    mv = mv[np.lexsort((mv[:, 0], mv[:, 2], mv[:, 1]))]
    keys = mv[:, 1:]
    cut = np.flatnonzero((keys[1:] != keys[:-1]).any(axis=1)) + 1
    for seg in np.split(np.arange(len(mv)), cut):
        c = int(mv[seg[0], 2])
        sub = mv[seg, 0].copy()
        st = node.states[c]
        if st.kind in (_DONE, _FAILED):
            runner._enter_start(node, sub)  # the HFA returned to Start
        elif st.kind == _CHILD:
            assert st.child is not None
            st.child.done[sub] = False
            st.child.failed[sub] = False
            runner._enter(st.child, sub, np.zeros(len(sub), dtype=np.int64))
        elif st.kind == _ATOMIC:
            b = st.behavior
            assert b is not None
            if type(b).start is not AtomicBehavior.start:
                b.start(ctx, sub, runner._targets(st.targets, sub), st.args)


def column(runner: Runner, t: ControllerTables, r: int, col: int, rows: np.ndarray) -> np.ndarray:
    """Column ``col`` of root ``r``'s finite feature matrix for controllers ``rows`` (which run
    it), as ``runner.features(node, rows)[:, col]`` gives it: the root's memo slots filled
    first where they are not yet this tick."""
    u = int(t.root_unit[r])
    _fill(runner, t, u)
    _pass(runner, t, u, runner.roots[r], runner.root_of, r, False)
    return t.X[rows, col]


def root_groups(runner: Runner, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(root, positions in ``rows``) of the controllers ``rows`` (the interpreter's order)."""
    return groups(runner.root_of[rows], np.arange(len(rows)))
