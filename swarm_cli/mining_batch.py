"""Batch mode for the mining scenario: the world, every robot's learned HFAs and the controller
hierarchy in one process, stepped in lockstep as fast as the CPU allows.

Tick order (the same as the distributed lockstep run): sense; the mining robots observe their
frame; controllers step top-down on group features of that frame (commands take effect at
once); the robots step their HFAs; the archers step theirs; the world applies every command.

This module is composition (world + engine + controllers), so it lives with the command line
rather than in ``sim_bridge`` (which may not import the host's controllers).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from controller_host.controllers import controller_library
from controller_host.hierarchy_runtime import HierarchyRuntime
from controller_host.scaler import assign, scale
from controller_host.spec import HierarchySpec, load_spec
from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.policies import POLICIES, AttackMined, Policy
from sim_bridge.mining.robots import robot_attributes, robot_ids
from sim_bridge.mining.world import MiningWorld, slice_actuators, slice_frame
from sim_bridge.simulate import ALLOCATIONS, MAPS
from swarm_agent.domains.mining_types import type_name
from swarm_agent.engine import BehaviorSource
from swarm_agent.hardware import ActuatorFrame, SensorFrame
from swarm_agent.library import Library
from swarm_agent.rng import run_seeds
from swarm_agent.robot_runtime import RobotRuntime
from swarm_agent.targets.hierarchy_ids import IdHierResolver

__all__ = [
    "BASELINE_BEHAVIORS",
    "DEFAULT_LIBRARY",
    "HIERARCHY_SPEC",
    "ROOT_BEHAVIOR",
    "MiningBatch",
    "load_library",
    "run_configuration",
]

REPO = Path(__file__).resolve().parent.parent
#: The trained mining library in the repository (``swarm train mining`` regenerates it).
DEFAULT_LIBRARY = REPO / "deploy" / "library" / "mining"
HIERARCHY_SPEC = REPO / "deploy" / "hierarchies" / "mining.toml"
#: The top controller's behavior in the hierarchy run.
ROOT_BEHAVIOR = "MultiMine"
#: The baseline: one individual behavior per type, no controllers (paper §7).
BASELINE_BEHAVIORS = {
    "seeker": "BaselineSeeker",
    "excavator": "BaselineExcavator",
    "infantry": "BaselineInfantry",
    "spotter": "BaselineSpotter",
    "shield": "BaselineShield",
}
ARCHER_BEHAVIOR = "AttackMined"


def load_library(path: str | Path | None = None) -> Library:
    """The mining library (HFAs and joint behaviors) from ``path`` or the repository's."""
    p = Path(path) if path is not None else DEFAULT_LIBRARY
    if not p.is_dir():
        raise FileNotFoundError(f"no behavior library at {p} (run 'swarm train mining' first)")
    lib = controller_library(p)
    if not lib.names():
        raise FileNotFoundError(f"behavior library {p} is empty (run 'swarm train mining')")
    return lib


class MiningBatch:
    """A mining world whose robots run library behaviors, optionally under controllers.

    Args:
        world: the world.
        library: behaviors.
        seed: engine seed (random draws of HFAs; the world has its own).
        spec: hierarchy to scale over the mining robots (None: no controllers).
        root_behavior: what the top controller runs (with ``spec``).
        behaviors: without ``spec``: behavior per robot type name (missing types stand still).
        archers: run the library's ``AttackMined`` HFA (True) or the scripted one (False).
    """

    def __init__(
        self,
        world: MiningWorld,
        library: Library,
        *,
        seed: int,
        spec: HierarchySpec | None = None,
        root_behavior: str | None = None,
        behaviors: Mapping[str, str] | None = None,
        archers: bool | None = None,
    ) -> None:
        self.world = world
        self.library = library
        m, n = world.n_mining, world.n
        frame = world.sense()
        self.m = m
        self.ids = robot_ids(frame.type[:m])
        self.world_id = {a: i for i, a in enumerate(self.ids)}
        cfg = world.config
        self.robots = RobotRuntime(
            np.arange(m),
            seed=seed,
            library=library,
            attributes=robot_attributes(cfg, frame.type[:m]),
            world_size=(cfg.map_size, cfg.map_size),
        )
        self.hierarchy: HierarchyRuntime | None = None
        if spec is not None:
            types = [type_name(int(t)) for t in frame.type[:m]]
            counts: dict[str, int] = {}
            by_type: dict[str, list[str]] = {}
            for a, t in zip(self.ids, types):
                counts[t] = counts.get(t, 0) + 1
                by_type.setdefault(t, []).append(a)
            scaled = assign(scale(spec, counts), by_type)
            node = scaled.to_dict()["root"]
            self.hierarchy = HierarchyRuntime(
                node, self.robots.runner, self.world_id, library, seed=seed
            )
            self.robots.ctx.hier_resolver = IdHierResolver(
                self.hierarchy.view, self.ids, self.world_id
            )
            self.robots.ctx.set_frame(slice_frame(frame, 0, m))
            if root_behavior:
                self.hierarchy.command_root(root_behavior)
        elif behaviors:
            self.robots.ctx.set_frame(slice_frame(frame, 0, m))
            codes = frame.type[:m]
            for tname, beh in behaviors.items():
                rows = np.flatnonzero([type_name(int(c)) == tname for c in codes])
                if len(rows):
                    self.robots.runner.command(rows, beh)
        self.out = ActuatorFrame.zeros(n)
        self._mining_out = slice_actuators(self.out, 0, m)
        self._archer_out = slice_actuators(self.out, m, n)
        use_lib = library.get_hfa(ARCHER_BEHAVIOR) is not None if archers is None else archers
        self.archer_runtime: RobotRuntime | None = None
        self.archer_policy: Policy | None = None
        if n > m:
            if use_lib:
                self.archer_runtime = RobotRuntime(
                    np.arange(m, n),
                    seed=seed,
                    library=library,
                    attributes=robot_attributes(cfg, frame.type[m:]),
                    world_size=(cfg.map_size, cfg.map_size),
                )
                self.archer_runtime.observe(slice_frame(frame, m, n))
                self.archer_runtime.runner.command(np.arange(n - m), ARCHER_BEHAVIOR)
            else:
                self.archer_policy = AttackMined(cfg, seed + 1)

    def step(self) -> None:
        """One tick of everything."""
        w = self.world
        frame = w.sense()
        m, n = self.m, w.n
        self.out.clear()
        if m:
            self.robots.observe(slice_frame(frame, 0, m))
            if self.hierarchy is not None:
                self.hierarchy.step_controllers(frame.tick)
            act = self.robots.step()
            _copy_rows(act, self._mining_out)
        if n > m:
            fa = slice_frame(frame, m, n)
            if self.archer_runtime is not None:
                _copy_rows(self.archer_runtime.tick(fa), self._archer_out)
            elif self.archer_policy is not None:
                self.archer_policy.act(fa, self._archer_out)
        w.step(self.out)

    def frame(self) -> SensorFrame:
        """The world's current sensor frame."""
        return self.world.sense()


