"""The table tick: a runner's compiled roots as flat arrays, stepped a few calls per tick.

:class:`~swarm_agent.engine.Runner` interprets its compiled nodes: per node and state group, a
registry call per behavior and feature, a target memo lookup per bound target, a tree call per
transition. For a batch of hundreds of agents that is hundreds of Python-level calls a tick. The
table tick does the same tick for every agent of the runner at once:

1. **Tables.** Each compiled root that qualifies (below) becomes rows of flat arrays: per state
   its kind, the domain's *row op* for its behavior and start hook, its target slots and scalar
   argument(s), its model; per root its feature ops, slots and arguments; and the fitted trees
   packed into three arrays (:func:`pack_trees`; the tree model is plain arrays already).
2. **Per-agent state as arrays**: the top-level nodes of a runner share one state / entry tick
   / flag array (an agent runs one root at a time), so the tick reads ``state[a]`` directly.
3. **The domain's vocabulary as row functions**, registered by name in a :class:`Rows`
   (``swarm_agent/domains/mining/rows.py``): a behavior, feature or start hook whose registered
   function has a row op runs inside the domain's row kernels, one call for every agent.
4. **One transition kernel** (:func:`swarm_agent.tables_kernels.transitions`) for every agent:
   built-in features, tree leaf, counter-based draw, sampling, flags, entry, hooks.

A tick is then: the targets the current states use resolved once (the runner's memos, every
agent at once), the domain's step kernel, the registry's own step for states whose behavior has
no row op (the open path: a user's Python behavior, or one the domain has no row for, e.g.
mining's circle behaviors), the domain's facing pass (:func:`swarm_agent.libm.arctan2`, as the
registry functions use it), the feature kernel,
the transition kernel and the start hooks.

Which roots qualify: top-level HFAs without child HFAs, whose features are built-in or have row
ops (non-toroidal), whose models are tree models of the node's width, and whose behaviors have
no exit hooks and no start hooks without a row op. Any other root runs through the interpreter
as before, in the same tick (per-root fallback), so the compiled vocabulary is an acceleration,
never a closed set. Results are bit-identical to the interpreter's (tests/swarm_agent/
test_tables.py compares them tick by tick on both kernel paths).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_agent import accel
from swarm_agent.learning.tree import TreeModel
from swarm_agent.registry import AtomicBehavior, FunctionBehavior
from swarm_agent.targets import TargetRef

if TYPE_CHECKING:
    from swarm_agent.engine import Node, Runner
    from swarm_agent.learning.model import Model

__all__ = ["Rows", "Tables", "TreePool", "pack_trees", "rows_for"]

_TK = accel.KernelSet("swarm_agent.tables_kernels")

_ATOMIC, _CHILD, _IDLE, _DONE, _FAILED = range(5)
_BUILTIN_OPS = {"@done": -1, "@failed": -2, "@counter": -3, "@time": -4}
_TOR = 2
#: behavior op of a state the domain's step kernel skips: no behavior, or one the registry runs
NO_STEP = -1
PY_STEP = -2


@dataclass
class Rows:
    """A domain's vocabulary as row ops: which registered functions the domain's row kernels
    implement, and how to run them.

    Ops are keyed by the registered *function* (``FunctionBehavior``'s step / start function,
    ``FeatureDef.fn``), never by name alone: a registry layered over the domain that registers
    its own ``GoTo`` gets the registry path for it.

    Attributes:
        name: the vocabulary's name (messages).
        behaviors: step function -> (op, how its scalar argument is read: (arg name, default)).
        hooks: start function -> op.
        features: feature function -> (op, (arg name, default) or None, implicit target or None).
        step: ``step(ctx, agents, tables, tp, ti, tv)`` runs the row behaviors of every agent
            on the tables, and their facing; ``agents`` is (root_of, root_ok, root_base, state,
            remap): agent ``a`` is in global state ``root_base[root_of[a]] + state[a]`` when
            ``root_ok[root_of[a]]``, and target slot ``s`` is row ``remap[s]`` of the stacked
            targets ``tp`` / ``ti`` / ``tv`` ((rows, n, 2), (rows, n), (rows, n)).
        features_fn: ``features_fn(ctx, agents, tables, tp, ti, tv, X)`` fills the row
            features' columns of X (n, width) for the agents whose state has a model.
        hooks_fn: ``hooks_fn(ctx, agents, ops)`` runs start hooks.
    """

    name: str
    step: Callable[..., None]
    features_fn: Callable[..., None]
    hooks_fn: Callable[..., None]
    behaviors: dict[Callable[..., Any], tuple[int, tuple[str, float] | None, int]] = field(
        default_factory=dict
    )
    hooks: dict[Callable[..., Any], int] = field(default_factory=dict)
    features: dict[Callable[..., Any], tuple[int, tuple[str, float] | None, Any]] = field(
        default_factory=dict
    )
    #: step function -> how a behavior's second scalar argument is read (``Tables.st_arg2``)
    args2: dict[Callable[..., Any], tuple[str, float]] = field(default_factory=dict)

    def behavior(
        self,
        fn: Callable[..., Any],
        op: int,
        arg: tuple[str, float] | None = None,
        targets: int = 1,
        *,
        arg2: tuple[str, float] | None = None,
    ) -> None:
        """Register the row op of the behavior whose step function is ``fn`` (``arg2``: a
        second scalar argument, read into ``Tables.st_arg2``)."""
        self.behaviors[fn] = (op, arg, targets)
        if arg2 is not None:
            self.args2[fn] = arg2

    def hook(self, fn: Callable[..., Any], op: int) -> None:
        """Register the row op of a start function."""
        self.hooks[fn] = op

    def feature(
        self,
        fn: Callable[..., Any],
        op: int,
        arg: tuple[str, float] | None = None,
        implicit: tuple[TargetRef, Callable[..., Any]] | None = None,
    ) -> None:
        """Register the row op of the feature computed by ``fn`` (``implicit``: a ground
        target the feature resolves itself, and the resolver it calls; the table tick resolves
        it through the runner's memo where the runner's registry has that resolver under that
        name)."""
        self.features[fn] = (op, arg, implicit)


_VOCABULARIES: list[Rows] = []


def register(rows: Rows) -> Rows:
    """Make ``rows`` available to every runner whose registry uses its functions."""
    _VOCABULARIES.append(rows)
    return rows


def rows_for(registry: Any) -> Rows | None:
    """The row vocabulary serving ``registry`` (the first registered one any of whose
    behaviors it uses), or None: every root then runs through the interpreter."""
    fns = set()
    for name in registry.behavior_names():
        b = registry.get_behavior(name)
        if isinstance(b, FunctionBehavior):
            fns.add(b._step)
    for v in _VOCABULARIES:
        if fns & set(v.behaviors):
            return v
    return None


def _step_fn(b: AtomicBehavior[Any]) -> Callable[..., Any] | None:
    return b._step if type(b) is FunctionBehavior else None


def _has_exit(b: AtomicBehavior[Any]) -> bool:
    if type(b) is FunctionBehavior:
        return b._stop is not None
    return type(b).stop is not AtomicBehavior.stop


class Tables:
    """The compiled roots of one runner as flat arrays (see the module doc).

    Built from the runner's roots; ``root_ok[r]`` says whether root ``r`` runs on the tables.
    Global state ``g = root_base[r] + s`` indexes the state arrays.
    """

    #: (root, its models list) of each root the tables were built from (set by the runner,
    #: which rebuilds them when a root or its models list is replaced)
    built_from: list[tuple[Node, list[Model | None]]]

    def __init__(self, runner: Runner, rows: Rows) -> None:
        self.rows = rows
        nr = len(runner.roots)
        self.root_ok = np.zeros(nr, dtype=bool)
        self.root_base = np.zeros(nr, dtype=np.int64)
        self.root_stream = np.zeros(nr, dtype=np.int64)
        self.f_base = np.zeros(nr, dtype=np.int64)
        self.f_count = np.zeros(nr, dtype=np.int64)
        st_kind: list[int] = []
        st_bop: list[int] = []
        st_hook: list[int] = []
        st_t: list[tuple[int, int]] = []
        st_arg: list[float] = []
        st_arg2: list[float] = []
        st_model: list[int] = []
        st_root: list[int] = []
        #: per global state: the interpreter's state object (registry steps)
        self.state_obj: list[Any] = []
        f_op: list[int] = []
        f_slot: list[int] = []
        f_arg: list[float] = []
        self.root_fslots: list[tuple[tuple[int, TargetRef], ...]] = []
        trees: list[TreeModel] = []
        for r, node in enumerate(runner.roots):
            plan = self._plan(runner, node, len(trees))
            self.root_base[r] = len(st_kind)
            self.f_base[r] = len(f_op)
            self.root_stream[r] = node.stream
            if plan is None:
                self.root_fslots.append(())
                continue
            states, feats, fslots, models = plan
            self.root_ok[r] = True
            for st, (kind, bop, hook, t, arg, model, arg2) in zip(node.states, states):
                st_arg2.append(arg2)
                st_kind.append(kind)
                st_bop.append(bop)
                st_hook.append(hook)
                st_t.append(t)
                st_arg.append(arg)
                st_model.append(model)
                st_root.append(r)
                self.state_obj.append(st)
            self.f_count[r] = len(feats)
            for op, slot, arg in feats:
                f_op.append(op)
                f_slot.append(slot)
                f_arg.append(arg)
            self.root_fslots.append(fslots)
            trees.extend(models)
        self.st_kind = np.array(st_kind, dtype=np.int64)
        self.st_bop = np.array(st_bop, dtype=np.int64)
        self.st_hook = np.array(st_hook, dtype=np.int64)
        self.st_t = np.array(st_t, dtype=np.int64).reshape(-1, 2)
        self.st_arg = np.array(st_arg, dtype=np.float64)
        self.st_arg2 = np.array(st_arg2, dtype=np.float64)
        self.st_model = np.array(st_model, dtype=np.int64)
        self.st_root = np.array(st_root, dtype=np.int64)
        self.f_op = np.array(f_op, dtype=np.int64)
        self.f_slot = np.array(f_slot, dtype=np.int64)
        self.f_arg = np.array(f_arg, dtype=np.float64)
        self.f_width = int(self.f_count.max()) if nr else 0
        self.all_ok = bool(self.root_ok.all())
        self.any_model = bool((self.st_model >= 0).any())
        #: slot -> target, for every slot the tables read
        self.slot_ref: dict[int, TargetRef] = {}
        width = max([len(f) for f in self.root_fslots] + [1])
        self.root_fslots_arr = np.full((nr, width), -1, dtype=np.int64)
        for r, fs in enumerate(self.root_fslots):
            for q, (slot, t) in enumerate(fs):
                self.root_fslots_arr[r, q] = slot
                self.slot_ref[slot] = t
        for g, st in enumerate(self.state_obj):
            for _, t, slot in st.targets if self.st_bop[g] >= 0 else ():
                self.slot_ref[slot] = t
        #: the transition kernel's tables packed (per root: first feature row, feature count,
        #: first global state, stream; per state: model, kind, start hook; the trees)
        self.rt = np.stack([self.f_base, self.f_count, self.root_base, self.root_stream], 1)
        self.stt = np.stack([self.st_model, self.st_kind, self.st_hook], 1).reshape(-1, 3)
        self.pool = pack_trees(trees)

    def _plan(self, runner: Runner, node: Node, tree0: int) -> Any:
        """Node ``node``'s rows, or None when it must run through the interpreter."""
        rows = self.rows
        if not runner._fused_draws:
            return None
        feats = []
        fslots: list[tuple[int, TargetRef]] = []
        for f in node.features:
            if f.builtin:
                if f.builtin not in _BUILTIN_OPS:
                    return None
                feats.append((_BUILTIN_OPS[f.builtin], -1, 0.0))
                continue
            assert f.fdef is not None
            got = rows.features.get(f.fdef.fn)
            if got is None or f.fdef.kind == _TOR or f.fdef.passthrough:
                return None
            op, arg, implicit = got
            slot = -1
            if implicit is not None:
                ref, fn = implicit
                if f.targets or runner.registry.get_target(ref.name).fn is not fn:
                    return None
                slot = runner._target_slot(ref)
                fslots.append((slot, ref))
            elif f.targets:
                if len(f.targets) != 1:
                    return None
                _, t, slot = f.targets[0]
                fslots.append((slot, t))
            a = 0.0 if arg is None else _scalar(f.args.get(arg[0], arg[1]))
            if a is None:
                return None
            feats.append((op, slot, a))
        states = []
        models: list[TreeModel] = []
        for i, st in enumerate(node.states):
            model = node.models[i]
            mi = -1
            if model is not None:
                if type(model) is not TreeModel or model.n_features != len(node.features):
                    return None
                if np.any(np.asarray(model.kinds) == _TOR):
                    return None
                mi = tree0 + len(models)
                models.append(model)
            if st.kind == _CHILD:
                return None
            if st.kind != _ATOMIC:
                states.append((st.kind, NO_STEP, -1, (-1, -1), 0.0, mi, 0.0))
                continue
            b = st.behavior
            assert b is not None
            if _has_exit(b):
                return None
            hook = -1
            if type(b) is FunctionBehavior and b._start is not None:
                if b._start not in rows.hooks:
                    return None
                hook = rows.hooks[b._start]
            elif type(b) is not FunctionBehavior and type(b).start is not AtomicBehavior.start:
                return None
            fn = _step_fn(b)
            got = rows.behaviors.get(fn) if fn is not None else None
            if not b.steps:
                states.append((_ATOMIC, NO_STEP, hook, (-1, -1), 0.0, mi, 0.0))
                continue
            if got is None:
                states.append((_ATOMIC, PY_STEP, hook, (-1, -1), 0.0, mi, 0.0))
                continue
            op, arg, _ = got
            names = [k for k, _, _ in st.targets]
            order = {k: s for k, _, s in st.targets}
            tslots = [order[p] for p in b.params] + [-1, -1]
            a = 0.0 if arg is None else _scalar(st.args.get(arg[0], arg[1]))
            arg2 = rows.args2.get(fn)  # type: ignore[arg-type]
            a2 = 0.0 if arg2 is None else _scalar(st.args.get(arg2[0], arg2[1]))
            if a is None or a2 is None or len(names) > 2:
                return None
            states.append((_ATOMIC, op, hook, (tslots[0], tslots[1]), a, mi, a2))
        return states, feats, tuple(fslots), models


