"""Controllers: aggregators, group/composite features, joint behaviors, tick order."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller_host.controllers import (
    AGGREGATORS,
    ControllerContext,
    ControllerRegistry,
    JointBehavior,
    JointGroup,
    aggregate,
    composite_feature,
    controller_library,
    group_feature,
)
from controller_host.hierarchy_runtime import HierarchyRuntime
from sim_bridge.forage import FORAGE, ForageWorld
from swarm_agent.engine import Runner
from swarm_agent.errors import HFAError
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import TargetRef, ground
from swarm_agent.training import TrainingSession

# every test here on both kernel paths (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("kernel_path")


def _reference(values: np.ndarray, seg: np.ndarray, n: int, agg: str) -> np.ndarray:
    out = np.zeros(n)
    for k in range(n):
        v = values[seg == k]
        if len(v) == 0:
            continue
        out[k] = {
            "any": float((v != 0).any()),
            "all": float((v != 0).all()),
            "count": float((v != 0).sum()),
            "fraction": float((v != 0).mean()),
            "min": v.min(),
            "max": v.max(),
            "mean": v.mean(),
            "sum": v.sum(),
        }[agg]
    return out


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 5), st.sampled_from([0.0, 1.0, -2.5, 3.0])), max_size=30),
    st.sampled_from(AGGREGATORS),
)
def test_aggregate_matches_reference(pairs: list[tuple[int, float]], agg: str) -> None:
    seg = np.array([p[0] for p in pairs], dtype=np.int64)
    vals = np.array([p[1] for p in pairs])
    np.testing.assert_allclose(aggregate(vals, seg, 6, agg), _reference(vals, seg, 6, agg))


def test_unknown_aggregator_is_named() -> None:
    with pytest.raises(HFAError, match="median"):
        aggregate(np.zeros(1), np.zeros(1, dtype=np.int64), 1, "median")
    with pytest.raises(HFAError, match="median"):
        group_feature("x", 0, "Carrying", "median")


class FakeGroup:
    """A subordinate group that records commands and serves fixed feature values."""

    def __init__(self, values: Mapping[str, np.ndarray]) -> None:
        self.values = values
        self.commands: list[tuple[list[int], str, dict[str, TargetRef]]] = []

    def feature(self, rows: np.ndarray, spec: FeatureSpec) -> np.ndarray:
        return self.values[spec.name][rows]

    def command(self, rows: np.ndarray, behavior: str, bindings: Mapping[str, TargetRef]) -> None:
        self.commands.append((list(map(int, rows)), behavior, dict(bindings)))


def _two_controllers() -> tuple[Runner, FakeGroup, FakeGroup]:
    lib = controller_library()
    g0 = FakeGroup({"Carrying": np.array([1.0, 0.0, 1.0, 1.0]), "Dist": np.array([3.0, 1, 7, 2])})
    g1 = FakeGroup({"Carrying": np.array([0.0, 0.0, 1.0])})
    # c0: group 0 rows {0, 1}, group 1 rows {0}; c1: group 0 rows {2, 3}, group 1 rows {1, 2}
    ctx = ControllerContext(
        ["c0", "c1"], "Team", [g0, g1], [[[0, 1], [0]], [[2, 3], [1, 2]]], seed=1
    )
    for j in (
        JointBehavior("Go", "Team", (JointGroup(0, "Forage", (("F", ground("Home")),)),)),
        JointBehavior("Rest", "Team", (JointGroup(0, "Stop"), JointGroup(1, "Stop"))),
    ):
        lib.put(j.to_dict(), kind="joint")
    return Runner(ctx, ControllerRegistry(lib), lib), g0, g1


def test_group_and_composite_features() -> None:
    runner, _, _ = _two_controllers()
    hfa = HFA(
        name="Probe",
        states=(StateSpec("start"),),
        features=(
            group_feature("carry0", 0, "Carrying", "fraction"),
            group_feature("carry1", 1, "Carrying", "any", kind=FeatureKind.CATEGORICAL),
            group_feature("mind", 0, "Dist", "min"),
            composite_feature("either", ["carry0", "carry1"], "max"),
        ),
    )
    runner.library.put(hfa)  # type: ignore[union-attr]
    runner.command([0, 1], "Probe")
    x = runner.features(runner.roots[0], np.array([0, 1]))
    np.testing.assert_allclose(x[:, 0], [0.5, 1.0])
    np.testing.assert_allclose(x[:, 1], [0.0, 1.0])
    np.testing.assert_allclose(x[:, 2], [1.0, 2.0])
    np.testing.assert_allclose(x[:, 3], [0.5, 1.0])
    # one controller alone gives the same values (batched = one by one)
    np.testing.assert_allclose(runner.features(runner.roots[0], np.array([1])), x[1:])


def test_composite_must_follow_its_parts() -> None:
    runner, _, _ = _two_controllers()
    hfa = HFA(
        name="Bad",
        states=(StateSpec("start"),),
        features=(
            composite_feature("early", ["later"], "max"),
            group_feature("later", 0, "Carrying", "any"),
        ),
    )
    runner.library.put(hfa)  # type: ignore[union-attr]
    runner.command([0], "Bad")
    with pytest.raises(HFAError, match="defined before"):
        runner.features(runner.roots[0], np.array([0]))


def test_joint_behavior_is_sent_once_on_entry() -> None:
    runner, g0, g1 = _two_controllers()
    runner.command([0, 1], "Go")
    assert g0.commands == [([0, 1, 2, 3], "Forage", {"F": ground("Home")})]
    assert g1.commands == []  # Go names no behavior for group 1
    for _ in range(5):
        runner.step()
    assert len(g0.commands) == 1  # stepping does not resend
    runner.command([1], "Rest")
    assert g0.commands[-1] == ([2, 3], "Stop", {})
    assert g1.commands[-1] == ([1, 2], "Stop", {})


def test_joint_behavior_documents_are_validated() -> None:
    good = JointBehavior("J", "Team", (JointGroup(0, "Stop"),)).to_dict()
    assert JointBehavior.from_dict(good) == JointBehavior("J", "Team", (JointGroup(0, "Stop"),))
    bad = dict(good, groups=[{"group": 0, "behavior": "Stop"}, {"group": 0, "behavior": "X"}])
    with pytest.raises(HFAError, match="twice"):
        JointBehavior.from_dict(bad)
    with pytest.raises(HFAError, match="unknown field"):
        JointBehavior.from_dict(dict(good, evil=1))
    lib = controller_library()
    with pytest.raises(ValueError, match="invalid joint"):
        lib.put(dict(good, name="bad name!"), kind="joint")


def _team(lib_extra: list[HFA] | None = None) -> tuple[ForageWorld, Runner, HierarchyRuntime]:
    lib = controller_library()
    for h in lib_extra or []:
        lib.put(h)
    lib.put(
        JointBehavior(
            "Out", "T", (JointGroup(0, "MoveToward", (("target", ground("ClosestFood")),)),)
        ).to_dict(),
        kind="joint",
    )
    node = {
        "type": "T",
        "path": "0",
        "groups": [
            {
                "index": 0,
                "of": "forager",
                "kind": "agent",
                "min": 1,
                "pref": 2,
                "max": 3,
                "members": ["a", "b", "c"],
            },
            {
                "index": 1,
                "of": "scout",
                "kind": "agent",
                "min": 1,
                "pref": 1,
                "max": 1,
                "members": ["s"],
            },
        ],
    }
    world = ForageWorld(3, n_scouts=1, seed=3)
    agents = Runner(world, FORAGE, lib)
    rt = HierarchyRuntime(node, agents, {"a": 0, "b": 1, "c": 2, "s": 3}, lib, seed=3)
    return world, agents, rt


def test_controllers_tick_before_subordinates() -> None:
    top = HFA(
        name="Top",
        agent_type="T",
        states=(StateSpec("start"), StateSpec("out", "Out")),
        samples=(),
    )
    from swarm_agent.hfa import Sample
    from swarm_agent.training import fit_hfa

    top = fit_hfa(top.with_samples([Sample(0, 1, (), False), Sample(1, 1, (), True)]))
    world, agents, rt = _team([top])
    rt.command_root("Top")
    before = world.pos.copy()
    rt.step()  # controller: start -> out (command sent) ...
    rt.step()  # ... and in this tick the foragers already run it before the world moves
    world.step_world()
    assert agents.current_behavior(np.arange(3)) == ["MoveToward"] * 3
    assert agents.current_behavior(np.array([3])) == [""]  # the scout got nothing
    assert (np.linalg.norm(world.pos[:3] - before[:3], axis=1) > 0).all()


def test_controller_trained_by_demonstration_on_group_features() -> None:
    draft = HFA(
        name="Coord",
        agent_type="T",
        states=(StateSpec("start"), StateSpec("out", "Out")),
        features=(group_feature("carry", 0, "Carrying", "fraction"),),
    )
    world, _agents, rt = _team()
    ctl = rt.controller_runners["T"]
    s = TrainingSession(ctl, 0, draft)
    s.switch("out")
    assert [x.x for x in s.samples] == [(0.0,), (0.0,)]
    world.carrying[:2] = True
    world.step_world()  # features are measured once per tick: the change shows next tick
    rt.step_controllers()
    s.keep_going()
    assert s.samples[-1].x == (2 / 3,)
    hfa = s.fit()
    assert hfa.models[1] is not None and hfa.models[0] is not None


def test_a_controller_under_training_holds_its_parents_commands() -> None:
    from controller_host.hierarchy_runtime import ControllerRunnerSource

    _world, _agents, rt = _team()
    parent_side = ControllerRunnerSource(rt, "T")  # how a parent's joint behavior commands T
    ctl = rt.controller_runners["T"]
    rt.held[("T", 0)] = None  # a training session owns T's row 0
    parent_side.command(np.array([0]), "Out", {})
    assert ctl.root_of[0] == -1 and rt.held[("T", 0)] == ("Out", {})
    del rt.held[("T", 0)]
    parent_side.command(np.array([0]), "Out", {})
    assert ctl.stack(0)[0] == "Out"
