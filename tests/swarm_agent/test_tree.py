"""HiTAB tree: split kinds, default-aware cuts, codecs, sampling, a scikit-learn cross-check."""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.learning import (
    FeatureKind,
    ModelError,
    TreeModel,
    fit_tree,
    model_from_arrays,
    sample_classes,
    wrap_angle,
)

# every test here on both kernel paths (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("kernel_path")

CAT, CONT, TOR = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS, FeatureKind.TOROIDAL


def _fit(X, y, kinds, k=None, default=None, **kw) -> TreeModel:
    X = np.asarray(X, dtype=float).reshape(len(y), -1)
    y = np.asarray(y)
    dflt = np.zeros(len(y), bool) if default is None else np.asarray(default, bool)
    return fit_tree(X, y, is_default=dflt, kinds=kinds, n_classes=k or int(y.max()) + 1, **kw)


def _predict(m: TreeModel, X) -> np.ndarray:
    return m.predict_proba(np.asarray(X, dtype=float).reshape(len(X), -1)).argmax(axis=1)


def _reference_predict(m: TreeModel, X: np.ndarray) -> np.ndarray:
    """Per-row traversal written straight from the split definitions, to check the batched one."""
    out = []
    for row in X:
        node = 0
        while m.feature[node] >= 0:
            f = int(m.feature[node])
            t, t2 = m.threshold[node], m.threshold2[node]
            kind = int(m.kinds[f])
            x = row[f]
            if kind == CONT:
                ok = x <= t
            elif kind == CAT:
                ok = x == t
            else:
                x = float(wrap_angle(np.array([x]))[0])
                ok = (t <= x < t2) if t <= t2 else (x >= t or x < t2)
            node = int(m.left[node] if ok else m.right[node])
        out.append(m.proba[node])
    return np.array(out)


# --- what the tree learns ----------------------------------------------------------------------


def test_axis_aligned_rectangles_are_learned_exactly() -> None:
    rng = np.random.default_rng(1)
    X = rng.uniform(0.0, 1.0, (400, 2))
    y = np.zeros(400, dtype=int)
    y[(X[:, 0] > 0.2) & (X[:, 0] < 0.5) & (X[:, 1] > 0.3) & (X[:, 1] < 0.7)] = 1
    y[(X[:, 0] > 0.6) & (X[:, 0] < 0.9) & (X[:, 1] > 0.1) & (X[:, 1] < 0.4)] = 2
    m = _fit(X, y, [CONT, CONT])
    assert (_predict(m, X) == y).all()
    # Points well inside each region are classified by it, not just the memorised samples.
    probe = np.array([[0.35, 0.5], [0.75, 0.25], [0.05, 0.9], [0.95, 0.95]])
    assert _predict(m, probe).tolist() == [1, 2, 0, 0]


def test_default_samples_push_the_cut_to_the_non_default_edge() -> None:
    x = [0, 1, 2, 3, 4, 9]
    y = [0, 0, 0, 0, 0, 1]  # 0 = "stay" (default samples), 1 = "go" (the demonstrated switch)
    m = _fit(x, y, [CONT], default=[1, 1, 1, 1, 1, 0])
    assert m.depth == 1
    assert _predict(m, [[8.9], [9.0], [6.6], [100.0]]).tolist() == [0, 1, 0, 1]
    # The same samples without default flags cut at the midpoint: the flag is what moves it.
    plain = _fit(x, y, [CONT])
    assert _predict(plain, [[6.4], [6.6]]).tolist() == [0, 1]


def test_default_edge_applies_on_the_left_side_too() -> None:
    m = _fit([0, 5, 6, 7, 8, 9], [1, 0, 0, 0, 0, 0], [CONT], default=[0, 1, 1, 1, 1, 1])
    assert _predict(m, [[0.0], [1e-9], [0.1], [-1.0]]).tolist() == [1, 0, 0, 1]