@dataclass(frozen=True)
class TreePool:
    """Fitted trees packed into three arrays (what a kernel reads in three arguments rather
    than eleven): ``ti`` (int64) holds each tree's kinds, feature, left and right arrays, ``tf``
    (float64) its threshold, threshold2 and cumulative-probability rows, and ``th`` (m, 8) per
    tree the offsets of those seven arrays and its class count (see
    :func:`swarm_agent.tables_kernels.tree_next`)."""

    ti: np.ndarray
    tf: np.ndarray
    th: np.ndarray


def pack_trees(trees: list[TreeModel]) -> TreePool:
    """The :class:`TreePool` of ``trees`` (tree ``i`` is row ``i`` of ``th``)."""
    ti: list[np.ndarray] = []
    tf: list[np.ndarray] = []
    th = np.zeros((len(trees), 8), dtype=np.int64)
    ni = nf = 0
    for i, t in enumerate(trees):
        for j, a in enumerate((t.kinds, t.feature, t.left, t.right)):
            a = np.asarray(a, dtype=np.int64).reshape(-1)
            th[i, j] = ni
            ti.append(a)
            ni += len(a)
        for j, a in enumerate((t.threshold, t.threshold2, t.cdf)):
            a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
            th[i, 4 + j] = nf
            tf.append(a)
            nf += len(a)
        th[i, 7] = t.cdf.shape[1]
    return TreePool(
        np.concatenate(ti) if ti else np.zeros(1, dtype=np.int64),
        np.concatenate(tf) if tf else np.zeros(1),
        th,
    )


