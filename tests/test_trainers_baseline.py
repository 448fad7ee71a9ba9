"""The baseline demonstrators: deterministic, few samples, and the learned HFAs do their jobs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_agent.domains.mining_types import Action
from swarm_agent.library import Library
from swarm_cli.mining_batch import (
    ARCHER_BEHAVIOR,
    BASELINE_BEHAVIORS,
    load_library,
    run_configuration,
)
from swarm_cli.trainers.baseline import (
    BASELINE_LESSONS,
    Stage,
    escort_excavator,
    lesson_seed,
    scripted_excavator,
    scripted_seeker,
    train_baseline,
)
from swarm_cli.trainers.harness import BASELINE_TEAM, LessonReport, Scene, teach

SEED = 0


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Library, list[LessonReport]]:
    root = tmp_path_factory.mktemp("baseline-library")
    lib = Library(root)
    reports = train_baseline(lib, SEED)
    return root, lib, reports


def _mining(stage: Stage, row: int, limit: int = 3000) -> int:
    """Step until robot ``row`` mines; returns the deposit's world id."""
    stage.settle(lambda: bool(stage.world.state.mining[row]), limit)
    return int(stage.world.state.attached[row])


def test_every_behavior_is_trained_into_the_library(trained) -> None:
    _, lib, reports = trained
    names = [r.name for r in reports]
    assert names == [name for name, _ in BASELINE_LESSONS]
    assert set(names) == {*BASELINE_BEHAVIORS.values(), ARCHER_BEHAVIOR}
    for agent_type, name in BASELINE_BEHAVIORS.items():
        hfa = lib.get_hfa(name)
        assert hfa is not None and hfa.agent_type == agent_type and hfa.models
    attack = lib.get_hfa(ARCHER_BEHAVIOR)
    assert attack is not None and attack.agent_type == "archer"


def test_samples_per_behavior_are_few(trained) -> None:
    _, lib, reports = trained
    for r in reports:
        print(f"{r.name}: {r.samples} samples, {r.corrections} corrections, {r.per_state}")
        hfa = lib.get_hfa(r.name)
        assert hfa is not None and len(hfa.samples) == r.samples
        assert 4 <= r.samples <= 200, r
        assert r.corrections <= 8, r
        # every state the behavior can be in was demonstrated
        assert all(n > 0 for n in r.per_state.values()), r


# AttackMined (continuous prey distances in its samples) and BaselineExcavator: quick lessons
@pytest.mark.parametrize("i", [0, 1])
def test_training_is_deterministic(trained, i: int) -> None:
    _, lib, _ = trained
    name, make = BASELINE_LESSONS[i]
    again = Library()
    hfa, _ = teach(make(again), again, seed=lesson_seed(SEED, i))
    first = lib.get_hfa(name)
    assert first is not None
    assert hfa.to_dict() == first.to_dict()


def test_learned_seeker_attaches_then_lets_go_when_mining_begins(trained) -> None:
    _, lib, _ = trained
    scene = Scene(lib, seed=21, teams=[BASELINE_TEAM], archers=0, hierarchy=False)
    me = scene.row_of("seeker-0")
    scene.command(["seeker-0"], BASELINE_BEHAVIORS["seeker"])
    for _ in range(300):
        scene.step()
        if scene.world.state.attached[me] >= 0:
            break
    mark = int(scene.world.state.attached[me])
    assert mark >= 0, "the learned seeker did not attach to ore within 300 ticks"
    # An excavator comes and mines the marked deposit: the seeker lets go and seeks again.
    stage = Stage(lib, seed=22, teams=[{"excavator": 1, "seeker": 1}])
    seeker, exc = stage.row_of("seeker-0"), stage.row_of("excavator-0")
    stage.command(["seeker-0"], BASELINE_BEHAVIORS["seeker"])
    stage.settle(lambda: bool(stage.world.state.attached[seeker] >= 0), 400)
    mark = int(stage.world.state.attached[seeker])
    stage.cast("excavator-0", escort_excavator)
    assert _mining(stage, exc) == mark
    stage.settle(lambda: bool(stage.world.state.attached[seeker] != mark), 20)
    assert stage.robots.stack(seeker)[1] in ("detach", "attach", "wander")


def test_learned_excavator_mines_what_a_seeker_marked(trained) -> None:
    _, lib, _ = trained
    stage = Stage(lib, seed=23, teams=[{"excavator": 1, "seeker": 1}])
    stage.cast("seeker-0", scripted_seeker)
    exc = stage.row_of("excavator-0")
    stage.command(["excavator-0"], BASELINE_BEHAVIORS["excavator"])
    dep = _mining(stage, exc, limit=2500)
    seeker = stage.row_of("seeker-0")
    assert stage.world.state.attached[seeker] == dep  # it mines the seeker's mark
    for _ in range(100):
        stage.step()
    assert stage.world.state.ore[exc] >= 90  # and keeps mining


