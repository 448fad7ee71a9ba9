"""1-nearest neighbour, HiTAB's alternative transition classifier.

Per-feature distances are put on a common scale before summing squares: a continuous difference
is divided by the feature's training range (a zero-range feature is ignored: it cannot tell
samples apart), an angle difference is wrapped to [0, pi] and divided by pi, and a categorical
difference is 0 or 1. A NaN query feature contributes nothing (it ranks no sample above another).
Ties go to the lowest sample index. Predictions are one-hot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from swarm_agent.learning.model import (
    MAX_CLASSES,
    MAX_FEATURES,
    FeatureKind,
    ModelError,
    _check_fit_inputs,
    _check_header,
    _float_matrix,
    _int_array,
    _int_scalar,
    _kinds_array,
    wrap_angle,
)

__all__ = ["MAX_KNN_CELLS", "MAX_KNN_SAMPLES", "KnnModel", "fit_knn"]

#: Caps on a decoded document: samples, and samples x features.
MAX_KNN_SAMPLES = 100_000
MAX_KNN_CELLS = 4_000_000
#: Distance cells per chunk (query rows x samples): small enough to stay in cache.
_CHUNK_CELLS = 1 << 14

_CAT = int(FeatureKind.CATEGORICAL)
_CONT = int(FeatureKind.CONTINUOUS)
_TOR = int(FeatureKind.TOROIDAL)


@dataclass(frozen=True, slots=True)
class KnnModel:
    """Stored samples and the per-feature distance weights derived from them.

    Attributes:
        n_classes: Number of classes (next states).
        n_features: Number of feature columns read.
        kinds: (n_features,) FeatureKind codes.
        X: (n, n_features) training samples, angles wrapped to [-pi, pi).
        y: (n,) training labels.
        weight: (n_features,) multiplier of each feature's difference (derived from X and kinds).
    """

    n_classes: int
    n_features: int
    kinds: np.ndarray
    X: np.ndarray
    y: np.ndarray
    weight: np.ndarray

    def nearest(self, X: np.ndarray) -> np.ndarray:
        """Index of the nearest training sample for each row of X (ties: lowest index)."""
        Q = np.asarray(X, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[1] != self.n_features:
            raise ModelError(f"X: expected shape (m, {self.n_features}), got {Q.shape}")
        tor = self.kinds == _TOR
        if np.any(tor):
            Q = Q.copy()
            Q[:, tor] = wrap_angle(Q[:, tor])
        n = self.X.shape[0]
        out = np.empty(Q.shape[0], dtype=np.int64)
        step = max(1, _CHUNK_CELLS // max(n, 1))
        cols = [j for j in range(self.n_features) if self.weight[j] > 0.0]
        # Continuous columns are pre-scaled so their term is a plain squared difference.
        Xs = self.X * np.where(self.kinds == _CONT, self.weight, 1.0)
        Qs = Q * np.where(self.kinds == _CONT, self.weight, 1.0)
        nan_cols = {j for j in cols if np.isnan(Q[:, j]).any()}
        for s in range(0, Q.shape[0], step):
            q = Qs[s : s + step]
            dist = np.zeros((q.shape[0], n))
            for j in cols:  # loop over features (few), vectorized over query rows x samples
                kind = self.kinds[j]
                if kind == _CAT:
                    term = np.not_equal(q[:, j, None], Xs[None, :, j]).astype(np.float64)
                else:
                    term = np.subtract(q[:, j, None], Xs[None, :, j])
                    if kind == _TOR:
                        np.abs(term, out=term)
                        np.minimum(term, 2.0 * math.pi - term, out=term)
                        term *= self.weight[j]
                    term *= term
                if j in nan_cols:
                    # NaN query values fail no comparison and rank no sample above another.
                    term[np.isnan(q[:, j])] = 0.0
                dist += term
            out[s : s + step] = np.argmin(dist, axis=1)
        return out

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """One-hot (m, n_classes) rows: the class of each row's nearest training sample."""
        idx = self.nearest(X)
        proba = np.zeros((idx.shape[0], self.n_classes))
        proba[np.arange(idx.shape[0]), self.y[idx]] = 1.0
        return proba

    def to_arrays(self) -> dict[str, Any]:
        """Plain msgpack/JSON-able dict; `from_arrays` rebuilds an identical model."""
        return {
            "kind": "knn",
            "version": 1,
            "n_classes": self.n_classes,
            "n_features": self.n_features,
            "kinds": self.kinds.astype(int).tolist(),
            "X": self.X.tolist(),
            "y": self.y.tolist(),
        }

    @classmethod
    def from_arrays(cls, d: Mapping[str, Any]) -> Self:
        """Decode and fully validate a `to_arrays` document; raises ModelError naming the field."""
        _check_header(d, "knn")
        k = _int_scalar(d, "n_classes", 1, MAX_CLASSES)
        nf = _int_scalar(d, "n_features", 0, MAX_FEATURES)
        kinds = _kinds_array(d.get("kinds"), "kinds", nf)
        y = _int_array(d.get("y"), "y", None, MAX_KNN_SAMPLES)
        n = y.shape[0]
        if n < 1:
            raise ModelError("y: a 1-NN model needs at least one sample")
        if n * nf > MAX_KNN_CELLS:
            raise ModelError(f"X: {n} x {nf} values exceed the cap of {MAX_KNN_CELLS}")
        if np.any((y < 0) | (y >= k)):
            raise ModelError(f"y: labels must lie in [0, {k})")
        X = _float_matrix(d.get("X"), "X", n, nf, MAX_KNN_SAMPLES)
        tor = kinds == _TOR
        if np.any((X[:, tor] < -math.pi) | (X[:, tor] >= math.pi)):
            raise ModelError("X: toroidal values must lie in [-pi, pi)")
        return cls(k, nf, kinds, X, y, _weights(X, kinds))


_MIN_SPAN = 0.5 / np.finfo(np.float64).max


def _weights(X: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    # Half the span: max - min of finite floats can overflow (e.g. -1e308 .. 1e308).
    span = X.max(axis=0) / 2.0 - X.min(axis=0) / 2.0 if X.shape[0] else np.zeros(X.shape[1])
    # A span too small to invert (subnormal: 0.5 / span overflows) is a constant feature.
    live = span > _MIN_SPAN
    w = np.where(live, 0.5 / np.where(live, span, 1.0), 0.0)
    w = np.where(kinds == _TOR, np.where(span > 0.0, 1.0 / math.pi, 0.0), w)
    return np.where(kinds == _CAT, np.where(span > 0.0, 1.0, 0.0), w)


def fit_knn(
    X: np.ndarray, y: np.ndarray, *, kinds: Sequence[FeatureKind], n_classes: int
) -> KnnModel:
    """Store the samples (X (n, d), y (n,) in [0, n_classes)); raises ModelError on bad input."""
    Xa, ya, ka = _check_fit_inputs(X, y, kinds, n_classes)
    tor = ka == _TOR
    if np.any(tor):
        Xa = Xa.copy()
        Xa[:, tor] = wrap_angle(Xa[:, tor])
    return KnnModel(n_classes, Xa.shape[1], ka, Xa, ya, _weights(Xa, ka))
