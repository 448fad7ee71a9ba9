"""The paper's gating: the formation's composite features, and mining only once it is complete.

The Support controller's DefenseAligned (Max of its three groups' errors), passed up through
Defense as SupAligned, and the Mining controller's DefenseAligned = Max(SupAligned,
Max(AlignedRear)) "indicate when the defensive formation is complete and mining can start"
(paper section 6). Feature values on hand-built frames and on seeded scenes; the learned MineOre
on a seeded scene. Uses the repository's trained library.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller_host.controllers import controller_library
from swarm_agent.domains.mining import MINING, NO_TARGET_DISTANCE
from swarm_agent.domains.mining.context import mining_context
from swarm_agent.domains.mining.context import mining_frame as make_frame
from swarm_agent.domains.robot_context import RobotContext
from swarm_agent.engine import Runner
from swarm_agent.hardware import ActuatorFrame
from swarm_agent.library import Library
from swarm_agent.targets import TargetValues
from swarm_cli.mining_batch import DEFAULT_LIBRARY
from swarm_cli.trainers import hierarchy as H


@pytest.fixture(scope="module")
def lib() -> Library:
    return controller_library(DEFAULT_LIBRARY)


def _ctx(frame) -> RobotContext:
    ctx = mining_context(frame.n, seed=3, uid=frame.ids.astype(np.uint64))
    ctx.set_frame(frame, ActuatorFrame.zeros(frame.n))
    return ctx


def _tv(pos, valid) -> TargetValues:
    p = np.asarray(pos, dtype=float).reshape(-1, 2)
    v = np.asarray(valid, dtype=bool)
    return TargetValues(np.where(v[:, None], p, np.nan), np.where(v, 900, -1), v)


def _feat(name: str, ctx: RobotContext, targets, **args) -> np.ndarray:
    return MINING.get_feature(name).fn(ctx, np.arange(ctx.n), targets, **args)


def _label(runner: Runner, row: int, label: str) -> float:
    """A controller's feature, by label, in the behavior it runs now."""
    st = runner.state_of(row)
    assert st is not None
    node, _ = st
    labels = [f.label for f in node.features]
    return float(runner.features(node, np.array([row]))[0, labels.index(label)])


# -- the features, on hand-built frames ------------------------------------------------------
def test_beyond_distance_is_zero_within_reach_and_the_shortfall_outside() -> None:
    ctx = _ctx(make_frame([(10, 0), (20, 0), (35, 0), (0, 0)]))
    t = _tv([(0, 0)] * 4, [True, True, True, False])
    out = _feat("BeyondDistance", ctx, {"target": t}, distance=20.0)
    np.testing.assert_allclose(out, [0.0, 0.0, 15.0, NO_TARGET_DISTANCE])


def test_facing_away_error_reads_exactly_zero_in_the_face_away_pose() -> None:
    # FaceAway's heading, wrap(angle to the target + pi), at bearings where rounding leaves
    # ~1e-14: the pose must read 0 exactly, a quarter turn must read a quarter circle
    pos = np.array([(13.7, -2.1), (-40.2, 7.9), (5.5, 59.1), (0.0, 0.0)])
    c = np.array([0.0, 0.0])
    ang = np.arctan2(*(c - pos[:3]).T[::-1])
    away = np.mod(ang + math.pi + math.pi, 2 * math.pi) - math.pi
    heading = np.append(away, math.pi / 2)  # the last one faces along +y, the target is at +x
    tgt = [(0, 0)] * 3 + [(10, 0)]
    ctx = _ctx(make_frame(pos, heading=heading))
    out = _feat("FacingAwayError", ctx, {"target": _tv(tgt, [True] * 4)}, scale=60.0)
    assert out[:3].tolist() == [0.0, 0.0, 0.0]
    assert out[3] == pytest.approx(60.0 * math.pi / 2)


# -- the composites, on seeded scenes --------------------------------------------------------
def _formed_support(lib: Library, seed: int) -> tuple[H.Scene, H._Team, Runner]:
    """Leaders standing on the circle, every Support forming up around them."""
    sc, t = H._holding_scene(lib, seed)
    sc.command(t.leaders, "RealignLeader", {"T": H.EXCAVATOR})
    sup = sc.controllers("Support")
    sup.command(np.arange(len(t.support)), "SupportForm")
    t.settle(250)
    return sc, t, sup


def test_support_defense_aligned_is_small_formed_up_and_large_with_an_agent_away(
    lib: Library,
) -> None:
    sc, t, sup = _formed_support(lib, seed=41)
    rows = range(len(t.support))
    formed = [_label(sup, r, "DefenseAligned") for r in rows]
    assert max(formed) < H.ALIGNED, formed
    # the composite is the Max of the three group errors
    for r in rows:
        parts = [_label(sup, r, x) for x in ("inf_err", "sh_err", "sp_err")]
        assert _label(sup, r, "DefenseAligned") == max(parts)
    # one support infantry walks off (straight away from its leader: a wanderer may come back
    # within reach by chance): its Support is no longer aligned
    away = t.support_agents[0][0]
    owner = next(i for i, s in enumerate(t.support) if away in sc.members(s, 0))
    sc.command([away], "MoveAway", {"target": H.LEADER})
    t.settle(120)
    assert _label(sup, owner, "inf_err") > 3 * H.ALIGNED
    assert _label(sup, owner, "DefenseAligned") > 3 * H.ALIGNED