def test_default_edge_applies_to_both_arc_boundaries() -> None:
    stay = np.linspace(-1.0, 1.0, 9)
    x = np.concatenate([stay, [2.0, -2.0]])
    y = np.array([0] * 9 + [1, 1])
    m = _fit(x, y, [TOR], default=[True] * 9 + [False, False])
    assert m.depth == 1
    probe = [[1.99], [2.0], [-1.99], [-2.0], [math.pi - 1e-9], [-math.pi]]
    assert _predict(m, probe).tolist() == [0, 1, 0, 1, 1, 1]


def test_default_edge_when_the_non_default_samples_are_inside_the_arc() -> None:
    stay = [-3.0, -2.0, -1.0, 0.0, 2.0, 2.5, 3.0]
    x = np.array([*stay, 0.5, 0.7, 1.0])
    y = np.array([0] * 7 + [1] * 3)
    m = _fit(x, y, [TOR], default=[True] * 7 + [False] * 3)
    assert m.depth == 1
    probe = [[0.49], [0.5], [1.0], [1.01], [1.6], [0.25]]
    assert _predict(m, probe).tolist() == [0, 1, 1, 0, 0, 0]


def test_lopsided_splits_need_above_average_gain() -> None:
    # Feature 0 isolates the lone class-2 sample: a perfect split, gain ratio 1, but tiny gain.
    # Feature 1 separates class 0 from class 1 with some noise: ratio < 1, large gain. C4.5
    # only lets above-average-gain splits compete on ratio, so the root must use feature 1.
    y = np.array([0] * 50 + [1] * 49 + [2])
    f0 = (y == 2).astype(float)
    f1 = (y != 0).astype(float)
    f1[:5] = 1.0
    m = _fit(np.column_stack([f0, f1]), y, [CONT, CONT])
    assert int(m.feature[0]) == 1


def test_toroidal_wraparound_region_is_one_pie_slice() -> None:
    rng = np.random.default_rng(2)
    a = rng.uniform(-math.pi, math.pi, 400)
    # Samples on both sides of each true boundary make the region recoverable exactly.
    edges = [3.0, float(np.nextafter(3.0, -np.inf)), -3.0, float(np.nextafter(-3.0, -np.inf))]
    a = np.concatenate([a, edges])

    def label(v: np.ndarray) -> np.ndarray:
        return ((v >= 3.0) | (v < -3.0)).astype(int)

    m = _fit(a, label(a), [TOR])
    assert m.depth == 1 and m.n_nodes == 3
    fresh = rng.uniform(-math.pi, math.pi, 20_000)
    assert (_predict(m, fresh[:, None]) == label(fresh)).all()
    # Angles outside [-pi, pi) are wrapped before the test.
    assert _predict(m, [[3.05 + 2 * math.pi], [-3.05 - 4 * math.pi], [0.0]]).tolist() == [1, 1, 0]


def test_arc_ending_at_the_wrap_gap() -> None:
    a = np.linspace(-math.pi, math.pi, 200, endpoint=False)
    y = (a >= 2.0).astype(int)  # the class boundary next to pi is the wrap gap itself
    m = _fit(a, y, [TOR])
    assert m.depth == 1
    # The last sample is at pi - 2 pi / 200, so the wrap-gap midpoint sits near pi - pi / 200.
    probe = [[3.12], [3.13], [-math.pi], [2.5], [0.0], [2.5 - 2 * math.pi]]
    assert _predict(m, probe).tolist() == [1, 0, 0, 1, 0, 1]
    # Samples from 2.0 to 3.1 (class 1) and from -2.9 to 1.9: the midpoint of the wrap gap lies
    # past pi, so the learned arc itself wraps (its end b is below its start a).
    a2 = np.concatenate([np.linspace(2.0, 3.1, 12), np.linspace(-2.9, 1.9, 49)])
    m2 = _fit(a2, (a2 >= 2.0).astype(int), [TOR])
    assert m2.depth == 1 and m2.threshold2[0] < m2.threshold[0]
    assert _predict(m2, [[-3.1], [-3.0], [3.14], [-math.pi]]).tolist() == [1, 0, 1, 1]


