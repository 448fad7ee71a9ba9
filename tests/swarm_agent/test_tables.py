"""The table tick (swarm_agent.tables) gives the interpreter's results bit for bit, on both
kernel paths: every behavior and feature with a row op, built-in features, @done / @failed,
start hooks, a user's Python parts beside it (the open path), and the learned mining batch."""

from __future__ import annotations

import numpy as np
import pytest
from test_domain_mining import random_mining_context
from test_extensions import EXT

from swarm_agent.domains.mining import MINING
from swarm_agent.domains.mining import kernels as mk
from swarm_agent.domains.mining_types import Action
from swarm_agent.domains.robot_context import RobotContext
from swarm_agent.engine import Runner
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.targets import ground

pytestmark = pytest.mark.usefixtures("kernel_path")

CAT, CONT = int(FeatureKind.CATEGORICAL), int(FeatureKind.CONTINUOUS)

STATES = (
    StateSpec("start"),
    StateSpec("goto", "GoTo", bind=(("target", ground("ClosestUnattachedOre")),)),
    StateSpec("wander", "Wander", args=(("period", 3),)),
    StateSpec("attack", "Attack", bind=(("target", ground("ClosestAttackable")),)),
    StateSpec(
        "follow", "Follow", bind=(("target", ground("ClosestThreat")),), args=(("distance", 7.0),)
    ),
    StateSpec("done", "@done"),
    StateSpec("failed", "@failed"),
    StateSpec(
        "shield",
        "Shield",
        bind=(("target", ground("ClosestArcher")), ("threat", ground("ClosestThreat"))),
    ),
    StateSpec(
        "between",
        "KeepBetween",
        bind=(("target", ground("ClosestMinedOre")), ("threat", ground("ClosestThreat"))),
        args=(("distance", 4.0),),
    ),
    StateSpec(
        "behind",
        "KeepBehind",
        bind=(("target", ground("ClosestArcher")), ("threat", ground("ClosestAttackable"))),
    ),
    StateSpec("attach", "Attach", bind=(("target", ground("ClosestUnattachedOre")),)),
    StateSpec("away", "MoveAway", bind=(("target", ground("ClosestThreat")),)),
    StateSpec("count", "IncrementCounter"),
    StateSpec("reset", "ResetCounter"),
    StateSpec("mine", "Mine"),
    StateSpec("detach", "Detach"),
    StateSpec("stop", "Stop"),
)
FEATURES = (
    FeatureSpec("ore", "DistanceTo", CONT, bind=(("target", ground("ClosestUnattachedOre")),)),
    FeatureSpec("vis", "Visible", CAT, bind=(("target", ground("ClosestAttackable")),)),
    FeatureSpec("t", "@time", CONT),
    FeatureSpec("c", "@counter", CONT),
    FeatureSpec("thr", "ThreatDistance", CONT),
    FeatureSpec("mined", "MinedOreWithin", CAT, args=(("distance", 90.0),)),
    FeatureSpec("att", "Attached", CAT),
    FeatureSpec("near", "WithinDistance", CAT, bind=(("target", ground("ClosestThreat")),)),
    FeatureSpec("d", "@done", CAT),
    FeatureSpec("dis", "Disabled", CAT),
    FeatureSpec("ore_n", "CarryingOre", CAT),
)


def _tree(n_states: int, salt: int) -> dict:
    """A fitted-tree document splitting on @time, Visible and a distance, whose leaves spread
    over every state (so the agents visit them all)."""
    g = np.random.default_rng(salt)
    proba = g.random((5, n_states)) ** 3
    proba /= proba.sum(axis=1, keepdims=True)
    return {
        "kind": "tree",
        "version": 1,
        "n_features": len(FEATURES),
        "n_classes": n_states,
        "kinds": [int(f.kind) for f in FEATURES],
        "feature": [2, -1, 1, -1, -1],
        "threshold": [2.0, 0.0, 0.0, 0.0, 0.0],
        "threshold2": [0.0] * 5,
        "left": [1, -1, 3, -1, -1],
        "right": [2, -1, 4, -1, -1],
        "proba": proba.tolist(),
    }


