"""``swarm sim``: the simulator's commands, with learned behaviors wired in.

``sim_bridge.sim_cli`` owns the parser (run, render, serve); this module installs the runner
for library behaviors (``hierarchy``, ``baseline`` or any library HFA), which needs the
controller hierarchy and so cannot live in ``sim_bridge``.
"""

from __future__ import annotations

import time
from typing import Any

from sim_bridge import sim_cli

__all__ = ["library_run", "register"]


def library_run(
    *,
    map_name: str,
    teams: int,
    allocation: str,
    behavior: str,
    steps: int,
    seed: int,
    record: str | None = None,
    record_every: int = 10,
) -> dict[str, Any]:
    """One batch run of a library behavior; the result has ``simulate``'s keys."""
    from sim_bridge.mining.record import Recorder
    from swarm_cli.mining_batch import build, load_library

    lib = load_library()
    known = {"hierarchy", "baseline", *lib.names()}
    if behavior not in known:
        raise LookupError(
            f"unknown behavior {behavior!r} (scripted: {', '.join(sorted(sim_cli.POLICIES))}; "
            f"learned: hierarchy, baseline, or a library HFA such as {sorted(lib.names())[:6]})"
        )
    batch = build(map_name=map_name, teams=teams, behavior=behavior, seed=seed, library=lib)
    recorder = Recorder(batch.world, record_every) if record else None
    t0 = time.perf_counter()
    for _ in range(steps):
        batch.step()
        if recorder is not None:
            recorder.capture(batch.world)
    elapsed = time.perf_counter() - t0
    if recorder is not None and record:
        recorder.save(record)
    w = batch.world
    return {
        **w.score(),
        "steps": steps,
        "seed": seed,
        "map": map_name,
        "teams": teams,
        "allocation": "baseline" if behavior == "baseline" else "hierarchy",
        "behavior": behavior,
        "agents": w.n_mining,
        "archers": w.n - w.n_mining,
        "steps_per_s": steps / elapsed if elapsed > 0 else float("inf"),
        "record": record,
    }


def register(sub: Any) -> None:
    """Add ``swarm sim`` with library behaviors available to ``run``."""
    sim_cli.LIBRARY_RUNNER = library_run
    sim_cli.register(sub)
