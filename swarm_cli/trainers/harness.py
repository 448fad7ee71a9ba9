"""What every scripted mining demonstrator shares: a scene to train in, and the trainer's loop.

A demonstrator is a *trainer*, not a policy. It sets up a scene (who is where, what the other
robots do), picks a draft HFA (states, features, bindings), and then, tick by tick, looks at the
trainee's features and presses the keys a person would (:class:`Lesson` ``decide``). After the
demonstration it fits, lets the learned HFA run on its own, and corrects it where it disagrees
(HiTAB's corrective training), refitting after each correction. What runs in experiments is the
saved HFA; the decision functions never do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from controller_host.spec import HierarchySpec, load_spec
from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.world import MiningWorld
from swarm_agent.domains.mining_types import type_code
from swarm_agent.engine import Runner
from swarm_agent.hfa import HFA
from swarm_agent.library import Library
from swarm_agent.targets import TargetRef
from swarm_agent.training import KEEP, TrainingSession
from swarm_cli.mining_batch import HIERARCHY_SPEC, MiningBatch

__all__ = [
    "KEEP",
    "Decide",
    "Lesson",
    "LessonReport",
    "Scene",
    "teach",
]

#: ``decide(state_name, features) -> next state name, KEEP, or None (do nothing)``.
Decide = Callable[[str, np.ndarray], str | None]
ONE_TEAM = {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}
BASELINE_TEAM = {"infantry": 8, "shield": 5, "excavator": 1, "seeker": 5, "spotter": 2}


class Scene:
    """A mining world prepared by the trainer.

    Args:
        library: what the scene's robots (and the trainee's children) can run.
        seed: world and engine seed.
        teams: team compositions.
        archers: number of archers (0 for quiet formation practice).
        hierarchy: scale this hierarchy over the robots (for hierarchy-context targets and
            controller training); None for individual baseline behaviors.
        map_size: side of the square map.
        archer_lib: archers run the library's AttackMined (else the scripted one).
    """

    def __init__(
        self,
        library: Library,
        *,
        seed: int,
        teams: Sequence[Mapping[str, int]] = (ONE_TEAM,),
        archers: int = 0,
        hierarchy: bool = True,
        map_size: float = 580.0,
        archer_lib: bool = False,
    ) -> None:
        cfg = dataclasses.replace(MiningConfig.small(), n_archers=archers, map_size=map_size)
        self.world = MiningWorld(cfg, teams, seed)
        spec: HierarchySpec | None = load_spec(HIERARCHY_SPEC) if hierarchy else None
        self.batch = MiningBatch(self.world, library, seed=seed, spec=spec, archers=archer_lib)
        self.library = library

    @property
    def robots(self) -> Runner:
        """The mining robots' runner."""
        return self.batch.robots.runner

    def controllers(self, ctype: str) -> Runner:
        """The runner of one controller type."""
        assert self.batch.hierarchy is not None, "this scene has no hierarchy"
        return self.batch.hierarchy.controller_runners[ctype]

    def rows(self, type_name: str) -> np.ndarray:
        """Robot rows of one type."""
        return np.flatnonzero(
            self.world.sense().type[: self.world.n_mining] == type_code(type_name)
        )

    def row_of(self, agent_id: str) -> int:
        """Row of a robot by fleet id (``infantry-3``)."""
        return self.batch.world_id[agent_id]

    def members(self, controller_id: str, group: int) -> tuple[str, ...]:
        """Member ids of a controller's group."""
        assert self.batch.hierarchy is not None
        return self.batch.hierarchy.view.members(controller_id, group)

    def controllers_of(self, ctype: str) -> list[str]:
        """Controller ids of one type, in row order."""
        assert self.batch.hierarchy is not None
        return self.batch.hierarchy.ids[ctype]

    def command(
        self, ids: Sequence[str], behavior: str, bindings: Mapping[str, TargetRef] | None = None
    ) -> None:
        """Make robots (by id) run a behavior: the trainer arranging the scene."""
        self.robots.command([self.row_of(a) for a in ids], behavior, bindings)

    def step(self) -> None:
        """One tick of the whole scene."""
        self.batch.step()


@dataclass(frozen=True, slots=True)
class Lesson:
    """How a trainer teaches one behavior.

    Attributes:
        draft: the untrained behavior (states, features, bindings).
        decide: the trainer's judgement, from the trainee's features.
        setup: builds a fresh scene for an episode and returns (scene, runner, trainee row).
        episodes: demonstration episodes.
        ticks: ticks per demonstration episode (the trainer may end it on Done).
        correct_ticks: ticks of corrective training after the first fit (0: none).
        bindings: what the draft's parameter slots are bound to while training.
        stop_on: end an episode when the trainer switches into this state.
        event: called every demonstration tick with the scene and the session, for what a
            trainer does to the world to show a case (e.g. take away the ore being approached).
    """

    draft: HFA
    decide: Decide
    setup: Callable[[int], tuple[Scene, Runner, int]]
    episodes: int = 2
    ticks: int = 400
    correct_ticks: int = 0
    bindings: Mapping[str, TargetRef] = field(default_factory=dict)
    stop_on: str | None = None
    event: Callable[[Scene, TrainingSession], None] | None = None


@dataclass
class LessonReport:
    """What a lesson took."""

    name: str
    samples: int
    corrections: int
    per_state: dict[str, int]


def _drive(
    s: TrainingSession,
    scene: Scene,
    decide: Decide,
    ticks: int,
    stop_on: str | None,
    event: Callable[[Scene, TrainingSession], None] | None = None,
) -> None:
    for _ in range(ticks):
        if event is not None:
            event(scene, s)
        scene.step()
        choice = decide(s.state, s.features())
        if choice == KEEP:
            s.keep_going()
        elif choice is not None and choice != s.state:
            s.switch(choice)
            if stop_on is not None and choice == stop_on:
                return


def _correct(s: TrainingSession, scene: Scene, decide: Decide, ticks: int) -> int:
    """Let the learned HFA run; take over and switch where the trainer disagrees."""
    corrections = 0
    s.release()
    for _ in range(ticks):
        scene.step()
        choice = decide(s.state, s.features())
        if choice is not None and choice not in (KEEP, s.state):
            s.take_over()
            s.switch(choice)
            s.fit()
            s.release()
            corrections += 1
    s.take_over()
    return corrections


def teach(lesson: Lesson, library: Library, *, seed: int) -> tuple[HFA, LessonReport]:
    """Run a lesson: demonstrate over episodes, fit, correct; saves the HFA into ``library``."""
    hfa = lesson.draft
    samples: list = []
    corrections = 0
    for ep in range(lesson.episodes):
        scene, runner, row = lesson.setup(seed + 101 * ep)
        s = TrainingSession(runner, row, hfa.with_samples(samples), bindings=dict(lesson.bindings))
        _drive(s, scene, lesson.decide, lesson.ticks, lesson.stop_on, lesson.event)
        if lesson.correct_ticks and ep == lesson.episodes - 1:
            s.fit()
            corrections += _correct(s, scene, lesson.decide, lesson.correct_ticks)
        samples = list(s.samples)
        hfa = s.fit()
        s.close()
    library.put(hfa)
    per_state = {
        st.name: sum(1 for x in hfa.samples if x.state == i) for i, st in enumerate(hfa.states)
    }
    return hfa, LessonReport(hfa.name, len(hfa.samples), corrections, per_state)
