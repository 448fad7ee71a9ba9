"""Per-step cost of the mining scenario with everything on learned HFAs (issue: experiments).

Large map, 4 hierarchy teams (84 mining agents under 47 controllers) and 555 archers, every
robot and controller running the trained library (deploy/library/mining), archers running the
learned AttackMined. Reported beside a bare ``pymunk.Space.step`` over the same bodies in the
same run (bench_world's mirror space), plus steps per second, the small-map figures, and the
paper profile's projected wall time on this machine (50 runs x 100,000 steps x 12
configurations over 2 cores, from per-configuration step rates).

    python benchmarks/bench_mining_learned.py [--warmup 200] [--steps 300]

Last, the large map with 4 hierarchy teams is measured again part by part (world sense and
step, robots, controllers, learned archers), each as a multiple of the bare pymunk step, by
wall time and by this thread's CPU time (what a loaded machine disturbs less; the CPU-time
columns and projection are for comparing runs on a busy machine).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pymunk.batch as pb
from bench_world import FIELDS, mirror_input, mirror_space

from swarm_cli.mining_batch import build, load_library


def measure(map_name: str, teams: int, behavior: str, warmup: int, steps: int) -> dict:
    lib = load_library()
    batch = build(map_name=map_name, teams=teams, behavior=behavior, seed=1, library=lib)
    world = batch.world
    for _ in range(warmup):
        batch.step()
    mirror = mirror_space(world)
    buf = pb.Buffer()
    io = np.zeros_like(world._physics._io)
    buf.set_float_buf(io)
    tick, bare, tick_cpu, bare_cpu = [], [], [], []
    for _ in range(steps):
        t0, c0 = time.perf_counter(), time.thread_time()
        batch.step()
        tick.append(time.perf_counter() - t0)
        tick_cpu.append(time.thread_time() - c0)
        mirror_input(world, io)
        pb.set_space_bodies(mirror, FIELDS, buf)
        t0, c0 = time.perf_counter(), time.thread_time()
        mirror.step(1.0)
        bare.append(time.perf_counter() - t0)
        bare_cpu.append(time.thread_time() - c0)
    t, b = statistics.median(tick), statistics.median(bare)
    tc, bc = statistics.median(tick_cpu), statistics.median(bare_cpu)
    return {
        "tick_ms": t * 1e3,
        "bare_ms": b * 1e3,
        "ratio": t / b,
        "steps_per_s": 1.0 / t,
        "cpu_ratio": tc / bc if bc > 0 else float("nan"),
        "cpu_steps_per_s": 1.0 / tc if tc > 0 else float("nan"),
    }


def parts(
    map_name: str,
    teams: int,
    behavior: str,
    warmup: int,
    steps: int,
    cpu: bool = False,
    controller_tables: bool | None = None,
) -> None:
    """Where one configuration's tick goes: the world (sense, step) and the decision layer
    (robots, controllers, learned archers), each as a multiple of the bare pymunk step
    (``cpu``: this thread's CPU time, which a loaded machine disturbs less than wall time;
    ``controller_tables``: the controllers' tick path, see ``HierarchyRuntime.use_tables``)."""
    lib = load_library()
    batch = build(map_name=map_name, teams=teams, behavior=behavior, seed=1, library=lib)
    if batch.hierarchy is not None:
        batch.hierarchy.use_tables = controller_tables
    world = batch.world
    for _ in range(warmup):
        batch.step()
    spent: dict[str, float] = {}
    series: dict[str, list[float]] = {}

    clock = time.thread_time if cpu else time.perf_counter

    def timed(obj: object, name: str, label: str) -> None:
        fn = getattr(obj, name)

        def wrapper(*a: object, **k: object) -> object:
            t0 = clock()
            out = fn(*a, **k)
            spent[label] = spent.get(label, 0.0) + clock() - t0
            return out

        setattr(obj, name, wrapper)  # instance attribute: shadows the method for this run

    timed(world, "sense", "world.sense")
    timed(world, "step", "world.step")
    timed(batch.robots, "observe", "robots.observe")
    timed(batch.robots, "step", "robots.step")
    if batch.hierarchy is not None:
        timed(batch.hierarchy, "step_controllers", "controllers")
    if batch.archer_runtime is not None:
        timed(batch.archer_runtime, "tick", "archers (learned)")
    mirror = mirror_space(world)
    buf = pb.Buffer()
    io = np.zeros_like(world._physics._io)
    buf.set_float_buf(io)
    bare = []
    for _ in range(steps):
        spent.clear()
        batch.step()
        for k, v in spent.items():
            series.setdefault(k, []).append(v)
        mirror_input(world, io)
        pb.set_space_bodies(mirror, FIELDS, buf)
        t0 = clock()
        mirror.step(1.0)
        bare.append(clock() - t0)
    b = statistics.median(bare)
    what = "cpu" if cpu else "wall"
    path = {None: "", True: ", controllers on tables", False: ", controllers interpreted"}
    print(
        f"parts of {map_name} / {teams} {behavior} ({what}: median us, x bare pymunk "
        f"{b * 1e6:.0f} us{path[controller_tables]}):"
    )
    decision = 0.0
    for k, v in series.items():
        m = statistics.median(v)
        if k in ("controllers", "robots.step", "archers (learned)"):
            decision += m
        print(f"  {k:<18} {m * 1e6:7.0f}  {m / b:5.2f}x")
    print(f"  {'decision layer':<18} {decision * 1e6:7.0f}  {decision / b:5.2f}x  (target <= 0.5x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument(
        "--parts-only",
        action="store_true",
        help="only the part-by-part breakdown (CPU time), with the controllers interpreted "
        "and on tables, --repeat times each, alternating",
    )
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if args.parts_only:
        for _ in range(args.repeat):
            for use in (False, True):
                parts("large", 4, "hierarchy", args.warmup, args.steps, True, use)
        return
    rates: dict[tuple[str, int, str], float] = {}
    cpu_rates: dict[tuple[str, int, str], float] = {}
    print(f"{'map':<6} {'teams':>5} {'behavior':<10} {'tick ms':>8} {'pymunk ms':>9} "
          f"{'ratio':>6} {'steps/s':>8} {'cpu ratio':>9} {'cpu st/s':>8}")  # fmt: skip
    for map_name in ("small", "large"):
        for teams in (1, 2, 4):
            for behavior in ("hierarchy", "baseline"):
                r = measure(map_name, teams, behavior, args.warmup, args.steps)
                rates[(map_name, teams, behavior)] = r["steps_per_s"]
                cpu_rates[(map_name, teams, behavior)] = r["cpu_steps_per_s"]
                print(f"{map_name:<6} {teams:>5} {behavior:<10} {r['tick_ms']:8.2f} "
                      f"{r['bare_ms']:9.3f} {r['ratio']:6.1f} {r['steps_per_s']:8.0f} "
                      f"{r['cpu_ratio']:9.1f} {r['cpu_steps_per_s']:8.0f}")  # fmt: skip
    seconds = sum(50 * 100_000 / s for s in rates.values()) / 2  # two cores
    cpu_seconds = sum(50 * 100_000 / s for s in cpu_rates.values()) / 2
    print(
        f"paper profile (50 x 100,000 steps x 12 configs, 2 cores): {seconds / 3600:.0f} h "
        f"(from cpu time: {cpu_seconds / 3600:.0f} h; target <= 6 h)"
    )
    parts("large", 4, "hierarchy", args.warmup, args.steps)
    parts("large", 4, "hierarchy", args.warmup, args.steps, cpu=True)


if __name__ == "__main__":
    main()
