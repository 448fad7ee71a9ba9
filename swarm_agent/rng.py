"""Counter-based random numbers: a pure function of (seed, agent, tick, stream).

A shared sequential generator would make an agent's draws depend on which other agents were
stepped in the same call. Hashing the coordinates instead gives every agent the same numbers
whether it is stepped alone, in a batch, or in another process, which is what the determinism
contract between batch and distributed runs needs.
"""

from __future__ import annotations

import functools
import zlib
from typing import NamedTuple

import numpy as np

from swarm_agent import accel

__all__ = ["RunSeeds", "draw_base", "run_seeds", "splitmix64", "stream_id", "tick_key", "uniform"]

_K = accel.KernelSet("swarm_agent.rng_kernels")


class RunSeeds(NamedTuple):
    """The seeds of one mining run, derived from its seed by :func:`run_seeds`."""

    engine: int  # the HFA engine's random draws (learned behaviors, batch and live)
    policy: int  # a scripted robot policy (``swarm sim run --behavior random``)
    archers: int  # the archers' AttackMined policy (batch runs and ``swarm sim serve``)


def run_seeds(seed: int) -> RunSeeds:
    """The one derivation of a run's seeds from its seed (world seed = ``seed`` itself): numpy's
    ``SeedSequence(seed)``'s first 32-bit word for the engine, and the first word of each of its
    two spawned children for the policy and the archers. ``swarm sim run``, ``swarm sim serve``
    and the batch runs of ``swarm experiment`` all use it, so a seed means the same run in each.
    """
    root = np.random.SeedSequence(seed)
    policy, archers = (int(s.generate_state(1)[0]) for s in root.spawn(2))
    return RunSeeds(int(root.generate_state(1)[0]), policy, archers)


_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLD = np.uint64(0x9E3779B97F4A7C15)


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, vectorized over a uint64 array."""
    with np.errstate(over="ignore"):
        z = x + _GOLD
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return np.asarray(z ^ (z >> np.uint64(31)))


def stream_id(label: str) -> int:
    """A stable 32-bit stream number for a label (e.g. a behavior name and HFA node path)."""
    return zlib.crc32(label.encode("utf-8"))


_MASK = 0xFFFFFFFFFFFFFFFF


def _mix(x: int) -> int:
    """splitmix64 on one Python int (the per-call key; no numpy overhead)."""
    z = (x + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


@functools.lru_cache(maxsize=64)
def tick_key(seed: int, tick: int) -> int:
    """The part of :func:`draw_base` shared by every stream of a tick (memoised: the runners
    of a batch ask for the same tick)."""
    return _mix(_mix(seed & _MASK) ^ (tick & _MASK))


def draw_base(seed: int, tick: int, stream: int) -> int:
    """The per-call key :func:`uniform` mixes into every agent's uid."""
    return _mix(tick_key(seed, tick) ^ (stream & 0xFFFFFFFF))


def uniform(seed: int, uid: np.ndarray, tick: int, stream: int) -> np.ndarray:
    """Uniform floats in [0, 1), one per entry of ``uid``, reproducible from the coordinates."""
    base = draw_base(seed, tick, stream)
    return np.asarray(_K.uniform(np.asarray(uid, dtype=np.uint64).reshape(-1), np.uint64(base)))
