"""Counter-based random numbers: range, determinism, independence of batching, uniformity."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent import rng
from swarm_agent.context import BatchContext


def _ks(u: np.ndarray) -> float:
    """Kolmogorov-Smirnov distance of the sample from U(0, 1)."""
    s = np.sort(u)
    n = s.size
    hi = np.arange(1, n + 1) / n - s
    lo = s - np.arange(n) / n
    return float(max(hi.max(), lo.max()))


def test_splitmix64_matches_the_reference_sequence() -> None:
    # splitmix64 seeded with 0: the first outputs of the reference generator (Vigna).
    x = np.array([0, 0x9E3779B97F4A7C15], dtype=np.uint64)
    assert rng.splitmix64(x).tolist() == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4]


def test_stream_id_is_a_stable_crc32() -> None:
    assert rng.stream_id("") == 0
    assert rng.stream_id("a") == 0xE8B7BE43
    assert rng.stream_id("Forage#0/1") == rng.stream_id("Forage#0/1")
    assert rng.stream_id("Forage#0/1") != rng.stream_id("Forage#0/2")


@settings(max_examples=100, deadline=None)
@given(
    st.integers(-(2**70), 2**70),
    st.lists(st.integers(0, 2**64 - 1), min_size=1, max_size=40),
    st.integers(-(2**40), 2**40),
    st.integers(0, 2**33),
)
def test_values_in_unit_interval_and_deterministic(
    seed: int, uids: list[int], tick: int, stream: int
) -> None:
    uid = np.array(uids, dtype=np.uint64)
    u = rng.uniform(seed, uid, tick, stream)
    assert u.dtype == np.float64 and u.shape == uid.shape
    assert np.all((u >= 0.0) & (u < 1.0))
    assert np.array_equal(u, rng.uniform(seed, uid.copy(), tick, stream))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32), st.integers(0, 10_000), st.randoms(use_true_random=False))
def test_an_agents_draw_does_not_depend_on_the_batch(seed: int, tick: int, r: object) -> None:
    uid = np.arange(200, dtype=np.uint64) * np.uint64(2654435761)
    full = rng.uniform(seed, uid, tick, 3)
    order = list(range(200))
    r.shuffle(order)  # type: ignore[attr-defined]
    sub = np.array(order[: r.randint(1, 200)])  # type: ignore[attr-defined]
    assert np.array_equal(rng.uniform(seed, uid[sub], tick, 3), full[sub])
    one = int(sub[0])
    assert rng.uniform(seed, uid[one : one + 1], tick, 3)[0] == full[one]


def test_coordinates_each_change_the_draw() -> None:
    uid = np.arange(1000, dtype=np.uint64)
    base = rng.uniform(1, uid, 5, 9)
    for other in (
        rng.uniform(2, uid, 5, 9),
        rng.uniform(1, uid, 6, 9),
        rng.uniform(1, uid, 5, 10),
        rng.uniform(1, uid + np.uint64(1000), 5, 9),
    ):
        assert np.mean(other == base) < 0.01
    assert np.unique(base).size == base.size


def test_roughly_uniform_across_agents_ticks_and_streams() -> None:
    n = 100_000
    across_agents = rng.uniform(7, np.arange(n, dtype=np.uint64), 0, 0)
    # KS critical value at alpha = 1e-4 is about 2.0 / sqrt(n); tolerance is looser.
    assert _ks(across_agents) < 3.0 / np.sqrt(n)
    one = np.array([42], dtype=np.uint64)
    across_ticks = np.array([rng.uniform(7, one, t, 0)[0] for t in range(5000)])
    assert _ks(across_ticks) < 3.0 / np.sqrt(5000)
    across_streams = np.array([rng.uniform(7, one, 0, s)[0] for s in range(5000)])
    assert _ks(across_streams) < 3.0 / np.sqrt(5000)
    # Neighbouring agents (consecutive uids) are not correlated.
    r = np.corrcoef(across_agents[:-1], across_agents[1:])[0, 1]
    assert abs(r) < 0.02
    # Bits look balanced: the mean of each decile bin is near 10 %.
    counts = np.bincount((across_agents * 10).astype(int), minlength=10) / n
    assert np.all(np.abs(counts - 0.1) < 0.005)


def test_a_non_uniform_sample_fails_the_check() -> None:
    """The KS helper can fail: a skewed sample is far from uniform."""
    u = rng.uniform(7, np.arange(10_000, dtype=np.uint64), 0, 0) ** 2
    assert _ks(u) > 0.1


def test_batch_context_draws_by_uid_and_tick() -> None:
    a = BatchContext(4, seed=3, uid=np.array([10, 11, 12, 13]))
    b = BatchContext(1, seed=3, uid=np.array([12]))
    a.tick = b.tick = 17
    assert a.uniform(np.array([2]), 5)[0] == b.uniform(np.array([0]), 5)[0]
    before = a.uniform(np.arange(4), 5)
    a.tick += 1
    assert not np.array_equal(before, a.uniform(np.arange(4), 5))


def test_run_seeds_is_the_one_derivation_of_a_runs_seeds() -> None:
    # the archers' seeds of world seeds 9 and 0 as swarm sim run / serve derived them before
    # the derivation was one function: a seed still means the same run
    assert rng.run_seeds(9).archers == 4053640108 and rng.run_seeds(0).archers == 673228719
    root = np.random.SeedSequence(5)
    children = root.spawn(2)
    assert rng.run_seeds(5) == (int(root.generate_state(1)[0]),
                            int(children[0].generate_state(1)[0]),
                            int(children[1].generate_state(1)[0]))  # fmt: skip
    assert rng.run_seeds(5).policy != rng.run_seeds(5).archers != rng.run_seeds(6).archers
    assert all(0 <= s < 2**32 for s in rng.run_seeds(123))