def test_categorical_equality_splits() -> None:
    rng = np.random.default_rng(3)
    cat = rng.integers(0, 4, 200).astype(float)
    noise = rng.uniform(0, 1, 200)
    y = (cat == 2).astype(int)
    m = _fit(np.column_stack([cat, noise]), y, [CAT, CONT])
    assert m.depth == 1 and int(m.feature[0]) == 0 and m.threshold[0] == 2.0
    probe = np.array([[0, 0.5], [1, 0.5], [2, 0.5], [3, 0.5], [7, 0.5]], dtype=float)
    assert _predict(m, probe).tolist() == [0, 0, 1, 0, 0]
    # A class made of two values needs two equality tests.
    y2 = np.isin(cat, [1, 3]).astype(int)
    m2 = _fit(cat, y2, [CAT])
    assert m2.depth == 2 and (_predict(m2, cat[:, None]) == y2).all()


def test_nan_at_predict_fails_every_test() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0])
    for kind in (CONT, CAT, TOR):
        m = _fit(x, np.array([1, 1, 0, 0]) if kind != CAT else np.array([1, 0, 0, 0]), [kind])
        assert m.depth == 1
        fail = m.proba[m.right[0]]  # the leaf for rows failing the root test
        assert not np.array_equal(fail, m.proba[m.left[0]])
        np.testing.assert_array_equal(m.predict_proba(np.array([[np.nan]]))[0], fail)


def test_stopping_rules_and_single_leaves() -> None:
    one_class = _fit([1.0, 2.0, 3.0], [2, 2, 2], [CONT], k=4)
    assert one_class.n_nodes == 1 and one_class.proba[0].tolist() == [0, 0, 1, 0]
    single = _fit([5.0], [1], [CONT], k=2)
    assert single.n_nodes == 1 and _predict(single, [[-1e9]]).tolist() == [1]
    x, y = np.arange(6.0), np.array([0, 0, 0, 1, 1, 1])
    assert _fit(x, y, [CONT], max_depth=0).n_nodes == 1
    assert _fit(x, y, [CONT], min_leaf=4).n_nodes == 1  # 6 < 2 * 4
    assert _fit(x, y, [CONT], min_leaf=3).n_nodes == 3
    # Identical features with mixed labels: no split has gain, the leaf holds the distribution.
    tie = _fit([[1.0]] * 4, [0, 0, 0, 1], [CONT])
    assert tie.n_nodes == 1 and tie.proba[0].tolist() == [0.75, 0.25]


def test_fit_rejects_bad_input_naming_the_field() -> None:
    X, y, d = np.zeros((3, 1)), np.array([0, 1, 0]), np.zeros(3, bool)
    bad_x = X.copy()
    bad_x[1, 0] = np.nan
    cases = [
        (dict(X=bad_x), "X"),
        (dict(X=np.zeros((0, 1)), y=np.array([], dtype=int), is_default=np.zeros(0, bool)), "X"),
        (dict(y=np.array([0, 2, 0])), "y"),
        (dict(y=np.array([0.0, 1.0, 0.0])), "y"),
        (dict(is_default=np.zeros(2, bool)), "is_default"),
        (dict(kinds=[CONT, CONT]), "kinds"),
        (dict(kinds=[9]), "kinds"),
        (dict(n_classes=0), "n_classes"),
        (dict(min_leaf=0), "min_leaf"),
    ]
    for override, field in cases:
        args = dict(X=X, y=y, is_default=d, kinds=[CONT], n_classes=2) | override
        with pytest.raises(ModelError, match=field):
            fit_tree(args.pop("X"), args.pop("y"), **args)
    m = _fit([0.0, 1.0], [0, 1], [CONT])
    with pytest.raises(ModelError, match="X"):
        m.predict_proba(np.zeros((2, 3)))


# --- agreement with a standard tree --------------------------------------------------------------