def _node(runner: Runner, row: int, name: str):
    """The node of behavior ``name`` in controller ``row``'s running stack."""
    st = runner.state_of(row)
    node = None if st is None else st[0]
    while node is not None:
        if node.hfa.name == name:
            return node
        node = node.states[int(node.state[row])].child
    return None


def _values(runner: Runner, row: int, name: str) -> dict[str, float] | None:
    node = _node(runner, row, name)
    if node is None:
        return None
    x = runner.features(node, np.array([row]))[0]
    return {f.label: float(v) for f, v in zip(node.features, x)}


def test_mining_defense_aligned_is_large_until_the_leaders_face_outward(lib: Library) -> None:
    sc, t = H._holding_scene(lib, seed=43)
    # as in MineOre: the Defense teams travelled with the excavator (a controller that runs
    # nothing reads 0 for every feature, which would look aligned)
    sc.controllers("Defense").command(np.arange(len(t.defense)), "DefTravel")
    t.settle(20)
    mining = sc.controllers("Mining")
    mining.command(np.array([0]), "Excavate")
    seen_unaligned = False
    for _ in range(900):
        sc.step()
        v = _values(mining, 0, "Excavate")
        assert v is not None
        # the composite is the Max of SupAligned and Max(AlignedRear), every tick
        assert v["DefenseAligned"] == max(v["SupAligned"], v["AlignedRear"])
        path = mining.stack(0)
        if path[1] == "mine":
            break  # v: what the controller saw this tick, when it opened the gate
        # positioning, finding peers, spreading: the leaders face along the ring (or inward)
        if path[1] == "surround" and path[3:4] in (["first"], ["second"], ["spread"]):
            assert v["AlignedRear"] > 30.0, path  # not yet outward (~94 along the ring)
            assert v["DefenseAligned"] > H.ALIGNED
            seen_unaligned = True
    assert seen_unaligned
    assert mining.stack(0)[1] == "mine", "the formation did not complete on this seed"
    assert v["AlignedRear"] == 0.0 and v["DefenseAligned"] < H.ALIGNED
    assert v["time"] < H.FORM_TIMEOUT  # the composite opened the gate, not the timeout


# -- the gate --------------------------------------------------------------------------------
def test_the_learned_gate_uses_the_composite(lib: Library) -> None:
    hfa = lib.get_hfa("Excavate")
    assert hfa is not None
    col = [f.label for f in hfa.features].index("DefenseAligned")
    model = hfa.to_dict()["models"][hfa.state_index("surround")]
    assert model["feature"][0] == col, model  # the first question the tree asks


def test_the_learned_gate_times_out_whatever_the_support_error(lib: Library) -> None:
    # A formation that cannot complete (a support agent far off, a leader pinned at a wall)
    # must not hold the team for good: after FORM_TIMEOUT ticks the gate opens, and before it
    # it waits, however far off the support is. (A library whose tree cut the timeout on
    # SupAligned instead kept a team surrounding its ore for the last 20,000 of 100,000 steps.)
    from swarm_agent.learning.model import model_from_arrays

    hfa = lib.get_hfa("Excavate")
    assert hfa is not None
    model = model_from_arrays(hfa.to_dict()["models"][hfa.state_index("surround")])
    mine = hfa.state_index("mine")
    for err in (12.0, 40.0, 100.0, 158.6, 400.0, 1e6):
        early, late = (np.array([[err, 0.0, err, t]]) for t in (300.0, H.FORM_TIMEOUT + 5))
        assert model.predict_proba(early)[0, mine] < 0.5, err
        assert model.predict_proba(late)[0, mine] > 0.5, err


@pytest.mark.parametrize("seed", [7])
def test_the_excavator_mines_only_once_the_formation_is_complete(lib: Library, seed: int) -> None:
    sc, t = H._scene(lib, seed, archers=40)
    sc.command(t.scouts, "SeekOre")
    mining = sc.controllers("Mining")
    mining.command(np.array([0]), "MineOre")
    ex = t.row(t.excavator)
    prev, opened, mined_before = "", [], False
    last_path: list[str] = []
    last: dict[str, float] = {}
    for _ in range(1500):
        sc.step()
        path = mining.stack(0)
        state = path[2] if len(path) > 2 and path[1] == "work" else ""
        if not opened and sc.world.sense().extra["mining"][ex]:
            mined_before = state != "mine"
        if state == "mine" and prev == "surround":
            opened.append((last_path, last))
        if state == "surround":  # the tick's values (the gate decides on the next tick's)
            last_path, last = path, _values(mining, 0, "Excavate") or {}
        prev = state
    assert not mined_before  # nothing is mined before the gate first opens
    assert opened, "the gate never opened"
    # each opening, one tick before: the leaders told to face outward (AlignDefensive) and the
    # support formed up (the composite falls to 0 as they turn), or the timeout
    complete = [
        p[2:5] == ["surround", "align", "align"] and v["SupAligned"] < H.ALIGNED for p, v in opened
    ]
    for ok, (_, v) in zip(complete, opened):
        assert ok or v["time"] >= H.FORM_TIMEOUT - 1, v
    assert complete[0]  # on this seed the formation completes: not the timeout
    assert float(sc.world.state.ore_team.sum()) > 0
