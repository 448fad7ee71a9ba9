"""The batched runner on a tiny 1-D test world: flags, hooks, timing, recursion, determinism."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest

from swarm_agent.context import BatchContext
from swarm_agent.engine import Runner, group_by
from swarm_agent.errors import HFAError, RegistryError, TargetError
from swarm_agent.hfa import DONE, FAILED, HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.registry import AtomicBehavior, Registry
from swarm_agent.targets import Scalar, TargetValues, ground, param
from swarm_agent.training import fit_hfa

# every test here on both kernel paths (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("kernel_path")

CAT, CONT = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS

# -- a 1-D test world ------------------------------------------------------------------------

REG = Registry("test")


class LineWorld(BatchContext):
    """Agents on a line; behaviors set a velocity, ``advance`` applies it and ticks."""

    def __init__(self, n: int, *, seed: int = 0, uid: np.ndarray | None = None) -> None:
        super().__init__(n, seed=seed, uid=uid)
        self.x = np.zeros(n)
        self.v = np.zeros(n)
        self.starts = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.stops = np.zeros(n, dtype=np.int64)

    def positions(self, idx: np.ndarray) -> np.ndarray:
        return np.column_stack((self.x[idx], np.zeros(len(idx))))

    def advance(self) -> None:
        self.x += self.v
        self.v[:] = 0.0
        self.tick += 1


def _point(k: int, at: float) -> TargetValues:
    pos = np.column_stack((np.full(k, float(at)), np.zeros(k)))
    return TargetValues(pos, np.zeros(k, dtype=np.int64), np.ones(k, dtype=bool))


@REG.target("Left")
def _left(ctx: LineWorld, idx: np.ndarray) -> TargetValues:
    return _point(len(idx), -10.0)


@REG.target("Right")
def _right(ctx: LineWorld, idx: np.ndarray) -> TargetValues:
    return _point(len(idx), 10.0)


@REG.target("Spot", args=("at",))
def _spot(ctx: LineWorld, idx: np.ndarray, at: float = 0.0) -> TargetValues:
    return _point(len(idx), at)


@REG.behavior("Move", params=("target",))
def _move(ctx: LineWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    ctx.v[idx] = np.clip(targets["target"].pos[:, 0] - ctx.x[idx], -1.0, 1.0)


@REG.behavior("Push", args=("dv",))
def _push(ctx: LineWorld, idx: np.ndarray, targets: Mapping[str, TargetValues], dv: float) -> None:
    ctx.v[idx] = dv


@REG.behavior("Idle")
def _idle(ctx: LineWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    ctx.v[idx] = 0.0


class Count(AtomicBehavior):
    """Counts start / step / stop calls per agent (in the world, so tests do not share state)."""

    name = "Count"

    def start(
        self, ctx: LineWorld, idx: np.ndarray, targets: object, args: Mapping[str, Scalar]
    ) -> None:
        np.add.at(ctx.starts, idx, 1)

    def step(
        self, ctx: LineWorld, idx: np.ndarray, targets: object, args: Mapping[str, Scalar]
    ) -> None:
        np.add.at(ctx.steps, idx, 1)

    def stop(self, ctx: LineWorld, idx: np.ndarray) -> None:
        np.add.at(ctx.stops, idx, 1)


REG.add_behavior(Count())


@REG.feature("X", kind=CONT)
def _fx(ctx: LineWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return ctx.x[idx].copy()


@REG.feature("Dist", kind=CONT, params=("target",))
def _fdist(ctx: LineWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return np.abs(targets["target"].pos[:, 0] - ctx.x[idx])


@REG.feature("Positive", kind=CAT)
def _fpos(ctx: LineWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    return (ctx.x[idx] > 0).astype(np.float64)


# -- HFAs used below -------------------------------------------------------------------------


def reach(name: str = "Reach", flag: str = DONE) -> HFA:
    """Reach(A): move toward A, raise ``flag`` within 1 unit."""
    h = HFA(
        name=name,
        params=("A",),
        states=(
            StateSpec("start"),
            StateSpec("go", "Move", bind=(("target", param("A")),)),
            StateSpec("end", flag),
        ),
        features=(FeatureSpec("dist", "Dist", CONT, (("target", param("A")),)),),
        samples=(
            Sample(0, 1, (8.0,)),
            Sample(1, 1, (8.0,), True),
            Sample(1, 1, (3.0,), True),
            Sample(1, 2, (0.5,)),
        ),
    )
    return fit_hfa(h)


def top() -> HFA:
    """Top: Reach(Right), then Idle once its Done flag is up."""
    h = HFA(
        name="Top",
        states=(
            StateSpec("start"),
            StateSpec("reach", "Reach", bind=(("A", ground("Right")),)),
            StateSpec("after", "Idle"),
        ),
        features=(FeatureSpec("done", "@done", CAT),),
        samples=(
            Sample(0, 1, (0.0,)),
            Sample(1, 1, (0.0,), True),
            Sample(1, 2, (1.0,)),
            Sample(2, 2, (0.0,), True),
        ),
    )
    return fit_hfa(h)


def _runner(n: int, *hfas: HFA, **kw: object) -> tuple[LineWorld, Runner]:
    world = LineWorld(n, **kw)  # type: ignore[arg-type]
    lib = Library()
    for h in hfas:
        lib.put(h)
    return world, Runner(world, REG, lib)


def _tick(world: LineWorld, runner: Runner, idx: np.ndarray | None = None) -> None:
    runner.step(idx)
    world.advance()


# -- flags -----------------------------------------------------------------------------------


def test_child_done_raises_the_parent_flag_and_returns_the_child_to_start() -> None:
    world, runner = _runner(1, reach(), top())
    runner.command([0], "Top")
    root = runner.roots[0]
    runner.transition(root, np.array([0]), np.array([1]))  # into "reach"
    runner.manual[0] = True  # the top level holds still, so the flag can be watched
    child = root.states[1].child
    assert child is not None
    assert child.state[0] == 0
    for _ in range(30):
        _tick(world, runner)
        if root.done[0]:
            break
    assert root.done[0], "the child never reached Done"
    assert world.x[0] == pytest.approx(9.0, abs=1.0)
    assert child.state[0] == 0  # back at Start
    assert runner.features(root, np.array([0]))[0, 0] == 1.0
    assert not runner.done[0]  # only the top level's own Done sets the runner's flag
    # The flag stays while the parent stays in its state ...
    _tick(world, runner)
    assert runner.features(root, np.array([0]))[0, 0] == 1.0
    # ... and clears as soon as the parent changes state.
    runner.transition(root, np.array([0]), np.array([2]))
    assert runner.features(root, np.array([0]))[0, 0] == 0.0
    assert runner.stack(0) == ["Top", "after"]


def test_learned_parent_moves_on_when_the_child_is_done() -> None:
    world, runner = _runner(3, reach(), top())
    world.x[:] = [0.0, 5.0, -5.0]
    runner.command(np.arange(3), "Top")
    seen_reach = np.zeros(3, dtype=bool)
    for _ in range(40):
        _tick(world, runner)
        seen_reach |= runner.roots[0].state == 1
    assert seen_reach.all()
    assert (runner.roots[0].state == 2).all()
    assert not runner.roots[0].done.any()  # cleared when the parent moved to "after"
    assert np.all(np.abs(world.x - 10.0) <= 1.0)


@pytest.mark.parametrize(("flag", "attr"), [(DONE, "done"), (FAILED, "failed")])
def test_top_level_flag_state_sets_the_runner_flag(flag: str, attr: str) -> None:
    world, runner = _runner(2, reach(flag=flag))
    world.x[:] = [0.0, -30.0]
    runner.command([0, 1], "Reach", {"A": ground("Right")})
    for _ in range(15):
        _tick(world, runner)
    other = "failed" if attr == "done" else "done"
    assert getattr(runner, attr).tolist() == [True, False]
    assert not getattr(runner, other).any()
    assert runner.roots[0].state[0] in (0, 1)  # back at Start (and possibly moving again)
    # A new command clears the runner's flags.
    runner.command([0], "Reach", {"A": ground("Left")})
    assert not getattr(runner, attr)[0]


def test_recommanding_clears_the_top_level_flags() -> None:
    """A new command starts the HFA afresh: its @done must read 0 at Start (bug: it stays 1)."""
    world, runner = _runner(1, reach(), top())
    runner.command([0], "Top")
    root = runner.roots[0]
    runner.transition(root, np.array([0]), np.array([1]))
    runner.manual[0] = True
    for _ in range(30):
        _tick(world, runner)
        if root.done[0]:
            break
    assert root.done[0]
    runner.command([0], "Top")
    assert root.state[0] == 0
    assert runner.features(root, np.array([0]))[0, 0] == 0.0


def test_entering_a_child_resets_it_to_start() -> None:
    world, runner = _runner(1, reach(), top())
    runner.command([0], "Top")
    root = runner.roots[0]
    child = root.states[1].child
    assert child is not None
    runner.manual[0] = True
    runner.transition(root, np.array([0]), np.array([1]))
    for _ in range(3):
        _tick(world, runner)
    assert child.state[0] == 1  # the child moved on to "go"
    runner.transition(root, np.array([0]), np.array([2]))
    assert child.state[0] == 1  # untouched while not running
    world.tick += 7
    runner.transition(root, np.array([0]), np.array([1]))
    assert child.state[0] == 0
    assert child.entered[0] == world.tick
    assert not child.done[0] and not child.failed[0]


def test_state_without_samples_stays_put() -> None:
    h = fit_hfa(
        HFA(
            "Stay",
            states=(StateSpec("start"), StateSpec("a", "Push", args=(("dv", 1.0),))),
            features=(FeatureSpec("x", "X"),),
            samples=(Sample(0, 1, (0.0,)), Sample(0, 1, (100.0,))),
        )
    )
    assert h.models[1] is None
    world, runner = _runner(4, h)
    runner.command(np.arange(4), "Stay")
    for _ in range(60):
        _tick(world, runner)
    assert (runner.roots[0].state == 1).all()
    assert np.allclose(world.x, 60.0 - 1.0)  # moved from the second tick on, every tick


def test_time_counts_ticks_in_the_current_state() -> None:
    h = HFA(
        "Timed",
        states=(StateSpec("start"), StateSpec("a", "Idle"), StateSpec("b", "Idle")),
        features=(FeatureSpec("t", "@time"), FeatureSpec("c", "@counter")),
    )
    world, runner = _runner(2, h)
    world.tick = 100
    runner.command([0, 1], "Timed")
    root = runner.roots[0]
    for k in range(5):
        f = runner.features(root, np.array([0, 1]))
        assert f[:, 0].tolist() == [k, k]
        _tick(world, runner)
    runner.transition(root, np.array([1]), np.array([2]))
    world.counter[:] = [3.0, 4.0]
    f = runner.features(root, np.array([0, 1]))
    assert f.tolist() == [[5.0, 3.0], [0.0, 4.0]]
    _tick(world, runner)
    assert runner.features(root, np.array([1]))[0, 0] == 1.0


def test_learned_time_threshold_leaves_after_the_demonstrated_wait() -> None:
    samples = [Sample(0, 1, (0.0,))] + [Sample(1, 1, (float(t),), True) for t in range(4)]
    samples.append(Sample(1, 2, (4.0,)))
    h = fit_hfa(
        HFA(
            "Wait",
            states=(StateSpec("start"), StateSpec("wait", "Idle"), StateSpec("go", "Idle")),
            features=(FeatureSpec("t", "@time"),),
            samples=tuple(samples),
        )
    )
    world, runner = _runner(1, h)
    runner.command([0], "Wait")
    trace = []
    for _ in range(8):
        _tick(world, runner)
        trace.append(int(runner.roots[0].state[0]))
    # tick 0: start -> wait; ticks 1..3 in wait with @time 1..3; tick 4 reads @time 4 -> go
    assert trace == [1, 1, 1, 1, 2, 2, 2, 2]


def test_atomic_start_and_stop_hooks_run_on_enter_and_exit() -> None:
    child = HFA("Counting", states=(StateSpec("start"), StateSpec("c", "Count")))
    parent = HFA(
        "Outer",
        states=(
            StateSpec("start"),
            StateSpec("count", "Count"),
            StateSpec("nest", "Counting"),
            StateSpec("idle", "Idle"),
        ),
    )
    world, runner = _runner(3, child, parent)
    runner.command(np.arange(3), "Outer")
    root = runner.roots[0]
    nest = root.states[2].child
    assert nest is not None
    runner.manual[:] = True
    assert world.starts.tolist() == [0, 0, 0]
    runner.transition(root, np.array([0, 1]), np.array([1, 1]))
    assert world.starts.tolist() == [1, 1, 0]
    for _ in range(4):
        _tick(world, runner)
    assert world.steps.tolist() == [4, 4, 0]
    runner.transition(root, np.array([0]), np.array([3]))
    assert world.stops.tolist() == [1, 0, 0]
    # Exiting a parent state stops the atomic behavior running inside its child HFA.
    runner.transition(root, np.array([2]), np.array([2]))
    runner.transition(nest, np.array([2]), np.array([1]))
    assert world.starts.tolist() == [1, 1, 1]
    _tick(world, runner)
    assert world.steps.tolist() == [4, 5, 1]
    runner.transition(root, np.array([2]), np.array([3]))
    assert world.stops.tolist() == [1, 0, 1]
    # Stopping (or re-commanding) an agent runs the exit hooks of what it was doing.
    runner.stop(np.array([1]))
    assert world.stops.tolist() == [1, 1, 1]
    assert runner.root_of[1] == -1
    _tick(world, runner)
    assert world.steps.tolist() == [4, 5, 1]


# -- compile-time checks ---------------------------------------------------------------------


def _uses(name: str, child: str) -> HFA:
    return HFA(name, states=(StateSpec("start"), StateSpec("s", child)))


@pytest.mark.parametrize(
    ("hfas", "root", "chain"),
    [
        ((_uses("A", "B"), _uses("B", "A")), "A", "A > B > A"),
        ((_uses("A", "B"), _uses("B", "A")), "B", "B > A > B"),
        ((_uses("A", "B"), _uses("B", "C"), _uses("C", "A")), "A", "A > B > C > A"),
        ((_uses("A", "B"), _uses("B", "C"), _uses("C", "B")), "A", "A > B > C > B"),
    ],
)
def test_an_hfa_containing_itself_is_rejected_naming_the_chain(
    hfas: tuple[HFA, ...], root: str, chain: str
) -> None:
    _, runner = _runner(1, *hfas)
    with pytest.raises(HFAError, match="contains itself") as ei:
        runner.command([0], root)
    assert chain in str(ei.value)
    assert runner.root_of[0] == -1


def test_an_hfa_naming_itself_is_rejected_on_construction() -> None:
    with pytest.raises(HFAError, match="itself"):
        _uses("A", "A")


def test_two_bindings_of_one_behavior_are_two_nodes_with_their_own_targets() -> None:
    shuttle = HFA(
        "Shuttle",
        states=(
            StateSpec("start"),
            StateSpec("west", "Reach", bind=(("A", ground("Left")),)),
            StateSpec("east", "Reach", bind=(("A", ground("Right")),)),
        ),
    )
    world, runner = _runner(2, reach(), shuttle)
    runner.command([0, 1], "Shuttle")
    root = runner.roots[0]
    west, east = root.states[1].child, root.states[2].child
    assert west is not None and east is not None and west is not east
    assert west.path != east.path
    runner.manual[:] = True
    runner.transition(root, np.array([0, 1]), np.array([1, 2]))
    for _ in range(5):
        _tick(world, runner)
    assert world.x.tolist() == [-4.0, 4.0]  # one start tick, then 1 unit per tick
    assert runner.stack(0) == ["Shuttle", "west", "go"]
    assert runner.stack(1) == ["Shuttle", "east", "go"]
    # Same behavior, bound two ways at the top level: two roots.
    runner.manual[:] = False
    runner.command([0], "Reach", {"A": ground("Left")})
    runner.command([1], "Reach", {"A": ground("Spot", at=3.0)})
    assert runner.root_of[0] != runner.root_of[1]
    for _ in range(20):
        _tick(world, runner)
    assert world.x[0] == pytest.approx(-9.5, abs=0.6)
    assert world.x[1] == pytest.approx(3.0, abs=1.0)


def test_unbound_parameter_slots_raise_target_error() -> None:
    outer = HFA(
        "Outer",
        params=("B",),
        states=(StateSpec("start"), StateSpec("r", "Reach", bind=(("A", param("B")),))),
    )
    no_bind = HFA("Loose", states=(StateSpec("start"), StateSpec("r", "Reach")))
    bare_move = HFA("Bare", states=(StateSpec("start"), StateSpec("m", "Move")))
    _, runner = _runner(1, reach(), outer, no_bind, bare_move)
    with pytest.raises(TargetError, match="A"):
        runner.command([0], "Reach")
    with pytest.raises(TargetError, match="B"):
        runner.command([0], "Outer")
    with pytest.raises(TargetError, match="A"):
        runner.command([0], "Loose")
    with pytest.raises(TargetError, match="target"):
        runner.command([0], "Bare")
    with pytest.raises(TargetError, match="target"):
        runner.command([0], "Move")  # an atomic behavior commanded without its target
    runner.command([0], "Outer", {"B": ground("Left")})  # bound: fine
    assert runner.stack(0) == ["Outer", "start"]


def test_unknown_behavior_error_lists_the_known_ones() -> None:
    """Like unknown features and targets, an unknown behavior names the known ones (bug)."""
    h = HFA("Typo", states=(StateSpec("start"), StateSpec("m", "Mvoe")))
    _, runner = _runner(1, h)
    with pytest.raises(RegistryError, match="Mvoe") as ei:
        runner.command([0], "Typo")
    for known in ("Move", "Push", "Idle", "Count"):
        assert known in str(ei.value)
    with pytest.raises(RegistryError, match="Nope") as ei:
        runner.command([0], "Nope")
    assert "Move" in str(ei.value)


def test_unknown_feature_and_target_errors_list_the_known_ones() -> None:
    feat = HFA("F", states=(StateSpec("start"),), features=(FeatureSpec("w", "Weather"),))
    targ = HFA(
        "G", states=(StateSpec("start"), StateSpec("m", "Move", bind=(("target", ground("Up")),)))
    )
    _, runner = _runner(1, feat, targ)
    with pytest.raises(RegistryError, match="Weather") as ei:
        runner.command([0], "F")
    assert all(k in str(ei.value) for k in ("X", "Dist", "Positive"))
    with pytest.raises(RegistryError, match="Up") as ei:
        runner.command([0], "G")
    assert all(k in str(ei.value) for k in ("Left", "Right", "Spot"))


def test_feature_with_wrong_targets_and_behavior_with_unknown_args_are_rejected() -> None:
    f = HFA("F", states=(StateSpec("start"),), features=(FeatureSpec("d", "Dist"),))
    a = HFA("A2", states=(StateSpec("start"), StateSpec("p", "Push", args=(("speed", 1.0),))))
    _, runner = _runner(1, f, a)
    with pytest.raises(TargetError, match="Dist"):
        runner.command([0], "F")
    with pytest.raises(HFAError, match="speed"):
        runner.command([0], "A2")


# -- batched equals one by one ---------------------------------------------------------------


def wobble() -> HFA:
    """A child whose leaves hold mixed distributions (conflicting samples)."""
    states = (
        StateSpec("start"),
        StateSpec("left", "Push", args=(("dv", -1.0),)),
        StateSpec("right", "Push", args=(("dv", 1.0),)),
        StateSpec("quit", DONE),
    )
    smp = [Sample(0, 1, (0.0, 0.0)), Sample(0, 2, (0.0, 0.0))]
    for s in (1, 2):
        o = 3 - s
        smp += [
            Sample(s, s, (1.0, 0.0), True),
            Sample(s, o, (1.0, 0.0)),
            Sample(s, s, (-1.0, 1.0), True),
            Sample(s, o, (-1.0, 1.0)),
            Sample(s, 3, (-1.0, 1.0)),
            Sample(s, s, (5.0, 1.0), True),
        ]
    h = HFA(
        "Wobble",
        states=states,
        features=(FeatureSpec("x", "X", CONT), FeatureSpec("pos", "Positive", CAT)),
        samples=tuple(smp),
    )
    return fit_hfa(h)


def shaker() -> HFA:
    """Two levels: Wobble, a pause, and a trip home, switching stochastically."""
    states = (
        StateSpec("start"),
        StateSpec("wob", "Wobble"),
        StateSpec("pause", "Idle"),
        StateSpec("home", "Move", bind=(("target", ground("Spot", at=0.0)),)),
    )
    smp = [Sample(0, 1, (0.0, 0.0, 0.0)), Sample(0, 2, (0.0, 0.0, 0.0))]
    smp += [
        Sample(1, 1, (2.0, 0.0, 0.0), True),
        Sample(1, 2, (3.0, 0.0, 0.0)),
        Sample(1, 1, (3.0, 0.0, 0.0), True),
        Sample(1, 3, (0.0, 1.0, 0.0)),
        Sample(2, 2, (0.0, 0.0, 0.0), True),
        Sample(2, 1, (2.0, 0.0, 0.0)),
        Sample(2, 3, (2.0, 0.0, 0.0)),
        Sample(3, 3, (0.0, 0.0, 4.0), True),
        Sample(3, 1, (0.0, 0.0, 0.5)),
        Sample(3, 2, (0.0, 0.0, 0.5)),
    ]
    h = HFA(
        "Shaker",
        states=states,
        features=(
            FeatureSpec("t", "@time"),
            FeatureSpec("done", "@done", CAT),
            FeatureSpec("d", "Dist", CONT, (("target", ground("Spot", at=0.0)),)),
        ),
        samples=tuple(smp),
    )
    return fit_hfa(h)


N, TICKS = 50, 200
_UIDS = np.arange(N, dtype=np.uint64) * 7919 + 11
_X0 = np.random.default_rng(3).uniform(-6, 6, N)


def _trace(runner: Runner) -> np.ndarray:
    root = runner.roots[runner.root_of[0]] if runner.ctx.n == 1 else runner.roots[0]
    child = root.states[1].child
    assert child is not None
    return np.stack((root.state.copy(), child.state.copy()))


def _run_batched(schedule: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    world, runner = _runner(N, wobble(), shaker(), seed=5, uid=_UIDS)
    world.x[:] = _X0
    runner.command(np.arange(N), "Shaker")
    out = []
    for _ in range(TICKS):
        if schedule is None:
            runner.step()
        else:
            perm = schedule.permutation(N)
            cuts = np.sort(schedule.choice(np.arange(1, N), size=4, replace=False))
            for part in np.split(perm, cuts):
                runner.step(part)
        world.advance()
        out.append(_trace(runner))
    return np.stack(out), world.x.copy()


def _run_one_by_one() -> tuple[np.ndarray, np.ndarray]:
    traces, xs = [], []
    for i in range(N):
        world, runner = _runner(1, wobble(), shaker(), seed=5, uid=_UIDS[i : i + 1])
        world.x[:] = _X0[i]
        runner.command([0], "Shaker")
        tr = []
        for _ in range(TICKS):
            runner.step()
            world.advance()
            tr.append(_trace(runner)[:, 0])
        traces.append(np.stack(tr))
        xs.append(world.x[0])
    return np.stack(traces, axis=2), np.array(xs)


def test_batched_run_equals_one_agent_per_runner_and_random_subsets() -> None:
    batched, xb = _run_batched(None)
    # The scenario is genuinely stochastic: agents' trajectories differ and both levels move.
    assert len({batched[:, 0, i].tobytes() for i in range(N)}) > N // 2
    assert set(np.unique(batched[:, 0])) >= {1, 2, 3}
    assert set(np.unique(batched[:, 1])) >= {1, 2}
    single, xs = _run_one_by_one()
    assert np.array_equal(batched, single)
    assert np.array_equal(xb, xs)
    subsets, xsub = _run_batched(np.random.default_rng(9))
    assert np.array_equal(batched, subsets)
    assert np.array_equal(xb, xsub)


def test_another_seed_gives_other_trajectories() -> None:
    """The comparison above can fail: a different seed changes the draws."""
    a, _ = _run_batched(None)
    world, runner = _runner(N, wobble(), shaker(), seed=6, uid=_UIDS)
    world.x[:] = _X0
    runner.command(np.arange(N), "Shaker")
    b = []
    for _ in range(TICKS):
        _tick(world, runner)
        b.append(_trace(runner))
    assert not np.array_equal(a, np.stack(b))


def test_draws_do_not_depend_on_what_else_the_runner_was_commanded() -> None:
    """An agent's trajectory must not depend on other roots compiled earlier in its runner (bug:
    a root's random stream is keyed by its compile order, so a robot commanded A then B draws
    differently from one commanded B only)."""
    uid = np.array([101, 202], dtype=np.uint64)
    w1, r1 = _runner(2, wobble(), shaker(), seed=5, uid=uid)
    w2, r2 = _runner(1, wobble(), shaker(), seed=5, uid=uid[1:])
    w1.x[:] = [0.0, 1.5]
    w2.x[:] = [1.5]
    r1.command([0], "Idle")  # another behavior compiled first in runner 1
    r1.command([1], "Shaker")
    r2.command([0], "Shaker")
    t1, t2 = [], []
    for _ in range(TICKS):
        _tick(w1, r1)
        _tick(w2, r2)
        n1 = r1.roots[r1.root_of[1]]
        t1.append((int(n1.state[1]), float(w1.x[1])))
        n2 = r2.roots[r2.root_of[0]]
        t2.append((int(n2.state[0]), float(w2.x[0])))
    assert t1 == t2


def test_group_by_partitions_in_ascending_order() -> None:
    vals = np.array([3, 1, 3, 0, 1, 3])
    idx = np.arange(10, 16)
    got = [(v, sub.tolist()) for v, sub in group_by(vals, idx)]
    assert got == [(0, [13]), (1, [11, 14]), (3, [10, 12, 15])]
    assert list(group_by(vals[:0], idx[:0])) == []
    assert [(v, s.tolist()) for v, s in group_by(np.array([2, 2]), np.array([4, 5]))] == [
        (2, [4, 5])
    ]


# -- hot pushes ------------------------------------------------------------------------------


def _approach3() -> HFA:
    """Approach: go right until x > 3, then idle (three states)."""
    h = HFA(
        name="Approach",
        states=(
            StateSpec("start"),
            StateSpec("go", "Move", bind=(("target", ground("Right")),)),
            StateSpec("rest", "Idle"),
        ),
        features=(FeatureSpec("x", "X", CONT),),
        samples=(
            Sample(0, 1, (0.0,)),
            Sample(1, 1, (0.0,), True),
            Sample(1, 2, (4.0,)),
            Sample(2, 2, (4.0,), True),
        ),
    )
    return fit_hfa(h)


def _approach2(behavior: str = "Move") -> HFA:
    """A new version with two states: go left from Start, forever."""
    h = HFA(
        name="Approach",
        states=(
            StateSpec("start"),
            StateSpec("back", behavior, bind=(("target", ground("Left")),)),
        ),
        features=(FeatureSpec("x", "X", CONT), FeatureSpec("pos", "Positive", CAT)),
        samples=(Sample(0, 1, (0.0, 0.0)), Sample(1, 1, (0.0, 0.0), True)),
    )
    return fit_hfa(h)


def test_a_hot_push_that_changes_the_states_restarts_the_agents_from_start() -> None:
    world, runner = _runner(2, _approach3())
    runner.command([0, 1], "Approach")
    for _ in range(8):
        _tick(world, runner)
    node = runner.roots[runner.root_of[0]]
    assert node.state.tolist() == [2, 2]  # both resting in the third state
    runner.library.put(_approach2())  # type: ignore[union-attr]
    runner.refresh(runner.library.get_hfa("Approach"))  # type: ignore[union-attr]
    fresh = runner.roots[runner.root_of[0]]
    assert [s.name for s in fresh.states] == ["start", "back"]
    assert fresh.state.tolist() == [0, 0]
    x0 = world.x.copy()
    for _ in range(3):
        _tick(world, runner)  # the old IndexError: state 2's model in a 2-state HFA
    assert fresh.state.tolist() == [1, 1]
    assert (world.x < x0).all()  # running the new version (going left)


def test_a_refit_keeps_the_agents_where_they_are() -> None:
    world, runner = _runner(1, _approach3())
    runner.command([0], "Approach")
    for _ in range(8):
        _tick(world, runner)
    before = runner.roots[runner.root_of[0]]
    runner.refresh(fit_hfa(_approach3()))
    assert runner.roots[runner.root_of[0]] is before and before.state.tolist() == [2]


def test_a_hot_push_of_a_child_restarts_the_roots_that_contain_it() -> None:
    child = reach()
    world, runner = _runner(1, child, top())
    runner.command([0], "Top")
    _tick(world, runner)
    _tick(world, runner)
    assert runner.stack(0) == ["Top", "reach", "go"]
    new = fit_hfa(HFA(name="Reach", params=("A",), states=(
        StateSpec("start"), StateSpec("hold", "Idle")),
        samples=(Sample(0, 1, ()), Sample(1, 1, (), True))))  # fmt: skip
    runner.library.put(new)  # type: ignore[union-attr]
    runner.refresh(new)
    root = runner.roots[runner.root_of[0]]
    assert root.state.tolist() == [0]
    for _ in range(3):
        _tick(world, runner)
    assert runner.stack(0) == ["Top", "reach", "hold"]


def test_a_version_that_cannot_be_compiled_is_refused_and_changes_nothing() -> None:
    world, runner = _runner(1, _approach3())
    runner.command([0], "Approach")
    for _ in range(8):
        _tick(world, runner)
    node = runner.roots[runner.root_of[0]]
    with pytest.raises(RegistryError, match="Fly"):
        runner.refresh(_approach2("Fly"))
    assert runner.roots[runner.root_of[0]] is node and node.state.tolist() == [2]
    assert len(node.models) == 3
    _tick(world, runner)


def test_memo_tables_stay_bounded_under_ever_new_bindings() -> None:
    """Commands with ever new bindings (as from the network) reuse freed memo slots: the
    tables stop growing once no compiled root binds the old targets, and results hold."""
    from swarm_agent.engine import MAX_IDLE_ROOTS

    world = LineWorld(2)
    runner = Runner(world, REG)
    for i in range(3000):
        runner.command([i % 2], "Move", {"target": ground("Spot", at=float(i))})
        runner.step()
        world.advance()
    assert len(runner.roots) <= world.n + MAX_IDLE_ROOTS
    assert len(runner._target_memos) <= 16 * MAX_IDLE_ROOTS + 4
    # the live targets still resolve to their own values after slots were handed out again
    tv = runner.resolve(ground("Spot", at=2999.0), np.array([1]))
    assert tv.pos[0, 0] == 2999.0
