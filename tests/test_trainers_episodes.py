"""A scripted demonstrator keeps its lesson as an episode beside the library it saves to, and
the episode replays through the behavior it trained (``swarm demos check``)."""

from __future__ import annotations

from pathlib import Path

from swarm_agent.demos import check_library
from swarm_agent.episodes import load_episodes
from swarm_agent.library import Library
from swarm_cli.trainers.baseline import BASELINE_LESSONS, lesson_seed
from swarm_cli.trainers.harness import teach


def test_a_scripted_lesson_is_kept_as_an_episode(tmp_path: Path) -> None:
    name, make = BASELINE_LESSONS[1]  # BaselineExcavator: a quick lesson
    lib = Library(tmp_path / "lib")
    hfa, report = teach(make(lib), lib, seed=lesson_seed(0, 1))
    (ep,) = load_episodes(tmp_path / "lib", name)
    assert ep.source == "scripted" and ep.version == 1 and ep.sha256 == lib.entry(name).sha256
    assert ep.states == [s.name for s in hfa.states]
    assert ep.features == [f.label for f in hfa.features]
    # the trainer's presses are the samples' decisions: one switch per non-default sample
    switches = [d for d in ep.decisions() if d["op"] == "switch"]
    assert len(switches) >= sum(1 for s in hfa.samples if not s.default) - report.corrections
    assert [o["op"] for o in ep.ops].count("restart") >= 1 and len(ep.stream) > 100
    (row,) = check_library(tmp_path / "lib", behavior=name)
    assert row.refit.ok and row.passed and row.agreement.episodes == 1
    # without a folder (an in-memory library) nothing is written and nothing fails
    mem = Library()
    teach(make(mem), mem, seed=lesson_seed(0, 1))
