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
from swarm_agent.engine import Runner, finite_features
from swarm_agent.episodes import EpisodeRecorder
from swarm_agent.hfa import HFA
from swarm_agent.library import Library
from swarm_agent.targets import TargetRef
from swarm_agent.training import KEEP, TrainingSession
from swarm_cli.mining_batch import HIERARCHY_SPEC, MiningBatch

__all__ = [
    "KEEP",
    "Agreement",
    "Decide",
    "Lesson",
    "LessonReport",
    "Scene",
    "replay",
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
        correct_rounds: corrective rounds on fresh scenes after the demonstrations, each
            ``correct_ticks`` long (or ``ticks`` when that is 0): scenes the demonstration did
            not show, where the learned HFA runs and the trainer takes over where it errs.
        keep_every: while the trainer lets a state run, it presses the state's key again every
            this many ticks (a "keep going" sample; 0: never). It shows what staying looks
            like while the features change, e.g. an orientation passing through 0 before Done.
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
    keep_every: int = 0
    correct_rounds: int = 0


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
    keep_every: int = 0,
    episode: EpisodeRecorder | None = None,
) -> None:
    since = 0  # ticks since the last key press
    for _ in range(ticks):
        if event is not None:
            event(scene, s)
        scene.step()
        since += 1
        state, f = s.state, s.features()
        choice = decide(state, f)
        keep = choice == KEEP or (keep_every and since >= keep_every and choice in (None, state))
        if episode is not None:
            episode.trainer_tick(state, f, KEEP if keep else choice)
        if keep:
            s.keep_going()
            since = 0
        elif choice is not None and choice != s.state:
            s.switch(choice)
            since = 0
            if stop_on is not None and choice == stop_on:
                return


def _trainer_next(decide: Decide, state: str, f: np.ndarray) -> str:
    """What the trainer would have the agent do next: a state name (its own to stay)."""
    choice = decide(state, f)
    return state if choice is None or choice == KEEP else choice


def _learned_proba(s: TrainingSession, f: np.ndarray) -> np.ndarray:
    """The learned HFA's next-state distribution from its current state at features ``f``."""
    node = s.node
    i = int(node.state[s.agent])
    model = node.models[i]
    out = np.zeros(len(node.hfa.states))
    if model is None:  # no samples, or every leaf says stay
        out[i] = 1.0
        return out
    x = np.array(f, dtype=np.float64)[None, :]
    finite_features(x)
    return model.predict_proba(x)[0]


def _apply(s: TrainingSession, j: int) -> None:
    node = s.node
    if j != int(node.state[s.agent]):
        s.runner.transition(node, np.array([s.agent]), np.array([j]))


def _correct(
    s: TrainingSession,
    scene: Scene,
    decide: Decide,
    ticks: int,
    rng: np.random.Generator,
    episode: EpisodeRecorder | None = None,
) -> int:
    """Let the learned HFA run; where it would do other than the trainer, the trainer takes over.

    Each tick the learned HFA draws its next state; when that is not what the trainer would do,
    the trainer does it instead: a switch (the sample pair) where it would switch, a "keep
    going" sample where the learned HFA would leave a state the trainer keeps; then everything
    is refit (HiTAB's corrective training). The agent stays under the session's control and
    the learned choices are applied by hand, so flags are read before any transition clears
    them, exactly as the trainer reads them.
    """
    corrections = 0
    for _ in range(ticks):
        scene.step()
        f = s.features()
        state = s.state
        want = _trainer_next(decide, state, f)
        if episode is not None:  # the trainer's judgement, whoever then acts on it
            episode.trainer_tick(state, f, want)
        proba = _learned_proba(s, f)
        got = int(np.searchsorted(np.cumsum(proba), rng.random(), side="right"))
        got = min(got, len(proba) - 1)
        if s.hfa.states[got].name == want:
            _apply(s, got)
            continue
        if want == state:
            s.keep_going()
        else:
            s.switch(want)
        s.fit()
        corrections += 1
    return corrections


