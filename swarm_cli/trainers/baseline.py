"""Scripted demonstrators for the mining baseline (paper §7) and the archers' AttackMined (§6).

Each lesson is what a trainer would do at the console: arrange a scene with atomic commands to
the other robots (a *stagehand* playing their parts), choose a draft HFA with a handful of
features, and switch the trainee's state from those features only. :func:`train_baseline`
teaches the six behaviors in :data:`BASELINE_LESSONS` order: AttackMined first (the infantry
lesson's archers run it), BaselineExcavator (with a scripted seeker), BaselineSeeker (with a
scripted excavator tagging along to mine what it marks), then BaselineInfantry,
BaselineSpotter and BaselineShield. Scene help is atomic commands to the other robots; the
only direct touches of the world are the trainer's disturbances (:func:`knock_off`) and the
lessons' small deposits (:class:`Stage` ``deposit_ore``), both to show rare events quickly.

The archer lesson trains on the archers' own runner (``scene.batch.archer_runtime.runner``):
the scene is built on a scratch library holding only the draft AttackMined, so MiningBatch's
archer runtime exists and compiles; the training session then overlays the draft for the
trainee and the stagehand sends the other archers wandering.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from swarm_agent.engine import Runner
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.targets import TargetRef, ground
from swarm_cli.mining_batch import ARCHER_BEHAVIOR, BASELINE_BEHAVIORS
from swarm_cli.trainers.harness import Lesson, LessonReport, Scene, teach

__all__ = [
    "BASELINE_LESSONS",
    "Stage",
    "attack_mined_lesson",
    "describe",
    "disable_once",
    "escort_excavator",
    "excavator_lesson",
    "fickle_seeker",
    "guard_lesson",
    "infantry_lesson",
    "knock_off",
    "lesson_seed",
    "scripted_excavator",
    "scripted_seeker",
    "seeker_lesson",
    "train_baseline",
]

CAT, CONT = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS
NEAR = 150.0  # paper §6/§7: "within 150 units"
SMALL_DEPOSIT = 120.0  # the lessons' deposits run out in 120 ticks of mining (world: 500)
ARCHER_RANGE = 40.0  # the archers' attack range (constants.py): the trainer's "in range"
THREAT_NEAR = 80.0  # the infantry trainer attacks archers closer than two attack ranges
AT_MINE = 60.0  # ... once it is at the mining location (within this of the deposit)
MINED_ORE = ground("ClosestMinedOre")
UNATTACHED_ORE = ground("ClosestUnattachedOre")
MARKED_ORE = ground("ClosestOre", attached=True, mined=False)  # a seeker's mark, not yet mined
HELD_ORE = ground("ClosestAttachedOre")  # a mine stays held while its excavator is disabled
FRIEND_INFANTRY = ground("ClosestAgent", type="infantry", friend=True)
THREAT = ground("ClosestThreat")

#: A stagehand's part for one robot: what it should run now, as (behavior, bindings).
Role = Callable[["Stage", int], tuple[str, tuple[tuple[str, TargetRef], ...]]]


# -- scenes -------------------------------------------------------------------------------------
class Stage(Scene):
    """A scene whose supporting robots are played by stagehand roles, re-decided every tick.

    A role only ever issues atomic commands or library behaviors to its robot; it never touches
    the trainee. Roles see the robots' own perception (their features), as a trainer's helpers
    at the console would.
    """

    def __init__(
        self, library: Library, *, seed: int, deposit_ore: float | None = None, **kw: Any
    ) -> None:
        super().__init__(library, seed=seed, hierarchy=False, **kw)
        #: the trainer's small deposits: ore in any deposit is capped at this, so a lesson sees
        #: one run out in ~100 ticks instead of 500 (None: the world's deposits).
        self.deposit_ore = deposit_ore
        self.roles: dict[int, Role] = {}
        #: the trainer's interventions in the world, run before the roles every tick
        self.events: list[Callable[[Stage], None]] = []
        self._playing: dict[int, tuple[str, tuple[tuple[str, TargetRef], ...]]] = {}

    def cast(self, agent_id: str, role: Role) -> None:
        """Let ``role`` play robot ``agent_id`` from now on."""
        self.roles[self.row_of(agent_id)] = role

    def seen(self, row: int, name: str, target: TargetRef, **args: Any) -> float:
        """Value of one mining feature for robot ``row`` (what the stagehand looks at)."""
        spec = FeatureSpec("probe", name, CAT, (("target", target),), tuple(sorted(args.items())))
        return float(self.robots.feature_values(spec, np.array([row]))[0])

    def attached(self, row: int) -> bool:
        """Whether robot ``row`` is attached to a deposit."""
        return bool(self.world.state.attached[row] >= 0)

    def step(self) -> None:
        """Stagehands act (on last tick's view), then the whole scene ticks."""
        for ev in self.events:
            ev(self)
        for row, role in self.roles.items():
            want = role(self, row)
            if self._playing.get(row) != want:
                self.robots.command([row], want[0], dict(want[1]))
                self._playing[row] = want
        if self.deposit_ore is not None:
            st = self.world.state
            st.dep_ore = np.minimum(st.dep_ore, self.deposit_ore)
        super().step()

    def settle(self, done: Callable[[], bool], limit: int) -> None:
        """Step until the arrangement holds (``done``), at most ``limit`` ticks."""
        for _ in range(limit):
            if done():
                return
            self.step()
        raise RuntimeError(f"scene arrangement did not settle within {limit} ticks")


def scripted_seeker(stage: Stage, row: int) -> tuple[str, tuple[tuple[str, TargetRef], ...]]:
    """Mark the closest free deposit and stay on it."""
    if stage.attached(row):
        return "Stop", ()
    if stage.seen(row, "Visible", UNATTACHED_ORE):
        return "Attach", (("target", UNATTACHED_ORE),)
    return "Wander", ()


def fickle_seeker(excavator: str) -> Role:
    """A scripted seeker that lets go once, for 20 ticks, as the excavator closes in.

    The excavator lesson needs the mark to vanish under an approaching excavator (which is
    what happens when a robot pushes a seeker off its deposit), so the trainer can show what to
    do then.
    """
    mem = {"phase": 0, "until": 0}

    def role(stage: Stage, row: int) -> tuple[str, tuple[tuple[str, TargetRef], ...]]:
        st = stage.world.state
        exc = stage.row_of(excavator)
        if mem["phase"] == 0 and stage.attached(row) and st.attached[exc] < 0:
            if float(np.hypot(*(st.pos[exc] - st.pos[row]))) < 40.0:
                mem["phase"] = 1
        if mem["phase"] == 1:
            if stage.attached(row):
                return "Detach", ()
            mem["phase"], mem["until"] = 2, stage.world.tick + 20
        if mem["phase"] == 2 and stage.world.tick < mem["until"]:
            return "Stop", ()
        return scripted_seeker(stage, row)

    return role


def knock_off(agent_id: str, after: int = 20) -> Callable[[Stage], None]:
    """The trainer knocks a robot off its deposit once, ``after`` ticks into holding it.

    Robots get pushed off deposits by others in a crowd; this shows the trainee what to do
    then (like the forage demo snatching the item from under the forager).
    """
    mem = {"held": 0, "done": False}

    def event(stage: Stage) -> None:
        row = stage.row_of(agent_id)
        if mem["done"]:
            return
        mem["held"] = mem["held"] + 1 if stage.attached(row) else 0
        if mem["held"] > after:
            stage.world.state.attached[row] = -1
            mem["done"] = True

    return event


def disable_once(agent_id: str, after: int) -> Callable[[Stage], None]:
    """The trainer disables a robot once, ``after`` ticks into the lesson (what the archers do
    in a fight), so the lesson shows mining stopping while the deposit is still held."""
    mem = {"ticks": 0}

    def event(stage: Stage) -> None:
        mem["ticks"] += 1
        if mem["ticks"] == after:
            stage.world.state.health[stage.row_of(agent_id)] = 0.0

    return event


def scripted_excavator(stage: Stage, row: int) -> tuple[str, tuple[tuple[str, TargetRef], ...]]:
    """Mine the closest deposit it sees (so that other lessons have active mining)."""
    if stage.attached(row):
        return "Mine", ()
    ore = ground("ClosestOre")
    if stage.seen(row, "Visible", ore):
        return "Attach", (("target", ore),)
    return "Wander", ()


def _wanderer(stage: Stage, row: int) -> tuple[str, tuple[tuple[str, TargetRef], ...]]:
    return "Wander", ()


def _ids(stage: Stage, type_name: str) -> list[str]:
    return [a for a in stage.batch.ids if a.startswith(f"{type_name}-")]


# -- drafts -------------------------------------------------------------------------------------
def _st(name: str, behavior: str, **bind: TargetRef) -> StateSpec:
    return StateSpec(name, behavior, bind=tuple(sorted(bind.items())))


def _ft(
    label: str, name: str, kind: FeatureKind, target: TargetRef | None = None, **args: Any
) -> FeatureSpec:
    bind = () if target is None else (("target", target),)
    return FeatureSpec(label, name, kind, bind, tuple(sorted(args.items())))


def _draft(
    name: str,
    agent_type: str,
    states: Sequence[StateSpec],
    features: Sequence[FeatureSpec],
    doc: str,
) -> HFA:
    return HFA(
        name=name,
        agent_type=agent_type,
        states=(StateSpec("start"), *states),
        features=tuple(features),
        doc=doc,
    )


# -- AttackMined (archer, paper §6) ------------------------------------------------------------
def attack_mined_draft() -> HFA:
    """Wander; go to mined ore within 150; attack infantry/excavators in range."""
    return _draft(
        ARCHER_BEHAVIOR,
        "archer",
        [
            _st("wander", "Wander"),
            _st("to_ore", "GoTo", target=MINED_ORE),
            _st("attack", "Attack", target=ground("ClosestAttackable")),
        ],
        [
            _ft("mined_near", "MinedOreWithin", CAT, distance=NEAR),
            _ft("prey_dist", "DistanceTo", CONT, ground("ClosestAttackable")),
        ],
        "Archer: wander until within 150 of ore being mined, go to it, attack the infantry and "
        "excavators near it.",
    )


def attack_mined_decide(state: str, f: np.ndarray) -> str | None:
    """The archer trainer: ore being mined near -> go there; prey in range -> attack."""
    mined_near, prey = f
    if not mined_near:
        return "wander"
    return "attack" if prey <= ARCHER_RANGE else "to_ore"


def attack_mined_lesson(library: Library, *, archers: int = 20) -> Lesson:
    """Teach AttackMined on the archers' runner, next to an excavator already mining."""
    draft = attack_mined_draft()

    def setup(seed: int) -> tuple[Scene, Runner, int]:
        scratch = Library()
        scratch.put(draft)  # MiningBatch commands every archer AttackMined: let it be the draft
        stage = Stage(
            scratch,
            seed=seed,
            teams=[{"excavator": 1, "infantry": 2}],
            archers=archers,
            archer_lib=True,
        )
        rt = stage.batch.archer_runtime
        assert rt is not None
        rt.runner.command(np.arange(rt.n), "Wander")
        exc = stage.row_of("excavator-0")
        stage.cast("excavator-0", scripted_excavator)
        stage.settle(lambda: bool(stage.world.state.mining[exc]), 3000)
        # The trainee: an archer a little farther than 150 from the mine, so the lesson shows
        # wandering, then the approach, then the attack.
        ore = stage.world.state.dep_pos[stage.world.state.attached[exc] - stage.world.n]
        d = np.hypot(*(stage.world.state.pos[stage.world.n_mining :] - ore).T)
        cost = np.where(d > NEAR + 10.0, np.abs(d - 200.0), np.inf)
        return stage, rt.runner, int(np.argmin(cost))

    return Lesson(draft, attack_mined_decide, setup, ticks=600, correct_ticks=300)


# -- BaselineExcavator --------------------------------------------------------------------------
def excavator_draft() -> HFA:
    """Wander; within 150 of a seeker's mark attach to it; mine while attached."""
    return _draft(
        BASELINE_BEHAVIORS["excavator"],
        "excavator",
        [
            _st("wander", "Wander"),
            _st("attach", "Attach", target=MARKED_ORE),
            _st("mine", "Mine"),
        ],
        [
            _ft("mark_near", "WithinDistance", CAT, MARKED_ORE, distance=NEAR),
            _ft("attached", "Attached", CAT),
        ],
        "Baseline excavator: wander until within 150 of a deposit a seeker is attached to, "
        "attach to and mine it; wander again when it is depleted.",
    )


def excavator_decide(state: str, f: np.ndarray) -> str | None:
    """The excavator trainer."""
    mark_near, attached = f
    if attached:
        return "mine"
    return "attach" if mark_near else "wander"


def excavator_lesson(library: Library) -> Lesson:
    """Teach BaselineExcavator with a scripted seeker marking deposits."""

    def setup(seed: int) -> tuple[Scene, Runner, int]:
        stage = Stage(
            library, seed=seed, teams=[{"excavator": 1, "seeker": 1}], deposit_ore=SMALL_DEPOSIT
        )
        stage.cast("seeker-0", fickle_seeker("excavator-0"))
        return stage, stage.robots, stage.row_of("excavator-0")

    return Lesson(excavator_draft(), excavator_decide, setup, ticks=900, correct_ticks=400)


# -- BaselineSeeker ------------------------------------------------------------------------------
def seeker_draft() -> HFA:
    """Wander; attach to a free deposit; hold; detach when mining begins."""
    return _draft(
        BASELINE_BEHAVIORS["seeker"],
        "seeker",
        [
            _st("wander", "Wander"),
            _st("attach", "Attach", target=UNATTACHED_ORE),
            _st("hold", "Stop"),
            _st("detach", "Detach"),
        ],
        [
            _ft("free_ore", "Visible", CAT, UNATTACHED_ORE),
            _ft("attached", "Attached", CAT),
            _ft("mining_began", "AttachedOreMined", CAT),
        ],
        "Baseline seeker: wander, go to and attach to a visible deposit nobody is attached to, "
        "and let go to repeat once mining begins on it.",
    )


def seeker_decide(state: str, f: np.ndarray) -> str | None:
    """The seeker trainer."""
    free_ore, attached, mining_began = f
    if attached:
        return "detach" if mining_began else "hold"
    return "attach" if free_ore else "wander"


def escort_excavator(stage: Stage, row: int) -> tuple[str, tuple[tuple[str, TargetRef], ...]]:
    """The seeker lesson's excavator: tag along behind the seeker and mine what it marks."""
    if stage.attached(row):
        return "Mine", ()
    if stage.seen(row, "WithinDistance", MARKED_ORE, distance=NEAR):
        return "Attach", (("target", MARKED_ORE),)
    seeker = ground("ClosestAgent", type="seeker")
    if stage.seen(row, "Visible", seeker):
        return "Follow", (("target", seeker),)
    return "Wander", ()


def seeker_lesson(library: Library) -> Lesson:
    """Teach BaselineSeeker on the big map, where free ore is not always in sight.

    The trainer picks a layout where the seeker starts with no free deposit in sight but one
    not far beyond (so the lesson shows wandering) and the excavator sees the seeker (so it can
    tag along and begin mining what the seeker marks, which shows the seeker letting go). Once,
    the trainer knocks the seeker off its deposit, to show that it should attach again.
    """

    def setup(seed: int) -> tuple[Scene, Runner, int]:
        for k in range(400):
            stage = Stage(
                library,
                seed=seed * 1000 + k,
                teams=[{"excavator": 1, "seeker": 1}],
                map_size=1080.0,
                deposit_ore=SMALL_DEPOSIT,
            )
            stage.step()  # a first frame to look at
            me, exc = stage.row_of("seeker-0"), stage.row_of("excavator-0")
            st = stage.world.state
            nearest = float(np.hypot(*(st.dep_pos - st.pos[me]).T).min())
            if (
                nearest < 350.0
                and not stage.seen(me, "Visible", UNATTACHED_ORE)
                and stage.seen(exc, "Visible", ground("ClosestAgent", type="seeker"))
            ):
                stage.cast("excavator-0", escort_excavator)
                stage.events.append(knock_off("seeker-0"))
                return stage, stage.robots, me
        raise RuntimeError(f"no layout for the seeker lesson near seed {seed}")

    return Lesson(seeker_draft(), seeker_decide, setup, ticks=900, correct_ticks=400)


# -- BaselineInfantry ---------------------------------------------------------------------------
def infantry_draft() -> HFA:
    """Wander; near active mining go there; attack archers that come close; wander again only
    when the deposit is depleted."""
    return _draft(
        BASELINE_BEHAVIORS["infantry"],
        "infantry",
        [
            _st("wander", "Wander"),
            StateSpec(
                "to_mine", "Follow", bind=(("target", HELD_ORE),), args=(("distance", 25.0),)
            ),
            _st("attack", "Attack", target=THREAT),
        ],
        [
            _ft("mined_near", "MinedOreWithin", CAT, distance=NEAR),
            _ft("held_near", "WithinDistance", CAT, HELD_ORE, distance=NEAR),
            _ft("at_mine", "WithinDistance", CAT, HELD_ORE, distance=AT_MINE),
            _ft("threat_dist", "ThreatDistance", CONT),
        ],
        "Baseline infantry: wander until within 150 of active mining, go to the mine and attack "
        "the archers there; wander again when the deposit is depleted.",
    )


def infantry_decide(state: str, f: np.ndarray) -> str | None:
    """The infantry trainer (paper section 7: "repeats the behavior when the deposit is
    depleted").

    Active mining within 150 starts it: it goes to the mine, and attacks archers within 80 once
    it is within 60 of the deposit (the mining location). The mine stays its post while the
    deposit is held, mined or not: when the excavator is disabled, mining stops for 1,000 ticks
    but the deposit is not depleted; a depleted deposit moves away and drops its attachments.
    Features are what the infantry perceives (180-degree view): after a fight facing away from
    the mine it may not see the mine, and then it wanders until it sees active mining again.
    """
    mined_near, held, at_mine, threat = f
    if state in ("start", "wander"):
        return "to_mine" if mined_near else "wander"
    if state == "to_mine":
        if not held:
            return "wander"
        return "attack" if threat <= THREAT_NEAR and at_mine else None
    if state == "attack" and threat > THREAT_NEAR:
        return "to_mine" if held else "wander"
    return None


def infantry_lesson(library: Library, *, archers: int = 20) -> Lesson:
    """Teach BaselineInfantry next to a scripted excavator, against AttackMined archers.

    Scenes vary: a third of them (by seed) have no archers, half as many in another third. With
    archers about, the infantry is fighting when the deposit runs out; in a quiet scene it is
    standing at the mine, and the trainer shows it to wander off then. In every scene the
    trainer disables the excavator once (:func:`disable_once`): mining stops, the deposit is
    still held, and the infantry stays.
    """
    use_lib = library.get_hfa(ARCHER_BEHAVIOR) is not None

    def setup(seed: int) -> tuple[Scene, Runner, int]:
        stage = Stage(
            library,
            seed=seed,
            teams=[{"excavator": 1, "infantry": 1}],
            archers=(archers, 0, archers // 2)[seed % 3],
            archer_lib=use_lib,
            deposit_ore=SMALL_DEPOSIT,
        )
        exc = stage.row_of("excavator-0")
        stage.cast("excavator-0", scripted_excavator)
        stage.settle(lambda: bool(stage.world.state.mining[exc]), 3000)
        stage.events.append(disable_once("excavator-0", after=150))
        return stage, stage.robots, stage.row_of("infantry-0")

    return Lesson(
        infantry_draft(),
        infantry_decide,
        setup,
        ticks=1500,
        correct_ticks=600,
        keep_every=20,
        correct_rounds=4,
    )


# -- BaselineSpotter / BaselineShield -----------------------------------------------------------
def guard_draft(agent_type: str) -> HFA:
    """Spotter: KeepBehind the infantry; shield: Shield it; both from the closest threat."""
    behavior, dist = {"spotter": ("KeepBehind", 30.0), "shield": ("Shield", 5.0)}[agent_type]
    what = {
        "spotter": "keeping it between the nearest archer and itself",
        "shield": "shielding it from the nearest archer",
    }[agent_type]
    return _draft(
        BASELINE_BEHAVIORS[agent_type],
        agent_type,
        [
            _st("wander", "Wander"),
            StateSpec(
                "guard",
                behavior,
                bind=(("target", FRIEND_INFANTRY), ("threat", THREAT)),
                args=(("distance", dist),),
            ),
        ],
        [_ft("infantry_seen", "Visible", CAT, FRIEND_INFANTRY)],
        f"Baseline {agent_type}: wander until it sees an infantry, then follow it, {what}.",
    )


def guard_decide(state: str, f: np.ndarray) -> str | None:
    """The spotter / shield trainer."""
    return "guard" if f[0] else "wander"


def guard_lesson(library: Library, agent_type: str, *, archers: int = 40) -> Lesson:
    """Teach BaselineSpotter or BaselineShield; the infantry starts just out of its sight."""
    vision = {"spotter": 250.0, "shield": 150.0}[agent_type]

    def setup(seed: int) -> tuple[Scene, Runner, int]:
        # The trainer picks a layout where the infantry starts a little beyond the trainee's
        # sight (its own team, so they are not in one start square), and lets it wander.
        for k in range(200):
            stage = Stage(
                library,
                seed=seed * 1000 + k,
                teams=[{agent_type: 1}, {"infantry": 1}],
                archers=archers,
            )
            me, inf = stage.row_of(f"{agent_type}-0"), stage.row_of("infantry-0")
            d = float(np.hypot(*(stage.world.state.pos[me] - stage.world.state.pos[inf])))
            if vision + 10.0 < d < vision + 60.0:
                stage.cast("infantry-0", _wanderer)
                return stage, stage.robots, me
        raise RuntimeError(f"no layout for the {agent_type} lesson near seed {seed}")

    # The archers only pass by (nobody mines), but a guard stepping in front of one can lose
    # sight of its infantry: the long corrective run lets the trainer show what to do then.
    return Lesson(guard_draft(agent_type), guard_decide, setup, ticks=500, correct_ticks=1000)


# -- all of it ----------------------------------------------------------------------------------
#: The lessons in dependency order: AttackMined first (the infantry lesson's archers run it),
#: the excavator before the seeker (whose lesson needs mining to begin on what it marks).
BASELINE_LESSONS: tuple[tuple[str, Callable[[Library], Lesson]], ...] = (
    (ARCHER_BEHAVIOR, attack_mined_lesson),
    (BASELINE_BEHAVIORS["excavator"], excavator_lesson),
    (BASELINE_BEHAVIORS["seeker"], seeker_lesson),
    (BASELINE_BEHAVIORS["infantry"], infantry_lesson),
    (BASELINE_BEHAVIORS["spotter"], lambda lib: guard_lesson(lib, "spotter")),
    (BASELINE_BEHAVIORS["shield"], lambda lib: guard_lesson(lib, "shield")),
)


def lesson_seed(seed: int, i: int) -> int:
    """Seed of lesson ``i`` of :data:`BASELINE_LESSONS` in a run seeded ``seed``."""
    return seed * 7919 + 1000 * i


def train_baseline(library: Library, seed: int) -> list[LessonReport]:
    """Teach AttackMined and the five baseline behaviors into ``library``, in dependency order."""
    reports = []
    for i, (_, make) in enumerate(BASELINE_LESSONS):
        _, rep = teach(make(library), library, seed=lesson_seed(seed, i))
        reports.append(rep)
    return reports


def describe(reports: Sequence[LessonReport]) -> Mapping[str, Mapping[str, Any]]:
    """Samples, corrections and per-state counts by behavior (for docs and logs)."""
    return {
        r.name: {"samples": r.samples, "corrections": r.corrections, "per_state": r.per_state}
        for r in reports
    }
