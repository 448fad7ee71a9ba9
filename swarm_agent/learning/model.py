"""What every learned transition function shares: feature kinds, errors, dispatch and sampling.

A model maps a batch of feature vectors to next-state distributions; the engine then draws the next
state with `sample_classes` from uniforms it derives from a counter-based RNG, so sampling stays a
pure function and an agent draws the same state alone, in a batch or in another process.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from swarm_agent import accel
from swarm_agent.errors import EngineError

if TYPE_CHECKING:
    from swarm_agent.learning.knn import KnnModel
    from swarm_agent.learning.tree import TreeModel

__all__ = [
    "MAX_CLASSES",
    "MAX_FEATURES",
    "FeatureKind",
    "Model",
    "ModelError",
    "model_from_arrays",
    "next_states",
    "sample_classes",
    "wrap_angle",
]

#: Caps on decoded documents, so a hostile model cannot make a decoder allocate without bound.
MAX_CLASSES = 1024
MAX_FEATURES = 1024

_T = accel.KernelSet("swarm_agent.learning.tree_kernels")
_TWO_PI = 2.0 * math.pi


class ModelError(EngineError):
    """A model document or a fit/predict input is invalid; the message names the field."""


class FeatureKind(enum.IntEnum):
    """How a feature's values are compared when splitting or measuring distance."""

    CATEGORICAL = 0
    """Discrete values (booleans are 0.0/1.0); tree splits are equality tests ``x == c``."""

    CONTINUOUS = 1
    """Real values; tree splits are thresholds ``x <= t``."""

    TOROIDAL = 2
    """Angles in radians (any real, wrapped to [-pi, pi)); tree splits are pie slices [a, b)."""