def _scalar(v: Any) -> float | None:
    """A behavior's or feature's numeric argument as the registry function reads it
    (``float(v)``), or None when it is not a number (the interpreter then raises)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v)


def tick(runner: Runner, tables: Tables) -> None:
    """One tick of every agent of ``runner`` (see the module doc)."""
    ctx = runner.ctx
    rows = tables.rows
    root_of = runner.root_of
    top = runner._top
    if not tables.all_ok:  # the interpreter's roots (disjoint agents: the order is immaterial)
        from swarm_agent.engine import groups_at

        on = root_of >= 0
        rest = np.flatnonzero(on & ~tables.root_ok[np.where(on, root_of, 0)])
        for r, sub in groups_at(root_of, rest):
            runner._step_node(runner.roots[r], sub)
    agents: tuple[np.ndarray, ...] = (root_of, tables.root_ok, tables.root_base, top.state)
    used = runner._used_buffer(len(runner._target_memos))
    py = runner._py_buffer(2 * ctx.n)
    plan = (tables.st_bop, tables.st_model, tables.st_t, tables.root_fslots_arr, used, py)
    npy = _TK.plan(*agents, *plan)
    # the targets the current states' steps and features use, once for every agent
    slots = np.flatnonzero(used)
    tp, ti, tv = runner._target_arrays([(int(s), tables.slot_ref[int(s)]) for s in slots])
    remap = runner._remap_buffer(len(used))  # slot -> its row of the stacked targets
    remap[slots] = np.arange(len(slots))
    agents = (*agents, remap)
    rows.step(ctx, agents, tables, tp, ti, tv)
    if npy:  # behaviors without a row op: the registry's own step, per state group
        from swarm_agent.engine import groups

        pairs = py[: 2 * npy].reshape(-1, 2)
        for g, sub in groups(pairs[:, 1].copy(), pairs[:, 0].copy()):
            st = tables.state_obj[g]
            st.behavior.step(ctx, sub, runner._targets(st.targets, sub), st.args)
    if not tables.any_model:
        return
    X = runner._feature_buffer(max(tables.f_width, 1))
    rows.features_fn(ctx, agents, tables, tp, ti, tv, X)
    hooks = runner._hook_buffer(2 * ctx.n)
    nh = _TK.transitions(
        tables.root_ok,
        X,
        tables.rt,
        tables.stt,
        tables.f_op,
        root_of,
        tables.pool.ti,
        tables.pool.tf,
        tables.pool.th,
        ctx.uid,
        runner._tkey,
        ctx.tick,
        ctx.counter,
        top.state,
        top.entered,
        top.done,
        top.failed,
        runner.done,
        runner.failed,
        hooks,
    )
    if nh:
        h = hooks[:nh].reshape(-1, 2)
        rows.hooks_fn(ctx, h[:, 0].copy(), tables.st_hook[h[:, 1]])
