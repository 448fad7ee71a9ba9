"""The training API: HiTAB's sample pairs, undo, manual control, release, correction, journal."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest

from swarm_agent.context import BatchContext
from swarm_agent.engine import Runner
from swarm_agent.errors import HFAError, TrainingError
from swarm_agent.hfa import DONE, HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues, ground, param
from swarm_agent.training import TrainingSession, fit_hfa, samples_per_state

CAT, CONT, TOR = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS, FeatureKind.TOROIDAL

REG = Registry("test-training")


class Line(BatchContext):
    """Agents on a line; behaviors set a velocity that ``advance`` applies."""

    def __init__(self, n: int, *, seed: int = 0) -> None:
        super().__init__(n, seed=seed)
        self.x = np.zeros(n)
        self.v = np.zeros(n)

    def positions(self, idx: np.ndarray) -> np.ndarray:
        return np.column_stack((self.x[idx], np.zeros(len(idx))))

    def advance(self) -> None:
        self.x += self.v
        self.v[:] = 0.0
        self.tick += 1


@REG.target("Goal")
def _goal(ctx: Line, idx: np.ndarray) -> TargetValues:
    k = len(idx)
    pos = np.column_stack((np.full(k, 6.0), np.zeros(k)))
    return TargetValues(pos, np.zeros(k, dtype=np.int64), np.ones(k, dtype=bool))


@REG.behavior("Push", args=("dv",))
def _push(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues], dv: float) -> None:
    ctx.v[idx] = dv


@REG.behavior("Idle")
def _idle(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    ctx.v[idx] = 0.0


@REG.behavior("Move", params=("target",))
def _move(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    ctx.v[idx] = np.clip(targets["target"].pos[:, 0] - ctx.x[idx], -1.0, 1.0)


@REG.feature("X", kind=CONT)
def _fx(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return ctx.x[idx].copy()


@REG.feature("Dist", kind=CONT, params=("target",))
def _fd(ctx: Line, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return np.abs(targets["target"].pos[:, 0] - ctx.x[idx])


def walker() -> HFA:
    """Untrained: walk right or left, or stop, looking at x."""
    return HFA(
        "Walker",
        states=(
            StateSpec("start"),
            StateSpec("right", "Push", args=(("dv", 1.0),)),
            StateSpec("left", "Push", args=(("dv", -1.0),)),
            StateSpec("stop", "Idle"),
        ),
        features=(FeatureSpec("x", "X"),),
    )


def reach() -> HFA:
    """A trained child: move to A, Done within 0.5."""
    h = HFA(
        "Reach",
        params=("A",),
        states=(
            StateSpec("start"),
            StateSpec("go", "Move", bind=(("target", param("A")),)),
            StateSpec("end", DONE),
        ),
        features=(FeatureSpec("d", "Dist", CONT, (("target", param("A")),)),),
        samples=(Sample(0, 1, (5.0,)), Sample(1, 1, (5.0,), True), Sample(1, 2, (0.2,))),
    )
    return fit_hfa(h)


def flagged() -> HFA:
    """Untrained parent reading @done and @failed of its Reach child."""
    return HFA(
        "Flagged",
        states=(
            StateSpec("start"),
            StateSpec("reach", "Reach", bind=(("A", ground("Goal")),)),
            StateSpec("rest", "Idle"),
            StateSpec("end", DONE),
        ),
        features=(
            FeatureSpec("x", "X"),
            FeatureSpec("done", "@done", CAT),
            FeatureSpec("failed", "@failed", CAT),
        ),
    )


def _session(
    hfa: HFA, n: int = 1, lib: Library | None = None, **kw: object
) -> tuple[Line, Runner, TrainingSession]:
    world = Line(n)
    runner = Runner(world, REG, lib if lib is not None else Library())
    return world, runner, TrainingSession(runner, 0, hfa, **kw)  # type: ignore[arg-type]


def _drive(
    s: TrainingSession, world: Line, decide: Callable[[str, float], str | None], ticks: int
) -> None:
    """A scripted trainer: tick, look, press a key (or not), advance the world."""
    for _ in range(ticks):
        s.runner.step()
        choice = decide(s.state, float(world.x[s.agent]))
        if choice == "keep":
            s.keep_going()
        elif choice is not None:
            s.switch(choice)
        world.advance()


def _stop_at_5(state: str, x: float) -> str | None:
    if state == "start":
        return "right"
    if state == "right" and x >= 5:
        return "stop"
    return None


def _run_alone(runner: Runner, world: Line, ticks: int) -> None:
    for _ in range(ticks):
        runner.step()
        world.advance()


# -- sample recording ------------------------------------------------------------------------


def test_switch_records_the_hitab_pair_at_the_current_features() -> None:
    world, _, s = _session(walker())
    world.x[0] = 2.0
    s.switch("right")
    assert s.samples == [Sample(0, 1, (2.0,), False), Sample(1, 1, (2.0,), True)]
    assert s.state == "right"
    world.x[0] = 7.0
    s.switch("stop")
    assert s.samples[2:] == [Sample(1, 3, (7.0,), False), Sample(3, 3, (7.0,), True)]
    assert s.counts() == {"start": 1, "right": 2, "stop": 1}


def test_default_sample_zeroes_the_flag_features() -> None:
    lib = Library()
    lib.put(reach())
    world, runner, s = _session(flagged(), lib=lib)
    s.switch("reach")
    node = s.node
    for _ in range(20):
        runner.step()
        world.advance()
        if node.done[0]:
            break
    f = s.features()
    assert f[1] == 1.0, "the child's Done flag should be up while the trainer waits"
    assert s.state == "reach"  # manual: the top level did not move on its own
    s.switch("rest")
    assert s.samples[-2] == Sample(1, 2, (f[0], 1.0, 0.0), False)
    assert s.samples[-1] == Sample(2, 2, (f[0], 0.0, 0.0), True)
    assert s.features()[1] == 0.0  # the flag cleared with the transition


def test_no_sample_into_start_and_none_from_a_flag_state() -> None:
    _, runner, s = _session(flagged(), lib=_lib_with(reach()))
    with pytest.raises(TrainingError, match="Start"):
        s.switch("start")
    with pytest.raises(TrainingError, match="Start"):
        s.switch(0)
    with pytest.raises(TrainingError):
        s.switch(9)
    with pytest.raises(HFAError, match="nowhere"):
        s.switch("nowhere")
    assert s.samples == []
    s.switch("rest")
    s.switch("end")  # a flag state: (rest, f, end) only, no default from/into it
    assert [(x.state, x.next, x.default) for x in s.samples] == [
        (0, 2, False),
        (2, 2, True),
        (2, 3, False),
    ]
    assert s.state == "start"  # a flag state returns the HFA to Start at once
    assert runner.done[0]
    s.keep_going()
    assert s.samples[-1] == Sample(0, 0, (0.0, 0.0, 0.0), True)
    for smp in s.samples:
        assert not s.hfa.states[smp.state].is_flag
        assert smp.next != 0 or smp.state == 0


def _lib_with(*hfas: HFA) -> Library:
    lib = Library()
    for h in hfas:
        lib.put(h)
    return lib


def test_keep_going_adds_one_default_and_undo_removes_the_last_group() -> None:
    world, _, s = _session(walker())
    assert s.undo() == 0
    s.switch("right")
    world.x[0] = 1.0
    s.keep_going()
    assert s.samples[-1] == Sample(1, 1, (1.0,), True)
    assert len(s.samples) == 3
    world.x[0] = 2.0
    s.switch("right")  # pressing the current behavior's key again: one default sample
    assert s.samples[-1] == Sample(1, 1, (2.0,), True)
    assert len(s.samples) == 4
    s.switch("stop")
    assert len(s.samples) == 6
    assert s.undo() == 2
    assert len(s.samples) == 4
    assert s.undo() == 1
    assert s.undo() == 1
    assert s.samples == [Sample(0, 1, (0.0,)), Sample(1, 1, (0.0,), True)]
    assert s.undo() == 2
    assert s.samples == [] and s.undo() == 0


# -- control ---------------------------------------------------------------------------------


def test_top_level_moves_only_when_the_trainer_switches() -> None:
    world, runner, s = _session(walker())
    _drive(s, world, _stop_at_5, 12)
    s.fit()
    s.restart()
    world.x[0] = 0.0
    _run_alone(runner, world, 10)
    assert s.state == "start" and world.x[0] == 0.0  # trained, but still under manual control
    s.release()
    _run_alone(runner, world, 12)
    assert s.state == "stop"
    assert world.x[0] == 6.0  # as demonstrated: the step at x = 5 still moves, then it stops


def test_released_learned_behavior_reproduces_the_demonstration() -> None:
    world, runner, s = _session(walker(), n=3)
    _drive(s, world, _stop_at_5, 12)
    # The trainer presses "stop" at x = 5, after that tick's step: the agent halts at 6.
    assert world.x[0] == 6.0
    h = s.fit()
    assert [m is not None for m in h.models] == [True, True, False, True]
    s.close()
    world.x[:] = [0.0, -3.0, 2.0]
    runner.command(np.arange(3), "Walker")
    _run_alone(runner, world, 20)
    assert world.x.tolist() == [6.0, 6.0, 6.0]


def test_corrective_training_changes_the_learned_behavior() -> None:
    world, runner, s = _session(walker())
    _drive(s, world, _stop_at_5, 12)
    s.fit()
    s.release()
    s.restart()
    world.x[0] = 10.0  # never demonstrated: the learned HFA walks right and stops at once
    _run_alone(runner, world, 20)
    assert world.x[0] > 10.0
    # The trainer takes over, shows what to do from there, and relearns.
    s.take_over()
    s.restart()
    world.x[0] = 10.0

    def from_the_right(state: str, x: float) -> str | None:
        if state == "start":
            return "left"
        if state == "left" and x <= 5:
            return "stop"
        return None

    _drive(s, world, from_the_right, 8)
    s.fit()
    s.release()
    for x0, end in ((10.0, 4.0), (0.0, 6.0), (8.0, 4.0), (-2.0, 6.0)):
        s.restart()
        world.x[0] = x0
        _run_alone(runner, world, 20)
        assert world.x[0] == end, f"from {x0}"


def test_training_a_parent_lets_its_children_run() -> None:
    world, runner, s = _session(flagged(), lib=_lib_with(reach()))
    s.switch("reach")
    for _ in range(10):
        runner.step()
        world.advance()
    assert world.x[0] == pytest.approx(6.0, abs=0.5)  # the child moved, the parent held still
    assert s.state == "reach"


def test_session_rejects_an_agent_outside_the_runner() -> None:
    runner = Runner(Line(2), REG, Library())
    with pytest.raises(TrainingError, match="agent 5"):
        TrainingSession(runner, 5, walker())


def test_save_puts_a_new_version_and_close_restores_the_library() -> None:
    lib = Library()
    world, runner, s = _session(walker(), lib=lib)
    _drive(s, world, _stop_at_5, 12)
    e1 = s.save(lib)
    assert e1.version == 1 and lib.get_hfa("Walker") == s.hfa
    s.keep_going()
    e2 = s.save(lib)
    assert e2.version == 2
    assert samples_per_state(lib.get_hfa("Walker")) == {  # type: ignore[arg-type]
        "start": 1,
        "right": 2,
        "left": 0,
        "stop": 2,
    }
    s.close()
    assert runner.library is lib
    assert not runner.manual.any()


def test_session_from_a_trained_hfa_keeps_its_samples_for_correction() -> None:
    world, _, s = _session(walker())
    _drive(s, world, _stop_at_5, 12)
    trained = s.fit()
    world2, runner2, s2 = _session(trained)
    assert s2.samples == list(trained.samples)
    assert s2.hfa.models == trained.models
    s2.release()
    _run_alone(runner2, world2, 10)
    assert world2.x[0] == 6.0


# -- journal ---------------------------------------------------------------------------------


def test_journal_is_written_after_every_change_and_loads_back(tmp_path: Path) -> None:
    path = tmp_path / "drafts" / "walker.json"
    world, _, s = _session(walker(), journal=path)
    assert not path.exists()
    s.switch("right")
    world.x[0] = 3.0
    s.keep_going()
    back = HFA.from_json(path.read_text())
    assert list(back.samples) == s.samples and len(back.samples) == 3
    assert back.name == "Walker" and back.models == ()
    s.undo()
    assert len(HFA.from_json(path.read_text()).samples) == 2
    world.x[0] = 5.0
    s.switch("stop")
    s.fit()
    assert list(HFA.from_json(path.read_text()).samples) == s.samples
    # Atomic writes leave no temporary files behind.
    assert sorted(p.name for p in path.parent.iterdir()) == ["walker.json"]


# -- fit_hfa ---------------------------------------------------------------------------------


def test_fit_hfa_fits_states_with_samples_only() -> None:
    h = HFA(
        "H",
        states=(
            StateSpec("start"),
            StateSpec("a", "Idle"),
            StateSpec("b", "Idle"),
            StateSpec("d", DONE),
        ),
        features=(FeatureSpec("x", "X"), FeatureSpec("ang", "X", TOR)),
        samples=(Sample(0, 1, (0.0, 3.0)), Sample(1, 3, (1.0, -3.0)), Sample(1, 1, (0.0, 0.0))),
    )
    for learner in ("tree", "knn"):
        f = fit_hfa(HFA(**{**_fields(h), "learner": learner}))
        assert [m is not None for m in f.models] == [True, True, False, False]
        assert f.models[1]["kind"] == learner  # type: ignore[index]
        assert HFA.from_json(f.to_json()) == f


def _fields(h: HFA) -> dict[str, object]:
    return {k: getattr(h, k) for k in h.__dataclass_fields__}


@pytest.mark.parametrize("learner", ["tree", "knn"])
def test_fit_hfa_handles_the_full_float_range(learner: str) -> None:
    """Samples are any finite floats; a huge span must not overflow (knn bug: a RuntimeWarning,
    an error under this suite's warnings-as-errors, from ``max - min`` in knn._weights)."""
    h = HFA(
        "H",
        learner=learner,
        states=(StateSpec("start"), StateSpec("a", "Idle"), StateSpec("b", "Idle")),
        features=(FeatureSpec("x", "X"),),
        samples=(Sample(0, 1, (-1.7e308,)), Sample(0, 2, (1.7e308,))),
    )
    f = fit_hfa(h)
    assert HFA.from_dict(f.to_dict()) == f


# -- undo, overlays, hand-back -----------------------------------------------------------------


def test_undo_restores_the_state_so_redo_records_the_same_transition() -> None:
    _, _, s = _session(walker())
    s.switch("right")
    first = list(s.samples)
    assert s.undo() == 2 and s.samples == [] and s.state == "start"
    s.switch("right")  # redo: the Start -> right transition again, not only a default
    assert s.samples == first
    s.keep_going()
    s.switch("stop")
    assert s.undo() == 2 and s.state == "right"
    assert s.undo() == 1 and s.state == "right"


def test_sessions_share_one_overlay_and_closing_one_keeps_the_others_draft() -> None:
    lib = Library()
    world = Line(2)
    runner = Runner(world, REG, lib)
    a = TrainingSession(runner, 0, walker())
    other = HFA("Other", states=(StateSpec("start"), StateSpec("go", "Push", args=(("dv", 1.0),))),
                features=(FeatureSpec("x", "X"),))  # fmt: skip
    b = TrainingSession(runner, 1, other)
    assert runner.library.base is lib  # type: ignore[union-attr]  # one wrapper, not two
    with pytest.raises(TrainingError, match="Walker"):
        TrainingSession(runner, 1, walker())
    a.close()
    assert runner.library.get_hfa("Other") is not None  # type: ignore[union-attr]
    b.switch("go")
    b.close()
    assert runner.library is lib


def test_close_with_hand_back_runs_what_the_agent_ran_before() -> None:
    lib = Library()
    lib.put(reach())
    world = Line(1)
    runner = Runner(world, REG, lib)
    runner.command([0], "Reach", {"A": ground("Goal")})
    s = TrainingSession(runner, 0, walker())
    assert runner.stack(0)[0] == "Walker"
    s.close(hand_back=True)
    assert runner.stack(0)[:2] == ["Reach", "start"]