@dataclass
class Agreement:
    """How often a learned behavior does what its trainer would, replayed in fresh scenes.

    Attributes:
        name: the behavior.
        ticks: ticks replayed (all seeds).
        agree: expected share of ticks where the learned HFA's next state is the trainer's
            (the leaf probability of the trainer's choice, averaged over ticks).
        switches: ticks where the trainer would switch.
        switch_agree: the same share over those ticks only.
        per_state: state name -> (ticks, agreement) over the ticks spent in it.
    """

    name: str
    ticks: int
    agree: float
    switches: int
    switch_agree: float
    per_state: dict[str, tuple[int, float]]


def replay(
    lesson: Lesson, hfa: HFA, *, seeds: Sequence[int], ticks: int | None = None
) -> Agreement:
    """Run the learned ``hfa`` on the lesson's trainee in fresh scenes (one per seed), beside
    the trainer's judgement, and measure how often they agree.

    The learned HFA drives (its next state drawn from its leaf, seeded by the scene seed); the
    trainer only watches. An episode ends after ``ticks`` (default: the lesson's demonstration
    plus correction length) or when the learned HFA reaches the lesson's ``stop_on`` state.
    """
    n = ticks if ticks is not None else lesson.ticks + lesson.correct_ticks
    tot = agree = sw = sw_agree = 0.0
    per: dict[str, list[float]] = {}
    for seed in seeds:
        rng = np.random.default_rng([int(seed), 14])
        scene, runner, row = lesson.setup(int(seed))
        s = TrainingSession(runner, row, hfa, bindings=dict(lesson.bindings))
        for _ in range(n):
            scene.step()
            f = s.features()
            state = s.state
            want = _trainer_next(lesson.decide, state, f)
            proba = _learned_proba(s, f)
            p = float(proba[s.hfa.state_index(want)])
            tot += 1
            agree += p
            cell = per.setdefault(state, [0.0, 0.0])
            cell[0] += 1
            cell[1] += p
            if want != state:
                sw += 1
                sw_agree += p
            got = int(np.searchsorted(np.cumsum(proba), rng.random(), side="right"))
            got = min(got, len(proba) - 1)
            if lesson.stop_on is not None and s.hfa.states[got].name == lesson.stop_on:
                break
            _apply(s, got)
        s.close()
    return Agreement(
        hfa.name,
        int(tot),
        agree / tot if tot else 1.0,
        int(sw),
        sw_agree / sw if sw else 1.0,
        {k: (int(v[0]), v[1] / v[0]) for k, v in per.items()},
    )


def teach(lesson: Lesson, library: Library, *, seed: int) -> tuple[HFA, LessonReport]:
    """Run a lesson: demonstrate over episodes, fit, correct; saves the HFA into ``library``."""
    hfa = lesson.draft
    samples: list = []
    corrections = 0
    # the whole lesson (every scene, demonstration and correction) is one episode
    episode = EpisodeRecorder.scripted(hfa, session=f"scripted-seed{seed}")
    for ep in range(lesson.episodes):
        scene, runner, row = lesson.setup(seed + 101 * ep)
        s = TrainingSession(runner, row, hfa.with_samples(samples), bindings=dict(lesson.bindings))
        episode.restart()
        _drive(
            s,
            scene,
            lesson.decide,
            lesson.ticks,
            lesson.stop_on,
            lesson.event,
            lesson.keep_every,
            episode,
        )
        if lesson.correct_ticks and ep == lesson.episodes - 1:
            s.fit()
            rng = np.random.default_rng([seed, ep, 14])
            corrections += _correct(s, scene, lesson.decide, lesson.correct_ticks, rng, episode)
        samples = list(s.samples)
        hfa = s.fit()
        s.close()
    for k in range(lesson.correct_rounds):
        ep = lesson.episodes + k
        scene, runner, row = lesson.setup(seed + 101 * ep)
        s = TrainingSession(runner, row, hfa, bindings=dict(lesson.bindings))
        rng = np.random.default_rng([seed, ep, 14])
        episode.restart()
        corrections += _correct(
            s, scene, lesson.decide, lesson.correct_ticks or lesson.ticks, rng, episode
        )
        hfa = s.fit()
        s.close()
    entry = library.put(hfa)
    if library.root is not None:  # kept beside the library: swarm demos check replays it
        episode.save(library.root, entry.version, entry.sha256)
    per_state = {
        st.name: sum(1 for x in hfa.samples if x.state == i) for i, st in enumerate(hfa.states)
    }
    return hfa, LessonReport(hfa.name, len(hfa.samples), corrections, per_state)