def test_accuracy_close_to_sklearn_entropy_tree() -> None:
    from sklearn.datasets import load_iris, make_classification
    from sklearn.tree import DecisionTreeClassifier

    X, y = make_classification(
        n_samples=1000, n_features=6, n_informative=6, n_redundant=0, random_state=0
    )
    rng = np.random.default_rng(0)
    Xi, yi = load_iris(return_X_y=True)
    perm = rng.permutation(150)
    splits = [
        (X[:500], y[:500], X[500:], y[500:]),
        (Xi[perm[:100]], yi[perm[:100]], Xi[perm[100:]], yi[perm[100:]]),
    ]
    for Xtr, ytr, Xte, yte in splits:
        ours = _fit(Xtr, ytr, [CONT] * Xtr.shape[1])
        ours_acc = float((_predict(ours, Xte) == yte).mean())
        sk = DecisionTreeClassifier(criterion="entropy", random_state=0).fit(Xtr, ytr)
        assert ours_acc > 0.7
        assert abs(ours_acc - sk.score(Xte, yte)) <= 0.05


# --- batched prediction and sampling ------------------------------------------------------


def test_batched_predict_matches_per_row_traversal() -> None:
    rng = np.random.default_rng(4)
    n = 300
    X = np.column_stack(
        [rng.uniform(0, 1, n), rng.integers(0, 3, n), rng.uniform(-math.pi, math.pi, n)]
    )
    y = rng.integers(0, 3, n)
    m = _fit(X, y, [CONT, CAT, TOR], k=3, default=rng.random(n) < 0.5)
    assert m.depth > 3
    Q = np.column_stack(
        [rng.uniform(-0.2, 1.2, 500), rng.integers(-1, 4, 500), rng.uniform(-7, 7, 500)]
    )
    Q[::17, 0] = np.nan
    Q[::13, 2] = np.nan
    got = m.predict_proba(Q)
    np.testing.assert_array_equal(got, _reference_predict(m, Q))
    np.testing.assert_allclose(got.sum(axis=1), 1.0)


def test_sample_classes_is_the_inverse_cdf() -> None:
    p = np.array([0.2, 0.3, 0.5])
    u = np.array([0.0, 0.1999, 0.2, 0.49, 0.5, 0.999999])
    assert sample_classes(np.tile(p, (6, 1)), u).tolist() == [0, 0, 1, 1, 2, 2]
    # Zero-probability classes are never drawn, wherever they sit.
    z = np.array([[0.5, 0.0, 0.5], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    assert sample_classes(z, np.array([0.5, 0.0, 0.999999])).tolist() == [2, 1, 0]
    with pytest.raises(ModelError, match="u"):
        sample_classes(z, np.zeros(2))


def test_leaf_distribution_is_honoured_statistically() -> None:
    m = _fit([[1.0]] * 4, [0, 0, 0, 1], [CONT])
    proba = m.predict_proba(np.ones((20_000, 1)))
    u = np.random.default_rng(5).random(20_000)
    drawn = sample_classes(proba, u)
    assert abs(float(np.mean(drawn == 0)) - 0.75) < 0.02
    assert set(np.unique(drawn).tolist()) == {0, 1}


# --- codec --------------------------------------------------------------------------------


def _random_model(seed: int, n: int, dims: int, k: int, min_leaf: int) -> TreeModel:
    rng = np.random.default_rng(seed)
    kinds = [FeatureKind(int(v)) for v in rng.integers(0, 3, dims)]
    cols = []
    for kind in kinds:
        if kind == CAT:
            cols.append(rng.integers(0, 3, n).astype(float))
        elif kind == CONT:
            cols.append(rng.normal(0, 10, n))
        else:
            cols.append(rng.uniform(-4.0, 4.0, n))
    X = np.column_stack(cols)
    y = rng.integers(0, k, n)
    return fit_tree(
        X, y, is_default=rng.random(n) < 0.5, kinds=kinds, n_classes=k, min_leaf=min_leaf
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 60),
    dims=st.integers(1, 4),
    k=st.integers(1, 4),
    min_leaf=st.integers(1, 3),
)
def test_round_trip_through_json_and_msgpack(
    seed: int, n: int, dims: int, k: int, min_leaf: int
) -> None:
    m = _random_model(seed, n, dims, k, min_leaf)
    doc = m.to_arrays()
    assert json.loads(json.dumps(doc)) == doc
    assert msgpack.unpackb(msgpack.packb(doc)) == doc
    back = model_from_arrays(msgpack.unpackb(msgpack.packb(doc)))
    assert isinstance(back, TreeModel) and back.to_arrays() == doc
    Q = np.random.default_rng(seed ^ 1).normal(0, 5, (50, dims))
    Q[::7, 0] = np.nan
    np.testing.assert_array_equal(back.predict_proba(Q), m.predict_proba(Q))


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 120),
    dims=st.integers(1, 4),
    k=st.integers(1, 4),
    min_leaf=st.integers(1, 3),
)
def test_training_rows_reach_leaves_that_hold_their_labels(
    seed: int, n: int, dims: int, k: int, min_leaf: int
) -> None:
    # Values rounded so ties and duplicates are common; defaults move cuts but never partitions.
    rng = np.random.default_rng(seed)
    kinds = [FeatureKind(int(v)) for v in rng.integers(0, 3, dims)]
    spread = {CAT: lambda: rng.integers(0, 4, n), CONT: lambda: rng.normal(0, 1, n).round(1)}
    X = np.column_stack([spread.get(kd, lambda: rng.uniform(-4, 4, n).round(1))() for kd in kinds])
    y = rng.integers(0, k, n)
    m = fit_tree(X, y, is_default=rng.random(n) < 0.5, kinds=kinds, n_classes=k, min_leaf=min_leaf)
    # One-hot node "distributions" turn predict_proba into a leaf-index lookup.
    marker = dataclasses.replace(m, n_classes=m.n_nodes, proba=np.eye(m.n_nodes))
    leaf = marker.predict_proba(X).argmax(axis=1)
    for node in np.unique(leaf):
        counts = np.bincount(y[leaf == node], minlength=k)
        np.testing.assert_allclose(m.proba[node], counts / counts.sum())
        assert counts.sum() >= min_leaf or m.n_nodes == 1


