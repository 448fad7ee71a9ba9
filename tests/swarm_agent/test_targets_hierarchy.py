"""Targets with hierarchy context: subpath grammar and resolution on the mining hierarchy."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.targets.hierarchy import (
    HierarchyError,
    HierarchyView,
    Item,
    Subpath,
    SubpathError,
    format_subpath,
    parse_subpath,
    resolve,
    resolve_all,
)

MINING = Path(__file__).resolve().parents[2] / "deploy" / "hierarchies" / "mining.toml"


# ----------------------------------------------------------------------------- grammar


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1[*]", Subpath((Item(1, None),))),
        ("0[*:1[*]]", Subpath((Item(0, None, Subpath((Item(1, None),))),))),
        ("0[2],1[*]", Subpath((Item(0, 2), Item(1, None)))),
        ("*[0]", Subpath((Item(None, 0),))),
        ("12[345:*[*:0[1]],2[0]]",
         Subpath((Item(12, 345, Subpath((Item(None, None, Subpath((Item(0, 1),))),
                                         Item(2, 0)))),))),
    ],
)  # fmt: skip
def test_parse_examples(text: str, expected: Subpath) -> None:
    assert parse_subpath(text) == expected
    assert format_subpath(expected) == text


def test_format_is_canonical() -> None:
    assert format_subpath(parse_subpath("007[01]")) == "7[1]"


@pytest.mark.parametrize(
    ("text", "message", "position"),
    [
        ("1[*,", "expected ']'", 3),
        ("0[*:1", "expected '['", 5),
        ("", "expected group number or '*'", 0),
        ("1[]", "expected member number or '*'", 2),
        ("0[*]:1[*]]", "expected ',' or end of subpath", 4),  # the paper's misprint
        ("1[*],", "expected group number or '*'", 5),
        (" 1[*]", "expected group number or '*'", 0),
        ("1[*] ", "expected ',' or end of subpath", 4),
        ("-1[*]", "expected group number or '*'", 0),
        ("1234567890[*]", "index longer than 9 digits", 0),
        ("1[\u0663]", "expected member number or '*'", 2),  # a non-ASCII digit
    ],
)
def test_errors_carry_position_and_caret(text: str, message: str, position: int) -> None:
    with pytest.raises(SubpathError) as exc:
        parse_subpath(text)
    assert exc.value.position == position
    first, shown, caret = str(exc.value).split("\n")
    assert first == f"{message} at position {position}"
    assert shown == text
    assert caret == " " * position + "^"


def test_nesting_is_bounded() -> None:
    deep = "0[0:" * 40 + "0[0]" + "]" * 40
    with pytest.raises(SubpathError, match="nested deeper"):
        parse_subpath(deep)


indices = st.one_of(st.none(), st.integers(0, 10**9 - 1))


def subpaths(depth: int = 3) -> st.SearchStrategy[Subpath]:
    if depth == 0:
        items = st.builds(Item, indices, indices, st.none())
    else:
        items = st.builds(Item, indices, indices, st.one_of(st.none(), subpaths(depth - 1)))
    return st.builds(Subpath, st.lists(items, min_size=1, max_size=3).map(tuple))


@settings(max_examples=200, deadline=None)
@given(subpaths())
def test_format_parse_round_trip(sp: Subpath) -> None:
    text = format_subpath(sp)
    assert parse_subpath(text) == sp
    assert format_subpath(parse_subpath(text)) == text


# ----------------------------------------------------------------------------- resolution


@pytest.fixture(scope="module")
def node() -> dict[str, Any]:
    from controller_host.scaler import assign, scale
    from controller_host.spec import load_spec

    counts = {"infantry": 16, "shield": 10, "excavator": 2, "spotter": 14}  # two teams
    ids = {t: [f"{t}-{i}" for i in range(n)] for t, n in counts.items()}
    return assign(scale(load_spec(MINING), counts), ids).to_dict()["root"]


@pytest.fixture(scope="module")
def view(node: dict[str, Any]) -> HierarchyView:
    return HierarchyView(node)


def mining_of(view: HierarchyView, team: int) -> str:
    (mining,) = view.members(view.members(view.root_id, 0)[team], 0)
    return mining


def test_support_agent_finds_its_formation_leader(view: HierarchyView) -> None:
    defense = view.members(mining_of(view, 1), 0)[2]
    (support,) = view.members(defense, 0)
    (leader,) = view.members(defense, 1)
    for group in range(3):  # infantry, shield and spotter under Support alike
        for agent in view.members(support, group):
            assert resolve(view, agent, 1, "1[*]") == (leader,)


def test_formation_leader_finds_its_excavator(view: HierarchyView) -> None:
    for team in range(2):
        mining = mining_of(view, team)
        (excavator,) = view.members(mining, 1)
        for defense in view.members(mining, 0):
            (leader,) = view.members(defense, 1)
            assert resolve(view, leader, 1, "1[*]") == (excavator,)


def test_formation_leader_finds_its_peers(view: HierarchyView) -> None:
    mining = mining_of(view, 0)
    leaders = [view.members(d, 1)[0] for d in view.members(mining, 0)]
    assert len(leaders) == 4
    for me in leaders:
        assert resolve(view, me, 1, "0[*:1[*]]") == tuple(x for x in leaders if x != me)
    # The paper prints level 0 here; under its own definition that is the leader's Defense,
    # whose group 0 is Support, so it names the Support's shields instead of peers.
    defense = view.position(leaders[0])[0]  # type: ignore[index]
    (support,) = view.members(defense, 0)
    assert resolve(view, leaders[0], 0, "0[*:1[*]]") == view.members(support, 1)


def test_controller_without_nested_subpath_is_itself(view: HierarchyView) -> None:
    mining = mining_of(view, 0)
    defenses = view.members(mining, 0)
    (leader,) = view.members(defenses[0], 1)
    assert resolve(view, leader, 1, "0[*]") == defenses  # controllers stand for themselves
    assert resolve(view, leader, 1, "0[1],1[*]") == (defenses[1], *view.members(mining, 1))


def test_controllers_have_targets_too(view: HierarchyView) -> None:
    mining = mining_of(view, 0)
    defenses = view.members(mining, 0)
    assert resolve(view, defenses[0], 0, "0[*]") == defenses[1:]  # peers, not itself
    locating = view.position(mining)[0]  # type: ignore[index]
    assert resolve(view, mining, 0, "1[*]") == view.members(locating, 1)  # Locating spotters
    assert resolve(view, view.root_id, 0, "0[*]") == ()  # nothing above the root


def test_edges(view: HierarchyView) -> None:
    mining = mining_of(view, 0)
    (leader,) = view.members(view.members(mining, 0)[0], 1)
    assert resolve(view, leader, 1, "7[*]") == ()  # no such group: nobody, not an error
    assert resolve(view, leader, 1, "0[99]") == ()
    assert resolve(view, leader, 1, "1[*:0[*]]") == ()  # agents have nothing below them
    assert resolve(view, leader, 9, "*[*]") == ()  # past the top
    assert resolve(view, leader, 3, "0[*]") == view.members(view.root_id, 0)  # under the root
    assert resolve(view, leader, 4, "0[*]") == ()  # Defense, Mining, Locating, MultiMine, none
    with pytest.raises(KeyError, match="nobody"):
        resolve(view, "nobody", 0, "0[*]")
    with pytest.raises(ValueError, match="level"):
        resolve(view, leader, -1, "0[*]")


def test_wildcard_group_order_is_deterministic(view: HierarchyView) -> None:
    defense = view.members(mining_of(view, 0), 0)[0]
    (support,) = view.members(defense, 0)
    agent = view.members(support, 0)[0]
    expected = (*view.members(support, 1), *view.members(support, 2))  # groups in order
    assert resolve(view, agent, 0, "*[*]") == expected
    assert resolve(view, agent, 0, "2[*],*[*]") == (*view.members(support, 2),
                                                    *view.members(support, 1))  # fmt: skip


@pytest.mark.parametrize(
    ("level", "text"),
    [(0, "*[*]"), (1, "1[*]"), (1, "0[*:1[*]]"), (2, "0[*:*[*:*[*]]]"), (3, "*[0]"), (0, "0[*]")],
)
def test_resolve_all_matches_resolve(view: HierarchyView, level: int, text: str) -> None:
    every = resolve_all(view, level, text)
    assert set(every) == {*view.agents, *view.controllers}
    for member, targets in every.items():
        assert targets == resolve(view, member, level, text)
    assert resolve_all(view, level, parse_subpath(text)) is every  # cached on the view


def test_view_indexes_everyone(view: HierarchyView, node: dict[str, Any]) -> None:
    assert len(view.agents) == 16 + 10 + 2 + 14
    assert view.controllers[0] == "MultiMine@0"
    assert len(view.controllers) == 1 + 2 * (1 + 1 + 4 + 4)
    assert view.controller_type("Mining@0/0/0/0/0") == "Mining"


def _broken(node: dict[str, Any], how: str) -> dict[str, Any]:
    d = copy.deepcopy(node)
    loc = d["groups"][0]["members"][0]
    if how == "path":
        loc["path"] = "0/0/5"
    elif how == "dup":
        loc["groups"][1]["members"][0] = loc["groups"][1]["members"][1]
    elif how == "kind":
        loc["groups"][1]["kind"] = "robot"
    elif how == "count":
        loc["groups"][1]["members"] = []
    elif how == "id":
        loc["groups"][1]["members"][0] = 7
    elif how == "type":
        d["type"] = "Multi@Mine"
    return d


@pytest.mark.parametrize("how", ["path", "dup", "kind", "count", "id", "type"])
def test_view_rejects_malformed(node: dict[str, Any], how: str) -> None:
    with pytest.raises(HierarchyError):
        HierarchyView(_broken(node, how))


def test_agent_side_does_not_import_the_host() -> None:
    code = (
        "import sys, swarm_agent.targets.hierarchy; "
        "sys.exit(any(m.split('.')[0] in ('controller_host', 'sim_bridge') for m in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
