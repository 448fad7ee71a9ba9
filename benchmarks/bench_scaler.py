"""Scaler cost on the mining hierarchy at 10^3, 10^4 and 10^5 agents in Table-1 proportions.

Prints, per fleet size, the median of 5 runs of: ``scale`` (Algorithm 1 + the node tree),
``assign`` (ids into slots), a sticky ``assign`` after one agent left (``previous`` given) and
``to_dict`` (the NODE dict the host publishes), with the cost per agent to show linearity.

    python benchmarks/bench_scaler.py
"""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller_host.scaler import assign, scale
from controller_host.spec import load_spec

MINING = Path(__file__).resolve().parents[1] / "deploy" / "hierarchies" / "mining.toml"
TEAM = {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}  # Table 1, one team
REPEATS = 5


def table1_counts(total: int) -> dict[str, int]:
    """``total`` agents split in Table-1 proportions (largest remainder, sums to ``total``)."""
    per_team = sum(TEAM.values())
    exact = {t: total * n / per_team for t, n in TEAM.items()}
    counts = {t: int(x) for t, x in exact.items()}
    for t in sorted(exact, key=lambda t: counts[t] - exact[t])[: total - sum(counts.values())]:
        counts[t] += 1
    return counts


def median_time(fn: Callable[[], Any]) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    spec = load_spec(MINING)
    print(f"mining hierarchy, Table-1 proportions, median of {REPEATS}")
    header = f"{'agents':>7} {'ctrls':>6} {'unalloc':>7} | {'scale':>8} {'us/agent':>8} | "
    header += f"{'assign':>8} {'us/agent':>8} | {'sticky':>8} | {'to_dict':>8}"
    print(header)
    for total in (10**3, 10**4, 10**5):
        counts = table1_counts(total)
        ids = {t: [f"{t}-{i}" for i in range(n)] for t, n in counts.items()}
        t_scale, scaled = median_time(functools.partial(scale, spec, counts))
        t_assign, placed = median_time(functools.partial(assign, scaled, ids))
        # one shield leaves: rescale and reassign against the previous placement
        left = {**ids, "shield": ids["shield"][1:]}
        rescaled = scale(spec, {t: len(v) for t, v in left.items()})
        t_sticky, _ = median_time(functools.partial(assign, rescaled, left, placed))
        t_dict, _ = median_time(placed.to_dict)
        n_ctrl = sum(scaled.controller_counts().values())
        unalloc = sum(scaled.unallocated.values())
        print(
            f"{total:>7} {n_ctrl:>6} {unalloc:>7} | {t_scale * 1e3:>6.1f}ms"
            f" {t_scale / total * 1e6:>8.2f} | {t_assign * 1e3:>6.1f}ms"
            f" {t_assign / total * 1e6:>8.2f} | {t_sticky * 1e3:>6.1f}ms"
            f" | {t_dict * 1e3:>6.1f}ms"
        )


if __name__ == "__main__":
    main()
