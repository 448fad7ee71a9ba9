"""Same seed, same trajectory; snapshot and restore continue bit-identically."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from sim_bridge.mining import world as world_mod
from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.policies import AttackMined, BatchRunner, RandomPolicy
from sim_bridge.mining.rules import STATE_ARRAYS
from sim_bridge.mining.world import MiningWorld
from swarm_agent import accel
from swarm_agent.domains.mining_types import Action, ObjType
from swarm_agent.hardware import ActuatorFrame

TEAM = {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}


def random_actuation(world: MiningWorld, rng: np.random.Generator) -> ActuatorFrame:
    """Random velocities, faces and actions with targets near the acting agent's id range."""
    n = world.n
    act = ActuatorFrame.zeros(n)
    act.vel[:] = rng.normal(0.0, 1.5, (n, 2))
    act.face[:] = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(-4, 4, n))
    act.action[:] = rng.integers(0, len(Action), n)
    act.target[:] = rng.integers(-1, n + len(world.state.dep_pos), n)
    return act


def run_random(seed: int, steps: int) -> list[np.ndarray]:
    world = MiningWorld(MiningConfig.small(), [TEAM, TEAM], seed)
    rng = np.random.default_rng(seed + 100)
    out = []
    for _ in range(steps):
        world.step(random_actuation(world, rng))
        out.append(world.state.pos.copy())
    return out


def test_same_seed_same_trajectory_bit_for_bit():
    a = run_random(7, 300)
    b = run_random(7, 300)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = run_random(8, 300)
    assert not np.array_equal(a[-1], c[-1])


def lethal_world(seed: int) -> tuple[MiningWorld, BatchRunner]:
    """Archers that hit hard, so agents get disabled, recover and respawn within the test."""
    cfg = MiningConfig.small()
    specs = list(cfg.specs)
    specs[ObjType.ARCHER] = dataclasses.replace(
        specs[ObjType.ARCHER], attack_damage=50.0, attack_accuracy=1.0, attack_range=60.0
    )
    for kind in (ObjType.INFANTRY, ObjType.EXCAVATOR):  # recover within the test too
        specs[kind] = dataclasses.replace(specs[kind], disable_ticks=30)
    cfg = dataclasses.replace(cfg, specs=tuple(specs), rebuild_every=64)
    world = MiningWorld(cfg, [TEAM], seed)
    return world, BatchRunner(world, RandomPolicy(cfg, seed), AttackMined(cfg, seed + 1))


def trajectory(world: MiningWorld, runner: BatchRunner, steps: int) -> dict[str, np.ndarray]:
    keys = ("pos", "vel", "heading", "health", "disabled", "ore")
    out: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    for _ in range(steps):
        runner.step()
        for k in keys:
            out[k].append(getattr(world.state, k).copy())
    return {k: np.stack(v) for k, v in out.items()}


def assert_plain(x, path="snapshot"):
    """Only numbers, strings, lists, dicts and non-object numpy arrays."""
    if isinstance(x, dict):
        for k, v in x.items():
            assert isinstance(k, str), path
            assert_plain(v, f"{path}.{k}")
    elif isinstance(x, list | tuple):
        for i, v in enumerate(x):
            assert_plain(v, f"{path}[{i}]")
    elif isinstance(x, np.ndarray):
        assert x.dtype != object, path
    else:
        assert x is None or isinstance(x, bool | int | float | str), (path, type(x))


def test_snapshot_restore_continues_identically():
    world, runner = lethal_world(3)
    trajectory(world, runner, 100)  # crosses rebuilds at 64; snapshot mid-chunk
    snap = world.snapshot()
    assert_plain(snap)
    json.dumps(snap["config"])
    at_snap = {k: np.copy(getattr(world.state, k)) for k in STATE_ARRAYS}
    # Policies keep their own state: clone them by replaying them to the same tick.
    _, ref_runner = lethal_world(3)
    trajectory(ref_runner.world, ref_runner, 100)
    cont = trajectory(world, runner, 100)  # crosses rebuilds at 128 and 192
    assert world.score()["losses"]["infantry"] > 0  # the rules really ran
    assert world.state.disabled_until.max() > 0 and world.score()["archer_deaths"] > 0

    restored = MiningWorld.restore(snap)
    assert restored.tick == 100
    for k, v in at_snap.items():
        assert np.array_equal(getattr(restored.state, k), v), k
    ref_runner.world = restored
    again = trajectory(restored, ref_runner, 100)
    for k in cont:
        assert np.array_equal(cont[k], again[k]), k
    assert restored.score() == world.score()


