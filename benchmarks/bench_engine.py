"""Engine tick and fit time: a two-level HFA with 5 features over N agents in a trivial world.

The world is a few numpy arrays, so the figures are the engine's own cost: grouping agents by
state, stepping behaviors, computing features, evaluating the fitted trees, sampling and moving.
Target: at most 1 µs per agent and tick at N = 10,000.

The tick table is printed for each kernel path (swarm_agent.accel): ``python`` (what a robot
process runs: the kernels as plain Python, numba never loaded) and ``compiled`` (a batch runner).

    python benchmarks/bench_engine.py                 # tables, both paths
    python benchmarks/bench_engine.py --path python   # one path only
    python benchmarks/bench_engine.py --profile       # plus a cProfile of the N = 10,000 tick
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import time
from collections.abc import Mapping

import numpy as np

from swarm_agent import accel
from swarm_agent.context import BatchContext
from swarm_agent.engine import Runner
from swarm_agent.hfa import DONE, HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues, ground, param
from swarm_agent.training import fit_hfa

CAT, CONT, TOR = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS, FeatureKind.TOROIDAL
REG = Registry("bench")


class Plane(BatchContext):
    """Agents on a plane with a heading; behaviors write a velocity."""

    def __init__(self, n: int, seed: int = 0) -> None:
        super().__init__(n, seed=seed)
        r = np.random.default_rng(seed)
        self.pos = r.uniform(-10, 10, (n, 2))
        self.heading = r.uniform(-np.pi, np.pi, n)
        self.vel = np.zeros((n, 2))

    def positions(self, idx: np.ndarray) -> np.ndarray:
        return self.pos[idx]

    def advance(self) -> None:
        self.pos = np.clip(self.pos + 0.1 * self.vel, -10, 10)
        self.vel[:] = 0.0
        self.tick += 1


@REG.target("Origin")
def _origin(ctx: Plane, idx: np.ndarray) -> TargetValues:
    k = len(idx)
    return TargetValues(np.zeros((k, 2)), np.zeros(k, dtype=np.int64), np.ones(k, dtype=bool))


@REG.behavior("Move", params=("target",))
def _move(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    ctx.vel[idx] = targets["target"].pos - ctx.pos[idx]


@REG.behavior("Turn", args=("rate",))
def _turn(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues], rate: float) -> None:
    h = ctx.heading[idx] + rate
    ctx.heading[idx] = (h + np.pi) % (2 * np.pi) - np.pi
    ctx.vel[idx] = np.column_stack((np.cos(h), np.sin(h)))


@REG.behavior("Idle")
def _idle(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    ctx.vel[idx] = 0.0


@REG.feature("PosX", kind=CONT)
def _px(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return ctx.pos[idx, 0]


@REG.feature("PosY", kind=CONT)
def _py(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return ctx.pos[idx, 1]


@REG.feature("Dist", kind=CONT, params=("target",))
def _dist(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return np.hypot(*(targets["target"].pos - ctx.pos[idx]).T)


@REG.feature("Quadrant", kind=CAT)
def _quad(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    p = ctx.pos[idx]
    return (p[:, 0] > 0) * 2.0 + (p[:, 1] > 0)


@REG.feature("Heading", kind=TOR)
def _heading(ctx: Plane, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return ctx.heading[idx]


FEATURES = (
    FeatureSpec("x", "PosX", CONT),
    FeatureSpec("y", "PosY", CONT),
    FeatureSpec("d", "Dist", CONT, (("target", param("A")),)),
    FeatureSpec("q", "Quadrant", CAT),
    FeatureSpec("h", "Heading", TOR),
)


def _samples(n_states: int, per_state: int, rng: np.random.Generator, stay: float) -> list[Sample]:
    """Noisy rule-based demonstrations, so trees have a few levels and mixed leaves."""
    out = []
    for s in range(n_states):
        for _ in range(per_state):
            x, y = rng.uniform(-10, 10, 2)
            h = rng.uniform(-np.pi, np.pi)
            f = (x, y, float(np.hypot(x, y)), float((x > 0) * 2 + (y > 0)), h)
            # The next state depends on the current one, so agents keep cycling through states.
            nxt = 1 + (s + int((x > 0) + (y > 3) + (h > 1.0))) % (n_states - 1)
            if rng.random() < 0.2:
                nxt = int(rng.integers(1, n_states))
            if s > 0 and rng.random() < stay:  # "keep going" presses: states last a while
                nxt = s
            out.append(Sample(s, nxt, f, nxt == s))
    return out


def build(seed: int = 0) -> tuple[HFA, HFA]:
    """Child Sweep(A) (3 states) and top level Patrol (4 states), both fitted."""
    rng = np.random.default_rng(seed)
    child = HFA(
        "Sweep",
        params=("A",),
        states=(
            StateSpec("start"),
            StateSpec("left", "Turn", args=(("rate", 0.2),)),
            StateSpec("right", "Turn", args=(("rate", -0.2),)),
        ),
        features=FEATURES,
        samples=tuple(_samples(3, 30, rng, 0.5)),
    )
    top = HFA(
        "Patrol",
        states=(
            StateSpec("start"),
            StateSpec("sweep", "Sweep", bind=(("A", ground("Origin")),)),
            StateSpec("home", "Move", bind=(("target", ground("Origin")),)),
            StateSpec("rest", "Idle"),
        ),
        params=("A",),
        features=FEATURES,
        samples=tuple(_samples(4, 40, rng, 0.8)),
    )
    return fit_hfa(child), fit_hfa(top)


def tick_times(n: int, ticks: int, warmup: int = 20) -> tuple[list[float], list[float], Runner]:
    child, top = build()
    lib = Library()
    lib.put(child)
    lib.put(top)
    world = Plane(n)
    runner = Runner(world, REG, lib)
    runner.command(np.arange(n), "Patrol", {"A": ground("Origin")})
    engine, world_t = [], []
    for i in range(warmup + ticks):
        t0 = time.perf_counter()
        runner.step()
        t1 = time.perf_counter()
        world.advance()
        t2 = time.perf_counter()
        if i >= warmup:
            engine.append(t1 - t0)
            world_t.append(t2 - t1)
    return engine, world_t, runner


def fit_times(n_samples: int, reps: int) -> list[float]:
    rng = np.random.default_rng(n_samples)
    kinds = [CONT] * 6 + [CAT] * 2 + [TOR] * 2
    feats = tuple(FeatureSpec(f"f{j}", "PosX", k) for j, k in enumerate(kinds))
    states = (
        StateSpec("start"),
        *(StateSpec(f"s{i}", "Idle") for i in range(1, 5)),
        StateSpec("done", DONE),
    )
    smp = []
    for _ in range(n_samples):
        x = rng.uniform(-3, 3, 10)
        x[6:8] = rng.integers(0, 4, 2)
        s = int(rng.integers(0, 5))
        nxt = 1 + int((x[0] > 0) + (x[1] > 1) + (x[6] == 2) + (np.cos(x[8]) > 0)) % 4
        if rng.random() < 0.1:
            nxt = int(rng.integers(1, 5))
        smp.append(Sample(s, nxt, tuple(float(v) for v in x), nxt == s))
    h = HFA("FitMe", states=states, features=feats)
    h = h.with_samples(smp)
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fit_hfa(h)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--profile", action="store_true", help="cProfile the N = 10,000 tick")
    ap.add_argument("--path", choices=("python", "compiled", "both"), default="both")
    args = ap.parse_args()
    paths = ("python", "compiled") if args.path == "both" else (args.path,)
    for path in paths:  # python first: it must not have numba loaded
        accel.force(path == "compiled")
        tick_table(path)
    if args.path == "python":
        import sys

        print(f"numba loaded: {'numba' in sys.modules}")
    fit_table()
    if args.profile:
        profile()


def tick_table(path: str) -> None:
    """The tick table on one kernel path."""
    print(f"Engine tick ({path} kernels): two-level HFA (4 + 3 states), 5 features, fitted trees")
    print(f"{'N':>7} {'tick median':>12} {'per agent':>11} {'world':>9}  states top / child")
    for n, ticks in ((1, 400), (100, 300), (1_000, 200), (10_000, 100)):
        eng, wt, runner = tick_times(n, ticks)
        med = statistics.median(eng)
        root = runner.roots[0]
        child = root.states[1].child
        assert child is not None
        top_counts = np.bincount(root.state, minlength=4).tolist()
        in_sweep = root.state == 1
        child_counts = np.bincount(child.state[in_sweep], minlength=3).tolist()
        print(
            f"{n:>7} {med * 1e3:>9.3f} ms {med / n * 1e6:>8.2f} µs "
            f"{statistics.median(wt) * 1e3:>6.3f} ms  {top_counts} / {child_counts}"
        )
    print()


def fit_table() -> None:
    """fit_hfa's time at two sample counts."""
    print("fit_hfa: 5 states (one Done), 10 features (6 continuous, 2 categorical, 2 toroidal)")
    for n, reps in ((100, 15), (1_000, 5)):
        ft = fit_times(n, reps)
        print(f"  {n:>5} samples: median {statistics.median(ft) * 1e3:8.1f} ms over {reps} fits")


def profile() -> None:
    """cProfile of 50 ticks at N = 10,000."""
    child, top = build()
    lib = Library()
    lib.put(child)
    lib.put(top)
    world = Plane(10_000)
    runner = Runner(world, REG, lib)
    runner.command(np.arange(10_000), "Patrol", {"A": ground("Origin")})
    for _ in range(20):
        runner.step()
        world.advance()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(50):
        runner.step()
        world.advance()
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(18)
    print("\ncProfile, 50 ticks at N = 10,000, by own time:")
    print(buf.getvalue())


if __name__ == "__main__":
    main()
