"""Fit and predict times of the HiTAB tree and 1-NN on demonstration-like data.

Data: 10 mixed features (7 continuous, 2 categorical, 1 toroidal), 4 classes decided by a few
rectangular / categorical / angular rules plus 3% label noise, about half the samples default.
Prints medians over repeated runs:

    python benchmarks/bench_fit.py [--repeats 15] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from swarm_agent.learning import FeatureKind, fit_knn, fit_tree, sample_classes

KINDS = [FeatureKind.CONTINUOUS] * 7 + [FeatureKind.CATEGORICAL] * 2 + [FeatureKind.TOROIDAL]


def make_data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, y, is_default) with the column layout of KINDS."""
    rng = np.random.default_rng(seed)
    X = np.column_stack(
        [
            rng.uniform(0.0, 1.0, (n, 7)),
            rng.integers(0, 3, (n, 2)).astype(float),
            rng.uniform(-math.pi, math.pi, n),
        ]
    )
    y = np.where(X[:, 0] > 0.5, 1, 0) + np.where(X[:, 7] == 1.0, 2, 0)
    y = np.where(np.abs(X[:, 9]) < 1.0, 3, y)
    noise = rng.random(n) < 0.03
    y[noise] = rng.integers(0, 4, int(noise.sum()))
    return X, y, rng.random(n) < 0.5


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up: first-call allocations are not what a retrain costs
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    Q, _, _ = make_data(10_000, args.seed + 1)
    u = np.random.default_rng(args.seed + 2).random(10_000)
    print(f"{'model':6} {'n':>6} {'fit ms':>9} {'predict 10k ms':>15} {'nodes':>6} {'depth':>6}")
    for n in (100, 1000):
        X, y, dflt = make_data(n, args.seed)
        tree = fit_tree(X, y, is_default=dflt, kinds=KINDS, n_classes=4)
        knn = fit_knn(X, y, kinds=KINDS, n_classes=4)
        fit_t = median_ms(
            lambda X=X, y=y, d=dflt: fit_tree(X, y, is_default=d, kinds=KINDS, n_classes=4),
            args.repeats,
        )
        pred_t = median_ms(lambda m=tree: m.predict_proba(Q), args.repeats)
        print(f"{'tree':6} {n:>6} {fit_t:>9.2f} {pred_t:>15.2f} {tree.n_nodes:>6} {tree.depth:>6}")
        fit_k = median_ms(lambda X=X, y=y: fit_knn(X, y, kinds=KINDS, n_classes=4), args.repeats)
        pred_k = median_ms(lambda m=knn: m.predict_proba(Q), args.repeats)
        print(f"{'knn':6} {n:>6} {fit_k:>9.2f} {pred_k:>15.2f} {'-':>6} {'-':>6}")
    proba = tree.predict_proba(Q)
    samp = median_ms(lambda: sample_classes(proba, u), args.repeats)
    print(f"sample_classes over 10k rows: {samp:.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
