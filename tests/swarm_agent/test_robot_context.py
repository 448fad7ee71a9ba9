"""RobotContext: frames in, perception gathering, id lookup and hierarchy-context targets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.domains.robot_context import (
    RobotContext,
    closest_percept,
    count_percepts,
    make_frame,
)
from swarm_agent.errors import TargetError
from swarm_agent.hardware import ActuatorFrame, FrameColumn, SensorFrame

# every test here on both kernel paths (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("kernel_path")


def four_agents() -> RobotContext:
    # ids out of row order on purpose, so id -> row mapping is exercised
    f = make_frame(
        [(0, 0), (10, 0), (0, 30), (100, 100)],
        ids=[7, 3, 12, 5],
        percepts=[
            (2, 6, 90, (1, 1), 0),
            (0, 6, 91, (4, 0), 0),
            (0, 5, 92, (2, 0), 0),
            (3, 6, 93, (0, 1), 0),
            (0, 6, 94, (1, 0), 0),
        ],
    )
    ctx = RobotContext(4, seed=1)
    ctx.set_frame(f, ActuatorFrame.zeros(4))
    return ctx


def test_make_frame_sorts_percepts_and_computes_distances():
    ctx = four_agents()
    assert ctx.frame.p_owner.tolist() == [0, 0, 0, 2, 3]
    np.testing.assert_allclose(ctx.frame.p_dist, [4, 2, 1, np.sqrt(2), 1])
    with pytest.raises(AttributeError):
        make_frame([(0, 0)], colour=[1])


def test_percepts_gathers_any_subset_in_batch_order():
    ctx = four_agents()
    pc = ctx.percepts(np.array([3, 0, 1]))
    assert pc.k == 3
    assert ctx.frame.p_id[pc.flat].tolist() == [93, 91, 92, 94]
    assert pc.seg.tolist() == [0, 1, 1, 1]
    assert count_percepts(pc, np.ones(len(pc.flat), bool)).tolist() == [1, 3, 0]
    best = closest_percept(ctx.frame, pc, ctx.frame.p_type[pc.flat] == 6)
    assert ctx.frame.p_id[best[:2]].tolist() == [93, 94] and best[2] == -1
    empty = ctx.percepts(np.zeros(0, dtype=np.int64))
    assert empty.flat.size == 0 and closest_percept(ctx.frame, empty, np.zeros(0, bool)).size == 0


def test_closest_percept_breaks_ties_by_id():
    f = make_frame([(0, 0)], percepts=[(0, 6, 9, (1, 0), 0), (0, 6, 4, (0, 1), 0)])
    ctx = RobotContext(1, seed=0)
    ctx.set_frame(f)
    pc = ctx.percepts(np.array([0]))
    assert f.p_id[closest_percept(f, pc, np.ones(2, bool))].tolist() == [4]


def test_rows_of_and_frame_lookup():
    ctx = four_agents()
    assert ctx.rows_of(np.array([5, 7, 99, 3, 12])).tolist() == [3, 0, -1, 1, 2]
    pos, valid = ctx.frame_lookup(np.array([12, 42]))
    assert valid.tolist() == [True, False]
    np.testing.assert_allclose(pos[0], (0, 30))
    assert np.isnan(pos[1]).all()


def test_set_frame_checks_rows_sets_tick_and_home_once():
    ctx = four_agents()
    with pytest.raises(ValueError, match="3 rows"):
        ctx.set_frame(SensorFrame.empty(3))
    with pytest.raises(ValueError, match="actuator frame"):
        ctx.set_frame(SensorFrame.empty(4), ActuatorFrame.zeros(2))
    moved = make_frame(np.ones((4, 2)) * 55, ids=[7, 3, 12, 5], tick=9)
    ctx.set_frame(moved)
    assert ctx.tick == 9
    np.testing.assert_allclose(ctx.home[1], (10, 0))
    np.testing.assert_allclose(ctx.positions(np.array([1])), [(55, 55)])


def test_type_code_and_parameters_are_validated():
    ctx = RobotContext(2, seed=0, type_names=("rover", "beacon", "rock"))
    assert ctx.type_code("Beacon") == 1 and ctx.type_code(2) == 2
    with pytest.raises(TargetError, match="unknown type 'tank'"):
        ctx.type_code("tank")
    with pytest.raises(TargetError, match="unknown type 'rover' \\(known: \\)"):
        RobotContext(1, seed=0).type_code("rover")  # the generic context names no domain
    with pytest.raises(ValueError, match="speed"):
        RobotContext(2, seed=0, speed=-1.0)
    assert RobotContext(3, seed=0, speed=[1, 2, 3]).speed.tolist() == [1, 2, 3]
    with pytest.raises(ValueError, match="reach"):
        RobotContext(2, seed=0, attributes={"reach": [1.0, -1.0]})
    with pytest.raises(ValueError, match="speed is its own keyword"):
        RobotContext(2, seed=0, attributes={"speed": 1.0})


def test_the_generic_context_has_no_domain_columns_or_attributes():
    ctx = RobotContext(3, seed=0)
    assert ctx.type_names == () and ctx.columns == () and ctx.attributes == {}
    assert ctx.frame.extra == {}
    col = FrameColumn("load", "float", 0.5)
    ctx = RobotContext(2, seed=0, columns=(col,), attributes={"grip": [1.0, 2.0]})
    assert ctx.frame.extra["load"].tolist() == [0.5, 0.5]
    assert ctx.attributes["grip"].tolist() == [1.0, 2.0]
    f = make_frame([(0, 0), (1, 1)], columns=(col,), load=[1.0, 2.0])
    ctx.set_frame(f)
    assert ctx.frame.extra["load"].tolist() == [1.0, 2.0]


def with_resolver(ctx: RobotContext, groups: dict[int, list[int]], **kw) -> RobotContext:
    calls = []

    def resolver(c, idx, level, subpath):
        calls.append((level, subpath, idx.tolist()))
        return [np.array(groups.get(int(i), []), dtype=np.int64) for i in idx]

    ctx.hier_resolver = resolver
    ctx.calls = calls  # type: ignore[attr-defined]
    for k, v in kw.items():
        setattr(ctx, k, v)
    return ctx


def test_resolve_hier_selects_and_excludes_self():
    # every agent names the whole team (ids 7, 3, 12, 5)
    ctx = with_resolver(four_agents(), {i: [7, 3, 12, 5] for i in range(4)})
    idx = np.arange(4)
    close = ctx.resolve_hier(idx, 1, "0[*:1[*]]", "closest")
    assert close.ident.tolist() == [3, 7, 7, 12]  # never the asker itself
    assert ctx.calls[0] == (1, "0[*:1[*]]", [0, 1, 2, 3])
    far = ctx.resolve_hier(idx, 1, "1[*]", "farthest")
    assert far.ident.tolist() == [5, 5, 5, 7]
    first = ctx.resolve_hier(idx, 1, "1[*]", "first")
    assert first.ident.tolist() == [3, 7, 7, 7]
    cen = ctx.resolve_hier(idx[:1], 1, "1[*]", "centroid")
    np.testing.assert_allclose(cen.pos[0], ((10 + 0 + 100) / 3, (0 + 30 + 100) / 3))
    assert cen.ident.tolist() == [-1] and cen.valid.all()
    np.testing.assert_allclose(close.pos[0], (10, 0))
    with pytest.raises(TargetError, match="select"):
        ctx.resolve_hier(idx, 0, "1[*]", "random")


def test_resolve_hier_without_members_or_resolver_is_invalid():
    ctx = four_agents()
    assert not ctx.resolve_hier(np.arange(4), 0, "1[*]", "closest").valid.any()
    ctx = with_resolver(four_agents(), {0: [7], 1: [99]})  # self only / an unknown id
    got = ctx.resolve_hier(np.arange(4), 0, "1[*]", "closest")
    assert not got.valid.any() and got.ident.tolist() == [-1] * 4


def test_resolve_hier_uses_injected_lookup_for_distributed_mode():
    ctx = with_resolver(four_agents(), {0: [500, 501]})

    def lookup(ids):
        table = {500: (0.0, 50.0), 501: (0.0, 5.0)}
        pos = np.array([table.get(int(i), (np.nan, np.nan)) for i in ids])
        return pos, np.array([int(i) in table for i in ids])

    ctx.lookup = lookup
    got = ctx.resolve_hier(np.array([0]), 2, "0[*]", "closest")
    assert got.ident.tolist() == [501]
    np.testing.assert_allclose(got.pos, [(0, 5)])


def test_resolver_must_answer_per_agent():
    ctx = four_agents()
    ctx.hier_resolver = lambda c, idx, level, subpath: [np.array([3])]
    with pytest.raises(TargetError, match="1 id lists for 4 agents"):
        ctx.resolve_hier(np.arange(4), 0, "1[*]", "closest")


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 8),
    data=st.data(),
)
def test_resolve_hier_is_batch_invariant(n, data):
    g = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    ids = g.permutation(50)[:n] + 10
    ctx = RobotContext(n, seed=0)
    ctx.set_frame(make_frame(g.uniform(0, 100, (n, 2)), ids=ids))
    groups = {i: list(g.choice(ids, size=g.integers(0, n + 1))) for i in range(n)}
    with_resolver(ctx, groups)
    mode = data.draw(st.sampled_from(["closest", "farthest", "first", "centroid"]))
    full = ctx.resolve_hier(np.arange(n), 1, "1[*]", mode)
    for i in range(n):
        one = ctx.resolve_hier(np.array([i]), 1, "1[*]", mode)
        assert one.ident[0] == full.ident[i] and one.valid[0] == full.valid[i]
        np.testing.assert_array_equal(one.pos[0], full.pos[i])