def _tree1(n_states: int, salt: int, threshold: float) -> dict:
    """A one-split tree on a single continuous feature."""
    g = np.random.default_rng(salt)
    proba = g.random((3, n_states)) ** 2
    proba /= proba.sum(axis=1, keepdims=True)
    return {
        "kind": "tree",
        "version": 1,
        "n_features": 1,
        "n_classes": n_states,
        "kinds": [CONT],
        "feature": [0, -1, -1],
        "threshold": [threshold, 0.0, 0.0],
        "threshold2": [0.0] * 3,
        "left": [1, -1, -1],
        "right": [2, -1, -1],
        "proba": proba.tolist(),
    }


def _patrol() -> HFA:
    n = len(STATES)
    return HFA(
        name="Patrol",
        states=STATES,
        features=FEATURES,
        models=tuple(None if i in (5, 6) else _tree(n, i) for i in range(n)),
    )


def _same(a: Runner, b: Runner, ca: RobotContext, cb: RobotContext, t: int) -> None:
    for name in ("vel", "face", "action", "target"):
        assert getattr(ca.act, name).tobytes() == getattr(cb.act, name).tobytes(), (name, t)
    for name in ("counter", "wander_heading", "wander_next"):
        assert getattr(ca, name).tobytes() == getattr(cb, name).tobytes(), (name, t)
    for name in ("state", "entered", "done", "failed"):
        assert getattr(a._top, name).tobytes() == getattr(b._top, name).tobytes(), (name, t)
    assert a.done.tobytes() == b.done.tobytes() and a.failed.tobytes() == b.failed.tobytes()


def _pair(registry, hfas: list[HFA], n: int = 60):
    lib = Library()
    for h in hfas:
        lib.put(h)
    out = []
    for use in (False, True):
        ctx = random_mining_context(n, seed=11)
        r = Runner(ctx, registry, lib)
        r.use_tables = use
        out.append((r, ctx))
    return out


def test_every_row_op_matches_the_interpreter() -> None:
    (a, ca), (b, cb) = _pair(MINING, [_patrol()])
    for r in (a, b):
        r.command(np.arange(40), "Patrol")
        r.command(np.arange(40, 50), "Follow", {"target": ground("ClosestArcher")})
    visited = set()
    for t in range(60):
        for c in (ca, cb):
            c.tick = 5 + t
        a.step()
        b.step()
        _same(a, b, ca, cb, t)
        visited.update(b._top.state[:40].tolist())
    assert b._tables is not None and b._tables.root_ok.all()
    assert a._tables is None  # the interpreter ran
    assert len(visited) >= len(STATES) - 3  # (done / failed return to Start at once)
    assert b.done.any() and b.failed.any()


def test_a_users_python_parts_run_beside_the_tables() -> None:
    """A root using an extension's behavior and feature (no row ops) runs through the
    interpreter in the same tick as a mining root on the tables, with the same results."""
    user = HFA(
        name="Roam",
        states=(
            StateSpec("start"),
            StateSpec("drift", "Drift", bind=(("target", ground("Centre")),)),
            StateSpec("spin", "Spin", args=(("sign", -1.0),)),
        ),
        features=(FeatureSpec("home", "HomeDistance", CONT),),
        models=(None, _tree1(3, 7, 3.0), _tree1(3, 8, 5.0)),
    )
    mixed = HFA(  # a mining HFA whose one state is a user's behavior: a registry step
        name="Mixed",
        states=(StateSpec("start"), StateSpec("spin", "Spin"), StateSpec("go", "GoTo",
                bind=(("target", ground("Centre")),))),
        features=(FeatureSpec("t", "@time", CONT),),
        models=(_tree1(3, 9, 1.0), _tree1(3, 10, 2.0), _tree1(3, 11, 3.0)),
    )  # fmt: skip
    (a, ca), (b, cb) = _pair(EXT, [_patrol(), user, mixed])
    for r in (a, b):
        r.command(np.arange(20), "Patrol")
        r.command(np.arange(20, 40), "Roam")
        r.command(np.arange(40, 60), "Mixed")
    for t in range(40):
        for c in (ca, cb):
            c.tick = 5 + t
        a.step()
        b.step()
        _same(a, b, ca, cb, t)
    ok = b._tables.root_ok
    assert ok[b.root_of[0]] and not ok[b.root_of[20]] and ok[b.root_of[40]]
    g = b._tables.root_base[b.root_of[40]] + 1
    assert b._tables.st_bop[g] == -2  # Spin: the registry's own step


