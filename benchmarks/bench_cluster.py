"""``swarm experiment fig5`` on Dask against the local process pool: overhead and runs/hour.

Two measurements, each through ``swarm_cli.experiment.execute`` (skip check, progress
bookkeeping, the atomic store of every run), so they are what the command pays:

- **Scheduling overhead per run**: R runs of a runner that does nothing (one step, no world),
  on the process pool (``--jobs``) and on a loopback Dask cluster (``--cluster local:N``: a
  scheduler and N worker processes talking TCP, as on a real cluster). Wall time / R is the
  per-run cost of each path, besides the run itself; the Dask figure includes shipping the
  behavior library with every task and the worker's environment check. The one-off start-up
  (pool spawn, or cluster start + worker check) is printed apart.
- **Runs per hour**: the real mining runner on a small protocol (small map, 1 and 2 teams,
  hierarchy and baseline) with 1 and 2 workers on each path, start-up included.

The machine is shared, so figures move by tens of percent from run to run: each path runs
``--repeat`` times, interleaved, and the best is printed. ``--jobs 1`` runs in this process, so
after its first round its imports and compiled kernels are warm; the other paths start fresh
worker processes every round, as the command does each time it is run.

    python benchmarks/bench_cluster.py [--noop-runs 200] [--runs 2] [--steps 3000] [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# Not swarm_cli.cluster here: pool workers re-import this module, and must not pay for Dask.
from swarm_cli import experiment

NOOP = "bench_cluster:noop_runner"  # imported by name in pool and Dask workers


def noop_runner(**kw: Any) -> dict[str, Any]:
    """No world: the smallest result the protocol accepts."""
    ticks = list(range(0, kw["steps"] + 1, kw["sample_every"]))
    return {"ore": 0.0, "series": {"tick": ticks, "ore": [0.0] * len(ticks)}}


def _timed(
    protocol: experiment.Protocol, runner: str, *, jobs: int, dask: int | None
) -> tuple[float, float, experiment.Report]:
    """(start-up seconds, run seconds, report) of one fresh execution."""
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        if dask is None:
            start = 0.0  # the pool starts inside execute; its spawn cost is in the runs
            report = experiment.execute(protocol, out, jobs=jobs, runner=runner, progress=None)
            return start, time.perf_counter() - t0, report
        from swarm_cli import cluster

        lib = cluster.library_for(protocol.library_dir)
        with cluster.connect(f"local:{dask}", library_dir=lib, stream=None) as session:
            start = time.perf_counter() - t0
            t1 = time.perf_counter()
            report = experiment.execute(
                protocol, out, runner=runner, progress=None, cluster=session
            )
            return start, time.perf_counter() - t1, report


PATHS = (
    ("pool, --jobs 1", 1, None),
    ("pool, --jobs 2", 2, None),
    ("dask, --cluster local:1", 1, 1),
    ("dask, --cluster local:2", 2, 2),
)


def _rounds(
    protocol: experiment.Protocol, runner: str, n: int, repeat: int
) -> dict[str, tuple[float, float]]:
    """Best (start-up, run seconds) of each path over ``repeat`` rounds, paths interleaved so
    a burst of load from elsewhere does not land on one path only."""
    best: dict[str, tuple[float, float]] = {}
    for _ in range(max(1, repeat)):
        for label, jobs, dask in PATHS:
            start, secs, rep = _timed(protocol, runner, jobs=jobs, dask=dask)
            assert rep.done == n and not rep.failures, rep.failures[:3]
            if label not in best or start + secs < sum(best[label]):
                best[label] = (start, secs)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noop-runs", type=int, default=200, help="runs for the overhead figure")
    ap.add_argument("--runs", type=int, default=2, help="runs per configuration (runs/hour)")
    ap.add_argument("--steps", type=int, default=3000, help="steps per run (runs/hour)")
    ap.add_argument("--repeat", type=int, default=2, help="rounds over the paths; best is kept")
    args = ap.parse_args()
    print(f"cpus: {os.cpu_count()}; load average: {os.getloadavg()[0]:.1f}")

    noop = experiment.build_protocol(
        "smoke", runs=args.noop_runs, steps=1, sample_every=1, maps=["small"], teams=[1],
        behaviors=["hierarchy"],
    )  # fmt: skip
    print(f"\nscheduling overhead per run ({args.noop_runs} runs that do nothing)")
    for label, (start, secs) in _rounds(noop, NOOP, args.noop_runs, args.repeat).items():
        per = secs / args.noop_runs * 1e3
        extra = f"; start-up {start:.2f} s" if start else ""
        print(f"  {label:34s} {per:7.2f} ms/run ({secs:.2f} s){extra}")

    real = experiment.build_protocol(
        "smoke", runs=args.runs, steps=args.steps, sample_every=args.steps // 10,
        maps=["small"], teams=[1, 2],
    )  # fmt: skip
    n = len(real.tasks())
    print(
        f"\nruns per hour, mining runner ({n} runs: small map, 1 and 2 teams, {args.steps} steps)"
    )
    rates = {}
    for label, (start, secs) in _rounds(real, experiment.DEFAULT_RUNNER, n, args.repeat).items():
        rates[label] = n / (start + secs) * 3600
        print(
            f"  {label:34s} {rates[label]:8.0f} runs/h  ({start + secs:.1f} s"
            + (f", of which start-up {start:.1f} s)" if start else ")")
        )
    ratio = rates[PATHS[3][0]] / rates[PATHS[1][0]]
    print(f"\ndask local:2 / pool --jobs 2 (runs per hour): {ratio:.2f}")


if __name__ == "__main__":
    main()
