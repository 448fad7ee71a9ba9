"""TargetRef: plain-data and short-form round trips, and bad input."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.errors import TargetError
from swarm_agent.targets import TargetRef, TargetValues, ground, hier, param, self_target

_ident = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,10}", fullmatch=True)
_scalar = st.one_of(
    st.booleans(),
    st.integers(-(2**53), 2**53),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=30),
)


@st.composite
def refs(draw: st.DrawFn) -> TargetRef:
    kind = draw(st.sampled_from(("ground", "param", "hier", "self")))
    if kind == "param":
        return param(draw(_ident))
    if kind == "self":
        return self_target()
    if kind == "hier":
        return hier(
            draw(st.integers(0, 32)),
            draw(st.text(min_size=1, max_size=40)),
            draw(st.sampled_from(("closest", "farthest", "first", "centroid"))),
        )
    return ground(draw(_ident), **draw(st.dictionaries(_ident, _scalar, max_size=4)))


@settings(max_examples=200, deadline=None)
@given(refs())
def test_plain_data_round_trip(t: TargetRef) -> None:
    assert TargetRef.from_dict(t.to_dict()) == t


_word = _ident.filter(lambda s: s not in ("true", "false"))
_short_scalar = st.one_of(st.booleans(), st.integers(-(10**9), 10**9), _word)


@settings(max_examples=200, deadline=None)
@given(
    _ident.filter(lambda s: not (len(s) == 1 and s.isupper())),  # "A" is a slot
    st.dictionaries(_ident, _short_scalar, max_size=4),
)
def test_short_form_round_trip(name: str, args: dict[str, Any]) -> None:
    t = ground(name, **args)
    assert TargetRef.parse(str(t)) == t
    assert TargetRef.from_dict(str(t)) == t  # from_dict accepts the short form too


@pytest.mark.parametrize("x", [1.5, -0.25, -0.0, 1e-07, 1e16, 2.5e-3, 123456.789, 1e300])
def test_short_form_round_trips_floats(x: float) -> None:
    """str() writes floats like 1e-07; parse must read them back as floats (bug: strings)."""
    t = ground("Near", r=x)
    back = TargetRef.parse(str(t))
    assert back == t
    assert isinstance(back.arg("r"), float)


def test_parse_short_forms() -> None:
    assert TargetRef.parse("A") == param("A")
    assert TargetRef.parse("self") == self_target()
    assert TargetRef.parse("Home") == ground("Home")
    t = TargetRef.parse("ClosestAgent(type=excavator, n=2, r=1.5, on=true, q='x y')")
    assert t == ground("ClosestAgent", type="excavator", n=2, r=1.5, on=True, q="x y")
    assert t.arg("n") == 2 and t.arg("missing", 7) == 7


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_whatever_parse_accepts_survives_plain_data(text: str) -> None:
    """parse either rejects the text or gives a reference that to_dict/from_dict keep (bug:
    parse accepts empty or duplicate argument keys such as ``F(=1)`` or ``F(k=1, k=2)``)."""
    try:
        t = TargetRef.parse(text)
    except TargetError:
        return
    assert TargetRef.from_dict(t.to_dict()) == t


@pytest.mark.parametrize("text", ["", "a b", "F(x)", "3D", "F(k=1", "F(=1)", "F(k=1, k=2)"])
def test_parse_rejects_bad_short_forms(text: str) -> None:
    with pytest.raises(TargetError):
        TargetRef.parse(text)


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"kind": "warp"}, "kind"),
        ({"kind": "ground", "name": "1x"}, "name"),
        ({"kind": "param", "name": ""}, "name"),
        ({"kind": "hier", "level": 33, "subpath": "0"}, "level"),
        ({"kind": "hier", "level": -1, "subpath": "0"}, "level"),
        ({"kind": "hier", "level": True, "subpath": "0"}, "level"),
        ({"kind": "hier", "subpath": ""}, "subpath"),
        ({"kind": "hier", "subpath": "x" * 257}, "subpath"),
        ({"kind": "hier", "subpath": "0", "select": "random"}, "select"),
    ],
)
def test_constructor_rejects_bad_references(kw: dict[str, Any], needle: str) -> None:
    with pytest.raises(TargetError, match=needle):
        TargetRef(**kw)


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        (3, "map"),
        (None, "map"),
        ({"name": "Home"}, "kind"),
        ({"kind": "orbit"}, "kind"),
        ({"kind": "self", "name": "me"}, "unknown field"),
        ({"kind": "param", "name": "A", "args": {}}, "unknown field"),
        ({"kind": "ground", "name": 5}, "name"),
        ({"kind": "ground", "name": "H", "args": [1]}, "args"),
        ({"kind": "ground", "name": "H", "args": {str(i): i for i in range(17)}}, "args"),
        ({"kind": "ground", "name": "H", "args": {"1k": 1}}, "key"),
        ({"kind": "ground", "name": "H", "args": {"k": [1]}}, "args.k"),
        ({"kind": "ground", "name": "H", "args": {"k": math.nan}}, "finite"),
        ({"kind": "ground", "name": "H", "args": {"k": 2**60}}, "range"),
        ({"kind": "ground", "name": "H", "args": {"k": "x" * 300}}, "256"),
        ({"kind": "hier", "level": "1", "subpath": "0"}, "level"),
        ({"kind": "hier", "level": 0, "subpath": 0}, "string"),
        ("not a target!", "parse"),
    ],
)
def test_from_dict_rejects_bad_documents_naming_where(doc: Any, needle: str) -> None:
    with pytest.raises(TargetError, match=needle) as ei:
        TargetRef.from_dict(doc, "state.bind.target")
    assert str(ei.value).startswith("state.bind.target")


def test_string_form_of_each_kind() -> None:
    assert str(param("A")) == "A"
    assert str(self_target()) == "self"
    assert str(ground("Home")) == "Home"
    assert str(ground("C", b=1, a="x")) == "C(a=x, b=1)"
    assert "subpath=1[*]" in str(hier(1, "1[*]"))


def test_target_values_empty_and_take() -> None:
    e = TargetValues.empty(3)
    assert e.pos.shape == (3, 2) and np.isnan(e.pos).all()
    assert e.ident.tolist() == [-1, -1, -1] and not e.valid.any()
    tv = TargetValues(np.arange(6.0).reshape(3, 2), np.array([4, 5, 6]), np.array([1, 0, 1], bool))
    sub = tv.take(np.array([2, 0]))
    assert sub.pos.tolist() == [[4.0, 5.0], [0.0, 1.0]]
    assert sub.ident.tolist() == [6, 4] and sub.valid.tolist() == [True, True]
