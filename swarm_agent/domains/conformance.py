"""A conformance suite any domain runs against itself (PettingZoo ``api_test`` style).

``check_domain(registry, make_context)`` exercises every ground target, feature and atomic
behavior of a registry on seeded random contexts and raises :class:`ConformanceError` naming the
part and the rule it broke:

* shapes and dtypes: targets give ``(k, 2)`` float positions, ``(k,)`` int ids and bool flags;
  features give ``(k,)`` float64; everything works for an empty batch;
* values: valid targets have finite positions and invalid ones ident -1; features are finite
  (NaN only for names in ``allow_nan``), toroidal ones in [-pi, pi), categorical ones small
  integers; behaviors write no infinities, and NaN only into arrays that start with NaN;
* batch invariance: running a batch of n agents equals running each agent alone and any subset;
* determinism: the same seed gives the same results on a fresh context;
* locality: a behavior changes per-agent state only in the rows of ``idx``; a feature or target
  resolver changes nothing.

``make_context(n, seed)`` must build the same context for the same arguments. The per-agent
state compared is every array attribute of the context with first dimension n, and those of its
dataclass attributes (e.g. ``act.vel``); pass ``snapshot`` to choose otherwise.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

import numpy as np

from swarm_agent.context import BatchContext
from swarm_agent.learning.model import FeatureKind
from swarm_agent.registry import AtomicBehavior, Registry, Targets
from swarm_agent.targets import Scalar, TargetValues

__all__ = ["ConformanceError", "ConformanceReport", "check_domain", "default_snapshot"]

ArgSets = Mapping[str, Sequence[Mapping[str, Scalar]]]
Snapshot = dict[str, np.ndarray]
Args = dict[str, Scalar]
#: ``bind(ctx, idx)``: the target values a behavior or feature is called with
Bind = Callable[[BatchContext, np.ndarray], Targets]
_MAX_CATEGORIES = 64


class ConformanceError(AssertionError):
    """A registry part broke a conformance rule; the message names the part and the rule."""


@dataclass(frozen=True, slots=True)
class ConformanceReport:
    """How much was checked (so a test can assert the suite saw the whole registry)."""

    targets: int
    features: int
    behaviors: int
    runs: int


def default_snapshot(ctx: BatchContext) -> Snapshot:
    """Copies of every per-agent array of ``ctx`` (first dimension ``ctx.n``), one level deep."""
    n = ctx.n
    out: Snapshot = {}

    def take(prefix: str, obj: Any) -> None:
        items = (
            {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
            if dataclasses.is_dataclass(obj)
            else vars(obj)
        )
        for name, val in items.items():
            if isinstance(val, np.ndarray):
                if val.ndim >= 1 and val.shape[0] == n:
                    out[prefix + name] = val.copy()
            elif not prefix and dataclasses.is_dataclass(val) and not isinstance(val, type):
                take(name + ".", val)

    take("", ctx)
    return out


def _fail(part: str, rule: str) -> NoReturn:
    raise ConformanceError(f"{part}: {rule}")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape:
        return False
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        return bool(np.allclose(a, b, rtol=1e-12, atol=1e-12, equal_nan=True))
    return bool(np.array_equal(a, b))


def _same_tv(a: TargetValues, b: TargetValues) -> bool:
    return _same(a.pos, b.pos) and _same(a.ident, b.ident) and _same(a.valid, b.valid)


def _same_snap(a: Snapshot, b: Snapshot) -> str | None:
    for key in a:
        if not _same(a[key], b[key]):
            return key
    return None


def _required(fn: Callable[..., Any], skip: int) -> list[str]:
    """Names of parameters after the first ``skip`` that have no default."""
    ps = list(inspect.signature(fn).parameters.values())[skip:]
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return [p.name for p in ps if p.kind in named and p.default is inspect.Parameter.empty]


def _arg_sets(name: str, fn: Callable[..., Any], skip: int, args: ArgSets) -> list[Args]:
    sets = [dict(a) for a in args.get(name, ())] or [{}]
    missing = [p for p in _required(fn, skip) if not all(p in s for s in sets)]
    if missing:
        _fail(name, f"needs example values for {missing}: pass args={{{name!r}: [{{...}}]}}")
    return sets


def _check_tv(part: str, tv: Any, k: int) -> None:
    if not isinstance(tv, TargetValues):
        _fail(part, f"returned {type(tv).__name__}, not TargetValues")
    if tv.pos.shape != (k, 2) or tv.pos.dtype.kind != "f":
        _fail(part, f"pos must be ({k}, 2) float, got {tv.pos.shape} {tv.pos.dtype}")
    if tv.ident.shape != (k,) or tv.ident.dtype.kind not in "iu":
        _fail(part, f"ident must be ({k},) int, got {tv.ident.shape} {tv.ident.dtype}")
    if tv.valid.shape != (k,) or tv.valid.dtype != np.bool_:
        _fail(part, f"valid must be ({k},) bool, got {tv.valid.shape} {tv.valid.dtype}")
    if not np.isfinite(tv.pos[tv.valid]).all():
        _fail(part, "a valid target has a non-finite position")
    if np.any(tv.ident[~tv.valid] != -1):
        _fail(part, "an invalid target has an ident other than -1")


def _check_feature_values(part: str, kind: FeatureKind, x: Any, k: int, nan_ok: bool) -> None:
    if not isinstance(x, np.ndarray) or x.shape != (k,) or x.dtype != np.float64:
        desc = f"{x.shape} {x.dtype}" if isinstance(x, np.ndarray) else type(x).__name__
        _fail(part, f"must return ({k},) float64, got {desc}")
    fin = x[~np.isnan(x)] if nan_ok else x
    if not np.isfinite(fin).all():
        _fail(part, "returned non-finite values" + ("" if nan_ok else " (NaN not allowed)"))
    if kind == FeatureKind.TOROIDAL and np.any((fin < -math.pi) | (fin >= math.pi)):
        _fail(part, "toroidal values outside [-pi, pi)")
    if kind == FeatureKind.CATEGORICAL:
        if np.any(fin != np.round(fin)) or len(np.unique(fin)) > _MAX_CATEGORIES:
            _fail(part, "categorical values must be a small set of whole numbers")


def check_domain(
    registry: Registry,
    make_context: Callable[[int, int], BatchContext],
    n: int = 12,
    *,
    seeds: Sequence[int] = (0, 1),
    ticks: int = 3,
    args: ArgSets | None = None,
    allow_nan: Collection[str] = (),
    snapshot: Callable[[BatchContext], Snapshot] = default_snapshot,
) -> ConformanceReport:
    """Run the conformance rules over every part of ``registry``; raise on the first violation.

    Args:
        registry: the domain's registry (parents included).
        make_context: ``(n, seed) -> context``, deterministic in its arguments.
        n: agents per context.
        seeds: one random context per seed.
        ticks: behavior steps per run (behaviors with memory need more than one).
        args: example scalar arguments per part name (required for arguments without defaults).
        allow_nan: feature names documented to return NaN (e.g. "no target").
        snapshot: per-agent state to compare, see :func:`default_snapshot`.
    """
    args = args or {}
    runs = 0
    everyone = np.arange(n, dtype=np.int64)
    none = np.zeros(0, dtype=np.int64)
    tnames = sorted(registry.target_names())
    fnames = sorted(registry.feature_names())
    bnames = sorted(registry.behavior_names())
    targ_args = {t: _arg_sets(t, registry.get_target(t).fn, 2, args) for t in tnames}
    feat_args = {f: _arg_sets(f, registry.get_feature(f).fn, 3, args) for f in fnames}
    for b in bnames:
        beh = registry.get_behavior(b)
        step = getattr(beh, "_step", None)
        if step is not None:
            _arg_sets(b, step, 3, args)

    for seed in seeds:
        pick = np.random.default_rng(seed)
        subset = np.sort(pick.choice(n, size=max(1, n // 3), replace=False)).astype(np.int64)
        synth = _synthetic_targets(make_context(n, seed), pick)

        bind = _Binder(registry, tnames, targ_args, synth).bind
        n_src = 1 + len(tnames)

        # -- targets --------------------------------------------------------------------------
        for name in tnames:
            fn = registry.get_target(name).fn
            for a in targ_args[name]:
                part = f"target {name}({a}) seed={seed}"
                ctx = make_context(n, seed)
                before = snapshot(ctx)
                tfull = fn(ctx, everyone, **a)
                _check_tv(part, tfull, n)
                _check_tv(part + " empty batch", fn(ctx, none, **a), 0)
                if (key := _same_snap(before, snapshot(ctx))) is not None:
                    _fail(part, f"resolving changed context state {key!r}")
                for i in range(n):
                    if not _same_tv(
                        fn(ctx, everyone[i : i + 1], **a), tfull.take(everyone[i : i + 1])
                    ):
                        _fail(part, f"agent {i} alone differs from the batch")
                if not _same_tv(fn(ctx, subset, **a), tfull.take(subset)):
                    _fail(part, "a subset batch differs from the full batch")
                if not _same_tv(fn(make_context(n, seed), everyone, **a), tfull):
                    _fail(part, "not deterministic for a seed")
                runs += n + 4

        # -- features -------------------------------------------------------------------------
        for name in fnames:
            fd = registry.get_feature(name)
            for a in feat_args[name]:
                for j in range(n_src if fd.params else 1):
                    part = f"feature {name}({a}) binding {j} seed={seed}"
                    ctx = make_context(n, seed)
                    before = snapshot(ctx)
                    full = fd.fn(ctx, everyone, bind(fd.params, j, ctx, everyone), **a)
                    nan_ok = name in allow_nan
                    _check_feature_values(part, fd.kind, full, n, nan_ok)
                    empty = fd.fn(ctx, none, bind(fd.params, j, ctx, none), **a)
                    _check_feature_values(part + " empty batch", fd.kind, empty, 0, nan_ok)
                    if (key := _same_snap(before, snapshot(ctx))) is not None:
                        _fail(part, f"evaluating changed context state {key!r}")
                    for i in range(n):
                        one = everyone[i : i + 1]
                        if not _same(fd.fn(ctx, one, bind(fd.params, j, ctx, one), **a), full[one]):
                            _fail(part, f"agent {i} alone differs from the batch")
                    sub = fd.fn(ctx, subset, bind(fd.params, j, ctx, subset), **a)
                    if not _same(sub, full[subset]):
                        _fail(part, "a subset batch differs from the full batch")
                    ctx2 = make_context(n, seed)
                    if not _same(
                        fd.fn(ctx2, everyone, bind(fd.params, j, ctx2, everyone), **a), full
                    ):
                        _fail(part, "not deterministic for a seed")
                    runs += n + 4

        # -- behaviors ------------------------------------------------------------------------
        for name in bnames:
            beh = registry.get_behavior(name)
            sets = [dict(s) for s in args.get(name, ())] or [{}]
            for a in sets:
                for j in range(n_src if beh.params else 1):
                    part = f"behavior {name}({a}) binding {j} seed={seed}"
                    runs += _check_behavior(
                        part,
                        beh,
                        a,
                        _bound(bind, beh.params, j),
                        make_context,
                        n,
                        seed,
                        ticks,
                        subset,
                        snapshot,
                    )

    return ConformanceReport(len(tnames), len(fnames), len(bnames), runs)


@dataclass(frozen=True, slots=True)
class _Binder:
    """Target values for parameters: source 0 is synthetic, source j > 0 ground target j - 1."""

    registry: Registry
    tnames: Sequence[str]
    targ_args: Mapping[str, Sequence[Args]]
    synth: TargetValues

    def source(self, j: int, ctx: BatchContext, idx: np.ndarray) -> TargetValues:
        if j == 0:
            return self.synth.take(idx)
        name = self.tnames[j - 1]
        return self.registry.get_target(name).fn(ctx, idx, **self.targ_args[name][0])

    def bind(
        self, params: Sequence[str], j: int, ctx: BatchContext, idx: np.ndarray
    ) -> dict[str, TargetValues]:
        # parameter i of binding j reads source j + i, so "target" and "threat" differ
        n_src = 1 + len(self.tnames)
        return {p: self.source((j + i) % n_src, ctx, idx) for i, p in enumerate(params)}


def _bound(
    bind: Callable[[Sequence[str], int, BatchContext, np.ndarray], Targets],
    params: Sequence[str],
    j: int,
) -> Bind:
    return lambda ctx, idx: bind(params, j, ctx, idx)


def _synthetic_targets(ctx: BatchContext, pick: np.random.Generator) -> TargetValues:
    """Random targets near the agents: some missing, some exactly on the agent."""
    n = ctx.n
    base = np.asarray(ctx.positions(np.arange(n, dtype=np.int64)), dtype=np.float64)
    pos = base + pick.normal(0.0, 40.0, size=(n, 2))
    on_agent = pick.random(n) < 0.15
    pos[on_agent] = base[on_agent]
    valid = pick.random(n) < 0.8
    ident = np.where(valid, pick.integers(0, 1000, size=n), -1).astype(np.int64)
    pos[~valid] = np.nan
    return TargetValues(pos, ident, valid)


def _run(
    beh: AtomicBehavior[Any],
    ctx: BatchContext,
    groups: Sequence[np.ndarray],
    a: Args,
    bind: Bind,
    ticks: int,
    snapshot: Callable[[BatchContext], Snapshot],
) -> list[Snapshot]:
    """Start, step ``ticks`` times and stop the behavior on each index group; snapshot per tick."""
    snaps = []
    for g in groups:
        beh.start(ctx, g, bind(ctx, g), a)
    snaps.append(snapshot(ctx))
    for t in range(ticks):
        ctx.tick = getattr(ctx, "tick", 0) + (1 if t else 0)
        for g in groups:
            beh.step(ctx, g, bind(ctx, g), a)
        snaps.append(snapshot(ctx))
    for g in groups:
        beh.stop(ctx, g)
    snaps.append(snapshot(ctx))
    return snaps


def _check_behavior(
    part: str,
    beh: AtomicBehavior[Any],
    a: Args,
    bind: Bind,
    make_context: Callable[[int, int], BatchContext],
    n: int,
    seed: int,
    ticks: int,
    subset: np.ndarray,
    snapshot: Callable[[BatchContext], Snapshot],
) -> int:
    everyone = np.arange(n, dtype=np.int64)
    ctx = make_context(n, seed)
    initial = snapshot(ctx)
    nan_able = {k for k, v in initial.items() if v.dtype.kind == "f" and np.isnan(v).any()}
    batch = _run(beh, ctx, [everyone], a, bind, ticks, snapshot)
    for t, snap in enumerate(batch):
        for arr, val in snap.items():
            if val.shape != initial[arr].shape or val.dtype != initial[arr].dtype:
                _fail(part, f"changed the shape or dtype of {arr!r}")
            if val.dtype.kind == "f":
                if np.isinf(val).any():
                    _fail(part, f"wrote an infinity into {arr!r} (snapshot {t})")
                if arr not in nan_able and np.isnan(val).any():
                    _fail(part, f"wrote NaN into {arr!r}, which starts without NaN")
    empty = np.zeros(0, dtype=np.int64)
    _run(beh, make_context(n, seed), [empty], a, bind, 1, snapshot)
    alone = _run(
        beh,
        make_context(n, seed),
        [everyone[i : i + 1] for i in range(n)],
        a,
        bind,
        ticks,
        snapshot,
    )
    for t, (sa, sb) in enumerate(zip(batch, alone)):
        if (key := _same_snap(sa, sb)) is not None:
            _fail(part, f"agents run alone differ from the batch in {key!r} (snapshot {t})")
    again = _run(beh, make_context(n, seed), [everyone], a, bind, ticks, snapshot)
    for sa, sb in zip(batch, again):
        if (key := _same_snap(sa, sb)) is not None:
            _fail(part, f"not deterministic for a seed ({key!r})")
    # locality: rows outside the subset keep their initial values
    ctx = make_context(n, seed)
    before = snapshot(ctx)
    after = _run(beh, ctx, [subset], a, bind, ticks, snapshot)[-1]
    others = np.setdiff1d(everyone, subset)
    for name in before:
        if not _same(before[name][others], after[name][others]):
            _fail(part, f"wrote rows outside idx in {name!r}")
        if not _same(after[name][subset], batch[-1][name][subset]):
            _fail(part, f"a subset batch differs from the full batch in {name!r}")
    return (n + 4) * (ticks + 2)
