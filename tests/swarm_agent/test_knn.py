"""1-nearest neighbour: scaled mixed distances, angle wrap, ties, chunking and the codec."""

from __future__ import annotations

import copy
import json
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.learning import FeatureKind, KnnModel, ModelError, fit_knn, model_from_arrays

CAT, CONT, TOR = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS, FeatureKind.TOROIDAL


def _knn(X, y, kinds, k=None) -> KnnModel:
    y = np.asarray(y)
    X = np.asarray(X, dtype=float).reshape(len(y), -1)
    return fit_knn(X, y, kinds=kinds, n_classes=k or int(y.max()) + 1)


def _predict(m: KnnModel, X) -> list[int]:
    return m.predict_proba(np.asarray(X, dtype=float).reshape(len(X), -1)).argmax(1).tolist()


def test_nearest_sample_wins_and_ties_go_to_the_lowest_index() -> None:
    m = _knn([0.0, 10.0], [0, 1], [CONT])
    assert _predict(m, [[4.0], [6.0], [-50.0], [50.0]]) == [0, 1, 0, 1]
    assert m.nearest(np.array([[5.0]])).tolist() == [0]
    swapped = _knn([10.0, 0.0], [1, 0], [CONT])
    assert swapped.nearest(np.array([[5.0]])).tolist() == [0]  # index 0 again, now class 1
    assert _predict(swapped, [[5.0]]) == [1]


def test_features_are_scaled_by_their_training_range() -> None:
    # Unscaled, the query is nearest sample 0 (the first feature dominates); scaled, sample 1.
    m = _knn([[0.0, 0.0], [1000.0, 1.0]], [0, 1], [CONT, CONT])
    assert _predict(m, [[200.0, 0.95]]) == [1]


def test_zero_range_features_are_ignored() -> None:
    X = [[5.0, 0.0], [5.0, 1.0]]
    m = _knn(X, [0, 1], [CONT, CONT])
    assert _predict(m, [[1e6, 0.2], [-1e6, 0.8], [5.0, 0.2]]) == [0, 1, 0]
    assert m.weight[0] == 0.0


def test_subnormal_range_features_count_as_constant() -> None:
    # 0.5 / 1e-310 overflows; hypothesis found it. The feature is constant for all purposes.
    m = _knn([[0.0, 0.0], [1e-310, 1.0]], [0, 1], [CONT, CONT])
    assert m.weight[0] == 0.0 and np.isfinite(m.weight).all()
    assert _predict(m, [[1e-310, 0.1], [0.0, 0.9]]) == [0, 1]


def test_toroidal_distance_wraps_around_pi() -> None:
    m = _knn([3.0, 0.0], [0, 1], [TOR])
    # -3.1 is 0.18 rad from 3.0 across pi, but 6.1 "straight"; 0.0 is 3.1 away.
    assert _predict(m, [[-3.1], [-3.1 + 4 * math.pi], [1.4], [1.6]]) == [0, 0, 1, 0]


def test_categorical_distance_is_zero_or_one() -> None:
    X = [[0.0, 0.0], [1.0, 1.0], [10.0, 0.5]]
    m = _knn(X, [0, 1, 2], [CAT, CONT])
    # Equal category (distance 0) beats a numerically close one (distance 1).
    assert _predict(m, [[0.0, 0.8]]) == [0]
    assert _predict(m, [[10.0, 0.9]]) == [2]


def test_nan_query_features_are_ignored_and_output_is_one_hot() -> None:
    m = _knn([[0.0, 0.0], [1.0, 1.0]], [0, 2], [CONT, CAT], k=4)
    proba = m.predict_proba(np.array([[np.nan, 1.0], [0.1, np.nan], [np.nan, np.nan]]))
    assert proba.shape == (3, 4)
    assert proba.argmax(1).tolist() == [2, 0, 0]
    np.testing.assert_array_equal(proba.sum(1), 1.0)
    assert set(np.unique(proba).tolist()) == {0.0, 1.0}


