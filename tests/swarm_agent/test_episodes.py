"""Episodes beside the library, and ``swarm demos check`` on them: a scripted trainer drives a
line world through a TrainingSession while an EpisodeRecorder keeps its ops and features."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest

from swarm_agent.context import BatchContext
from swarm_agent.demos import agreement, check_library
from swarm_agent.engine import Runner
from swarm_agent.episodes import EpisodeError, EpisodeRecorder, history, load_episodes
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues
from swarm_agent.training import TrainingSession
from swarm_cli.main import main

REG = Registry("test-episodes")


class Line(BatchContext):
    def __init__(self, n: int) -> None:
        super().__init__(n, seed=0)
        self.x = np.zeros(n)
        self.v = np.zeros(n)

    def positions(self, idx: np.ndarray) -> np.ndarray:
        return np.column_stack((self.x[idx], np.zeros(len(idx))))

    def advance(self) -> None:
        self.x += self.v
        self.v[:] = 0.0
        self.tick += 1


@REG.behavior("Push", args=("dv",))
def _push(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues], dv: float) -> None:
    ctx.v[idx] = dv


@REG.feature("X", kind=FeatureKind.CONTINUOUS)
def _fx(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return ctx.x[idx].copy()


def walker() -> HFA:
    return HFA(
        "Walker",
        states=(StateSpec("start"), StateSpec("right", "Push", args=(("dv", 1.0),)),
                StateSpec("left", "Push", args=(("dv", -1.0),))),
        features=(FeatureSpec("x", "X"),),
    )  # fmt: skip


def train(lib: Library, decide: Callable[[str, float], str | None], ticks: int = 40,
          session: str = "s1", hfa: HFA | None = None) -> EpisodeRecorder:  # fmt: skip
    """Scripted trainer: each tick look, press (switch / keep / nothing), record, advance."""
    world = Line(1)
    runner = Runner(world, REG, lib)
    s = TrainingSession(runner, 0, hfa or walker())
    h = s.hfa
    clock = iter(range(10**6))
    rec = EpisodeRecorder(behavior=h.name, session=session, target="line-0",
                          target_type="line", states=[x.name for x in h.states],
                          features=[f.label for f in h.features], source="scripted",
                          clock=lambda: float(next(clock)))  # fmt: skip
    for _ in range(ticks):
        runner.step()
        before, x = s.state, tuple(s.features())
        rec.features(before, x, tick=world.tick)
        choice = decide(before, x[0])
        if choice == "keep":
            s.keep_going()
            rec.op("keep", state=before, next=before, x=x)
        elif choice is not None:
            s.switch(choice)
            rec.op("switch", state=before, next=choice, x=x)
        world.advance()
    entry = s.save(lib)
    rec.op("save", version=entry.version)
    assert lib.root is not None
    rec.save(lib.root, entry.version, entry.sha256)
    return rec


def bounce(keeps: bool, hi: float = 8.0) -> Callable[[str, float], str | None]:
    """Right up to ``hi``, then left down to 2, then right again...; optionally keep near the
    turning points."""

    def decide(state: str, x: float) -> str | None:
        if state == "start":
            return "right"
        if state == "right" and x >= hi:
            return "left"
        if state == "left" and x <= 2:
            return "right"
        if keeps and ((state == "right" and x == hi - 1) or (state == "left" and x == 3)):
            return "keep"
        return None

    return decide


def test_episode_is_saved_beside_the_library_and_listed_in_the_version_history(
    tmp_path: Path,
) -> None:
    lib = Library(tmp_path / "lib")
    rec = train(lib, bounce(True))
    ep = rec.episode
    path = tmp_path / "lib/episodes/Walker/1/s1.json"
    assert path.exists() and ep.version == 1 and ep.sha256 == lib.entry("Walker").sha256
    h = history(tmp_path / "lib", "Walker")
    assert h["versions"] == [{"version": 1, "sha256": ep.sha256, "episodes": ["1/s1.json"],
                              "saved": ep.ended}]  # fmt: skip
    (back,) = load_episodes(tmp_path / "lib", "Walker")
    assert back.to_dict() == json.loads(json.dumps(ep.to_dict()))
    assert [o["op"] for o in back.ops].count("switch") >= 5 and len(back.stream) == 40
    assert Library(tmp_path / "lib").names() == ["Walker"]  # the episodes folder is not a doc
    # corrective training: a second session saves v2; both versions keep their episodes
    train(lib, bounce(True), session="s2", hfa=lib.get_hfa("Walker"), ticks=20)
    h = history(tmp_path / "lib", "Walker")
    assert [(v["version"], v["episodes"]) for v in h["versions"]] == [
        (1, ["1/s1.json"]), (2, ["2/s2.json"])]  # fmt: skip


def test_a_consistent_demonstration_is_reproduced_and_passes(tmp_path: Path) -> None:
    lib = Library(tmp_path / "lib")
    train(lib, bounce(True))
    (report,) = check_library(tmp_path / "lib")
    a = report.agreement
    assert report.refit.ok and report.passed
    assert a.episodes == 1 and a.switches >= 5 and a.stays >= 25
    assert a.agreement == 1.0, a.misses


def test_a_retrain_that_contradicts_a_kept_demonstration_fails_the_check(
    tmp_path: Path,
) -> None:
    # v1 was shown "turn at 8"; v2 is trained from scratch to turn at 4. The v1 episode stays
    # in the version history, and replayed through v2 its "keep going right" ticks at x = 4..7
    # are not reproduced: the check names the regression
    lib = Library(tmp_path / "lib")
    train(lib, bounce(True))
    train(lib, bounce(True, hi=4.0), session="s2")
    (report,) = check_library(tmp_path / "lib")
    a = report.agreement
    assert report.version == 2 and report.refit.ok and not report.passed
    assert a.episodes == 2 and a.stay_share is not None and a.stay_share < 0.95
    assert {(m["kind"], m["state"], m["got"]) for m in a.misses} == {("stay", "right", "left")}
    assert all(4.0 <= m["x"][0] < 8.0 for m in a.misses)
    assert main(["demos", "check", str(tmp_path / "lib")]) == 1
    assert main(["demos", "check", str(tmp_path / "lib"), "--min-agreement", "0.5"]) == 0


def test_undone_decisions_are_not_counted(tmp_path: Path) -> None:
    rec = EpisodeRecorder(behavior="Walker", session="u", target="a", target_type="line",
                          states=["start", "right", "left"], features=["x"])  # fmt: skip
    rec.op("switch", state="start", next="right", x=[0.0])
    rec.op("switch", state="right", next="left", x=[1.0])
    rec.op("undo", removed=2)
    rec.op("keep", state="right", next="right", x=[1.0])
    assert [(d["op"], d["next"]) for d in rec.episode.decisions()] == [
        ("switch", "right"), ("keep", "right")]  # fmt: skip
    with pytest.raises(EpisodeError, match="not a state"):
        rec.op("switch", state="start", next="up", x=[0.0])
    with pytest.raises(EpisodeError, match="finite"):
        rec.features("right", [float("inf")])


def test_demos_check_fails_when_a_stored_model_no_longer_matches_its_samples(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lib = Library(tmp_path / "lib")
    train(lib, bounce(True))
    f = tmp_path / "lib/Walker.v1.json"
    body = json.loads(f.read_text())
    body["doc"]["models"][1]["threshold"][0] += 0.25  # what a learner change would do
    from swarm_agent.library import content_hash

    body["sha256"] = content_hash(body["doc"])
    f.write_text(json.dumps(body))
    assert main(["demos", "check", str(tmp_path / "lib")]) == 1
    out = capsys.readouterr().out
    assert "DIFF" in out and "models differ in state(s) right" in out
    assert main(["demos", "check", str(tmp_path / "lib"), "--json"]) == 1
    got = json.loads(capsys.readouterr().out)
    assert got["passed"] is False and got["behaviors"][0]["refit_ok"] is False


def test_demos_check_passes_on_the_committed_mining_library(
    capsys: pytest.CaptureFixture[str],
) -> None:
    root = Path(__file__).resolve().parents[2] / "deploy/library/mining"
    assert main(["demos", "check", str(root), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["passed"] and len(got["behaviors"]) >= 20
    assert all(b["refit_ok"] and b["samples"] > 0 for b in got["behaviors"])
    # every behavior keeps its demonstration, and reproduces it
    for b in got["behaviors"]:
        assert b["episodes"] >= 1 and b["agreement"] >= 0.95, b


def test_agreement_skips_episodes_of_another_shape() -> None:
    rec = EpisodeRecorder(behavior="Walker", session="o", target="a", target_type="line",
                          states=["start", "up"], features=["y"])  # fmt: skip
    a = agreement(walker(), [rec.episode])
    assert a.episodes == 0 and a.agreement is None and "differ" in a.skipped[0]


def test_a_scripted_trainer_records_one_row_a_tick_and_its_presses(tmp_path: Path) -> None:
    rec = EpisodeRecorder.scripted(walker(), session="scripted-seed0")
    rec.restart()
    rec.trainer_tick("start", [0.0], "right")
    rec.trainer_tick("right", [float("inf")], None)  # the engine's finite value is recorded
    rec.trainer_tick("right", [1.0], "keep")
    rec.trainer_tick("right", [float("nan")], "right")  # pressing the current state: no op
    ep = rec.episode
    assert ep.source == "scripted" and ep.target_type == "*"
    assert [r["x"] for r in ep.stream] == [[0.0], [1e6], [1.0], [0.0]]
    assert [r["ts"] for r in ep.stream] == sorted(r["ts"] for r in ep.stream)  # tick clock
    ops = [(o["op"], o["state"], o["next"]) for o in ep.ops]
    assert ops == [("restart", "start", None), ("switch", "start", "right"),
                   ("keep", "right", "right")]  # fmt: skip


def test_a_leaf_split_between_two_demonstrated_answers_reproduces_half_of_each() -> None:
    # the trainer once switched right -> left at x = 3 and once kept going right at x = 3
    rec = EpisodeRecorder(behavior="Walker", session="t", target="a", target_type="line",
                          states=["start", "right", "left"], features=["x"])  # fmt: skip
    rec.op("switch", state="start", next="right", x=[0.0])
    rec.op("switch", state="right", next="left", x=[3.0])
    rec.op("keep", state="right", next="right", x=[3.0])
    from dataclasses import replace

    from swarm_agent.hfa import Sample
    from swarm_agent.training import fit_hfa

    samples = (Sample(0, 1, (0.0,)), Sample(1, 1, (0.0,), True), Sample(1, 2, (3.0,)),
               Sample(2, 2, (3.0,), True), Sample(1, 1, (3.0,), True))  # fmt: skip
    hfa = fit_hfa(replace(walker(), samples=samples))
    a = agreement(hfa, [rec.episode])
    p_left = a.switches_ok - 1.0  # the start -> right switch is certain
    assert 0.0 < p_left < 1.0 and a.switch_share is not None and a.switch_share < 0.95
    assert a.stays == 1 and abs(a.stays_ok - (1.0 - p_left)) < 1e-12
