"""The mining vocabulary on hand-built frames with known answers, and its conformance run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_agent.domains.conformance import ConformanceError, check_domain
from swarm_agent.domains.mining import MINING, NO_TARGET_BEARING, NO_TARGET_DISTANCE
from swarm_agent.domains.mining.context import mining_context
from swarm_agent.domains.mining.context import mining_frame as make_frame
from swarm_agent.domains.mining_types import MINING_COLUMNS, Action, ObjType, PerceptFlag
from swarm_agent.domains.robot_context import RobotContext
from swarm_agent.errors import TargetError
from swarm_agent.hardware import ActuatorFrame, SensorFrame
from swarm_agent.learning.model import FeatureKind
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues

# every test here on both kernel paths (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("kernel_path")

ORE, ARCHER, INF, EXC = int(ObjType.ORE), int(ObjType.ARCHER), int(ObjType.INFANTRY), 2
MINED, ATT, DIS, FRIEND = (
    int(PerceptFlag.MINED),
    int(PerceptFlag.ATTACHED),
    int(PerceptFlag.DISABLED),
    int(PerceptFlag.FRIEND),
)


def ctx_for(frame: SensorFrame, **kw) -> RobotContext:
    ctx = mining_context(frame.n, seed=kw.pop("seed", 7), uid=frame.ids.astype(np.uint64), **kw)
    ctx.set_frame(frame, ActuatorFrame.zeros(frame.n))
    return ctx


def tv(pos, ident=None, valid=None) -> TargetValues:
    p = np.asarray(pos, dtype=float).reshape(-1, 2)
    k = len(p)
    ident = np.arange(k) + 500 if ident is None else np.asarray(ident)
    valid = np.ones(k, bool) if valid is None else np.asarray(valid, bool)
    return TargetValues(np.where(valid[:, None], p, np.nan), np.where(valid, ident, -1), valid)


def run(name: str, ctx: RobotContext, targets=None, **args) -> None:
    b = MINING.get_behavior(name)
    idx = np.arange(ctx.n)
    b.start(ctx, idx, targets or {}, args)
    b.step(ctx, idx, targets or {}, args)


def feat(name: str, ctx: RobotContext, targets=None, idx=None, **args) -> np.ndarray:
    idx = np.arange(ctx.n) if idx is None else np.asarray(idx)
    return MINING.get_feature(name).fn(ctx, idx, targets or {}, **args)


def target(name: str, ctx: RobotContext, idx=None, **args) -> TargetValues:
    idx = np.arange(ctx.n) if idx is None else np.asarray(idx)
    return MINING.get_target(name).fn(ctx, idx, **args)


# -- targets ---------------------------------------------------------------------------------
def test_closest_mined_ore_picks_by_flags_and_distance():
    f = make_frame(
        [(0, 0), (100, 100)],
        percepts=[
            (0, ORE, 11, (5, 0), 0),  # closest, not mined
            (0, ORE, 12, (0, 30), MINED | ATT),
            (0, ORE, 13, (20, 0), MINED),  # closest mined
            (0, ARCHER, 14, (1, 1), 0),
            (1, ORE, 12, (-100, -70), ATT),  # agent 1 sees 12 as attached only
        ],
    )
    ctx = ctx_for(f)
    got = target("ClosestMinedOre", ctx)
    assert got.ident.tolist() == [13, -1]
    assert got.valid.tolist() == [True, False]
    np.testing.assert_allclose(got.pos[0], (20, 0))
    assert target("ClosestOre", ctx).ident.tolist() == [11, 12]
    assert target("ClosestUnattachedOre", ctx).ident.tolist() == [11, -1]
    assert target("ClosestAttachedOre", ctx).ident.tolist() == [12, 12]
    assert target("ClosestOre", ctx, mined=True, attached=False).ident.tolist() == [13, -1]
    np.testing.assert_allclose(target("ClosestAttachedOre", ctx).pos[1], (0, 30))


def test_threat_attackable_and_agent_filters():
    f = make_frame(
        [(0, 0), (50, 0)],
        type=[INF, ARCHER],
        percepts=[
            (0, ARCHER, 21, (3, 0), DIS),  # disabled: not a threat
            (0, ARCHER, 22, (9, 0), 0),
            (0, INF, 23, (1, 0), FRIEND),
            (1, INF, 31, (4, 0), 0),
            (1, EXC, 32, (2, 0), 0),
            (1, ARCHER, 33, (1, 0), FRIEND),
        ],
    )
    ctx = ctx_for(f)
    assert target("ClosestThreat", ctx).ident.tolist() == [22, 31]
    assert target("ClosestArcher", ctx).ident.tolist() == [21, 33]
    assert target("ClosestAttackable", ctx).ident.tolist() == [22, 32]
    assert target("ClosestAgent", ctx, type="infantry").ident.tolist() == [23, 31]
    assert target("ClosestAgent", ctx, type="archer", enabled=True).ident.tolist() == [22, 33]
    assert target("ClosestVisible", ctx, type="any", friend=False).ident.tolist() == [21, 32]
    assert target("ClosestVisible", ctx, type="archer", friend=True).ident.tolist() == [-1, 33]
    with pytest.raises(TargetError, match="unknown type 'dragon'"):
        target("ClosestAgent", ctx, type="dragon")
    with pytest.raises(TargetError, match="friend"):
        target("ClosestVisible", ctx, friend="maybe")


def test_self_and_home_keep_the_first_position():
    f = make_frame([(1, 2), (3, 4)], ids=[40, 41])
    ctx = ctx_for(f)
    ctx.set_frame(make_frame([(10, 10), (20, 20)], ids=[40, 41], tick=1))
    assert target("Self", ctx).ident.tolist() == [40, 41]
    np.testing.assert_allclose(target("Self", ctx).pos, [(10, 10), (20, 20)])
    np.testing.assert_allclose(target("Home", ctx).pos, [(1, 2), (3, 4)])
    assert target("Home", ctx).valid.all()


# -- behaviors -------------------------------------------------------------------------------
def test_goto_points_at_target_and_stops_on_it():
    ctx = ctx_for(make_frame([(0, 0), (0, 0)]), speed=2.0)
    run("GoTo", ctx, {"target": tv([(30, 40), (1, 0)])})
    np.testing.assert_allclose(ctx.act.vel, [(1.2, 1.6), (1.0, 0.0)])
    ctx.act.clear()
    run("GoTo", ctx, {"target": tv([(30, 40), (1, 0)], valid=[False, True])})
    np.testing.assert_allclose(ctx.act.vel[0], (0, 0))


def test_attack_in_range_sets_action_else_closes_in():
    ctx = ctx_for(make_frame([(0, 0), (0, 0)]), speed=3.0, attack_range=10.0)
    run("Attack", ctx, {"target": tv([(6, 0), (0, 50)], ident=[77, 78])})
    assert ctx.act.action.tolist() == [Action.ATTACK, Action.NONE]
    assert ctx.act.target.tolist() == [77, -1]
    np.testing.assert_allclose(ctx.act.vel, [(0, 0), (0, 3)])
    assert ctx.act.face[0] == pytest.approx(0.0)


def test_wander_is_seeded_periodic_and_batch_invariant():
    f = make_frame(np.full((5, 2), 50.0), ids=[3, 9, 12, 20, 31])

    def headings(seed, ticks, idx_groups):
        ctx = ctx_for(f, seed=seed, speed=1.0)
        b = MINING.get_behavior("Wander")
        out = []
        for t in range(ticks):
            ctx.tick = t
            for g in idx_groups:
                if t == 0:
                    b.start(ctx, g, {}, {"period": 3})
                b.step(ctx, g, {}, {"period": 3})
            out.append(ctx.act.vel.copy())
        return np.array(out)

    batch = headings(1, 7, [np.arange(5)])
    alone = headings(1, 7, [np.array([i]) for i in range(5)])
    np.testing.assert_array_equal(batch, alone)
    np.testing.assert_array_equal(batch, headings(1, 7, [np.arange(5)]))
    assert not np.allclose(batch, headings(2, 7, [np.arange(5)]))
    np.testing.assert_allclose(np.hypot(batch[..., 0], batch[..., 1]), 1.0)
    # constant for a period of 3 ticks, then a new draw
    np.testing.assert_array_equal(batch[0], batch[2])
    assert not np.allclose(batch[2], batch[3])


def test_wander_turns_back_at_walls():
    ctx = ctx_for(make_frame([(1.0, 50.0), (99.0, 50.0)]), world_size=(100, 100), speed=1.0)
    ctx.wander_heading[:] = [math.pi - 0.1, 0.1]  # both heading into their wall
    ctx.wander_next[:] = 100
    MINING.get_behavior("Wander").step(ctx, np.arange(2), {}, {})
    assert ctx.act.vel[0, 0] > 0 and ctx.act.vel[1, 0] < 0


def test_realign_puts_target_on_the_right():
    ctx = ctx_for(make_frame([(100, 0)]), speed=100.0)
    run("Realign", ctx, {"target": tv([(0, 0)])}, radius=40.0)
    np.testing.assert_allclose(ctx.act.vel[0], (-60, 0))
    assert ctx.act.face[0] == pytest.approx(-math.pi / 2)  # facing -y: origin is to the right
    # in that pose the orientation error is zero
    f = make_frame([(40, 0)], heading=[-math.pi / 2])
    assert feat("OrientationError", ctx_for(f), {"target": tv([(0, 0)])})[0] == pytest.approx(0)


def test_move_along_circle_keeps_radius_and_direction():
    pos = np.array([[50.0, 0.0]])
    for _ in range(100):
        ctx = ctx_for(make_frame(pos), speed=2.0)
        run("MoveAlongCircle", ctx, {"target": tv([(0, 0)])}, radius=50.0, direction=-1)
        pos = pos + ctx.act.vel
    assert np.hypot(*pos[0]) == pytest.approx(50.0, abs=0.1)
    # clockwise by 100 steps of 2 / 50 rad = -4 rad (wrapped)
    assert math.atan2(pos[0, 1], pos[0, 0]) == pytest.approx(-4.0 + 2 * math.pi, abs=1e-6)


def test_stay_on_circle_and_face_away():
    ctx = ctx_for(make_frame([(0, 10)]), speed=100.0)
    run("StayOnCircle", ctx, {"target": tv([(0, 0)])}, radius=30.0, direction=1)
    np.testing.assert_allclose(ctx.act.vel[0], (0, 20))
    assert ctx.act.face[0] == pytest.approx(-math.pi)  # ccw tangent at the top of the circle
    run("FaceAway", ctx, {"target": tv([(0, 0)])})
    np.testing.assert_allclose(ctx.act.vel[0], (0, 0))
    assert ctx.act.face[0] == pytest.approx(math.pi / 2)


def test_keep_between_keep_behind_and_shield():
    targets = {"target": tv([(0, 0)]), "threat": tv([(100, 0)])}
    ctx = ctx_for(make_frame([(0, 50)]), speed=1000.0, shield_radius=10.0)
    run("KeepBetween", ctx, targets, distance=10.0)
    np.testing.assert_allclose(ctx.act.vel[0], (10, -50))
    run("KeepBehind", ctx, targets, distance=30.0)
    np.testing.assert_allclose(ctx.act.vel[0], (-30, -50))
    run("Shield", ctx, targets, distance=5.0)
    assert ctx.act.action[0] == Action.NONE  # 50 away: too far to shield yet
    ctx2 = ctx_for(make_frame([(4, 0)]), speed=1000.0, shield_radius=10.0)
    run("Shield", ctx2, targets, distance=5.0)
    np.testing.assert_allclose(ctx2.act.vel[0], (1, 0))
    assert (ctx2.act.action[0], ctx2.act.target[0]) == (Action.SHIELD, 500)


def test_follow_holds_at_distance():
    ctx = ctx_for(make_frame([(0, 0), (0, 0)]), speed=100.0)
    run("Follow", ctx, {"target": tv([(50, 0), (5, 0)])}, distance=20.0)
    np.testing.assert_allclose(ctx.act.vel, [(30, 0), (0, 0)])
    assert math.isnan(ctx.act.face[0]) and ctx.act.face[1] == pytest.approx(0.0)


def test_attach_mine_detach_and_counter():
    f = make_frame([(0, 0), (0, 0)], attached=[-1, 99])
    ctx = ctx_for(f, speed=1.0, reach=5.0)
    run("Attach", ctx, {"target": tv([(3, 4), (30, 40)], ident=[61, 62])})
    assert ctx.act.action.tolist() == [Action.ATTACH, Action.NONE]
    assert ctx.act.target.tolist() == [61, -1]
    np.testing.assert_allclose(ctx.act.vel, [(0, 0), (0.6, 0.8)])
    run("Mine", ctx)
    assert ctx.act.action.tolist() == [Action.MINE] * 2 and ctx.act.target[1] == 99
    run("Detach", ctx)
    assert ctx.act.action.tolist() == [Action.DETACH] * 2
    run("IncrementCounter", ctx)
    run("IncrementCounter", ctx)
    assert feat("Counter", ctx).tolist() == [2.0, 2.0]
    run("ResetCounter", ctx)
    assert feat("Counter", ctx).tolist() == [0.0, 0.0]


# -- features --------------------------------------------------------------------------------
def test_bearing_ahead_left_behind_and_missing():
    ctx = ctx_for(make_frame(np.zeros((4, 2)), heading=[0, 0, math.pi / 2, 0]))
    t = tv([(10, 0), (0, 10), (0, 10), (0, 0)], valid=[True, True, True, False])
    b = feat("BearingTo", ctx, {"target": t})
    np.testing.assert_allclose(b, [0, math.pi / 2, 0, NO_TARGET_BEARING], atol=1e-12)
    d = feat("DistanceTo", ctx, {"target": t})
    np.testing.assert_allclose(d, [10, 10, 10, NO_TARGET_DISTANCE])
    assert feat("Visible", ctx, {"target": t}).tolist() == [1, 1, 1, 0]
    w = feat("WithinDistance", ctx, {"target": t}, distance=10.0)
    assert w.tolist() == [1, 1, 1, 0]
    r = feat("RadiusError", ctx, {"target": t}, radius=4.0)
    np.testing.assert_allclose(r, [6, 6, 6, NO_TARGET_DISTANCE])
    # facing it: pi; target on the left: pi/2; facing away is 0 (checked below); scaled
    a = feat("FacingAwayError", ctx, {"target": t}, scale=2.0)
    np.testing.assert_allclose(a, [2 * math.pi, math.pi, 2 * math.pi, NO_TARGET_DISTANCE])


def test_facing_away_error_is_zero_facing_away():
    ctx = ctx_for(make_frame(np.zeros((2, 2)), heading=[math.pi, 0.1]))
    t = tv([(10, 0), (10, 0)], valid=[True, True])
    a = feat("FacingAwayError", ctx, {"target": t})
    np.testing.assert_allclose(a, [0.0, math.pi - 0.1], atol=1e-12)


def test_self_state_features():
    f = make_frame(
        np.zeros((3, 2)),
        health=[5, 0, 10],
        max_health=[10, 10, 10],
        disabled=[False, True, False],
        attached=[-1, 4, 4],
        mining=[False, False, True],
        ore=[0, 0, 2.5],
        percepts=[(2, ORE, 4, (1, 0), MINED | ATT), (1, ORE, 4, (1, 0), ATT)],
    )
    ctx = ctx_for(f)
    np.testing.assert_allclose(feat("Health", ctx), [0.5, 0, 1])
    assert feat("Disabled", ctx).tolist() == [0, 1, 0]
    assert feat("Attached", ctx).tolist() == [0, 1, 1]
    assert feat("Mining", ctx).tolist() == [0, 0, 1]
    assert feat("CarryingOre", ctx).tolist() == [0, 0, 1]
    assert feat("AttachedOreMined", ctx).tolist() == [0, 0, 1]
    assert target("AttachedOre", ctx).ident.tolist() == [-1, 4, 4]


def test_perception_counts_mined_within_and_threat_distance():
    f = make_frame(
        [(0, 0), (0, 0), (0, 0)],
        percepts=[
            (0, ORE, 1, (100, 0), MINED),
            (0, ARCHER, 2, (30, 40), 0),
            (0, ARCHER, 3, (3, 4), DIS),
            (1, ORE, 1, (200, 0), MINED),
            (1, ORE, 5, (10, 0), 0),
            (2, INF, 6, (1, 0), FRIEND),
        ],
    )
    ctx = ctx_for(f)
    assert feat("MinedOreWithin", ctx, distance=150.0).tolist() == [1, 0, 0]
    assert feat("NumVisible", ctx, type="archer").tolist() == [2, 0, 0]
    assert feat("NumVisible", ctx).tolist() == [3, 2, 1]
    assert feat("NumVisible", ctx, type="any", friend=True).tolist() == [0, 0, 1]
    np.testing.assert_allclose(feat("ThreatDistance", ctx), [50, 1e6, 1e6])
    dis = feat("TargetDisabled", ctx, {"target": tv([(3, 4)] * 3, ident=[3, 3, 3])})
    assert dis.tolist() == [1, 0, 0]


def test_closest_visible_is_closest_means_the_closest_peer_is_seen():
    f = make_frame([(0, 0), (0, 0)], percepts=[(0, INF, 8, (5, 0), FRIEND)])
    ctx = ctx_for(f)
    closest_peer = tv([(5, 0), (5, 0)], ident=[8, 8])
    assert feat("ClosestVisibleIsClosest", ctx, {"target": closest_peer}).tolist() == [1, 0]
    assert feat("Perceives", ctx, {"target": tv([(5, 0)] * 2, ident=[9, 9])}).tolist() == [0, 0]


def _ring_ctx(angles_deg):
    a = np.radians(angles_deg)
    pos = np.stack([np.cos(a), np.sin(a)], axis=1) * 50.0
    ids = np.arange(len(a)) + 10
    ctx = ctx_for(make_frame(pos, ids=ids))
    ctx.hier_resolver = lambda c, idx, level, subpath: [ids for _ in idx]
    return ctx


def test_angular_gap_and_peer_distance_balance():
    centre = {"target": tv([(0, 0)] * 4)}
    even = _ring_ctx([0, 90, 180, 270])
    np.testing.assert_allclose(feat("AngularGapImbalance", even, centre), 0, atol=1e-12)
    np.testing.assert_allclose(feat("PeerDistanceBalance", even), 0, atol=1e-12)
    odd = _ring_ctx([0, 30, 180, 270])
    g = feat("AngularGapImbalance", odd, centre)
    # agent at 0 deg: 30 deg ahead, 90 behind -> |30 - 90| / 120
    assert g[0] == pytest.approx(0.5)
    assert feat("PeerDistanceBalance", odd)[0] > 0.1
    lone = _ring_ctx([0])
    assert feat("AngularGapImbalance", lone, {"target": tv([(0, 0)])}).tolist() == [0.0]


# -- conformance -----------------------------------------------------------------------------
def random_mining_context(n: int, seed: int) -> RobotContext:
    """A random but consistent mining world seen by n robots (perception within 120 units)."""
    g = np.random.default_rng(seed)
    ids = 100 + 3 * np.arange(n)
    types = g.integers(0, 6, n)
    pos = g.uniform(0, 300, (n, 2))
    disabled = g.random(n) < 0.2
    ore_pos = g.uniform(0, 300, (6, 2))
    ore_ids = 1000 + np.arange(6)
    ore_flags = g.choice([0, ATT, MINED | ATT, MINED], 6)
    attached = np.where(g.random(n) < 0.3, g.choice(ore_ids, n), -1)
    obj_pos = np.vstack([pos, ore_pos])
    obj_ids = np.concatenate([ids, ore_ids])
    obj_type = np.concatenate([types, np.full(6, ORE)])
    rel = obj_pos[None, :, :] - pos[:, None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    see = dist < 120
    see[np.arange(n), np.arange(n)] = False
    owner, obj = np.nonzero(see)
    archer = types == ARCHER
    flags = np.zeros(len(owner), dtype=np.int64)
    is_agent = obj < n
    oa = np.minimum(obj, n - 1)
    flags |= np.where(is_agent & (archer[owner] == archer[oa]), FRIEND, 0)
    flags |= np.where(is_agent & disabled[oa], DIS, 0)
    flags |= np.where(~is_agent, ore_flags[np.maximum(obj - n, 0)], 0)
    flags |= np.where(is_agent & archer[oa] & (g.random(len(owner)) < 0.5), 8, 0)
    f = SensorFrame.empty(n, MINING_COLUMNS)
    f.tick = 5
    f.ids, f.type, f.pos = ids, types, pos
    f.team = np.where(archer, -1, 0)
    f.heading = g.uniform(-math.pi, math.pi, n)
    f.health = g.uniform(0, 10, n) * ~disabled
    f.max_health = np.full(n, 10.0)
    f.disabled = disabled
    f.extra["attached"] = attached
    f.extra["mining"] = (attached >= 0) & (g.random(n) < 0.5)
    f.extra["ore"] = g.integers(0, 3, n).astype(float)
    f.p_owner, f.p_type, f.p_id = owner, obj_type[obj], obj_ids[obj]
    f.p_rel, f.p_dist, f.p_flags = rel[owner, obj], dist[owner, obj], flags

    def same_type(c, idx, level, subpath):
        return [ids[types == types[i]] for i in idx]

    ctx = mining_context(
        n,
        seed=seed,
        uid=ids.astype(np.uint64),
        speed=2.0,
        world_size=(300, 300),
        hier_resolver=same_type,
    )
    ctx.set_frame(f, ActuatorFrame.zeros(n))
    ctx.counter[:] = g.integers(0, 3, n)
    return ctx


EXAMPLES = {
    "ClosestVisible": [{}, {"type": "ore"}, {"type": "archer", "friend": False}],
    "ClosestAgent": [{"type": "infantry"}, {"type": "any", "enabled": True, "friend": True}],
    "ClosestOre": [{}, {"mined": True, "attached": False}],
    "NumVisible": [{}, {"type": "archer", "friend": False}],
    "Wander": [{"period": 2, "margin": 20.0}],
    "MoveAlongCircle": [{"radius": 30.0, "direction": 1}, {"radius": 60.0, "direction": -1}],
}


def test_mining_passes_conformance():
    report = check_domain(MINING, random_mining_context, n=10, seeds=(0, 1), args=EXAMPLES)
    assert report.targets == len(MINING.target_names()) >= 13
    assert report.features == len(MINING.feature_names()) >= 20
    assert report.behaviors == len(MINING.behavior_names()) >= 19
    assert report.runs > 1000


def test_random_context_sees_things():
    ctx = random_mining_context(10, 0)
    assert len(ctx.frame.p_owner) > 10
    assert target("ClosestOre", ctx).valid.any()


def _bad_registry(kind: str) -> Registry:
    r = Registry("bad")
    calls = {"n": 0}
    if kind == "all_rows":

        @r.behavior("Greedy")
        def greedy(ctx, idx, targets):
            ctx.act.vel[:] = 1.0

    elif kind == "nan_vel":

        @r.behavior("Broken")
        def broken(ctx, idx, targets):
            ctx.act.vel[idx] = np.nan

    elif kind == "batch_size":

        @r.feature("Crowd")
        def crowd(ctx, idx, targets):
            return np.full(len(idx), float(len(idx)))

    elif kind == "toroidal":

        @r.feature("Spin", kind=FeatureKind.TOROIDAL)
        def spin(ctx, idx, targets):
            return np.full(len(idx), 4.0)

    elif kind == "categorical":

        @r.feature("Half", kind=FeatureKind.CATEGORICAL)
        def half(ctx, idx, targets):
            return np.full(len(idx), 0.5)

    elif kind == "nondeterministic":

        @r.feature("Clock")
        def clock(ctx, idx, targets):
            calls["n"] += 1
            return np.full(len(idx), float(calls["n"] > 3))

    elif kind == "mutating":

        @r.feature("Sneaky")
        def sneaky(ctx, idx, targets):
            ctx.counter[idx] += 1
            return np.zeros(len(idx))

    elif kind == "bad_ident":

        @r.target("Ghost")
        def ghost(ctx, idx):
            k = len(idx)
            return TargetValues(np.full((k, 2), np.nan), np.full(k, 3), np.zeros(k, bool))

    elif kind == "needs_arg":

        @r.target("Typed")
        def typed(ctx, idx, type):
            return TargetValues.empty(len(idx))

    return r


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("all_rows", "wrote rows outside idx in 'act.vel'"),
        ("nan_vel", "wrote NaN into 'act.vel'"),
        ("batch_size", "alone differs from the batch"),
        ("toroidal", "outside \\[-pi, pi\\)"),
        ("categorical", "small set of whole numbers"),
        ("nondeterministic", "differs|not deterministic"),
        ("mutating", "changed context state 'counter'"),
        ("bad_ident", "ident other than -1"),
        ("needs_arg", "needs example values for \\['type'\\]"),
    ],
)
def test_conformance_catches_violations(kind, message):
    with pytest.raises(ConformanceError, match=message):
        check_domain(_bad_registry(kind), random_mining_context, n=6, seeds=(0,))