def test_row_constants_match_the_domain() -> None:
    assert (mk._A_ATTACK, mk._A_SHIELD, mk._A_ATTACH, mk._A_MINE, mk._A_DETACH) == (
        int(Action.ATTACK),
        int(Action.SHIELD),
        int(Action.ATTACH),
        int(Action.MINE),
        int(Action.DETACH),
    )
    assert mk._ARCHER == 5


@pytest.mark.parametrize("map_name, teams", [("small", 1), ("large", 4)])
def test_learned_mining_batch_matches_the_interpreter(map_name: str, teams: int) -> None:
    from swarm_cli.mining_batch import build, load_library

    lib = load_library()
    pair = []
    for use in (False, True):
        batch = build(map_name=map_name, teams=teams, behavior="hierarchy", seed=2, library=lib)
        runtimes = [batch.robots] + [x for x in (batch.archer_runtime,) if x is not None]
        for rt in runtimes:
            rt.runner.use_tables = use
        pair.append((batch, runtimes))
    (A, ra), (B, rb) = pair
    for t in range(60 if map_name == "small" else 25):
        A.step()
        B.step()
        for x, y in zip(ra, rb):
            _same(x.runner, y.runner, x.ctx, y.ctx, t)
    assert all(y.runner._tables.root_ok.any() for y in rb)


def test_wander_at_the_walls_matches_the_interpreter() -> None:
    """Wander as a row op: due draws, the wall rule, and the per-state heading rewrite (every
    agent of a state whose one agent turned at a wall gets its heading rewritten; the agents
    of another state keep theirs) as the registry's function does it."""
    roam = HFA(
        name="Roam",
        states=(
            StateSpec("start"),
            StateSpec("slow", "Wander", args=(("period", 7), ("margin", 40.0))),
            StateSpec("fast", "Wander", args=(("period", 2.5),)),
        ),
        features=(FeatureSpec("t", "@time", CONT),),
        models=(_tree1(3, 3, 1.0), _tree1(3, 4, 4.0), _tree1(3, 5, 3.0)),
    )
    (a, ca), (b, cb) = _pair(MINING, [roam])
    for c in (ca, cb):  # a third of the agents at a wall (x or y), heading anywhere
        c.frame.pos[:20, 0] = np.linspace(0.5, 30.0, 20)
        c.frame.pos[20:30, 1] = np.linspace(270.0, 299.5, 10)
    for r in (a, b):
        r.command(np.arange(45), "Roam")
        r.command(np.arange(45, 60), "Wander", {})
    rewrites = 0
    for t in range(40):
        for c in (ca, cb):
            c.tick = 5 + t
        before = cb.wander_heading.copy()
        a.step()
        b.step()
        _same(a, b, ca, cb, t)
        due = cb.wander_next == cb.tick + 1  # (no draw this tick: a rewrite or nothing)
        rewrites += int(((cb.wander_heading != before) & ~np.isnan(before) & ~due).sum())
        for c in (ca, cb):  # the agents move, as the world would move them
            c.frame.pos[:] = np.clip(c.frame.pos + c.act.vel, 0.0, 300.0)
    assert b._tables is not None and b._tables.root_ok.all()
    assert (b._tables.st_bop[b._tables.st_bop >= 0] == mk.B_WANDER).all()
    assert rewrites > 0
