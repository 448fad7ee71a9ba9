"""The mining world in batch mode: :func:`simulate` steps a world with a scripted behavior for
the mining teams and the scripted AttackMined for the archers and returns the score
(``swarm sim run``, whose command line is :mod:`swarm_cli.sim_cmd`); :func:`run_world` steps any
world and records it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.policies import POLICIES, AttackMined, BatchRunner, resolve_policy
from sim_bridge.mining.world import MiningWorld
from swarm_agent.rng import run_seeds

__all__ = ["ALLOCATIONS", "MAPS", "POLICIES", "run_world", "simulate"]

# Table 1 of the paper, per team: h = controller hierarchy, b = baseline.
ALLOCATIONS: dict[str, dict[str, int]] = {
    "hierarchy": {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7},
    "baseline": {"infantry": 8, "shield": 5, "excavator": 1, "seeker": 5, "spotter": 2},
}
MAPS = {"small": MiningConfig.small, "large": MiningConfig.large}


def simulate(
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
    """Run one batch simulation and return its result (what ``--json`` prints)."""
    factory = resolve_policy(behavior)
    config = MAPS[map_name]()
    world = MiningWorld(config, [ALLOCATIONS[allocation]] * teams, seed)
    seeds = run_seeds(seed)
    runner = BatchRunner(world, factory(config, seeds.policy), AttackMined(config, seeds.archers))
    return run_world(
        world,
        runner.step,
        steps=steps,
        record=record,
        record_every=record_every,
        meta={
            "seed": seed,
            "map": map_name,
            "teams": teams,
            "allocation": allocation,
            "behavior": behavior,
        },
    )


def run_world(
    world: MiningWorld,
    step: Callable[[], None],
    *,
    steps: int,
    record: str | None,
    record_every: int,
    meta: dict[str, Any],
) -> dict[str, Any]:
    """Step ``world`` (through ``step``) ``steps`` times, recording if asked; the result map."""
    recorder = None
    if record:
        from sim_bridge.mining.record import Recorder

        recorder = Recorder(world, record_every)
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
        if recorder is not None:
            recorder.capture(world)
    elapsed = time.perf_counter() - t0
    if recorder is not None and record:
        recorder.save(record)
    return {
        **world.score(),
        "steps": steps,
        **meta,
        "agents": world.n_mining,
        "archers": world.n - world.n_mining,
        "steps_per_s": steps / elapsed if elapsed > 0 else float("inf"),
        "record": record,
    }
