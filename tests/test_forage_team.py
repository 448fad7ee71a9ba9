"""Acceptance: a controller learned from demonstration coordinates a heterogeneous team at
least as well as the demonstrator (Foundation 2, part 4)."""

from __future__ import annotations

from swarm_cli.forage_team import run_team_demo


def test_learned_controller_matches_demonstrator_over_20_episodes() -> None:
    rep = run_team_demo(seed=0, episodes=20)
    learned = sum(e.success for e in rep.learned)
    demo = sum(e.success for e in rep.demonstrator)
    assert learned >= demo
    assert learned >= 15  # and the task is actually done, not both failing
    # the controller learned from a handful of samples on group + composite features
    assert 0 < sum(rep.samples["Coordinate"].values()) <= 20
    # foragers reached the scout through the hierarchy-context target and delivered food
    assert sum(e.delivered for e in rep.learned) >= 12 * 15