def test_snapshot_survives_npz_round_trip(tmp_path):
    world, runner = lethal_world(4)
    trajectory(world, runner, 70)
    snap = world.snapshot()
    flat = {f"base.{k}": v for k, v in snap["base"].items() if isinstance(v, np.ndarray)}
    flat |= {f"log.{k}": v for k, v in snap["log"].items()}
    np.savez(tmp_path / "s.npz", **flat)
    with np.load(tmp_path / "s.npz", allow_pickle=False) as z:
        base = dict(snap["base"]) | {k[5:]: z[k] for k in z.files if k.startswith("base.")}
        log = {k[4:]: z[k] for k in z.files if k.startswith("log.")}
    restored = MiningWorld.restore({**snap, "base": base, "log": log})
    assert np.array_equal(restored.state.pos, world.state.pos)
    assert np.array_equal(restored.state.health, world.state.health)


def test_velocity_only_writes_match_full_writes(monkeypatch):
    """The physics writes only velocities (and the positions the rules moved) when the space
    already holds every position; forcing a full write each tick gives the same trajectory,
    through disabling, pinning and respawns."""
    calls = {"velocity": 0}
    set_bodies = world_mod.pb.set_space_bodies

    def counting(space, fields, buf):
        calls["velocity"] += fields == world_mod._VFIELDS
        set_bodies(space, fields, buf)

    monkeypatch.setattr(world_mod.pb, "set_space_bodies", counting)

    def trajectory(full: bool) -> tuple[list[np.ndarray], int]:
        world, runner = lethal_world(5)
        calls["velocity"] = 0
        ph = world._physics
        write = type(ph)._write

        def full_write(self, pos, vel):
            self._known = None
            write(self, pos, vel)

        if full:
            monkeypatch.setattr(type(ph), "_write", full_write)
        out = []
        for _ in range(300):
            runner.step()
            out.append(np.concatenate([world.state.pos, world.state.vel], axis=1))
        monkeypatch.setattr(type(ph), "_write", write)
        return out, calls["velocity"]

    quick, n_fast = trajectory(False)
    slow, n_slow = trajectory(True)
    assert n_fast > 250 and n_slow == 0  # the fast path really ran, and really was bypassed
    assert all(np.array_equal(a, b) for a, b in zip(quick, slow))


def _scripted_run(steps: int) -> tuple[list[bytes], dict]:
    """Per tick, the bytes of the world state and of its sensed frame; then the score."""
    cfg = dataclasses.replace(MiningConfig.small(), n_archers=60)
    world = MiningWorld(cfg, [TEAM, TEAM], 5)
    runner = BatchRunner(world, RandomPolicy(cfg, 6), AttackMined(cfg, 7))
    ticks = []
    for _ in range(steps):
        runner.step()
        f = world.sense()
        parts = [getattr(world.state, k) for k in STATE_ARRAYS]
        parts += [f.p_owner, f.p_id, f.p_rel, f.p_dist, f.p_flags, f.p_type, f.heading]
        ticks.append(b"".join(np.ascontiguousarray(a).tobytes() for a in parts))
    return ticks, world.score()


def test_python_path_runs_the_world_bit_for_bit_as_compiled():
    """The kernels' own code run by the interpreter moves, senses, fights and mines exactly as
    their compiled versions: one source, two ways to run it."""
    accel.force(True)
    fast, fast_score = _scripted_run(60)
    accel.force(False)
    try:
        slow, slow_score = _scripted_run(60)
    finally:
        accel.force(True)
    assert fast_score == slow_score
    for t, (a, b) in enumerate(zip(fast, slow, strict=True)):
        assert a == b, f"tick {t}"
    assert fast_score["ore"] > 0 or any(fast_score["losses"].values())  # the rules ran
