"""Scripted demonstration of the forage behaviors, and their evaluation.

The demonstrator plays the trainer through :class:`~swarm_agent.training.TrainingSession`
only: it chooses states, features and bindings, watches the agent's features each tick and
switches behaviors when a trainer would. What is evaluated afterwards is the learned HFA running
on its own, compared with the demonstrator driving the same (untrained) HFA by hand on the same
seeds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.forage import FORAGE, ForageWorld
from swarm_agent.engine import Runner
from swarm_agent.hfa import DONE, HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.targets import ground, param
from swarm_agent.training import KEEP, TrainingSession, drive_by_hand, samples_per_state

__all__ = [
    "KEEP",
    "EpisodeResult",
    "ForageReport",
    "demonstrate",
    "drive",
    "evaluate",
    "forage_decision",
    "forage_draft",
    "goto_decision",
    "goto_draft",
    "run_forage_demo",
]

TASK_FORAGERS = 3
TASK_DELIVERIES = 15
TASK_TICKS = 400
ARRIVE = 1.0  # the trainer calls "arrived" within this distance
FOOD = {"F": ground("ClosestFood")}


def goto_draft() -> HFA:
    """GoTo(A): move toward A until there. Trained once, used with two bindings."""
    return HFA(
        name="GoTo",
        agent_type="forager",
        params=("A",),
        states=(
            StateSpec("start"),
            StateSpec("move", "MoveToward", bind=(("target", param("A")),)),
            StateSpec("done", DONE),
        ),
        features=(
            FeatureSpec("dist", "DistanceTo", FeatureKind.CONTINUOUS, (("target", param("A")),)),
        ),
        doc="Go to target A; Done when there.",
    )


def forage_draft() -> HFA:
    """Forage(F): go to food F, pick it up, go home, drop it, repeat."""
    return HFA(
        name="Forage",
        agent_type="forager",
        params=("F",),
        states=(
            StateSpec("start"),
            StateSpec("to_food", "GoTo", bind=(("A", param("F")),)),
            StateSpec("pick", "PickUp"),
            StateSpec("to_home", "GoTo", bind=(("A", ground("Home")),)),
            StateSpec("drop", "Drop"),
        ),
        features=(
            FeatureSpec("done", "@done", FeatureKind.CATEGORICAL),
            FeatureSpec("carrying", "Carrying", FeatureKind.CATEGORICAL),
            FeatureSpec("time", "@time", FeatureKind.CONTINUOUS),
        ),
        doc="Carry food F home, forever.",
    )


# -- the trainer's judgement: what a person would press, given what they see -----------------
def goto_decision(state: str, f: np.ndarray) -> str | None:
    if state == "start":
        return "move"
    if state == "move" and f[0] <= ARRIVE:
        return "done"
    return None


def forage_decision(state: str, f: np.ndarray) -> str | None:
    done, carrying, time = f
    if state == "start":
        return "to_food"
    if state == "to_food" and done:
        return "pick"
    if state == "pick":
        if carrying:
            return "to_home"
        if time >= 3:  # the item was gone: try again
            return "to_food"
        return KEEP  # holding the key: "keep trying to pick up"
    if state == "to_home" and not carrying:
        return "to_food"
    if state == "to_home" and done:
        return "drop"
    if state == "drop" and not carrying:
        return "to_food"
    return None


@dataclass
class ForageReport:
    """What the demonstration took and what the learned behavior did."""

    samples: dict[str, dict[str, int]] = field(default_factory=dict)
    learned: list[EpisodeResult] = field(default_factory=list)
    demonstrator: list[EpisodeResult] = field(default_factory=list)

    def success(self, which: str) -> int:
        return sum(r.success for r in getattr(self, which))


@dataclass(frozen=True, slots=True)
class EpisodeResult:
    seed: int
    delivered: int
    ticks: int
    success: bool


def drive(
    session: TrainingSession,
    world: ForageWorld,
    decide: Callable[[str, np.ndarray], str | None],
    ticks: int,
    *,
    stop_on_done: bool,
    snatch: bool = False,
) -> None:
    for _ in range(ticks):
        if snatch and session.state == "pick":
            j = int(np.argmin(np.linalg.norm(world.food - world.pos[0], axis=1)))
            world.food[j] = -world.food[j]  # the item vanishes from under the agent
            snatch = False
        session.runner.step()
        choice = decide(session.state, session.features())
        if choice == KEEP:
            session.keep_going()
        elif choice is not None:
            session.switch(choice)
            if stop_on_done and choice == "done":
                return
        world.step_world()


def demonstrate(seed: int = 0, *, log: Callable[[str], None] | None = None) -> Library:
    """Train GoTo, then Forage, by scripted demonstration; returns the library with both."""
    say = log or (lambda _m: None)
    lib = Library()
    # GoTo: two short demonstrations toward food at different distances.
    world = ForageWorld(1, seed=seed)
    runner = Runner(world, FORAGE, lib)
    s = TrainingSession(runner, 0, goto_draft(), bindings={"A": ground("ClosestFood")})
    for _ in range(2):
        s.restart()
        drive(s, world, goto_decision, 200, stop_on_done=True)
        world.pos[0] = world.rng.uniform(-15, 15, size=2)
    lib.put(s.fit())
    say(f"GoTo trained from {len(s.samples)} samples: {s.counts()}")
    s.close()
    # Forage: one demonstration run of a few round trips, the trainer pressing keys.
    world = ForageWorld(1, seed=seed + 1)
    runner = Runner(world, FORAGE, lib)
    s = TrainingSession(runner, 0, forage_draft(), bindings=FOOD)
    drive(s, world, forage_decision, 100, stop_on_done=False)
    # The trainer snatches the food the agent is about to pick up, to show what to do then.
    drive(s, world, forage_decision, 60, stop_on_done=False, snatch=True)
    hfa = s.fit()
    say(f"Forage trained from {len(s.samples)} samples: {s.counts()}")
    # Let it run; the trainer corrects where it errs (here: a pick-up whose item vanished).
    s.release()
    for _ in range(200):
        runner.step()
        world.step_world()
    s.close()
    lib.put(hfa)
    return lib


def _episode(
    seed: int, lib: Library, decide: Callable[[str, np.ndarray], str | None] | None
) -> EpisodeResult:
    world = ForageWorld(TASK_FORAGERS, seed=10_000 + seed)
    runner = Runner(world, FORAGE, lib)
    idx = np.arange(TASK_FORAGERS)
    runner.command(idx, "Forage", FOOD)
    if decide is not None:
        runner.manual[:] = True  # the demonstrator drives every agent by hand
    for t in range(TASK_TICKS):
        runner.step()
        if decide is not None:
            drive_by_hand(runner, idx, decide)
        world.step_world()
        if world.delivered >= TASK_DELIVERIES:
            return EpisodeResult(seed, world.delivered, t + 1, True)
    return EpisodeResult(seed, world.delivered, TASK_TICKS, False)


def evaluate(lib: Library, episodes: int = 20) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    """Run the learned Forage and the demonstrator on the same seeded episodes."""
    learned = [_episode(s, lib, None) for s in range(episodes)]
    demo = [_episode(s, lib, forage_decision) for s in range(episodes)]
    return learned, demo


def run_forage_demo(
    seed: int = 0, episodes: int = 20, *, log: Callable[[str], None] | None = None
) -> ForageReport:
    """Demonstrate, then evaluate: the README's first command."""
    lib = demonstrate(seed, log=log)
    report = ForageReport()
    for name in ("GoTo", "Forage"):
        h = lib.get_hfa(name)
        assert h is not None
        report.samples[name] = samples_per_state(h)
    report.learned, report.demonstrator = evaluate(lib, episodes)
    return report
