"""WanderDraws gives numpy's own Generator values, in order, for interleaved calls, with its
kernel compiled and as plain Python."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.mining.draws import WanderDraws

pytestmark = pytest.mark.usefixtures("kernel_path")  # compiled and Python kernels (conftest)

# Spans: the wander's 41; tiny; one that rejects about half of all 32-bit draws
# (threshold (2**32 - 1 - 2**31) % (2**31 + 1) = 2**31 - 1), so the retry path runs often; and
# the largest supported.
SPANS = (41, 2, 1, 1000, 2**31 + 1, 2**32 - 2)
CALLS = st.lists(
    st.tuples(
        st.sampled_from(("uniform", "integers", "random_then_integers")),
        st.integers(0, 9),
        st.sampled_from(SPANS),
    ),
    min_size=1,
    max_size=60,
)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), CALLS)
def test_interleaved_draws_match_numpy(seed, calls):
    ours, ref = WanderDraws(seed), np.random.default_rng(seed)
    for kind, size, span in calls:
        if kind == "uniform":
            got, want = ours.uniform(-np.pi, np.pi, size), ref.uniform(-np.pi, np.pi, size=size)
        elif kind == "random_then_integers":
            unit, got = ours.random_then_integers(size, 30, 30 + span)
            assert np.array_equal(unit, ref.random(size)) and unit.dtype == np.float64
            want = ref.integers(30, 30 + span, size=size)
        else:
            got, want = ours.integers(30, 30 + span, size), ref.integers(30, 30 + span, size=size)
        assert got.dtype == want.dtype
        assert np.array_equal(got, want), (kind, size, span)
    # The generators end in the same place: the next 64-bit draws agree.
    assert np.array_equal(ours.rng.random(4), ref.random(4))


def test_long_wander_sequence_matches_numpy():
    ours, ref = WanderDraws(11), np.random.default_rng(11)
    sizes = np.random.default_rng(0).integers(0, 25, size=3000)
    for k in sizes.tolist():
        assert np.array_equal(ours.uniform(-np.pi, np.pi, k), ref.uniform(-np.pi, np.pi, size=k))
        assert np.array_equal(ours.integers(30, 71, k), ref.integers(30, 71, size=k))


def test_many_rejections_match_numpy():
    ours, ref = WanderDraws(5), np.random.default_rng(5)
    got = ours.integers(0, 2**31 + 1, 5001)
    assert np.array_equal(got, ref.integers(0, 2**31 + 1, size=5001))
    assert np.array_equal(ours.integers(7, 48, 3), ref.integers(7, 48, size=3))
    unit, got = ours.random_then_integers(4001, 0, 2**31 + 1)  # rejections after the units
    assert np.array_equal(unit, ref.random(4001))
    assert np.array_equal(got, ref.integers(0, 2**31 + 1, size=4001))
    assert np.array_equal(ours.integers(7, 48, 3), ref.integers(7, 48, size=3))


@pytest.mark.parametrize("span", [0, -3, 2**32 - 1, 2**40])
def test_unsupported_ranges_are_refused(span):
    with pytest.raises(ValueError, match="ranges of 1 to 2"):
        WanderDraws(1).integers(10, 10 + span, 3)
