"""The forage demonstration: the learned HFA, alone, does the task as well as its trainer."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.forage import FORAGE, ForageWorld
from sim_bridge.forage_demo import (
    FOOD,
    TASK_DELIVERIES,
    ForageReport,
    demonstrate,
    evaluate,
    run_forage_demo,
)
from swarm_agent.engine import Runner
from swarm_agent.targets import ground

EPISODES = 20


@pytest.fixture(scope="module")
def report() -> ForageReport:
    return run_forage_demo(seed=0, episodes=EPISODES)


def test_learned_hfa_completes_the_task_at_least_as_often_as_the_demonstrator(
    report: ForageReport,
) -> None:
    assert len(report.learned) == len(report.demonstrator) == EPISODES
    assert [r.seed for r in report.learned] == [r.seed for r in report.demonstrator]
    demo, learned = report.success("demonstrator"), report.success("learned")
    assert demo >= EPISODES // 2, "the task should be doable for the scripted trainer"
    assert learned >= demo
    for r in report.learned:
        assert r.success == (r.delivered >= TASK_DELIVERIES)


def test_samples_per_behavior_are_reported_and_few(report: ForageReport) -> None:
    assert set(report.samples) == {"GoTo", "Forage"}
    goto, forage = report.samples["GoTo"], report.samples["Forage"]
    assert set(goto) == {"start", "move", "done"}
    assert goto["done"] == 0  # nothing is recorded from a flag state
    assert 0 < sum(goto.values()) < 20
    assert set(forage) == {"start", "to_food", "pick", "to_home", "drop"}
    assert all(v > 0 for v in forage.values())
    assert sum(forage.values()) < 100


def test_demonstration_is_deterministic_and_yields_fitted_behaviors() -> None:
    a, b = demonstrate(3), demonstrate(3)
    for name in ("GoTo", "Forage"):
        ha, hb = a.get_hfa(name), b.get_hfa(name)
        assert ha is not None and ha == hb
        assert any(m is not None for m in ha.models)
    la, _ = evaluate(a, 2)
    lb, _ = evaluate(b, 2)
    assert la == lb


def test_one_goto_serves_two_bindings_in_forage() -> None:
    lib = demonstrate(0)
    world = ForageWorld(2, seed=1)
    runner = Runner(world, FORAGE, lib)
    runner.command([0, 1], "Forage", FOOD)
    root = runner.roots[0]
    to_food, to_home = root.states[1].child, root.states[3].child
    assert to_food is not None and to_home is not None and to_food is not to_home
    assert to_food.hfa.name == to_home.hfa.name == "GoTo"
    # Bound to Home at the top level, the trained GoTo walks an agent home and raises Done.
    runner.command([0], "GoTo", {"A": ground("Home")})
    world.pos[0] = [12.0, -9.0]
    for _ in range(40):
        runner.step()
        world.step_world()
        if runner.done[0]:
            break
    assert runner.done[0]
    assert np.linalg.norm(world.pos[0]) <= 1.5