def _copy_rows(src: ActuatorFrame, dst: ActuatorFrame) -> None:
    dst.vel[:] = src.vel
    dst.face[:] = src.face
    dst.action[:] = src.action
    dst.target[:] = src.target


def _allocation(behavior: str) -> str:
    return "baseline" if behavior == "baseline" else "hierarchy"


def build(
    *,
    map_name: str,
    teams: int,
    behavior: str,
    seed: int,
    library: BehaviorSource | Library | None = None,
    config: MiningConfig | None = None,
) -> MiningBatch | Any:
    """A ready batch for ``behavior`` ("hierarchy", "baseline", or a library behavior for all)."""
    cfg = config or MAPS[map_name]()
    world = MiningWorld(cfg, [ALLOCATIONS[_allocation(behavior)]] * teams, seed)
    lib = library if isinstance(library, Library) else load_library()
    engine_seed = run_seeds(seed).engine
    if behavior == "hierarchy":
        return MiningBatch(
            world,
            lib,
            seed=engine_seed,
            spec=load_spec(HIERARCHY_SPEC),
            root_behavior=ROOT_BEHAVIOR,
        )
    if behavior == "baseline":
        return MiningBatch(world, lib, seed=engine_seed, behaviors=BASELINE_BEHAVIORS)
    types = {type_name(int(t)) for t in world.sense().type[: world.n_mining]}
    return MiningBatch(world, lib, seed=engine_seed, behaviors=dict.fromkeys(types, behavior))


def run_configuration(
    *,
    map_name: str,
    teams: int,
    behavior: str,
    steps: int,
    seed: int,
    sample_every: int = 100,
    library_dir: str | None = None,
) -> dict[str, Any]:
    """Run one configuration; returns the score and the ore-over-time series."""
    occ = None
    if behavior in POLICIES:  # a scripted placeholder: the sim's own batch runner
        from sim_bridge.mining.policies import BatchRunner, resolve_policy

        cfg = MAPS[map_name]()
        world = MiningWorld(cfg, [ALLOCATIONS["hierarchy"]] * teams, seed)
        seeds = run_seeds(seed)
        policy = resolve_policy(behavior)(cfg, seeds.policy)
        step: Any = BatchRunner(world, policy, AttackMined(cfg, seeds.archers)).step
    else:
        from swarm_cli.occupancy import Occupancy

        lib = load_library(library_dir)
        batch = build(map_name=map_name, teams=teams, behavior=behavior, seed=seed, library=lib)
        world = batch.world
        occ = Occupancy(batch)

        def step() -> None:
            batch.step()
            occ.tick()

    ticks, ore = [0], [0.0]
    t0 = time.perf_counter()
    for t in range(1, steps + 1):
        step()
        if t % sample_every == 0 or t == steps:
            ticks.append(t)
            ore.append(float(world.state.ore_team.sum()))
    elapsed = time.perf_counter() - t0
    extra = {} if occ is None else {"occupancy": occ.shares(), "library": lib.digest()}
    return {
        **world.score(),
        **extra,
        "series": {"tick": ticks, "ore": ore},
        "steps": steps,
        "seed": seed,
        "map": map_name,
        "teams": teams,
        "behavior": behavior,
        "agents": world.n_mining,
        "archers": world.n - world.n_mining,
        "seconds": elapsed,
        "steps_per_s": steps / elapsed if elapsed > 0 else float("inf"),
    }
