"""The kernels (``*_kernels.py``, see swarm_agent.accel) on their two paths.

Every check runs the same public call twice, once on the python path and once on the compiled
one (``accel.force``), and requires bit-identical results: a batch run (compiled) and a robot
process (python) must produce the same trajectory. Where an independent reference exists
(numpy's ``nan_to_num``, the model's ``sample_classes``, a plain loop) the result is checked
against it too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_domain_mining import EXAMPLES, random_mining_context

from controller_host.controllers import AGGREGATORS, ControllerContext, aggregate
from swarm_agent import accel, libm, rng
from swarm_agent.context import BatchContext
from swarm_agent.domains.mining import MINING, Seen, count_seen
from swarm_agent.domains.mining.common import _closest
from swarm_agent.domains.mining_types import ObjType
from swarm_agent.domains.robot import Percepts, closest_percept, seg_argmin, select_among
from swarm_agent.engine import Runner, finite_features, group_by, groups, groups_at
from swarm_agent.hardware import ActuatorFrame
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind, sample_classes
from swarm_agent.learning.tree import fit_tree
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues

SEEDS = st.integers(0, 2**32 - 1)


_ENGINE = accel.KernelSet("swarm_agent.engine_kernels")


def both(fn: Callable[[], Any]) -> tuple[Any, Any]:
    """``fn()`` on the python path, then on the compiled path."""
    accel.force(False)
    assert not _ENGINE.is_compiled
    a = fn()
    accel.force(True)
    assert _ENGINE.is_compiled
    b = fn()
    return a, b


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """Equal structure, dtypes, shapes and bytes (-0.0 is not 0.0; any NaN equals any NaN)."""
    if isinstance(a, TargetValues):
        a, b = (a.pos, a.ident, a.valid), (b.pos, b.ident, b.valid)
    if isinstance(a, Percepts):
        a, b = (a.k, a.flat, a.seg), (b.k, b.flat, b.seg)
    if isinstance(a, tuple | list):
        assert isinstance(b, tuple | list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
        return
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype)
        if a.dtype.kind == "f":  # NaN payloads and signs carry no meaning; everything else does
            nan = np.isnan(a)
            assert np.array_equal(nan, np.isnan(b)), (where, a, b)
            a, b = a[~nan], b[~nan]
        assert a.tobytes() == b.tobytes(), (where, a, b)
        return
    assert type(a) is type(b) and a == b, (where, a, b)


# -- engine ----------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(1, 40), st.sampled_from([2, 5, 1000, 10**9]))
def test_group_by(seed, n, span):
    g = np.random.default_rng(seed)
    values = g.integers(-1, span, n).astype(np.int64)
    idx = np.sort(g.choice(10 * n, n, replace=False)).astype(np.int64)
    a, b = both(lambda: list(group_by(values, idx)))
    assert_same(a, b)


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(0, 40), st.sampled_from([1, 2, 5, 1000, 10**9]))
def test_groups_at(seed, n, span):
    g = np.random.default_rng(seed)
    full = g.integers(-1, span, 10 * n + 1).astype(np.int64)
    idx = g.choice(10 * n + 1, n, replace=False).astype(np.int64)
    a, b = both(lambda: groups_at(full, idx))
    assert_same(a, b)
    assert_same(a, groups(full[idx], idx))


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(0, 30), st.integers(0, 4))
def test_feature_matrix_is_sanitized_alike(seed, m, nf):
    g = np.random.default_rng(seed)
    x = g.normal(0, 1e6, (m, nf))
    x[g.random((m, nf)) < 0.2] = np.nan
    x[g.random((m, nf)) < 0.1] = np.inf
    x[g.random((m, nf)) < 0.1] = -np.inf

    def run() -> np.ndarray:
        y = x.copy()
        finite_features(y)
        return y

    a, b = both(run)
    assert_same(a, b)
    assert_same(a, np.nan_to_num(x, nan=0.0, posinf=1e6, neginf=-1e6))


@settings(max_examples=60, deadline=None)
@given(SEEDS, SEEDS, st.integers(0, 10**6), st.integers(0, 2**32 - 1), st.integers(0, 50))
def test_uniform(seed, uid_seed, tick, stream, n):
    uid = np.random.default_rng(uid_seed).integers(0, 2**63, n, dtype=np.uint64)
    a, b = both(lambda: rng.uniform(seed, uid, tick, stream))
    assert_same(a, b)


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(0, 30), st.integers(1, 6))
def test_sample_classes(seed, m, k):
    g = np.random.default_rng(seed)
    p = g.random((m, k)) * (g.random((m, k)) < 0.7)
    p[:, 0] += 1e-3
    u = g.random(m)
    u[: m // 4] = 0.0
    a, b = both(lambda: sample_classes(p, u))
    assert_same(a, b)


def _random_tree(g: np.random.Generator, kinds: list[FeatureKind], n: int, k: int):
    X = np.empty((n, len(kinds)))
    for j, kind in enumerate(kinds):
        if kind == FeatureKind.CATEGORICAL:
            X[:, j] = g.integers(0, 3, n)
        elif kind == FeatureKind.TOROIDAL:
            X[:, j] = g.uniform(-math.pi, math.pi, n)
        else:
            X[:, j] = g.normal(0, 10, n)
    y = g.integers(0, k, n)
    return fit_tree(X, y, is_default=y == 0, kinds=kinds, n_classes=k), X


@settings(max_examples=60, deadline=None)
@given(
    SEEDS,
    st.lists(st.sampled_from(list(FeatureKind)), min_size=1, max_size=4),
    st.integers(1, 60),
    st.integers(1, 5),
    st.integers(0, 40),
)
def test_tree_predict_and_sample(seed, kinds, n, k, m):
    g = np.random.default_rng(seed)
    tree, X = _random_tree(g, kinds, n, k)
    Q = X[g.integers(0, n, m)] + g.normal(0, 1, (m, len(kinds))) * (g.random((m, 1)) < 0.5)
    Q[g.random(Q.shape) < 0.1] = np.nan
    Q[g.random(Q.shape) < 0.1] = 7.5  # outside [-pi, pi) for toroidal columns
    Q[g.random(Q.shape) < 0.05] = -np.inf
    u = g.random(m)
    a, b = both(lambda: (tree.leaves(Q), tree.predict_proba(Q), tree.sample_next(Q, u)))
    assert_same(a, b)
    assert_same(a[2], sample_classes(a[1], u))


# -- robots ----------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(0, 50), st.integers(1, 12))
def test_seg_argmin(seed, m, k):
    g = np.random.default_rng(seed)
    seg = np.sort(g.integers(0, k, m)).astype(np.int64)
    key = g.integers(0, 4, m).astype(np.float64)  # many ties
    key[g.random(m) < 0.05] = np.nan
    key[g.random(m) < 0.1] = -0.0
    tie = g.integers(0, 5, m).astype(np.int64)
    a, b = both(lambda: seg_argmin(seg, key, tie, k))
    assert_same(a, b)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 14))
def test_percepts_and_closest(seed, n):
    ctx = random_mining_context(n, seed % 1000)
    g = np.random.default_rng(seed)
    idx = np.sort(g.choice(n, g.integers(1, n + 1), replace=False)).astype(np.int64)
    pc = ctx.percepts(idx)
    keep = g.random(len(pc.flat)) < 0.6
    key = g.integers(0, 3, len(pc.flat)).astype(np.float64)

    def run():
        p = ctx.percepts(idx)
        best = closest_percept(ctx.frame, p, keep)
        by_key = closest_percept(ctx.frame, p, keep, key)
        return p, best, by_key, ctx.percept_targets(idx, best)

    a, b = both(run)
    assert_same(a, b)


def _mining_parts() -> list[tuple[str, str, dict]]:
    parts = []
    for kind, names in (
        ("target", MINING.target_names()),
        ("feature", MINING.feature_names()),
        ("behavior", MINING.behavior_names()),
    ):
        for name in sorted(names):
            for a in EXAMPLES.get(name, [{}]):
                parts.append((kind, name, a))
    return parts


def _targets_for(ctx, idx, g) -> dict[str, TargetValues]:
    k = len(idx)
    base = ctx.frame.pos[idx]
    pos = base + g.normal(0, 40, (k, 2))
    on_agent = g.random(k) < 0.15
    pos[on_agent] = base[on_agent]
    valid = g.random(k) < 0.8
    pos[~valid] = np.nan
    ident = np.where(valid, g.choice(ctx.frame.p_id, k) if len(ctx.frame.p_id) else -1, -1)
    t = TargetValues(pos, ident.astype(np.int64), valid)
    threat = MINING.get_target("ClosestThreat").fn(ctx, idx)
    return {"target": t, "threat": threat}


@pytest.mark.parametrize(("kind", "name", "args"), _mining_parts())
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_mining_part_on_both_paths(kind, name, args, seed):
    n = 14

    def run():
        ctx = random_mining_context(n, seed)
        g = np.random.default_rng(seed + 100)
        out = []
        for idx in (np.arange(n, dtype=np.int64), np.array([0, 3, 4, 9], dtype=np.int64)):
            if kind == "target":
                out.append(MINING.get_target(name).fn(ctx, idx, **args))
            elif kind == "feature":
                v = MINING.get_feature(name).fn(ctx, idx, _targets_for(ctx, idx, g), **args)
                out.append(np.asarray(v, dtype=np.float64))
            else:
                beh = MINING.get_behavior(name)
                ctx.act = ActuatorFrame.zeros(n)
                beh.start(ctx, idx, _targets_for(ctx, idx, g), args)
                for _ in range(3):
                    beh.step(ctx, idx, _targets_for(ctx, idx, g), args)
                    ctx.tick += 1
                a = ctx.act
                out.append((a.vel, a.face, a.action, a.target, ctx.counter.copy()))
                out.append((ctx.wander_heading.copy(), ctx.wander_next.copy()))
        return out

    a, b = both(run)
    assert_same(a, b, f"{kind} {name}({args})")


# -- controllers -----------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(SEEDS, st.integers(0, 40), st.integers(0, 8), st.sampled_from(AGGREGATORS))
def test_aggregate(seed, m, n, agg):
    g = np.random.default_rng(seed)
    seg = np.sort(g.integers(0, max(n, 1), m if n else 0)).astype(np.int64)
    vals = g.choice([0.0, -0.0, 1.0, -2.5, 3.25, 1e300, np.nan, np.inf, -np.inf], len(seg))
    vals = np.where(g.random(len(seg)) < 0.5, g.normal(0, 10, len(seg)), vals)
    with np.errstate(all="ignore"):  # numpy warns on NaN and infinities
        a, b = both(lambda: aggregate(vals, seg, n, agg))
    assert_same(a, b)


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(0, 12), st.integers(1, 5), st.sampled_from(AGGREGATORS))
def test_composite_feature(seed, k, m, agg):
    from controller_host.controllers import _composite_feature, composite_feature

    g = np.random.default_rng(seed)
    x = g.choice([0.0, -0.0, 1.0, -2.5, 3.25, 1e300, np.nan, np.inf, -np.inf], (k, m))
    x = np.where(g.random((k, m)) < 0.5, g.normal(0, 10, (k, m)), x)
    labels = [f"c{j}" for j in range(m)]
    cols = {lb: x[:, j] for j, lb in enumerate(labels)}  # views, as _feature_matrix builds
    spec = composite_feature("comp", labels, agg)
    idx = np.arange(k, dtype=np.int64)
    with np.errstate(all="ignore"):
        a, b = both(lambda: _composite_feature(None, idx, spec=spec, cols=cols))
    assert_same(a, b)


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(1, 8), st.integers(1, 3))
def test_member_rows(seed, n, groups):
    g = np.random.default_rng(seed)
    members = [[list(g.integers(0, 50, g.integers(0, 5))) for _ in range(groups)] for _ in range(n)]
    ctx = ControllerContext([f"c{i}" for i in range(n)], "T", [None] * groups, members, seed=1)
    idx = np.sort(g.choice(n, g.integers(0, n + 1), replace=False)).astype(np.int64)
    a, b = both(lambda: [ctx.member_rows(idx, gr) for gr in range(groups)])
    assert_same(a, b)


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(1, 40))
def test_take_target(seed, n):
    from swarm_agent.engine import _take_target

    g = np.random.default_rng(seed)
    pos = np.where(g.random((n, 2)) < 0.2, np.nan, g.normal(0, 100, (n, 2)))
    ident = g.integers(-1, 99, n).astype(np.int64)
    valid = g.random(n) < 0.5
    idx = g.choice(n, g.integers(0, n + 1)).astype(np.int64)  # any order, repeats allowed
    a, b = both(lambda: _take_target(pos, ident, valid, idx))
    assert_same(a, b)
    assert_same(a, _take_target(pos, ident, valid, list(idx)))  # (lists: numpy's indexing)


def test_member_rows_for_everyone_are_kept_read_only_until_set_members():
    from swarm_agent.engine import everyone

    members = [[[3, 4], [1]], [[], [2, 0]], [[5], []]]
    ctx = ControllerContext(["a", "b", "c"], "T", [None, None], members, seed=1)
    every = everyone(3)
    rows, seg = ctx.member_rows(every, 0)
    assert rows.tolist() == [3, 4, 5] and seg.tolist() == [0, 0, 2]
    assert not rows.flags.writeable and not seg.flags.writeable
    again = ctx.member_rows(every, 0)
    assert again[0] is rows and again[1] is seg
    fresh = ctx.member_rows(np.arange(3), 0)  # a writable arange: computed, not the kept one
    assert fresh[0] is not rows and fresh[0].tolist() == [3, 4, 5]
    ctx.set_members([[[1], [1]], [[2], []], [[], []]])
    assert ctx.member_rows(every, 0)[0].tolist() == [1, 2]


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(0, 12))
def test_finite_diff(seed, k):
    from swarm_agent.domains.mining.common import _finite_diff

    g = np.random.default_rng(seed)
    special = [0.0, -0.0, 1.0, 1e308, -1e308, np.nan, np.inf, -np.inf]
    a, b = (
        np.where(g.random((k, 2)) < 0.5, g.normal(0, 10, (k, 2)), g.choice(special, (k, 2)))
        for _ in "ab"
    )
    with np.errstate(all="ignore"):
        x, y = both(lambda: _finite_diff(a, b))
    assert_same(x, y)


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(0, 12))
def test_face_angles(seed, k):
    """Facing is the C library's arctan2 (swarm_agent.libm) wrapped by numpy's float remainder
    (edge values too)."""
    from swarm_agent.domains.mining.common import _face

    g = np.random.default_rng(seed)
    special = [0.0, -0.0, 1e-300, -1e-300, 1e308, -1e308, np.nan, np.inf, -np.inf]
    v = np.where(g.random((k, 2)) < 0.6, g.normal(0, 10, (k, 2)), g.choice(special, (k, 2)))
    ok = g.random(k) < 0.8
    idx = g.permutation(k + 3)[:k].astype(np.int64)
    ctx = random_mining_context(k + 3, seed % 1000)

    def run():
        ctx.act = ActuatorFrame.zeros(k + 3)
        _face(ctx, idx, ok, v)
        return ctx.act.face

    with np.errstate(all="ignore"):
        x, y = both(run)
        want = np.where(
            ok, np.mod(libm.arctan2(v[:, 1], v[:, 0]) + math.pi, 2 * math.pi) - math.pi, 0
        )
    assert_same(x, y)
    assert_same(x[idx][ok], want[ok])
    assert np.isnan(x[idx][~ok]).all()


# -- mining percept filters ------------------------------------------------------------------
def test_kernel_codes_mirror_the_enums():
    from swarm_agent.domains.mining import kernels as mining_kernels
    from swarm_agent.learning import tree_kernels

    assert mining_kernels._ARCHER == ObjType.ARCHER
    assert (tree_kernels._CAT, tree_kernels._CONT, tree_kernels._TOR) == tuple(FeatureKind)


RULES = st.tuples(st.booleans(), st.lists(st.integers(0, 6), max_size=3).map(tuple))


@settings(max_examples=80, deadline=None)
@given(SEEDS, RULES, st.none() | RULES, st.integers(0, 31), st.integers(0, 31))
def test_seen_filters_alike_with_odd_type_codes(seed, types, archer_types, ms, mc):
    ctx = random_mining_context(12, seed % 997)
    f = ctx.frame
    g = np.random.default_rng(seed)
    f.p_type = np.where(g.random(len(f.p_type)) < 0.2, g.integers(-3, 12, len(f.p_type)), f.p_type)
    seen = Seen(types, archer_types, ms, mc)
    idx = np.arange(12, dtype=np.int64)
    for within in (None, 80.0):
        a, b = both(lambda w=within: count_seen(ctx, idx, seen, w))
        assert_same(a, b)
    a, b = both(lambda: _closest(ctx, idx, seen))
    assert_same(a, b)


# -- hierarchy targets -----------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(1, 14), st.sampled_from(["closest", "farthest", "first", "centroid"]))
def test_hier_members_and_resolve_hier(seed, n, select):
    ctx = random_mining_context(n, seed % 991)
    g = np.random.default_rng(seed)
    f = ctx.frame
    f.pos[g.random(n) < 0.15] = np.nan  # peers with no position
    ids = f.ids.copy()
    f.ids[g.random(n) < 0.2] = ids[0]  # duplicate world ids
    extra = g.integers(90, 200, 3)  # and ids that are no robot of the frame

    def resolver(c, idx, level, subpath):
        return [np.concatenate([ids[(np.arange(n) + i) % 3 == level % 3], extra]) for i in idx]

    ctx.hier_resolver = resolver
    ctx.set_frame(f)
    idx = np.sort(g.choice(n, g.integers(1, n + 1), replace=False)).astype(np.int64)
    a, b = both(lambda: (ctx.hier_members(idx, 1, "x"), ctx.resolve_hier(idx, 2, "x", select)))
    assert_same(a, b)


class _CsrResolver:
    """Fixed id lists per row, answered as lists and as CSR (like ``IdHierResolver``)."""

    def __init__(self, per_row: list[np.ndarray]) -> None:
        self.per_row = per_row

    def __call__(self, ctx, idx, level, subpath):
        return [self.per_row[i] for i in idx]

    def csr(self, level, subpath):
        lens = [len(a) for a in self.per_row]
        off = np.concatenate(([0], np.cumsum(lens))).astype(np.int64)
        return off, np.concatenate([*self.per_row, np.zeros(0, np.int64)]).astype(np.int64)


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.integers(1, 14), st.sampled_from(["closest", "farthest", "first", "centroid"]))
def test_hier_members_from_csr_alike(seed, n, select):
    """A resolver that also answers as CSR gives what its lists give, on both paths."""
    ctx = random_mining_context(n, seed % 991)
    g = np.random.default_rng(seed)
    f = ctx.frame
    f.pos[g.random(n) < 0.15] = np.nan
    ids = f.ids.copy()
    f.ids[g.random(n) < 0.2] = ids[0]
    ctx.set_frame(f)
    pool = np.concatenate([ids, g.integers(90, 200, 3)])
    per_row = [
        pool[g.random(len(pool)) < 0.4].astype(np.int64) if g.random() < 0.8 else pool[:0]
        for _ in range(n)
    ]
    idx = np.sort(g.choice(n, g.integers(1, n + 1), replace=False)).astype(np.int64)
    res = _CsrResolver(per_row)

    def run(use_csr):
        ctx.hier_resolver = res if use_csr else res.__call__
        return ctx.hier_members(idx, 1, "x"), ctx.resolve_hier(idx, 1, "x", select)

    lists = both(lambda: run(False))
    csr = both(lambda: run(True))
    assert_same(lists[0], lists[1])
    assert_same(lists[0], csr[0])
    assert_same(lists[0], csr[1])


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(0, 30), st.integers(1, 8), st.booleans())
def test_select_among(seed, m, k, farthest):
    g = np.random.default_rng(seed)
    seg = np.sort(g.integers(0, k, m)).astype(np.int64)
    ids = g.integers(0, 6, m).astype(np.int64)
    pos = g.integers(-3, 4, (m, 2)).astype(np.float64)  # equal distances: ties by id
    pos[g.random(m) < 0.05] = np.nan
    my = g.integers(-3, 4, (k, 2)).astype(np.float64)
    mode = "farthest" if farthest else "closest"
    a, b = both(lambda: select_among(ids, seg, pos, my, mode))
    assert_same(a, b)


# -- engine: transitions ---------------------------------------------------------------------
_TR = Registry("transition-test")


@_TR.feature("Col", args=("j",))
def _col(ctx, idx, targets, j):
    return ctx.vals[idx, int(j)]


@_TR.behavior("Hold")
def _hold(ctx, idx, targets):
    ctx.steps[idx] += 1


class _OneHFA:
    def __init__(self, hfa: HFA) -> None:
        self.hfa = hfa

    def get_hfa(self, name: str) -> HFA | None:
        return self.hfa if name == self.hfa.name else None


@settings(max_examples=40, deadline=None)
@given(
    SEEDS,
    st.lists(st.sampled_from(list(FeatureKind)), min_size=1, max_size=3),
    st.integers(1, 40),
    st.integers(2, 4),
)
def test_runner_transitions_alike(seed, kinds, n, k):
    """The compiled transition (features made finite, tree, draws, sampling, who moves in one
    call) against the numpy one, over ticks with NaN, infinite and out-of-range angles."""
    g = np.random.default_rng(seed)
    feats = tuple(
        FeatureSpec(f"c{j}", "Col", kind, args=(("j", j),)) for j, kind in enumerate(kinds)
    )
    models = []
    for _ in range(k):
        tree, _X = _random_tree(g, kinds, 30, k)
        models.append(tree.to_arrays())
    hfa = HFA(
        name="T",
        states=tuple(StateSpec("start" if i == 0 else f"s{i}", "Hold") for i in range(k)),
        features=feats,
        models=tuple(models),
    )
    vals = g.normal(0, 3, (12, n, len(kinds)))
    vals[g.random(vals.shape) < 0.1] = np.nan
    vals[g.random(vals.shape) < 0.05] = np.inf
    vals[g.random(vals.shape) < 0.1] = 7.5  # outside [-pi, pi) for toroidal columns
    uid = g.integers(0, 2**63, n, dtype=np.uint64)

    def run():
        ctx = BatchContext(n, seed=seed, uid=uid)
        ctx.steps = np.zeros(n, dtype=np.int64)
        runner = Runner(ctx, _TR, _OneHFA(hfa))
        runner.command(np.arange(n), "T")
        out = []
        for t in range(12):
            ctx.tick = t
            ctx.vals = vals[t]
            runner.step()
            out.append((runner.roots[0].state.copy(), runner.roots[0].entered.copy()))
        return out, ctx.steps

    a, b = both(run)
    assert_same(a, b)


def test_mining_batch_alike():
    """A learned mining run with controllers (small map) steps identically on both paths."""
    import hashlib

    from swarm_cli.mining_batch import build, load_library

    lib = load_library()

    def run():
        b = build(map_name="small", teams=2, behavior="hierarchy", seed=4, library=lib)
        h = hashlib.sha256()
        for _ in range(120):
            b.step()
            o = b.out
            for a in (o.vel, o.face, o.action, o.target, b.world.sense().pos):
                h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    a, b = both(run)
    assert a == b


def test_id_hier_resolver_csr_matches_lists():
    from swarm_cli.mining_batch import build, load_library

    b = build(map_name="small", teams=2, behavior="hierarchy", seed=4, library=load_library())
    for _ in range(5):
        b.step()
    r = b.robots.ctx.hier_resolver
    keys = list(r._cache)
    assert keys
    rows = np.arange(len(r.row_ids))
    for level, subpath in keys:
        off, flat = r.csr(level, subpath)
        lists = r(None, rows, level, subpath)
        assert len(off) == len(lists) + 1
        for i, a in enumerate(lists):
            assert_same(flat[off[i] : off[i + 1]], a)