def _doc() -> dict:
    # root splits on x0 <= 0.5; node 1 splits on the angle; leaves 2, 3, 4
    rng = np.random.default_rng(6)
    X = np.column_stack([rng.uniform(0, 1, 200), rng.uniform(-3, 3, 200)])
    y = np.where(X[:, 0] > 0.5, 2, np.where(X[:, 1] > 0.0, 1, 0))
    doc = _fit(X, y, [CONT, TOR]).to_arrays()
    assert len(doc["feature"]) == 5
    return doc


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(kind="forest"), "kind"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d.pop("left"), "left"),
        (lambda d: d.update(n_classes="3"), "n_classes"),
        (lambda d: d.update(n_classes=True), "n_classes"),
        (lambda d: d["left"].__setitem__(0, 99), "left"),
        (lambda d: d["right"].__setitem__(0, 0), "right"),  # a cycle back to the root
        (lambda d: d.update(right=[d["left"][0], *d["right"][1:]]), "left|right"),
        (lambda d: d["proba"][3].__setitem__(0, -0.5), "proba"),
        (lambda d: d["proba"][3].__setitem__(0, 7.0), "proba"),
        (lambda d: d["proba"][3].__setitem__(0, float("nan")), "proba"),
        (lambda d: d["proba"][3].append(0.0), r"proba\[3\]"),
        (lambda d: d["threshold"].__setitem__(0, float("nan")), "threshold"),
        (lambda d: d["threshold"].__setitem__(0, "0.5"), "threshold"),
        (lambda d: d["threshold2"].pop(), "threshold2"),
        (lambda d: d["feature"].__setitem__(0, 2), "feature"),
        (lambda d: d["feature"].__setitem__(2, 0), "left"),  # a leaf marked as a split
        (lambda d: d["kinds"].__setitem__(0, 5), "kinds"),
        (lambda d: d.update(kinds=[1]), "kinds"),
        (lambda d: d.update(feature=[-1] * 100_001), "feature"),
        (lambda d: d.update(proba=[[1.0]] * 5), r"proba\[0\]"),
        (lambda d: d.update(feature=[2**70, *d["feature"][1:]]), "feature"),
    ],
)
def test_from_arrays_rejects_hostile_documents(mutate, field: str) -> None:
    doc = _doc()
    assert isinstance(model_from_arrays(copy.deepcopy(doc)), TreeModel)
    bad = copy.deepcopy(doc)
    mutate(bad)
    with pytest.raises(ModelError, match=field):
        model_from_arrays(bad)


