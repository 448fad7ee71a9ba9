"""A heterogeneous team under one learned controller: scouts find and mark food, foragers fetch.

Foragers see only 12 units, scouts the whole field. The trainer, through the same training API
as for robots:

1. trains the agents' behaviors (GoTo, Forage(F), ScoutMark) by demonstration;
2. defines two joint behaviors as data: *Explore* (scouts mark food, foragers follow the closest
   scout: a target with hierarchy context, level 0, subpath ``1[*]``) and *Harvest* (scouts keep
   marking, foragers run Forage with F = the closest marked food);
3. defines group features (any scout Done, the most marked food a forager knows of, the fraction
   of foragers carrying) and a composite feature (``ready`` = max of the first two), and trains
   the controller's HFA *Coordinate* by switching joint behaviors.

The learned controller then runs on its own and is compared, on the same seeded episodes, with
the demonstrator switching the joint behaviors by hand.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller_host.controllers import (
    JointBehavior,
    JointGroup,
    composite_feature,
    controller_library,
    group_feature,
)
from controller_host.hierarchy_runtime import HierarchyRuntime
from controller_host.scaler import assign, scale
from controller_host.spec import HierarchySpec, parse_spec
from sim_bridge.forage import FORAGE, ForageConfig, ForageWorld
from sim_bridge.forage_demo import KEEP, demonstrate, drive
from swarm_agent.engine import Runner
from swarm_agent.hfa import DONE, HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.targets import ground, hier
from swarm_agent.targets.hierarchy_ids import IdHierResolver
from swarm_agent.training import TrainingSession, drive_by_hand, samples_per_state

__all__ = ["TeamReport", "run_team_demo"]

SPEC = """
root = "ForageTeam"
[controllers.ForageTeam]
groups = [
    { of = "forager", min = 1, pref = 2, max = 4 },
    { of = "scout", min = 1, pref = 1, max = 2 },
]
"""
N_FORAGERS, N_SCOUTS = 4, 1
TASK_DELIVERIES = 12
TASK_TICKS = 700
TEAM_CONFIG = ForageConfig(forager_vision=12.0)


def scout_draft() -> HFA:
    """ScoutMark: go to the closest unmarked food, mark it, Done."""
    return HFA(
        name="ScoutMark",
        agent_type="scout",
        states=(
            StateSpec("start"),
            StateSpec("to_food", "GoTo", bind=(("A", ground("ClosestUnmarkedFood")),)),
            StateSpec("mark", "Mark"),
            StateSpec("done", DONE),
        ),
        features=(
            FeatureSpec("done", "@done", FeatureKind.CATEGORICAL),
            FeatureSpec("time", "@time", FeatureKind.CONTINUOUS),
        ),
        doc="Find unmarked food and mark it for the team.",
    )


def _scout_decision(state: str, f: np.ndarray) -> str | None:
    done, time = f
    if state == "start":
        return "to_food"
    if state == "to_food" and done:
        return "mark"
    if state == "mark":
        return "done" if time >= 1 else KEEP
    return None


JOINTS = (
    JointBehavior(
        "Explore",
        "ForageTeam",
        (
            JointGroup(1, "ScoutMark"),
            JointGroup(0, "GoTo", (("A", hier(0, "1[*]", "closest")),)),
        ),
        doc="Scouts mark food; foragers follow the closest scout.",
    ),
    JointBehavior(
        "Harvest",
        "ForageTeam",
        (
            JointGroup(1, "ScoutMark"),
            JointGroup(0, "Forage", (("F", ground("ClosestMarkedFood")),)),
        ),
        doc="Scouts keep marking; foragers fetch marked food.",
    ),
)


def coordinate_draft() -> HFA:
    """The controller's behavior: explore until food is marked, harvest while there is some."""
    return HFA(
        name="Coordinate",
        agent_type="ForageTeam",
        states=(
            StateSpec("start"),
            StateSpec("explore", "Explore"),
            StateSpec("harvest", "Harvest"),
        ),
        features=(
            group_feature("scout_done", 1, "@done", "any", kind=FeatureKind.CATEGORICAL),
            group_feature("marked", 0, "MarkedFood", "max"),
            group_feature("carrying", 0, "Carrying", "fraction"),
            composite_feature("ready", ["scout_done", "marked"], "max"),
        ),
        doc="Coordinate scouts and foragers.",
    )


def _coordinate_decision(state: str, f: np.ndarray) -> str | None:
    _scout_done, marked, carrying, ready = f
    if state == "start":
        return "explore"
    if state == "explore" and ready > 0 and marked > 0:
        return "harvest"
    if state == "harvest" and marked == 0 and carrying == 0:
        return "explore"
    return None


