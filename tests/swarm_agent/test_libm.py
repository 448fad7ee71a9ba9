"""``swarm_agent.libm``: the C library's results, on both kernel paths, whatever numpy's SIMD.

The references are CPython's ``math`` functions, which call the C library; numpy's own
``arctan2`` / ``log2`` may differ from them in the last bit (SVML on AVX-512 CPUs), which is
why the module exists: the comparison with numpy is printed, not asserted, since it depends on
the CPU running the tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_agent import accel, libm


@pytest.fixture(params=[False, True], ids=["python", "compiled"])
def path(request: pytest.FixtureRequest):
    accel.force(request.param)
    yield request.param
    accel.force(True)


def _points(n: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    g = np.random.default_rng(11)
    y, x = g.uniform(-500, 500, n), g.uniform(-500, 500, n)
    # the awkward ones: axes, signed zeros, infinities, NaN, tiny and equal magnitudes
    odd = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 1e-300, 3.0])
    yy, xx = np.meshgrid(odd, odd)
    return np.concatenate([y, yy.ravel()]), np.concatenate([x, xx.ravel()])


def test_arctan2_is_the_c_librarys_on_both_paths(path: bool) -> None:
    y, x = _points()
    got = libm.arctan2(y, x)
    want = np.array([math.atan2(a, b) for a, b in zip(y, x)])
    assert got.tobytes() == want.tobytes()
    print("numpy's arctan2 differs in", int((np.arctan2(y, x) != want).sum()), "of", len(y))


def test_arctan2_broadcasts_and_keeps_shapes(path: bool) -> None:
    y = np.arange(6, dtype=np.float64).reshape(2, 3) - 2.5
    assert libm.arctan2(y, 1.0).shape == (2, 3)
    assert libm.arctan2(y[:, ::2], -1.0).tobytes() == np.array(
        [[math.atan2(v, -1.0) for v in row] for row in y[:, ::2]]
    ).tobytes()
    assert libm.arctan2(np.empty(0), np.empty(0)).shape == (0,)
    assert libm.arctan2(1.0, 1.0).shape == ()


def test_log2_is_the_c_librarys_on_both_paths(path: bool) -> None:
    x = np.concatenate([np.arange(1, 5000, dtype=np.float64), [0.5, 1e-300, 1e300, np.inf]])
    got = libm.log2(x)
    assert got.tobytes() == np.array([math.log2(v) for v in x]).tobytes()
