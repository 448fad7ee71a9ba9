"""What the ``Wander`` row op saves the learned archers (issue 11 item 2).

Large map, 4 hierarchy teams, 555 archers on the learned AttackMined: the archers' runtime
tick (thread CPU time, median of ``--steps`` ticks after ``--warmup``) with ``Wander`` stepped
by the registry (its row op withdrawn from the mining row vocabulary before the batch is built)
and as the row op, alternating ``--repeat`` times in one process.

    python benchmarks/bench_archer_rows.py [--warmup 60] [--steps 150] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from swarm_agent.domains.mining import MINING
from swarm_agent.domains.mining import rows as mining_rows
from swarm_agent.registry import FunctionBehavior
from swarm_cli.mining_batch import build, load_library


def archer_tick_us(lib: Any, with_row: bool, warmup: int, steps: int) -> float:
    wander = MINING.get_behavior("Wander")
    assert isinstance(wander, FunctionBehavior)
    vocab = mining_rows.ROWS.behaviors
    entry = vocab[wander._step]
    if not with_row:
        del vocab[wander._step]
    try:
        batch = build(map_name="large", teams=4, behavior="hierarchy", seed=1, library=lib)
        rt = batch.archer_runtime
        assert rt is not None
        for _ in range(warmup):
            batch.step()
        spent: list[float] = []
        tick = rt.tick

        def timed(*a: Any) -> Any:
            t0 = time.thread_time()
            out = tick(*a)
            spent.append(time.thread_time() - t0)
            return out

        rt.tick = timed  # type: ignore[method-assign]
        for _ in range(steps):
            batch.step()
        return statistics.median(spent) * 1e6
    finally:
        vocab[wander._step] = entry


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--warmup", type=int, default=60)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    lib = load_library()
    for _ in range(args.repeat):
        py = archer_tick_us(lib, False, args.warmup, args.steps)
        row = archer_tick_us(lib, True, args.warmup, args.steps)
        print(f"archers' tick (cpu, median): Wander by the registry {py:6.0f} us, "
              f"as a row op {row:6.0f} us")  # fmt: skip


if __name__ == "__main__":
    main()