def team_spec() -> HierarchySpec:
    """The one-controller hierarchy (the same shape as deploy/hierarchies/forage.toml)."""
    return parse_spec(SPEC, source="forage-team")


def build_team(lib: Library, seed: int) -> tuple[ForageWorld, Runner, HierarchyRuntime]:
    """A world, its agents' runner and the controller runtime over a scaled hierarchy."""
    world = ForageWorld(N_FORAGERS, n_scouts=N_SCOUTS, seed=seed, config=TEAM_CONFIG)
    ids = [f"forager-{i}" for i in range(N_FORAGERS)] + [f"scout-{i}" for i in range(N_SCOUTS)]
    scaled = scale(team_spec(), {"forager": N_FORAGERS, "scout": N_SCOUTS})
    scaled = assign(scaled, {"forager": ids[:N_FORAGERS], "scout": ids[N_FORAGERS:]})
    node = scaled.to_dict()["root"]
    rows = {a: i for i, a in enumerate(ids)}
    agents = Runner(world, FORAGE, lib)
    runtime = HierarchyRuntime(node, agents, rows, lib, seed=seed)
    world.hier = IdHierResolver(runtime.view, ids, rows)
    return world, agents, runtime


def train_team(seed: int = 0, *, log: Callable[[str], None] | None = None) -> Library:
    """Demonstrate every behavior bottom-up; returns the library."""
    say = log or (lambda _m: None)
    lib = controller_library()
    base = demonstrate(seed, log=say)
    for e in base.entries():
        h = base.get_hfa(e.name)
        assert h is not None
        lib.put(h)
    # ScoutMark on a scout
    world = ForageWorld(0, n_scouts=1, seed=seed + 7, config=TEAM_CONFIG)
    runner = Runner(world, FORAGE, lib)
    s = TrainingSession(runner, 0, scout_draft())
    for _ in range(2):
        s.restart()
        drive(s, world, _scout_decision, 120, stop_on_done=True)
    lib.put(s.fit())
    say(f"ScoutMark trained from {len(s.samples)} samples: {s.counts()}")
    s.close()
    for j in JOINTS:
        lib.put(j.to_dict(), kind="joint")
    say(f"joint behaviors defined: {[j.name for j in JOINTS]}")
    # Coordinate on the controller, with the whole team running underneath
    world, agents, rt = build_team(lib, seed + 11)
    ctl = rt.controller_runners["ForageTeam"]
    s = TrainingSession(ctl, 0, coordinate_draft())
    for _ in range(TASK_TICKS):
        rt.step_controllers()
        choice = _coordinate_decision(s.state, s.features())
        if choice is not None and choice != KEEP:
            s.switch(choice)
        agents.step()
        world.step_world()
    hfa = s.fit()
    s.close()
    lib.put(hfa)
    say(f"Coordinate trained from {len(hfa.samples)} samples: {samples_per_state(hfa)}")
    return lib


@dataclass(frozen=True, slots=True)
class TeamEpisode:
    seed: int
    delivered: int
    ticks: int
    success: bool


@dataclass
class TeamReport:
    samples: dict[str, dict[str, int]]
    learned: list[TeamEpisode]
    demonstrator: list[TeamEpisode]


def team_episode(lib: Library, seed: int, *, by_hand: bool) -> TeamEpisode:
    """One episode: the learned controller, or the demonstrator switching joint behaviors."""
    world, agents, rt = build_team(lib, 20_000 + seed)
    rt.command_root("Coordinate")
    ctl = rt.controller_runners["ForageTeam"]
    if by_hand:
        ctl.manual[:] = True
    for t in range(TASK_TICKS):
        rt.step_controllers()
        if by_hand:
            drive_by_hand(ctl, [0], _coordinate_decision)
        agents.step()
        world.step_world()
        if world.delivered >= TASK_DELIVERIES:
            return TeamEpisode(seed, world.delivered, t + 1, True)
    return TeamEpisode(seed, world.delivered, TASK_TICKS, False)


def run_team_demo(
    seed: int = 0, episodes: int = 20, *, log: Callable[[str], None] | None = None
) -> TeamReport:
    """Train the team bottom-up, then compare learned controller and demonstrator."""
    lib = train_team(seed, log=log)
    samples = {
        n: samples_per_state(h)
        for n in ("GoTo", "Forage", "ScoutMark", "Coordinate")
        if (h := lib.get_hfa(n)) is not None
    }
    learned = [team_episode(lib, s, by_hand=False) for s in range(episodes)]
    demo = [team_episode(lib, s, by_hand=True) for s in range(episodes)]
    return TeamReport(samples, learned, demo)