def test_from_arrays_rejects_out_of_range_arc_and_non_mappings() -> None:
    doc = _doc()
    tor_nodes = [i for i, f in enumerate(doc["feature"]) if f == 1]
    assert tor_nodes
    doc["threshold2"][tor_nodes[0]] = 4.0
    with pytest.raises(ModelError, match="threshold2"):
        TreeModel.from_arrays(doc)
    with pytest.raises(ModelError, match="model"):
        model_from_arrays([1, 2, 3])  # type: ignore[arg-type]


def _keep_on_circle_fix_samples() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """KeepOnCircle's ``fix`` state as it was demonstrated: the Done flag and the orientation
    error both separate "stay" from "go back to orbit" perfectly (gain ratio 1 each)."""
    ori = np.array([2.1, -1.7, 2.8, -2.5, 0.02, -0.03])
    done = np.array([0, 0, 0, 0, 1, 1], dtype=float)
    rad = np.array([30.0, 12.0, 25.0, 40.0, 1.0, 1.5])
    y = np.array([0, 0, 0, 0, 1, 1])
    return np.column_stack([rad, ori, done]), y, np.array([True] * 4 + [False] * 2)


def test_exact_gain_ratio_ties_are_broken_at_random_and_seeded() -> None:
    X, y, dflt = _keep_on_circle_fix_samples()
    X = X[:, :2]  # radius and orientation errors: both separate perfectly
    chosen = set()
    for seed in range(40):
        m = fit_tree(X, y, is_default=dflt, kinds=[CONT, TOR], n_classes=2, seed=seed)
        again = fit_tree(X, y, is_default=dflt, kinds=[CONT, TOR], n_classes=2, seed=seed)
        assert again.to_arrays() == m.to_arrays()  # same samples and seed: the same tree
        chosen.add(int(m.feature[0]))
        # whichever tied feature wins, every training point is reproduced
        assert _predict(m, X).tolist() == y.tolist()
    assert chosen == {0, 1}  # not always the lowest index


def test_a_tied_categorical_test_wins_over_a_guessed_boundary() -> None:
    # With the Done flag among the tied features, the flag is chosen whatever the seed: a
    # continuous or toroidal cut is one guess among many that fit, the flag needs none.
    X, y, dflt = _keep_on_circle_fix_samples()
    for seed in range(20):
        m = fit_tree(X, y, is_default=dflt, kinds=[CONT, TOR, CAT], n_classes=2, seed=seed)
        assert int(m.feature[0]) == 2


def test_ties_between_cuts_of_one_feature_are_broken_at_random() -> None:
    # Class 1 in the middle: cutting off either class-0 end gains exactly the same.
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0, 1, 1, 0])
    cuts = {float(_fit(x[:, None], y, [CONT], seed=s, min_leaf=1).threshold[0]) for s in range(30)}
    assert cuts == {0.5, 2.5}


def test_a_demonstration_that_shows_staying_breaks_the_tie() -> None:
    # The remedy is in the lessons: "keep fixing" samples with a small orientation error but no
    # Done leave the flag as the only perfect split, whatever the seed.
    X, y, dflt = _keep_on_circle_fix_samples()
    extra = np.array([[0.5, 0.01, 0.0], [1.2, -0.02, 0.0]])  # on the circle, Done not yet up
    X2, y2 = np.vstack([X, extra]), np.concatenate([y, [0, 0]])
    d2 = np.concatenate([dflt, [True, True]])
    for seed in range(20):
        m = fit_tree(X2, y2, is_default=d2, kinds=[CONT, TOR, CAT], n_classes=2, seed=seed)
        assert int(m.feature[0]) == 2
        assert _predict(m, [[5.0, 0.0, 0.0], [5.0, 0.0, 1.0]]).tolist() == [0, 1]


def test_seed_must_be_a_non_negative_int() -> None:
    X, y, dflt = _keep_on_circle_fix_samples()
    for bad in (-1, 1.5, True):
        with pytest.raises(ModelError, match="seed"):
            fit_tree(X, y, is_default=dflt, kinds=[CONT, TOR, CAT], n_classes=2, seed=bad)
