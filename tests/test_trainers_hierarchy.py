"""The hierarchy's demonstrators: learned behaviors agree with their trainers, the formation
forms, training is deterministic, and the agreement check catches a behavior that errs.

Uses the repository's trained library (``swarm train mining --seed 0`` regenerates it); the
retraining test retrains one lesson into a copy of it.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from controller_host.controllers import controller_library
from swarm_agent.library import Library
from swarm_cli.main import main
from swarm_cli.mining_batch import DEFAULT_LIBRARY, run_configuration
from swarm_cli.occupancy import LEADER_ROLE, share_of
from swarm_cli.trainers import hierarchy as H
from swarm_cli.trainers.check import THRESHOLD, check_lessons
from swarm_cli.trainers.harness import replay, teach
from swarm_cli.trainers.hierarchy import hierarchy_lessons


@pytest.fixture(scope="module")
def lib() -> Library:
    return controller_library(DEFAULT_LIBRARY)


def _lessons(lib: Library, *names: str):
    by = {lesson.draft.name: lesson for lesson in hierarchy_lessons(lib)}
    return [by[n] for n in names]


def test_formation_behaviors_agree_with_their_trainers_on_a_fresh_seed(lib: Library) -> None:
    names = ("KeepOnCircle", "FindPeer", "SpreadEvenly", "InitILeaders", "AlignILeaders")
    rows = check_lessons(_lessons(lib, *names), lib, seeds=(9101,))
    for a in rows:
        assert a.agree >= THRESHOLD, a
    # KeepOnCircle really leaves `fix` (on Done) on the fresh seed, where the trainer would
    keep = rows[0]
    assert keep.per_state["fix"][1] >= THRESHOLD and keep.switch_agree > 0.5


@pytest.mark.parametrize("seed", [1, 4])
def test_the_defense_formation_completes(seed: int) -> None:
    res = run_configuration(map_name="small", teams=1, behavior="hierarchy", steps=2500, seed=seed)
    occ = res["occupancy"]
    assert share_of(occ, LEADER_ROLE, "DefendPost") > 0.05  # the leaders reach their posts
    # AlignDefensive (the turn outward) completes the formation: the gate opens within ticks
    assert share_of(occ, "Mining", "AlignDefensive") > 0
    assert share_of(occ, "Mining", "M_Mine") > 0.05  # the gate opened: the excavator mines
    assert share_of(occ, "excavator", "Mine") > 0.1


def test_replay_catches_a_behavior_that_never_leaves_a_state(lib: Library) -> None:
    (lesson,) = _lessons(lib, "KeepOnCircle")
    good = lib.get_hfa("KeepOnCircle")
    assert good is not None
    # only the very first demonstration pair: `fix` has one "stay" sample and never leaves
    stuck = dataclasses.replace(good, samples=good.samples[:2], models=())
    bad = replay(lesson, stuck, seeds=(9102,), ticks=600)
    ok = replay(lesson, good, seeds=(9102,), ticks=600)
    assert bad.agree < THRESHOLD <= ok.agree
    assert bad.per_state["fix"][1] < 0.5


def test_retraining_a_lesson_is_deterministic(lib: Library, tmp_path: Path) -> None:
    copy = tmp_path / "lib"
    shutil.copytree(DEFAULT_LIBRARY, copy)
    scratch = controller_library(copy)
    (lesson,) = _lessons(scratch, "SpreadEvenly")
    hfa, rep = teach(lesson, scratch, seed=0)
    committed = lib.get_hfa("SpreadEvenly")
    assert committed is not None
    assert hfa.to_dict() == committed.to_dict()
    assert rep.samples == len(committed.samples)


def test_check_cli_rejects_bad_seeds_and_a_missing_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        main(["train", "mining", "--check", "--seeds", "1,x"])
    assert "--seeds" in capsys.readouterr().err
    assert main(["train", "mining", "--check", "--out", str(tmp_path / "nope")]) == 1
    assert "no library" in capsys.readouterr().err


@pytest.mark.parametrize("seed", [3, 8])
def test_an_excavator_that_loses_sight_of_its_ore_while_attaching_looks_again(
    lib: Library, seed: int
) -> None:
    # The paper profile's large map, 1 team, run 0 stopped mining at step ~55,900 for good: the
    # excavator, pushed past its deposit by its shields, faced away from it in Prospect's
    # `attach` (180 degree view: the ore out of sight, Attach stands still) and the learned
    # Prospect had no way out of `attach` but Attached. Here: the one deposit in reach lies 3
    # behind the excavator, which is in `attach`; it must look again and attach to it.
    sc, t = H._scene(lib, seed, map_size=1080.0)
    sc.command(t.scouts, "SeekOre")
    sc.step()  # the world senses afresh on the next tick: the deposits moved below are seen
    ex = t.row(t.excavator)
    st = sc.world.state
    p, h = st.pos[ex].copy(), float(st.heading[ex])
    st.dep_pos[:] = np.where(p < 540.0, 1040.0, 40.0)  # every deposit in the far corner ...
    st.dep_pos[0] = p - 3.0 * np.array([np.cos(h), np.sin(h)])  # ... but one, behind it
    sc.command([t.excavator], "Prospect")
    state = sc.robots.state_of(ex)
    assert state is not None
    node = state[0]
    sc.robots.transition(node, np.array([ex]), np.array([node.hfa.state_index("attach")]))
    for _ in range(1500):
        sc.step()
        if sc.world.state.attached[ex] >= 0:
            break
    assert sc.world.state.attached[ex] >= 0, sc.robots.stack(ex)
