"""The controllers' table tick (controller_host.controller_tables) gives the interpreter's
results bit for bit, on both kernel paths: group features (a subordinate feature, @done,
GroupSize), composites over earlier columns (built-ins included), @time, Done states, start
hooks (joint commands), a parent reading its subordinate controllers' columns, roots the tables
cannot express (the interpreter, in the same tick), and the learned mining hierarchy."""

from __future__ import annotations

import numpy as np
import pytest

from controller_host import controller_tables
from controller_host.controllers import (
    CONTROLLER_BASE,
    JointBehavior,
    JointGroup,
    composite_feature,
    controller_library,
    group_feature,
)
from controller_host.hierarchy_runtime import HierarchyRuntime
from sim_bridge.forage import FORAGE, ForageWorld
from swarm_agent.engine import Runner
from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.registry import Registry
from swarm_agent.targets import ground
from swarm_agent.training import fit_hfa

pytestmark = pytest.mark.usefixtures("kernel_path")


def _same_controllers(a: HierarchyRuntime, b: HierarchyRuntime, t: int) -> None:
    for ty in a.order:
        x, y = a.controller_runners[ty], b.controller_runners[ty]
        assert [n.path for n in x.roots] == [n.path for n in y.roots], (t, ty)
        for name in ("root_of", "done", "failed"):
            assert getattr(x, name).tobytes() == getattr(y, name).tobytes(), (t, ty, name)
        for name in ("state", "entered", "done", "failed"):
            assert getattr(x._top, name).tobytes() == getattr(y._top, name).tobytes(), (t, ty)


def _feats(with_user: bool) -> tuple[FeatureSpec, ...]:
    fs = [
        group_feature("carry", 0, "Carrying", "fraction"),
        group_feature("near", 0, "DistanceTo", "min", bind={"target": ground("ClosestFood")}),
        group_feature("fin", 0, "@done", "all"),
        FeatureSpec("size", "GroupSize", args=(("group", 1),)),
        FeatureSpec("time", "@time"),
        composite_feature("late", ("carry", "time"), "max"),
        composite_feature("mix", ("near", "size", "fin"), "mean"),
    ]
    if with_user:
        fs.append(FeatureSpec("twice", "Twice", args=(("of", "carry"),)))
    return tuple(fs)


def _hfa(with_user: bool, seed: int) -> HFA:
    """A controller HFA with stochastic transitions between two joint behaviors and Done."""
    states = (
        StateSpec("start"),
        StateSpec("out", "Out"),
        StateSpec("home", "Home"),
        StateSpec("done", "@done"),
    )
    feats = _feats(with_user)
    rng = np.random.default_rng(seed)
    samples = []
    for _ in range(160):
        s = int(rng.integers(0, 3))
        x = tuple(float(v) for v in rng.uniform(0, 3, len(feats)))
        nxt = int(rng.integers(1, 4)) if s else int(rng.integers(0, 4))
        samples.append(Sample(s, nxt, x, False))
    draft = HFA(name="Coord", agent_type="T", states=states, features=feats)
    return fit_hfa(draft.with_samples(samples))


def _team(hfa: HFA, use: bool, extra: Registry | None) -> tuple[ForageWorld, HierarchyRuntime]:
    lib = controller_library()
    lib.put(hfa)
    for name, beh in (("Out", "MoveToward"), ("Home", "MoveToward")):
        target = ground("ClosestFood" if name == "Out" else "Home")
        lib.put(
            JointBehavior(name, "T", (JointGroup(0, beh, (("target", target),)),)).to_dict(),
            kind="joint",
        )
    group = {"kind": "agent", "min": 1, "pref": 2, "max": 3}
    node = {
        "type": "T",
        "path": "0",
        "groups": [
            {**group, "index": 0, "of": "forager", "members": ["a", "b", "c"]},
            {**group, "index": 1, "of": "scout", "members": ["s"]},
        ],
    }
    world = ForageWorld(3, n_scouts=1, seed=3)
    agents = Runner(world, FORAGE, lib)
    rt = HierarchyRuntime(node, agents, {"a": 0, "b": 1, "c": 2, "s": 3}, lib, seed=3, extra=extra)
    rt.use_tables = use
    return world, rt


def _user_registry() -> Registry:
    reg = Registry("user-controller", parent=CONTROLLER_BASE)

    @reg.feature("Twice", columns=lambda spec: (dict(spec.args)["of"],))
    def _twice(ctx, idx, *, spec, cols):  # type: ignore[no-untyped-def]
        return 2.0 * cols[dict(spec.args)["of"]]

    return reg


