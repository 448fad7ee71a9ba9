"""Hierarchy spec loading and validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller_host.spec import GroupSpec, Mode, SpecError, load_spec, parse_spec

REPO = Path(__file__).resolve().parents[2]
MINING = REPO / "deploy" / "hierarchies" / "mining.toml"
FORAGE = REPO / "deploy" / "hierarchies" / "forage.toml"

GOOD = """
root = "Top"
[controllers.Top]
groups = [ { of = "Team", min = 1, pref = 2, max = 3 },
           { of = "scout", min = 0, pref = 1, max = 1 } ]
[controllers.Team]
groups = [ { of = "worker", min = 1, pref = 2, max = 4 } ]
"""


def test_parse_good_spec() -> None:
    spec = parse_spec(GOOD)
    assert spec.root == "Top"
    top = spec.controllers["Top"]
    assert top.groups[0] == GroupSpec(0, "Team", "controller", 1, 2, 3)
    assert top.groups[1] == GroupSpec(1, "scout", "agent", 0, 1, 1)
    assert spec.agent_types == ("worker", "scout")
    assert spec.controller_order == ("Top", "Team")
    assert top.groups[0].count(Mode.PREF) == 2


def test_mining_spec_shape() -> None:
    spec = load_spec(MINING)
    assert spec.root == "MultiMine"
    assert spec.controller_order == ("MultiMine", "Locating", "Mining", "Defense", "Support")
    assert set(spec.agent_types) == {"infantry", "shield", "excavator", "spotter"}
    mining = spec.controllers["Mining"].groups
    assert (mining[0].of, mining[0].min, mining[0].pref, mining[0].max) == ("Defense", 4, 5, 6)
    assert mining[1].of == "excavator"
    defense = spec.controllers["Defense"].groups
    assert [g.of for g in defense] == ["Support", "infantry"]
    assert [g.of for g in spec.controllers["Support"].groups] == ["infantry", "shield", "spotter"]


def test_forage_spec() -> None:
    spec = load_spec(FORAGE)
    groups = spec.controllers[spec.root].groups
    assert [(g.of, g.min, g.pref, g.max) for g in groups] == [
        ("forager", 1, 2, 4),
        ("scout", 1, 1, 2),
    ]


def _with_group(group: str) -> str:
    return f'root = "A"\n[controllers.A]\ngroups = [ {group} ]\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_with_group('{ of = "x", min = 5, pref = 3, max = 6 }'), "groups[0]: min 5 > pref 3"),
        (_with_group('{ of = "x", min = 1, pref = 3, max = 2 }'), "groups[0]: pref 3 > max 2"),
        (_with_group('{ of = "x", min = 0, pref = 0, max = 0 }'), "groups[0]: max is 0"),
        (_with_group('{ of = "x", min = -1, pref = 0, max = 1 }'), "min must be >= 0"),
        (_with_group('{ of = "x", min = 1.5, pref = 2, max = 3 }'), "min must be an integer"),
        (_with_group('{ of = "x", min = true, pref = 2, max = 3 }'), "min must be an integer"),
        (_with_group('{ of = "x", min = 1, pref = 1 }'), "groups[0]: missing 'max'"),
        (_with_group('{ of = "x", min = 1, pref = 1, max = 1, size = 2 }'), "unknown key 'size'"),
        (_with_group('{ of = "a/b", min = 1, pref = 1, max = 1 }'), "bad type name 'a/b'"),
        ('root = "A"\n[controllers.A]\ngroups = []\n', "controllers.A.groups: must be a non-empty"),
        ('root = "B"\n[controllers.A]\ngroups = [ { of = "x", min = 1, pref = 1, max = 1 } ]\n',
         "root: unknown controller type 'B'"),
        ('root = "A"\nextra = 1\n[controllers.A]\ngroups = []\n', "top level: unknown key 'extra'"),
        ('root = "A"\n[controllers.A]\nsize = 1\ngroups = []\n',
         "controllers.A: unknown key 'size'"),
        ('root = "A"\n', "missing [controllers]"),
        ("root = ", "invalid TOML"),
    ],
)  # fmt: skip
def test_rejects_with_named_entry(text: str, message: str) -> None:
    with pytest.raises(SpecError) as exc:
        parse_spec(text, source="t.toml")
    assert message in str(exc.value)
    assert str(exc.value).startswith("t.toml: ")
    assert "\n" not in str(exc.value)


def test_error_names_the_controller_and_group_index() -> None:
    text = """
root = "Mining"
[controllers.Mining]
groups = [ { of = "excavator", min = 1, pref = 1, max = 1 },
           { of = "x", min = 5, pref = 3, max = 6 } ]
"""
    with pytest.raises(SpecError, match=r"controllers\.Mining\.groups\[1\]: min 5 > pref 3"):
        parse_spec(text)


def test_rejects_cycle_at_depth() -> None:
    text = """
root = "A"
[controllers.A]
groups = [ { of = "B", min = 1, pref = 1, max = 1 } ]
[controllers.B]
groups = [ { of = "C", min = 1, pref = 1, max = 1 } ]
[controllers.C]
groups = [ { of = "A", min = 1, pref = 1, max = 1 }, { of = "x", min = 1, pref = 1, max = 1 } ]
"""
    with pytest.raises(SpecError, match=r"contains itself \(A -> B -> C -> A\)"):
        parse_spec(text)


def test_rejects_self_containment() -> None:
    with pytest.raises(SpecError, match="contains itself"):
        parse_spec(_with_group('{ of = "A", min = 0, pref = 1, max = 1 }'))


def test_rejects_unreachable_controller() -> None:
    text = GOOD + '[controllers.Lonely]\ngroups = [ { of = "x", min = 1, pref = 1, max = 1 } ]\n'
    with pytest.raises(SpecError, match=r"controllers\.Lonely: not reachable from root 'Top'"):
        parse_spec(text)


def test_load_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "nope.toml")


def test_spec_is_frozen() -> None:
    spec = parse_spec(GOOD)
    with pytest.raises(AttributeError):
        spec.root = "Other"  # type: ignore[misc]
