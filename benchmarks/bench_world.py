"""Per-step cost of the batch mining world against a bare pymunk step over the same bodies.

Large map, 4 hierarchy teams (84 mining agents) and 555 archers; mining agents run the
scripted RandomPolicy, archers AttackMined. Each measured step is the full lockstep tick
(sense + both policies + world.step). The reference is a second pymunk space with the same
bodies and shapes, given the same positions and velocities each tick and stepped alone.
Also: steps per second on the small map with one team, and the JIT warm-up (the first tick
compiles the numba kernels, or loads them from numba's cache in __pycache__).

    python benchmarks/bench_world.py [--warmup 500] [--steps 500]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pymunk
import pymunk.batch as pb

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.policies import AttackMined, BatchRunner, RandomPolicy
from sim_bridge.mining.world import MiningWorld, slice_frame
from sim_bridge.simulate import ALLOCATIONS
from swarm_agent import accel

FIELDS = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY


def mirror_space(world: MiningWorld) -> pymunk.Space:
    """A space with the same walls, bodies and shapes as the world's."""
    cfg = world.config
    space = pymunk.Space()
    size = cfg.map_size
    corners = [(0.0, 0.0), (size, 0.0), (size, size), (0.0, size)]
    for a, b in zip(corners, corners[1:] + corners[:1]):
        wall = pymunk.Segment(space.static_body, a, b, 1.0)
        wall.friction = 0.0
        space.add(wall)
    for _ in range(world.n):
        body = pymunk.Body(1.0, float("inf"))
        shape = pymunk.Circle(body, cfg.body_radius)
        shape.elasticity, shape.friction = 0.0, 0.0
        space.add(body, shape)
    return space


def mirror_input(world: MiningWorld, io: np.ndarray) -> None:
    """The positions and velocities the world's physics last stepped from, as batch records."""
    ph = world._physics
    pos, vel = ph.last_input
    io[: world.n, ph._p : ph._p + 2] = pos
    io[: world.n, ph._v : ph._v + 2] = vel


def large_ratio(warmup: int, steps: int, seed: int) -> None:
    cfg = MiningConfig.large()
    world = MiningWorld(cfg, [ALLOCATIONS["hierarchy"]] * 4, seed)
    runner = BatchRunner(world, RandomPolicy(cfg, seed + 1), AttackMined(cfg, seed + 2))
    t0 = time.perf_counter()
    runner.step()
    first = time.perf_counter() - t0
    for _ in range(warmup - 1):
        runner.step()
    mirror = mirror_space(world)
    buf = pb.Buffer()
    io = np.zeros_like(world._physics._io)
    buf.set_float_buf(io)

    tick_wall, tick_cpu, bare_wall, bare_cpu = [], [], [], []
    parts = {"sense": [], "policies": [], "world.step": []}
    m, n = world.n_mining, world.n
    for _ in range(steps):
        w0, c0 = time.perf_counter(), time.thread_time()
        runner.step()
        tick_wall.append(time.perf_counter() - w0)
        tick_cpu.append(time.thread_time() - c0)
        # Same inputs the world's physics just stepped from, into the mirror (untimed).
        mirror_input(world, io)
        pb.set_space_bodies(mirror, FIELDS, buf)
        w0, c0 = time.perf_counter(), time.thread_time()
        mirror.step(1.0)
        bare_wall.append(time.perf_counter() - w0)
        bare_cpu.append(time.thread_time() - c0)
    # Breakdown on separate ticks (timing each part alone).
    for _ in range(min(steps, 200)):
        t0 = time.perf_counter()
        frame = world.sense()
        t1 = time.perf_counter()
        runner.out.clear()
        runner.policy.act(slice_frame(frame, 0, m), runner._mining_out)
        runner.archer_policy.act(slice_frame(frame, m, n), runner._archer_out)
        t2 = time.perf_counter()
        world.step(runner.out)
        t3 = time.perf_counter()
        parts["sense"].append(t1 - t0)
        parts["policies"].append(t2 - t1)
        parts["world.step"].append(t3 - t2)

    med = {k: float(np.median(v)) * 1e6 for k, v in parts.items()}
    tw, tc = np.median(tick_wall) * 1e6, np.median(tick_cpu) * 1e6
    bw, bc = np.median(bare_wall) * 1e6, np.median(bare_cpu) * 1e6
    frame = world.sense()
    print(f"large map: {m} mining agents + {n - m} archers, {steps} steps after {warmup} warm-up")
    print(f"  observations per tick: {len(frame.p_owner)}   ore so far: {world.score()['ore']:.0f}")
    mean = np.mean(tick_wall) * 1e6
    print(f"  full tick   median {tw:8.1f} us wall  {tc:8.1f} us cpu   mean {mean:8.1f} us wall")
    print(f"  bare pymunk median {bw:8.1f} us wall  {bc:8.1f} us cpu")
    print(f"  ratio (median)  {tw / bw:5.2f} wall   {tc / bc:5.2f} cpu   (target <= 3)")
    print("  breakdown (median us): " + "  ".join(f"{k} {v:.1f}" for k, v in med.items()))
    hits, misses = jit_cache_counts()
    print(
        f"  JIT warm-up: first tick {first * 1e3:.0f} ms "
        f"({misses} kernels compiled, {hits} loaded from numba's cache)"
    )


def jit_cache_counts() -> tuple[int, int]:
    """(cache hits, cache misses) over the numba kernels used so far."""
    hits = misses = 0
    for disp in accel.dispatchers():
        stats = disp.stats
        hits += sum(stats.cache_hits.values())
        misses += sum(stats.cache_misses.values())
    return hits, misses


def small_rate(steps: int, seed: int) -> None:
    cfg = MiningConfig.small()
    world = MiningWorld(cfg, [ALLOCATIONS["hierarchy"]], seed)
    runner = BatchRunner(world, RandomPolicy(cfg, seed + 1), AttackMined(cfg, seed + 2))
    runner.run(100)
    t0 = time.perf_counter()
    runner.run(steps)
    dt = time.perf_counter() - t0
    print(f"small map, 1 team ({world.n_mining} agents + {world.n - world.n_mining} archers):")
    print(f"  {steps / dt:8.0f} steps/s over {steps} steps  (ore {world.score()['ore']:.0f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    large_ratio(args.warmup, args.steps, args.seed)
    small_rate(2000, args.seed)


if __name__ == "__main__":
    main()