def test_chunked_search_matches_a_full_distance_matrix() -> None:
    rng = np.random.default_rng(0)
    n, m_rows = 1000, 5000  # more than one chunk of query rows
    X = np.column_stack(
        [rng.uniform(0, 3, n), rng.integers(0, 3, n), rng.uniform(-math.pi, math.pi, n)]
    )
    y = rng.integers(0, 5, n)
    model = _knn(X, y, [CONT, CAT, TOR], k=5)
    Q = np.column_stack(
        [rng.uniform(0, 3, m_rows), rng.integers(0, 3, m_rows), rng.uniform(-7, 7, m_rows)]
    )
    span = X[:, 0].max() - X[:, 0].min()
    d_cont = ((Q[:, None, 0] - X[None, :, 0]) / span) ** 2
    d_cat = (Q[:, None, 1] != X[None, :, 1]).astype(float)
    ang = np.abs(np.angle(np.exp(1j * (Q[:, None, 2] - X[None, :, 2])))) / math.pi
    want = np.argmin(d_cont + d_cat + ang**2, axis=1)
    got = model.nearest(Q)
    assert (got == want).mean() > 0.999  # allow last-bit ties between the two formulations
    np.testing.assert_array_equal(model.predict_proba(Q).argmax(1), y[got])


def test_fit_rejects_bad_input() -> None:
    with pytest.raises(ModelError, match="X"):
        fit_knn(np.array([[np.nan]]), np.array([0]), kinds=[CONT], n_classes=1)
    with pytest.raises(ModelError, match="y"):
        fit_knn(np.zeros((2, 1)), np.array([0, 3]), kinds=[CONT], n_classes=2)
    with pytest.raises(ModelError, match="X"):
        _knn([0.0, 1.0], [0, 1], [CONT]).predict_proba(np.zeros((1, 2)))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 40),
    dims=st.integers(0, 4),
    k=st.integers(1, 4),
)
def test_round_trip_through_json_and_msgpack(seed: int, n: int, dims: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    kinds = [FeatureKind(int(v)) for v in rng.integers(0, 3, dims)]
    X = rng.normal(0, 3, (n, dims))
    X[:, [i for i, kd in enumerate(kinds) if kd == CAT]] = rng.integers(0, 3, (n, 1))
    m = fit_knn(X, rng.integers(0, k, n), kinds=kinds, n_classes=k)
    doc = m.to_arrays()
    assert json.loads(json.dumps(doc)) == doc
    assert msgpack.unpackb(msgpack.packb(doc)) == doc
    back = model_from_arrays(json.loads(json.dumps(doc)))
    assert isinstance(back, KnnModel) and back.to_arrays() == doc
    Q = rng.normal(0, 3, (30, dims))
    np.testing.assert_array_equal(back.predict_proba(Q), m.predict_proba(Q))


def _doc() -> dict:
    return _knn([[0.0, 1.0], [1.0, -1.0], [2.0, 3.0]], [0, 1, 1], [CONT, TOR]).to_arrays()


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(kind="svm"), "kind"),
        (lambda d: d["y"].__setitem__(0, 5), "y"),
        (lambda d: d["y"].__setitem__(0, 0.5), "y"),
        (lambda d: d["X"][1].append(0.0), r"X\[1\]"),
        (lambda d: d["X"].pop(), "X"),
        (lambda d: d["X"][0].__setitem__(0, float("nan")), "X"),
        (lambda d: d["X"][0].__setitem__(1, 4.0), "X"),  # angle outside [-pi, pi)
        (lambda d: d.update(y=[0] * 100_001), "y"),
        (lambda d: d.update(y=[]), "y"),
        (lambda d: d.update(kinds=[1, 2, 0]), "kinds"),
        (lambda d: d.update(n_features=2000), "n_features"),
    ],
)
def test_from_arrays_rejects_hostile_documents(mutate, field: str) -> None:
    doc = _doc()
    assert isinstance(model_from_arrays(copy.deepcopy(doc)), KnnModel)
    mutate(doc)
    with pytest.raises(ModelError, match=field):
        model_from_arrays(doc)