@runtime_checkable
class Model(Protocol):
    """A fitted transition function over ``n_features`` features and ``n_classes`` next states."""

    @property
    def n_classes(self) -> int:
        """Number of classes (next states) the model predicts over."""
        ...

    @property
    def n_features(self) -> int:
        """Number of feature columns the model reads."""
        ...

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Class distributions, shape (m, n_classes), for the rows of X (m, n_features)."""
        ...

    def to_arrays(self) -> dict[str, Any]:
        """The model as a plain msgpack/JSON-able dict with a ``"kind"`` entry."""
        ...


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi); values already in range are returned bit-exact.

    Keeping in-range values untouched matters: a threshold learned at a sample's exact value must
    compare equal to the same value at predict time. Non-finite angles become NaN.
    """
    a = np.asarray(a, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        w = np.mod(a + math.pi, _TWO_PI) - math.pi
        w = np.where(w >= math.pi, w - _TWO_PI, w)
        inside = (a >= -math.pi) & (a < math.pi)
    return np.where(inside, a, w)


def sample_classes(proba: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Class indices drawn from each row of ``proba`` by inverse CDF of the uniforms ``u``.

    Row i gets the smallest class c with ``u[i] * sum(proba[i]) < cumsum(proba[i])[c]``, so a
    zero-probability class is never chosen and rows need not sum to exactly 1 (they must have a
    positive sum). Pure and vectorized: the same (proba, u) always gives the same classes.

    Args:
        proba: (m, k) non-negative class weights.
        u: (m,) uniforms in [0, 1).

    Returns:
        (m,) int64 class indices in [0, k).
    """
    p = np.asarray(proba, dtype=np.float64)
    uu = np.asarray(u, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 1:
        raise ModelError(f"proba: expected shape (m, k>=1), got {p.shape}")
    if uu.shape != (p.shape[0],):
        raise ModelError(f"u: expected shape ({p.shape[0]},), got {uu.shape}")
    # (the count is capped at k - 1: u >= 1 or an all-zero row stays on a valid index)
    return np.asarray(_T.sample_classes(np.ascontiguousarray(p), np.ascontiguousarray(uu)))


def next_states(model: Model, X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``sample_classes(model.predict_proba(X), u)``, through the model's own fused
    ``sample_next`` when it has one (trees: no (m, k) distribution is gathered)."""
    fused = getattr(model, "sample_next", None)
    if fused is not None:
        return np.asarray(fused(X, u))
    return sample_classes(model.predict_proba(X), u)


def model_from_arrays(d: Mapping[str, Any]) -> TreeModel | KnnModel:
    """Rebuild a model from `to_arrays` output, dispatching on ``d["kind"]``; validates fully."""
    # Imported here because tree and knn import this module for FeatureKind and the validators.
    from swarm_agent.learning.knn import KnnModel
    from swarm_agent.learning.tree import TreeModel

    if not isinstance(d, Mapping):
        raise ModelError(f"model: expected a mapping, got {type(d).__name__}")
    kind = d.get("kind")
    if kind == "tree":
        return TreeModel.from_arrays(d)
    if kind == "knn":
        return KnnModel.from_arrays(d)
    raise ModelError(f"kind: unknown model kind {kind!r} (expected 'tree' or 'knn')")


# --- validation helpers shared by the model decoders and the fit functions -------------------


def _field(d: Mapping[str, Any], key: str) -> Any:
    if key not in d:
        raise ModelError(f"{key}: missing")
    return d[key]


def _check_header(d: Mapping[str, Any], kind: str) -> None:
    if not isinstance(d, Mapping):
        raise ModelError(f"model: expected a mapping, got {type(d).__name__}")
    if d.get("kind") != kind:
        raise ModelError(f"kind: expected {kind!r}, got {d.get('kind')!r}")
    if _field(d, "version") != 1:
        raise ModelError(f"version: unsupported {d['version']!r} (expected 1)")


def _int_scalar(d: Mapping[str, Any], key: str, lo: int, hi: int) -> int:
    v = _field(d, key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ModelError(f"{key}: expected an int, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise ModelError(f"{key}: {v} out of range [{lo}, {hi}]")
    return v


def _seq(v: Any, key: str, length: int | None, cap: int) -> list[Any] | tuple[Any, ...]:
    # The length check comes before any numpy conversion so a huge list costs nothing to reject.
    if not isinstance(v, list | tuple):
        raise ModelError(f"{key}: expected a list, got {type(v).__name__}")
    if len(v) > cap:
        raise ModelError(f"{key}: {len(v)} entries exceed the cap of {cap}")
    if length is not None and len(v) != length:
        raise ModelError(f"{key}: expected {length} entries, got {len(v)}")
    return v


def _int_array(v: Any, key: str, length: int | None, cap: int) -> np.ndarray:
    seq = _seq(v, key, length, cap)
    if any(isinstance(e, bool) or not isinstance(e, int) for e in seq):
        raise ModelError(f"{key}: every entry must be an int")
    try:
        arr = np.array(seq, dtype=np.int64).reshape(len(seq))
    except (OverflowError, ValueError) as exc:
        raise ModelError(f"{key}: not a list of 64-bit ints ({exc})") from None
    return arr


def _float_matrix(v: Any, key: str, rows: int | None, cols: int, cap: int) -> np.ndarray:
    """A (rows, cols) float64 array from a list of lists of numbers; finite values only."""
    seq = _seq(v, key, rows, cap)
    for i, row in enumerate(seq):
        _seq(row, f"{key}[{i}]", cols, cols)
        if any(isinstance(e, bool) or not isinstance(e, int | float) for e in row):
            raise ModelError(f"{key}[{i}]: every entry must be a number")
    try:
        arr = np.array(seq, dtype=np.float64).reshape(len(seq), cols)
    except (OverflowError, ValueError) as exc:
        raise ModelError(f"{key}: not a matrix of floats ({exc})") from None
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{key}: contains NaN or infinity")
    return arr


def _float_array(v: Any, key: str, length: int, cap: int) -> np.ndarray:
    seq = _seq(v, key, length, cap)
    if any(isinstance(e, bool) or not isinstance(e, int | float) for e in seq):
        raise ModelError(f"{key}: every entry must be a number")
    try:
        arr = np.array(seq, dtype=np.float64).reshape(len(seq))
    except (OverflowError, ValueError) as exc:
        raise ModelError(f"{key}: not a list of floats ({exc})") from None
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{key}: contains NaN or infinity")
    return arr


def _kinds_array(kinds: Any, key: str, n_features: int) -> np.ndarray:
    arr = _int_array(kinds, key, n_features, MAX_FEATURES)
    valid = {int(k) for k in FeatureKind}
    bad = [int(k) for k in arr if int(k) not in valid]
    if bad:
        raise ModelError(f"{key}: unknown feature kind {bad[0]} (expected one of {sorted(valid)})")
    return arr.astype(np.int8)


def _check_fit_inputs(
    X: Any, y: Any, kinds: Any, n_classes: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated (X float64 (n, d), y int64 (n,), kinds int8 (d,)) for a fit call."""
    if isinstance(n_classes, bool) or not isinstance(n_classes, int | np.integer):
        raise ModelError(f"n_classes: expected an int, got {type(n_classes).__name__}")
    if not 1 <= n_classes <= MAX_CLASSES:
        raise ModelError(f"n_classes: {n_classes} out of range [1, {MAX_CLASSES}]")
    try:
        Xa = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"X: not a float matrix ({exc})") from None
    if Xa.ndim != 2:
        raise ModelError(f"X: expected a 2-D array, got shape {Xa.shape}")
    n, dims = Xa.shape
    if n < 1:
        raise ModelError("X: no samples (a state without samples stays put; do not fit it)")
    if dims > MAX_FEATURES:
        raise ModelError(f"X: {dims} features exceed the cap of {MAX_FEATURES}")
    if not np.all(np.isfinite(Xa)):
        raise ModelError("X: contains NaN or infinity")
    ya = np.asarray(y)
    if ya.shape != (n,) or ya.dtype.kind not in "iu":
        raise ModelError(f"y: expected {n} ints, got shape {ya.shape} dtype {ya.dtype}")
    ya = ya.astype(np.int64)
    if ya.min() < 0 or ya.max() >= n_classes:
        raise ModelError(f"y: labels must lie in [0, {n_classes})")
    try:
        ka = _kinds_array([int(k) for k in kinds], "kinds", dims)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ModelError):
            raise
        raise ModelError(f"kinds: expected {dims} FeatureKind values ({exc})") from None
    return Xa, ya, ka
