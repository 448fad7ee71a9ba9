"""Same results check: ``swarm sim run --json`` of two checkouts on fixed seeds, compared
apart from timing fields (issue 11 "Same results").

    python benchmarks/compare_sim_runs.py REF_CHECKOUT [--steps 800] [--jobs 2]

Runs every configuration (hierarchy, baseline and random behaviors; both maps; 1 and 4 teams)
in this checkout and in ``REF_CHECKOUT`` and prints, per configuration, whether the JSON
objects are identical once the timing fields are dropped. Exit status 1 if any differs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
TIMING = {"seconds", "wall_s", "steps_per_s", "elapsed_s", "time_s", "ms_per_step"}


def run(checkout: Path, map_name: str, teams: int, behavior: str, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    out = subprocess.run(
        [sys.executable, "-m", "swarm_cli.main", "sim", "run", "--map", map_name, "--teams",
         str(teams), "--behavior", behavior, "--steps", str(steps), "--seed", "1", "--json"],
        cwd=checkout, env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return _strip(json.loads(out.stdout))


def _strip(d: object) -> object:
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in TIMING}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ref", type=Path)
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    configs = list(
        itertools.product(("small", "large"), (1, 4), ("hierarchy", "baseline", "random"))
    )
    jobs = [(c, p) for c in configs for p in (HERE, args.ref.resolve())]
    with ThreadPoolExecutor(args.jobs) as pool:
        res = list(pool.map(lambda j: run(j[1], *j[0], args.steps), jobs))
    bad = 0
    for i, c in enumerate(configs):
        a, b = res[2 * i], res[2 * i + 1]
        same = a == b
        bad += not same
        print(f"{c[0]:<6} {c[1]} {c[2]:<10} {'identical' if same else 'DIFFERENT'}")
    print(f"{len(configs) - bad}/{len(configs)} identical ({args.steps} steps, seed 1)")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