def test_learned_attack_mined_archers_approach_and_attack(trained) -> None:
    _, lib, _ = trained
    stage = Stage(
        lib, seed=24, teams=[{"excavator": 1, "infantry": 2}], archers=30, archer_lib=True
    )
    assert stage.batch.archer_runtime is not None  # archers run the learned AttackMined
    exc = stage.row_of("excavator-0")
    stage.cast("excavator-0", scripted_excavator)
    dep = _mining(stage, exc) - stage.world.n
    st = stage.world.state
    m = stage.world.n_mining
    ore = st.dep_pos[dep].copy()
    near_at_start = int((np.hypot(*(st.pos[m:] - ore).T) < 60.0).sum())
    attacks, most_near = 0, 0
    for _ in range(400):
        stage.step()
        most_near = max(most_near, int((np.hypot(*(st.pos[m:] - ore).T) < 60.0).sum()))
        act = stage.batch.out
        hits = act.action[m:] == int(Action.ATTACK)
        attacks += int(np.isin(act.target[m:][hits], [exc, *stage.rows("infantry")]).sum())
    # wandering archers come in once they see the mining (and leave once it stops)
    assert most_near >= near_at_start + 3
    assert attacks > 0
    assert st.health[exc] < st.table.max_health[exc] or st.disabled[exc]


def test_learned_infantry_goes_to_the_mine_and_attacks_archers(trained) -> None:
    _, lib, _ = trained
    stage = Stage(
        lib, seed=28, teams=[{"excavator": 1, "infantry": 1}], archers=20, archer_lib=True
    )
    exc, me = stage.row_of("excavator-0"), stage.row_of("infantry-0")
    stage.cast("excavator-0", scripted_excavator)
    dep = _mining(stage, exc) - stage.world.n
    stage.command(["infantry-0"], BASELINE_BEHAVIORS["infantry"])
    st = stage.world.state
    closest, attacks = np.inf, 0
    for _ in range(600):
        stage.step()
        closest = min(closest, float(np.hypot(*(st.pos[me] - st.dep_pos[dep]))))
        act = stage.batch.out
        if act.action[me] == int(Action.ATTACK) and act.target[me] >= stage.world.n_mining:
            attacks += 1
    assert closest < 60.0
    assert attacks > 0


def test_learned_infantry_stays_while_the_excavator_is_disabled(trained) -> None:
    # Paper section 7: the infantry "repeats the behavior when the deposit is depleted", not
    # whenever mining pauses. Disabled, the excavator stops mining for 1,000 ticks but holds on.
    _, lib, _ = trained
    stage = Stage(lib, seed=27, teams=[{"excavator": 1, "infantry": 1}], archers=0)
    exc, me = stage.row_of("excavator-0"), stage.row_of("infantry-0")
    stage.cast("excavator-0", scripted_excavator)
    dep = _mining(stage, exc) - stage.world.n
    stage.command(["infantry-0"], BASELINE_BEHAVIORS["infantry"])
    st = stage.world.state
    stage.settle(
        lambda: (
            stage.robots.stack(me)[1] == "to_mine"
            and float(np.hypot(*(st.pos[me] - st.dep_pos[dep]))) < 40.0
        ),
        600,
    )
    st.health[exc] = 0.0  # the trainer's stand-in for the archers' work
    near = []
    for _ in range(300):
        stage.step()
        near.append(float(np.hypot(*(st.pos[me] - st.dep_pos[dep]))) < 60.0)
    assert st.disabled[exc] and not st.mining[exc]
    assert np.mean(near) > 0.9
    assert stage.robots.stack(me)[1] != "wander"


@pytest.mark.parametrize(("agent_type", "within"), [("spotter", 45.0), ("shield", 15.0)])
def test_learned_guards_follow_the_infantry(trained, agent_type: str, within: float) -> None:
    _, lib, _ = trained
    stage = Stage(lib, seed=26, teams=[{agent_type: 1, "infantry": 1}], archers=10)
    me, inf = stage.row_of(f"{agent_type}-0"), stage.row_of("infantry-0")
    stage.command(["infantry-0"], "Wander")
    stage.command([f"{agent_type}-0"], BASELINE_BEHAVIORS[agent_type])
    st = stage.world.state
    dist, shields = [], 0
    for _ in range(500):
        stage.step()
        dist.append(float(np.hypot(*(st.pos[me] - st.pos[inf]))))
        shields += int(stage.batch.out.action[me] == int(Action.SHIELD))
    # it keeps up with a wandering infantry (and finds it again when it loses sight of it)
    print(agent_type, "near the infantry", np.mean(np.array(dist[-300:]) < within), shields)
    assert np.mean(np.array(dist[-300:]) < within) > 0.7
    if agent_type == "shield":
        assert shields > 200


def test_learned_baseline_team_mines_ore(trained) -> None:
    root, _, _ = trained
    res = run_configuration(
        map_name="small", teams=1, behavior="baseline", steps=1200, seed=SEED, library_dir=str(root)
    )
    assert res["ore"] > 0
    assert res["archers"] == 160
    assert res["library"] == load_library(str(root)).digest()  # fig5 refuses other libraries' runs