@pytest.mark.parametrize("with_user", [False, True])
def test_controller_tables_match_the_interpreter(with_user: bool) -> None:
    hfa = _hfa(with_user, seed=5)
    extra = _user_registry() if with_user else None
    runs = [_team(hfa, use, extra) for use in (False, True)]
    for _, rt in runs:
        rt.command_root("Coord")
    moved = 0
    for t in range(80):
        for world, rt in runs:
            rt.step()
            world.step_world()
            if t % 7 == 3:
                world.carrying[: 1 + t % 3] = ~world.carrying[: 1 + t % 3]
        _same_controllers(runs[0][1], runs[1][1], t)
        a, b = runs[0][1].agents, runs[1][1].agents
        assert a is not None and b is not None
        assert a.root_of.tobytes() == b.root_of.tobytes(), t
        assert runs[0][0].pos.tobytes() == runs[1][0].pos.tobytes(), t
        ctl = runs[1][1].controller_runners["T"]
        moved += int(ctl._top.entered[0] == ctl.ctx.tick)
    t_tables = runs[1][1]._tables["T"]
    assert bool(t_tables.root_ok.all()) is not with_user  # a user's column feature: interpreter
    assert runs[0][1]._tables == {}
    assert moved >= 5  # the draws moved the controller (hooks ran) several times


def _outer() -> HFA:
    """A controller HFA whose state runs the child HFA Coord (its Done raises @done here)."""
    rng = np.random.default_rng(9)
    feats = (FeatureSpec("d", "@done"), FeatureSpec("time", "@time"), _feats(False)[0])
    samples = []
    for _ in range(120):
        s = int(rng.integers(0, 3))
        x = (float(rng.integers(0, 2)), float(rng.uniform(0, 6)), float(rng.uniform(0, 1)))
        samples.append(Sample(s, int(rng.integers(1, 3)) if s else 1, x, False))
    draft = HFA(
        name="Outer",
        agent_type="T",
        states=(StateSpec("start"), StateSpec("inner", "Coord"), StateSpec("home", "Home")),
        features=feats,
    )
    return fit_hfa(draft.with_samples(samples))


def test_child_hfas_on_the_tables_match_the_interpreter() -> None:
    runs = []
    for use in (False, True):
        world, rt = _team(_hfa(False, seed=6), use, None)
        rt.library.put(_outer())
        rt.command_root("Outer")
        runs.append((world, rt))
    entered_child = 0
    for t in range(120):
        for world, rt in runs:
            rt.step()
            world.step_world()
            if t % 5 == 2:
                world.carrying[: 1 + t % 3] = ~world.carrying[: 1 + t % 3]
        _same_controllers(runs[0][1], runs[1][1], t)
        ra, rb = (rt.controller_runners["T"] for _, rt in runs)
        child_a, child_b = (r.roots[0].states[1].child for r in (ra, rb))
        assert child_a is not None and child_b is not None
        for name in ("state", "entered", "done", "failed"):
            assert getattr(child_a, name).tobytes() == getattr(child_b, name).tobytes(), t
        assert runs[0][1].agents.root_of.tobytes() == runs[1][1].agents.root_of.tobytes(), t
        entered_child += int(child_b.entered[0] == rb.ctx.tick)
    tb = runs[1][1]._tables["T"]
    assert tb.root_ok.all() and len(tb.ri) == 2  # the root and its child, one unit each
    assert entered_child >= 3


def test_a_composite_before_its_parts_runs_through_the_interpreter() -> None:
    bad = HFA(
        name="Coord",
        agent_type="T",
        states=(StateSpec("start"), StateSpec("out", "Out")),
        features=(composite_feature("x", ("carry",), "max"),),
    )
    _, rt = _team(bad, True, None)
    rt.command_root("Coord")
    runner = rt.controller_runners["T"]
    t = controller_tables.ControllerTables(runner)
    assert not t.root_ok.any()


@pytest.mark.parametrize("map_name, teams", [("small", 1), ("small", 4)])
def test_learned_mining_hierarchy_matches_the_interpreter(map_name: str, teams: int) -> None:
    from controller_host.hierarchy_runtime import ControllerRunnerSource
    from swarm_agent import accel
    from swarm_cli.mining_batch import build, load_library

    lib = load_library()
    pair = []
    for use in (False, True):
        batch = build(map_name=map_name, teams=teams, behavior="hierarchy", seed=2, library=lib)
        assert batch.hierarchy is not None
        batch.hierarchy.use_tables = use
        pair.append(batch)
    A, B = pair
    assert A.hierarchy is not None and B.hierarchy is not None
    steps = 400 if accel.compiled() else 120
    moved = 0
    for t in range(steps):
        A.step()
        B.step()
        _same_controllers(A.hierarchy, B.hierarchy, t)
        assert A.robots.runner.root_of.tobytes() == B.robots.runner.root_of.tobytes(), t
        assert A.robots.runner._top.state.tobytes() == B.robots.runner._top.state.tobytes(), t
        assert A.world.sense().pos.tobytes() == B.world.sense().pos.tobytes(), t
        moved += sum(
            int((r._top.entered == r.ctx.tick).sum())
            for r in B.hierarchy.controller_runners.values()
        )
    assert moved > 0
    on = [ty for ty, t in B.hierarchy._tables.items() if t.root_ok.any()]
    assert {"Defense", "Support", "Locating", "MultiMine", "Mining"} <= set(on)
    mining = B.hierarchy._tables["Mining"]
    assert len(mining.ri) > mining.root_ok.sum()  # Mining's roots hold a child HFA (Excavate)
    assert any(
        isinstance(s, ControllerRunnerSource)
        for ty in on
        for s in B.hierarchy.controller_runners[ty].ctx.sources
    )
