"""HiTAB's decision tree: C4.5 gain ratio, binary splits, default-aware thresholds, pie slices.

Splits are binary: ``x <= t`` (continuous), ``x == c`` (categorical) and "inside the arc [a, b)"
(toroidal, counter-clockwise from a to b; the arc wraps through pi when b < a). The left child
holds the rows that pass the test. Rows with NaN fail every test, so at predict time a NaN goes
right at every node (outside every arc); fitting rejects NaN.

Split choice follows C4.5: per feature the partition with the largest information gain, then
among features whose gain is at least the average positive gain, the largest gain ratio. Exact
ties (equal gain between cuts of one feature, equal gain ratio between features; a split that
keeps every class on one side always has gain ratio 1) are broken at random, as GMU's Horde
does, by a generator seeded from ``fit_tree``'s ``seed``: the same samples and seed give the same
tree. The lowest index would favour whichever feature the trainer listed first.

Where a chosen split separates a default ("keep doing this") sample from a non-default one, the
boundary sits on the non-default sample's edge rather than at the midpoint, so the default class
keeps as much of the feature space as possible (HiTAB's rule; see /work/shared/HITAB.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from swarm_agent import accel, libm
from swarm_agent.learning.model import (
    MAX_CLASSES,
    MAX_FEATURES,
    FeatureKind,
    ModelError,
    _check_fit_inputs,
    _check_header,
    _float_array,
    _float_matrix,
    _int_array,
    _int_scalar,
    _kinds_array,
    wrap_angle,
)

__all__ = ["MAX_ARC_GAPS", "MAX_NODES", "TreeModel", "fit_tree"]

_T = accel.KernelSet("swarm_agent.learning.tree_kernels")

#: Cap on nodes, both when fitting and when decoding a document.
MAX_NODES = 100_000
#: Pie-slice search tries all pairs of at most this many boundary gaps per node (evenly thinned
#: beyond it), bounding the pair search at MAX_ARC_GAPS**2 candidates.
MAX_ARC_GAPS = 64

_CAT = int(FeatureKind.CATEGORICAL)
_CONT = int(FeatureKind.CONTINUOUS)
_TOR = int(FeatureKind.TOROIDAL)
_EPS = 1e-12
_PROBA_TOL = 1e-6


@dataclass(frozen=True, slots=True)
class TreeModel:
    """A fitted HiTAB tree as flat node arrays; node 0 is the root, children follow parents.

    Attributes:
        n_classes: Number of classes (next states).
        n_features: Number of feature columns read.
        kinds: (n_features,) FeatureKind codes.
        feature: (N,) split feature per node, -1 for a leaf.
        threshold: (N,) ``t`` (continuous), ``c`` (categorical) or arc start ``a`` (toroidal).
        threshold2: (N,) arc end ``b`` for toroidal splits, else 0.
        left: (N,) child for rows passing the test, -1 for a leaf.
        right: (N,) child for rows failing the test, -1 for a leaf.
        proba: (N, n_classes) class distribution of the training samples reaching each node.
        depth: Length of the longest root-to-leaf path (bounds the predict loop).
    """

    n_classes: int
    n_features: int
    kinds: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    threshold2: np.ndarray
    left: np.ndarray
    right: np.ndarray
    proba: np.ndarray
    depth: int
    #: (N, n_classes) cumulative sums of ``proba`` rows, what `sample_classes` would compute
    cdf: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cdf", np.cumsum(self.proba, axis=1))

    @property
    def n_nodes(self) -> int:
        """Number of nodes, leaves included."""
        return int(self.feature.shape[0])

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Leaf distributions (m, n_classes) for the rows of X (m, n_features); NaN goes right."""
        return np.asarray(self.proba[self.leaves(X)])

    def sample_next(self, X: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``sample_classes(self.predict_proba(X), u)``, bit for bit, without the gather."""
        leaves = self.leaves(X)
        uu = np.asarray(u, dtype=np.float64)
        if uu.shape != leaves.shape:
            raise ModelError(f"u: expected shape ({leaves.shape[0]},), got {uu.shape}")
        return np.asarray(_T.sample_leaves(leaves, self.cdf, uu))

    def leaves(self, X: np.ndarray) -> np.ndarray:
        """(m,) index of the leaf each row of X (m, n_features) reaches; NaN goes right."""
        Xa = np.ascontiguousarray(X, dtype=np.float64)
        if Xa.ndim != 2 or Xa.shape[1] != self.n_features:
            raise ModelError(f"X: expected shape (m, {self.n_features}), got {Xa.shape}")
        args = (self.kinds, self.feature, self.threshold, self.threshold2, self.left)
        leaves, ok = _T.tree_leaves(Xa, *args, self.right)
        if ok:
            return np.asarray(leaves)
        Xa = Xa.copy()
        tor = np.flatnonzero(self.kinds == _TOR)
        Xa[:, tor] = wrap_angle(Xa[:, tor])
        return np.asarray(_T.tree_leaves(Xa, *args, self.right)[0])

    def to_arrays(self) -> dict[str, Any]:
        """Plain msgpack/JSON-able dict; `from_arrays` rebuilds an identical model."""
        return {
            "kind": "tree",
            "version": 1,
            "n_classes": self.n_classes,
            "n_features": self.n_features,
            "kinds": self.kinds.astype(int).tolist(),
            "feature": self.feature.tolist(),
            "threshold": self.threshold.tolist(),
            "threshold2": self.threshold2.tolist(),
            "left": self.left.tolist(),
            "right": self.right.tolist(),
            "proba": self.proba.tolist(),
        }

    @classmethod
    def from_arrays(cls, d: Mapping[str, Any]) -> Self:
        """Decode and fully validate a `to_arrays` document; raises ModelError naming the field."""
        _check_header(d, "tree")
        k = _int_scalar(d, "n_classes", 1, MAX_CLASSES)
        nf = _int_scalar(d, "n_features", 0, MAX_FEATURES)
        kinds = _kinds_array(d.get("kinds"), "kinds", nf)
        feature = _int_array(d.get("feature"), "feature", None, MAX_NODES)
        n = feature.shape[0]
        if n < 1:
            raise ModelError("feature: a tree needs at least one node")
        left = _int_array(d.get("left"), "left", n, MAX_NODES)
        right = _int_array(d.get("right"), "right", n, MAX_NODES)
        thr = _float_array(d.get("threshold"), "threshold", n, MAX_NODES)
        thr2 = _float_array(d.get("threshold2"), "threshold2", n, MAX_NODES)
        proba = _float_matrix(d.get("proba"), "proba", n, k, MAX_NODES)
        _check_structure(feature, left, right, nf)
        internal = feature >= 0
        tor = internal & (kinds[np.maximum(feature, 0)] == _TOR) if nf else internal & False
        for name, arr in (("threshold", thr), ("threshold2", thr2)):
            if np.any((arr[tor] < -math.pi) | (arr[tor] >= math.pi)):
                raise ModelError(f"{name}: toroidal boundaries must lie in [-pi, pi)")
        if np.any(proba < 0.0):
            raise ModelError("proba: negative probability")
        if np.any(np.abs(proba.sum(axis=1) - 1.0) > _PROBA_TOL):
            raise ModelError("proba: every row must sum to 1")
        return cls(k, nf, kinds, feature, thr, thr2, left, right, proba, _depth(left, right))


def _check_structure(feature: np.ndarray, left: np.ndarray, right: np.ndarray, nf: int) -> None:
    """Node 0 is the root, every other node has exactly one parent, and children follow parents.

    Requiring ``child > parent`` rules out cycles with one vectorized comparison.
    """
    n = feature.shape[0]
    leaf = feature == -1
    if np.any((feature < -1) | (feature >= nf)):
        raise ModelError(f"feature: split feature out of range [0, {nf}) (or -1 for a leaf)")
    for name, child in (("left", left), ("right", right)):
        if np.any(child[leaf] != -1):
            raise ModelError(f"{name}: a leaf (feature -1) must have child -1")
        ch = child[~leaf]
        if np.any((ch < 0) | (ch >= n)):
            raise ModelError(f"{name}: child index out of range [0, {n})")
        if np.any(ch <= np.flatnonzero(~leaf)):
            raise ModelError(f"{name}: child index must exceed its parent's (no cycles)")
    children = np.concatenate([left[~leaf], right[~leaf]])
    if children.size != n - 1 or np.unique(children).size != children.size:
        raise ModelError("left: every node but the root needs exactly one parent")


def _depth(left: np.ndarray, right: np.ndarray) -> int:
    depth = np.zeros(left.shape[0], dtype=np.int64)
    for i in range(left.shape[0]):  # children follow parents, so one forward sweep suffices
        if left[i] >= 0:
            depth[left[i]] = depth[right[i]] = depth[i] + 1
    return int(depth.max())


# --- fitting ---------------------------------------------------------------------------------


def _xlogx(c: np.ndarray | float) -> np.ndarray:
    # Counts are 0 or >= 1, so log2(max(c, 1)) gives 0*log 0 = 0 without a warning.
    c = np.asarray(c, dtype=np.float64)
    return np.asarray(c * libm.log2(np.maximum(c, 1.0)))


@dataclass(frozen=True, slots=True)
class _Candidate:
    feature: int
    gain: float
    split_info: float
    payload: tuple[Any, ...]


def _gains(left: np.ndarray, total: np.ndarray, ml: int, tab: np.ndarray) -> np.ndarray:
    """Information gain per candidate partition; -inf where a side is below min_leaf.

    ``left`` (k, ...) holds integer class counts class-first (so sums over classes add whole
    contiguous planes), ``total`` (k,) the node's counts, and ``tab[c] = c log2 c``: every
    entropy term is then a table lookup instead of a logarithm.
    """
    n = int(total.sum())
    right = total.reshape((-1,) + (1,) * (left.ndim - 1)) - left
    nl = left.sum(axis=0)
    nr = n - nl
    parent = tab[n] - tab[total].sum()
    child = tab[nl] + tab[nr] - tab[left].sum(axis=0) - tab[right].sum(axis=0)
    gain = (parent - child) / n
    return np.where((nl >= ml) & (nr >= ml), gain, -np.inf)


def _split_info(nl: int, n: int, tab: np.ndarray) -> float:
    return float((tab[n] - tab[nl] - tab[n - nl]) / n)


@dataclass(frozen=True, slots=True)
class _Ctx:
    """Per-fit constants shared by every node's split search."""

    k: int
    ml: int
    tab: np.ndarray  # tab[c] = c log2 c for c in 0..n
    classes: np.ndarray  # arange(k), compared against labels to count them per class
    rng: np.random.Generator  # breaks exact ties; drawn from only when there is one

    def pick(self, scores: np.ndarray) -> int:
        """Index of the largest score; among exact ties (within 1e-12) one at random."""
        top = float(scores.max())
        if top <= _EPS:  # no useful split: the caller rejects it, so spend no draw
            return int(np.argmax(scores))
        best = np.flatnonzero(scores >= top - _EPS)
        return int(best[0]) if best.size == 1 else int(self.rng.choice(best))


def _continuous(
    X: np.ndarray, y: np.ndarray, cols: np.ndarray, total: np.ndarray, cx: _Ctx
) -> list[_Candidate]:
    """Best ``x <= t`` per continuous column, all columns in one sort + cumulative count."""
    n = y.shape[0]
    Xc = X[:, cols]
    # Any sort order works: cuts are only taken between distinct values, where counts agree.
    order = np.argsort(Xc, axis=0)
    xs = np.take_along_axis(Xc, order, axis=0)
    # (k, n-1, cols): class counts of the first i+1 sorted rows, for every cut i
    cum = np.cumsum(y[order][None, :-1] == cx.classes[:, None, None], axis=1)
    gain = _gains(cum, total, cx.ml, cx.tab)
    gain = np.where(xs[1:] > xs[:-1], gain, -np.inf)
    out = []
    for j in range(len(cols)):
        p = cx.pick(gain[:, j])
        g = float(gain[p, j])
        if g > _EPS:
            si = _split_info(p + 1, n, cx.tab)
            out.append(_Candidate(int(cols[j]), g, si, (float(xs[p, j]), float(xs[p + 1, j]))))
    return out


def _groups(x: np.ndarray, y: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Sorted distinct values of x and the (groups, k) integer class counts of each."""
    vals, inv = np.unique(x, return_inverse=True)
    counts = np.bincount(inv * k + y, minlength=vals.size * k).reshape(vals.size, k)
    return vals, counts


def _categorical(
    X: np.ndarray, y: np.ndarray, col: int, total: np.ndarray, cx: _Ctx
) -> _Candidate | None:
    """Best ``x == c`` versus the rest for one categorical column."""
    vals, counts = _groups(X[:, col], y, cx.k)
    if vals.size < 2:
        return None
    gain = _gains(np.ascontiguousarray(counts.T), total, cx.ml, cx.tab)
    g = cx.pick(gain)
    if gain[g] <= _EPS:
        return None
    si = _split_info(int(counts[g].sum()), y.shape[0], cx.tab)
    return _Candidate(col, float(gain[g]), si, (float(vals[g]),))


def _toroidal(
    X: np.ndarray, y: np.ndarray, col: int, total: np.ndarray, cx: _Ctx
) -> _Candidate | None:
    """Best pie slice for one (wrapped) angle column.

    Sorted distinct angles form groups 0..G-1 on the circle; gap g lies after group g (gap G-1
    wraps through pi). The arc between gaps i < j holds groups i+1..j. Both boundaries of an
    optimal arc can be taken at gaps where the class mix changes (Fayyad & Irani's boundary-point
    argument, applied to each end with the other fixed), so only those gaps pair up.
    """
    vals, counts = _groups(X[:, col], y, cx.k)
    if vals.size < 2:
        return None
    pure = np.where(np.count_nonzero(counts, axis=1) == 1, counts.argmax(axis=1), -1)
    gaps = np.flatnonzero((pure < 0) | (pure != np.roll(pure, -1)))
    if gaps.size < 2:
        return None
    if gaps.size > MAX_ARC_GAPS:
        gaps = gaps[np.arange(MAX_ARC_GAPS) * gaps.size // MAX_ARC_GAPS]
    cum = np.ascontiguousarray(np.cumsum(counts, axis=0)[gaps].T)  # (k, gaps)
    # inside[:, i, j] counts groups i+1..j; for j < i that is the complementary arc (adding the
    # node total), so every cell is a valid partition and no triangle gather is needed.
    tri = np.arange(gaps.size)
    inside = cum[:, None, :] - cum[:, :, None]
    inside += total[:, None, None] * (tri[None, :] < tri[:, None])
    gain = _gains(inside, total, cx.ml, cx.tab).ravel()
    best = cx.pick(gain)
    if gain[best] <= _EPS:
        return None
    bi, bj = divmod(best, gaps.size)
    if bj < bi:  # same partition as the pair (j, i) with the sides swapped
        bi, bj = bj, bi
    inside_n = int((cum[:, bj] - cum[:, bi]).sum())
    si = _split_info(inside_n, y.shape[0], cx.tab)
    return _Candidate(col, float(gain[best]), si, (vals, int(gaps[bi]), int(gaps[bj])))


def _nondefault_at(x: np.ndarray, value: float, is_default: np.ndarray) -> bool:
    return bool(np.any(~is_default[x == value]))


def _cut_threshold(x: np.ndarray, lo: float, hi: float, dflt: np.ndarray) -> float:
    """``t`` for ``x <= t`` between sorted neighbours lo < hi, HiTAB's default-aware placement."""
    lo_nd, hi_nd = _nondefault_at(x, lo, dflt), _nondefault_at(x, hi, dflt)
    if lo_nd and not hi_nd:
        return lo  # non-default lo stays left, exactly on the boundary
    if hi_nd and not lo_nd:
        return float(np.nextafter(hi, -np.inf))  # largest t that still sends hi right
    t = lo / 2.0 + hi / 2.0
    return t if lo <= t < hi else lo


def _arc_bounds(
    x: np.ndarray, vals: np.ndarray, gi: int, gj: int, dflt: np.ndarray
) -> tuple[float, float]:
    """(a, b) of the arc [a, b) holding groups gi+1..gj, with default-aware boundary placement."""
    G = vals.size
    pi = math.pi
    # Start gap gi < G-1 never wraps: groups gi (outside) and gi+1 (inside) are in sorted order.
    out_v, in_v = float(vals[gi]), float(vals[gi + 1])
    out_nd, in_nd = _nondefault_at(x, out_v, dflt), _nondefault_at(x, in_v, dflt)
    if in_nd and not out_nd:
        a = in_v  # inclusive start: the non-default inside sample sits on it
    elif out_nd and not in_nd:
        a = float(np.nextafter(out_v, np.inf))
    else:
        a = out_v / 2.0 + in_v / 2.0
        a = a if out_v < a <= in_v else in_v
    # End gap gj may be the wrap gap (gj == G-1), whose outside neighbour is group 0 + 2 pi.
    in_v = float(vals[gj])
    wraps = gj == G - 1
    out_raw = float(vals[(gj + 1) % G])
    out_v = out_raw + 2.0 * pi if wraps else out_raw
    in_nd, out_nd = _nondefault_at(x, in_v, dflt), _nondefault_at(x, out_raw, dflt)
    if out_nd and not in_nd:
        b = out_raw  # exclusive end: the non-default outside sample sits on it
    elif in_nd and not out_nd:
        b = float(np.nextafter(in_v, np.inf))
    else:
        b = in_v / 2.0 + out_v / 2.0
        b = b if in_v < b <= out_v else out_v
    if b >= pi:
        b -= 2.0 * pi
        b = min(max(b, -pi), out_raw) if wraps else b
    return a, b


def _arc_inside(x: np.ndarray, a: float, b: float) -> np.ndarray:
    return (x >= a) & (x < b) if a <= b else (x >= a) | (x < b)


def _best_split(
    X: np.ndarray, y: np.ndarray, dflt: np.ndarray, kinds: np.ndarray, cx: _Ctx
) -> tuple[int, float, float, np.ndarray] | None:
    """(feature, threshold, threshold2, passes-mask) of the C4.5 choice at one node, or None."""
    total = np.bincount(y, minlength=cx.k)
    cands: list[_Candidate] = []
    cont = np.flatnonzero(kinds == _CONT)
    if cont.size:
        cands.extend(_continuous(X, y, cont, total, cx))
    for col in np.flatnonzero(kinds == _CAT).tolist():
        c = _categorical(X, y, col, total, cx)
        if c is not None:
            cands.append(c)
    for col in np.flatnonzero(kinds == _TOR).tolist():
        c = _toroidal(X, y, col, total, cx)
        if c is not None:
            cands.append(c)
    if not cands:
        return None
    # C4.5: gain ratio alone favours lopsided splits, so only above-average-gain ones compete.
    avg = sum(c.gain for c in cands) / len(cands)
    pool = [c for c in cands if c.gain >= avg - _EPS]
    ratio = np.array([c.gain / max(c.split_info, _EPS) for c in pool])
    # Among exact ties a categorical test (a flag, a state) wins: it needs no boundary guessed
    # between samples, where a tied continuous or toroidal cut is only one of many that fit.
    top = ratio >= ratio.max() - _EPS
    cat = np.array([kinds[c.feature] == _CAT for c in pool])
    if np.any(top & cat) and not np.all(top <= cat):
        ratio = np.where(cat, ratio, -np.inf)
    best = pool[cx.pick(ratio)]
    x = X[:, best.feature]
    kind = int(kinds[best.feature])
    if kind == _CONT:
        lo, hi = best.payload
        t = _cut_threshold(x, lo, hi, dflt)
        return best.feature, t, 0.0, x <= t
    if kind == _CAT:
        c = best.payload[0]
        return best.feature, c, 0.0, x == c
    vals, gi, gj = best.payload
    a, b = _arc_bounds(x, vals, gi, gj, dflt)
    return best.feature, a, b, _arc_inside(x, a, b)


def fit_tree(
    X: np.ndarray,
    y: np.ndarray,
    *,
    is_default: np.ndarray,
    kinds: Sequence[FeatureKind],
    n_classes: int,
    min_leaf: int = 1,
    max_depth: int = 32,
    seed: int = 0,
) -> TreeModel:
    """Fit a HiTAB tree to samples (X (n, d), y (n,) in [0, n_classes), is_default (n,) bool).

    A node becomes a leaf when it is pure, has fewer than ``2 * min_leaf`` samples, is at
    ``max_depth``, or no split has positive gain. ``seed`` seeds the generator that breaks exact
    ties between splits. Raises ModelError on invalid input (NaN in X, labels out of range, no
    samples, mismatched lengths).
    """
    Xa, ya, ka = _check_fit_inputs(X, y, kinds, n_classes)
    dflt = np.asarray(is_default)
    if dflt.shape != ya.shape or dflt.dtype != np.bool_:
        raise ModelError(f"is_default: expected {ya.shape[0]} bools, got {dflt.shape} {dflt.dtype}")
    if isinstance(min_leaf, bool) or not isinstance(min_leaf, int) or min_leaf < 1:
        raise ModelError(f"min_leaf: expected an int >= 1, got {min_leaf!r}")
    if isinstance(max_depth, bool) or not isinstance(max_depth, int) or max_depth < 0:
        raise ModelError(f"max_depth: expected an int >= 0, got {max_depth!r}")
    tor = np.flatnonzero(ka == _TOR)
    if tor.size:
        Xa = Xa.copy()
        Xa[:, tor] = wrap_angle(Xa[:, tor])
    k = n_classes
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ModelError(f"seed: expected an int >= 0, got {seed!r}")
    rng = np.random.default_rng(seed)
    cx = _Ctx(k, min_leaf, _xlogx(np.arange(ya.shape[0] + 1)), np.arange(k), rng)
    feature: list[int] = [-1]
    thr: list[float] = [0.0]
    thr2: list[float] = [0.0]
    left: list[int] = [-1]
    right: list[int] = [-1]
    proba: list[np.ndarray] = [np.zeros(k)]
    stack = [(0, np.arange(ya.shape[0]), 0)]
    while stack:
        nid, idx, depth = stack.pop()
        yn = ya[idx]
        counts = np.bincount(yn, minlength=k)
        proba[nid] = counts / idx.size
        if (
            np.count_nonzero(counts) <= 1
            or idx.size < 2 * min_leaf
            or depth >= max_depth
            or len(feature) + 2 > MAX_NODES
        ):
            continue
        split = _best_split(Xa[idx], yn, dflt[idx], ka, cx)
        if split is None:
            continue
        f, t, t2, passed = split
        n_pass = int(np.count_nonzero(passed))
        if n_pass < min_leaf or idx.size - n_pass < min_leaf:
            continue  # floating-point placement changed the partition; keep the node a leaf
        lid = len(feature)
        feature[nid], thr[nid], thr2[nid], left[nid], right[nid] = f, t, t2, lid, lid + 1
        for _ in range(2):
            feature.append(-1)
            thr.append(0.0)
            thr2.append(0.0)
            left.append(-1)
            right.append(-1)
            proba.append(np.zeros(k))
        stack.append((lid + 1, idx[~passed], depth + 1))
        stack.append((lid, idx[passed], depth + 1))
    la, ra = np.array(left, dtype=np.int64), np.array(right, dtype=np.int64)
    return TreeModel(
        n_classes=k,
        n_features=Xa.shape[1],
        kinds=ka,
        feature=np.array(feature, dtype=np.int64),
        threshold=np.array(thr, dtype=np.float64),
        threshold2=np.array(thr2, dtype=np.float64),
        left=la,
        right=ra,
        proba=np.vstack(proba),
        depth=_depth(la, ra),
    )
