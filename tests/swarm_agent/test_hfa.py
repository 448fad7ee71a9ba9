"""HFA documents: exact msgpack/JSON round-trips of random valid HFAs, and hostile input."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import replace
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_agent.errors import HFAError
from swarm_agent.hfa import (
    DONE,
    FAILED,
    HFA,
    MAX_STATES,
    SCHEMA,
    SCHEMA_VERSION,
    FeatureSpec,
    Sample,
    StateSpec,
)
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import TargetRef, ground, hier, param, self_target
from swarm_agent.training import fit_hfa

# -- strategies ------------------------------------------------------------------------------

_ident = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True)
_finite = st.floats(allow_nan=False, allow_infinity=False)
# Within +-2**53: a larger int is "valid" today but cannot be msgpacked (see the test below).
_int = st.integers(-(2**53), 2**53)
_scalar = st.one_of(st.booleans(), _int, _finite, st.text(max_size=20))


@st.composite
def _target(draw: st.DrawFn, slots: tuple[str, ...]) -> TargetRef:
    kinds = ["ground", "hier", "self"] + (["param"] if slots else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "param":
        return param(draw(st.sampled_from(slots)))
    if kind == "self":
        return self_target()
    if kind == "hier":
        return hier(
            draw(st.integers(0, 32)),
            draw(st.text(min_size=1, max_size=12)),
            draw(st.sampled_from(("closest", "farthest", "first", "centroid"))),
        )
    args = draw(st.dictionaries(_ident, _scalar, max_size=3))
    return ground(draw(_ident), **args)


def _binds(draw: st.DrawFn, slots: tuple[str, ...]) -> tuple[tuple[str, TargetRef], ...]:
    keys = draw(st.lists(_ident, unique=True, max_size=3))
    return tuple((k, draw(_target(slots))) for k in sorted(keys))


def _args(draw: st.DrawFn) -> tuple[tuple[str, Any], ...]:
    d = draw(
        st.dictionaries(
            _ident,
            st.one_of(_scalar, st.lists(_scalar, max_size=4).map(tuple)),
            max_size=3,
        )
    )
    return tuple(sorted(d.items()))


_FEATURE_NAMES = ("X", "Dist", "Sees", "@done", "@failed", "@counter", "@time")
_BEHAVIORS = ("Move", "Push", "Idle", "Child", DONE, FAILED)


@st.composite
def hfas(draw: st.DrawFn, *, fitted: bool | None = None) -> HFA:
    """Random valid HFAs: every TargetRef kind, all feature kinds, samples and fitted models."""
    slots = tuple(draw(st.lists(st.sampled_from("ABCD"), unique=True, max_size=3)))
    n_states = draw(st.integers(1, 6))
    states = [StateSpec("start", draw(st.sampled_from(("", "Idle"))))]
    for i in range(1, n_states):
        states.append(
            StateSpec(
                f"s{i}",
                draw(st.sampled_from(_BEHAVIORS)),
                bind=_binds(draw, slots),
                args=_args(draw),
            )
        )
    n_feat = draw(st.integers(0, 4))
    feats = tuple(
        FeatureSpec(
            f"f{j}",
            draw(st.sampled_from(_FEATURE_NAMES)),
            FeatureKind(draw(st.integers(0, 2))),
            bind=_binds(draw, slots),
            args=_args(draw),
        )
        for j in range(n_feat)
    )
    fit = draw(st.booleans()) if fitted is None else fitted
    # Fitting huge spans is its own test (test_training); here values only need to serialize.
    xs = st.floats(-1e9, 1e9) if fit else _finite
    src = [i for i, s in enumerate(states) if not s.is_flag]
    samples = []
    for _ in range(draw(st.integers(0, 15))):
        s = draw(st.sampled_from(src))
        nxt = draw(st.integers(0 if s == 0 else 1, n_states - 1)) if n_states > 1 else 0
        x = tuple(draw(st.lists(xs, min_size=n_feat, max_size=n_feat)))
        samples.append(Sample(s, nxt, x, draw(st.booleans())))
    h = HFA(
        name=draw(_ident.filter(lambda n: n not in _BEHAVIORS)),
        states=tuple(states),
        features=feats,
        params=slots,
        agent_type=draw(st.sampled_from(("*", "forager", "scout"))),
        samples=tuple(samples),
        learner=draw(st.sampled_from(("tree", "knn"))),
        doc=draw(st.text(max_size=40)),
    )
    return fit_hfa(h) if fit else h


_SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- round trips -----------------------------------------------------------------------------


@_SETTINGS
@given(hfas())
def test_dict_round_trip_is_exact(h: HFA) -> None:
    assert HFA.from_dict(h.to_dict()) == h


@_SETTINGS
@given(hfas())
def test_msgpack_round_trip_is_exact(h: HFA) -> None:
    data = h.to_msgpack()
    assert isinstance(data, bytes)
    back = HFA.from_msgpack(data)
    assert back == h
    assert back.to_msgpack() == data


@_SETTINGS
@given(hfas())
def test_json_round_trip_is_exact(h: HFA) -> None:
    text = h.to_json()
    back = HFA.from_json(text)
    assert back == h
    assert back.to_json() == text
    assert HFA.from_json(h.to_json(indent=2)) == h


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hfas(fitted=True))
def test_fitted_models_survive_round_trip_and_fit_the_shape(h: HFA) -> None:
    assert len(h.models) == len(h.states)
    for i, m in enumerate(h.models):
        has = any(s.state == i for s in h.samples) and not h.states[i].is_flag
        assert (m is not None) == has
    assert HFA.from_msgpack(h.to_msgpack()).models == h.models


def test_schema_and_version_are_in_every_document() -> None:
    h = HFA("T", states=(StateSpec("start"), StateSpec("go", "Move")))
    d = h.to_dict()
    assert d["schema"] == SCHEMA == "hitab-swarm/hfa"
    assert d["v"] == SCHEMA_VERSION == 1
    assert json.loads(h.to_json())["v"] == 1
    assert msgpack.unpackb(h.to_msgpack())["schema"] == SCHEMA


def test_huge_integer_argument_is_rejected_or_serializable() -> None:
    """A JSON document with an int beyond 64 bits is accepted but cannot be msgpacked (bug:
    ``hfa._scalar`` does not cap ints, unlike ``targets._check_scalar``)."""
    d = HFA("T", states=(StateSpec("start"), StateSpec("go", "Push"))).to_dict()
    d["states"][1]["args"] = {"dv": 2**70}
    try:
        h = HFA.from_json(json.dumps(d))
    except HFAError as e:
        assert "dv" in str(e)  # rejected with the field named: fine
        return
    # Decoded with msgpack directly so this test does not depend on HFA.from_msgpack.
    assert HFA.from_dict(msgpack.unpackb(h.to_msgpack())) == h


# -- hostile and invalid documents -----------------------------------------------------------


def _good() -> dict[str, Any]:
    h = HFA(
        "T",
        params=("A",),
        states=(
            StateSpec("start"),
            StateSpec("go", "Move", bind=(("target", param("A")),)),
            StateSpec("done", DONE),
        ),
        features=(FeatureSpec("d", "Dist", FeatureKind.CONTINUOUS, (("target", param("A")),)),),
        samples=(Sample(0, 1, (5.0,), False), Sample(1, 1, (5.0,), True), Sample(1, 2, (0.5,))),
    )
    return fit_hfa(h).to_dict()


def _bad(mutate) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    d = copy.deepcopy(_good())
    mutate(d)
    return d


def _set(path: list[Any], value: Any):  # type: ignore[no-untyped-def]
    def f(d: Any) -> None:
        for p in path[:-1]:
            d = d[p]
        d[path[-1]] = value

    return f


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        (_bad(_set(["schema"], "other/hfa")), "schema"),
        (_bad(_set(["v"], 2)), "version"),
        (_bad(lambda d: d.pop("v")), "version"),
        (_bad(_set(["colour"], "red")), "colour"),
        (_bad(_set(["states", 1, "colour"], "red")), "colour"),
        (_bad(_set(["features", 0, "colour"], "red")), "colour"),
        (_bad(_set(["samples", 0, 1], 7)), "samples[0].next"),
        (_bad(_set(["samples", 0, 0], -1)), "samples[0].state"),
        (_bad(_set(["samples", 0, 0], True)), "samples[0].state"),
        (_bad(lambda d: d["samples"].append([2, 1, [1.0], False])), "flag state"),
        (_bad(lambda d: d["samples"].append([1, 0, [1.0], False])), "into Start"),
        (_bad(_set(["samples", 0, 2, 0], math.nan)), "samples[0].x[0]"),
        (_bad(_set(["samples", 0, 2, 0], math.inf)), "samples[0].x[0]"),
        (_bad(_set(["samples", 0, 2], [1.0, 2.0])), "samples[0].x"),
        (_bad(_set(["samples", 0, 3], "yes")), "samples[0].default"),
        (
            _bad(
                lambda d: d["states"].extend(
                    {"name": f"x{i}", "behavior": "Move"} for i in range(MAX_STATES)
                )
            ),
            "states",
        ),
        (_bad(lambda d: d["models"].pop()), "models"),
        (_bad(_set(["models", 1, "n_classes"], 5)), "models[1]"),
        (_bad(_set(["models", 1, "n_features"], 3)), "models[1]"),
        (_bad(_set(["models", 1, "kind"], "svm")), "models[1]"),
        (_bad(_set(["models", 1, "proba", 0, 0], math.nan)), "models[1]"),
        (_bad(_set(["states", 0, "name"], "begin")), "Start"),
        (_bad(_set(["states", 1, "name"], "start")), "duplicate"),
        (_bad(_set(["states", 1, "behavior"], "T")), "itself"),
        (_bad(_set(["states", 1, "bind", "target"], {"kind": "param", "name": "Z"})), "slot Z"),
        (_bad(_set(["states", 1, "bind", "target"], {"kind": "warp"})), "kind"),
        (_bad(_set(["features", 0, "kind"], 3)), "kind"),
        (_bad(_set(["features", 0, "name"], "@weather")), "@weather"),
        (_bad(_set(["name"], "no spaces allowed")), "name"),
        (_bad(_set(["learner"], "svm")), "learner"),
        (_bad(_set(["doc"], 5)), "doc"),
        (_bad(_set(["states"], "start")), "states"),
        ([1, 2, 3], "map"),
        ("hfa", "map"),
    ],
)
def test_invalid_documents_raise_hfa_error_naming_the_problem(doc: Any, needle: str) -> None:
    with pytest.raises(HFAError, match=None) as ei:
        HFA.from_dict(doc)
    assert needle in str(ei.value)


def test_good_document_is_accepted() -> None:
    """The hostile cases above are mutations of this valid document."""
    h = HFA.from_dict(_good())
    assert h.to_dict() == _good()


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\xc1",  # never used in msgpack
        b"\x92\x01",  # truncated array
        b"\xde\xff\xff",  # map header with no entries
        b"\xd4\x01\x02",  # an extension type
        msgpack.packb(3),
        msgpack.packb({1: 2}),  # non-string key
        bytes(range(256)),
        b"\x91" * 100_000,  # deeply nested arrays
    ],
)
def test_garbage_msgpack_raises_hfa_error(data: bytes) -> None:
    with pytest.raises(HFAError):
        HFA.from_msgpack(data)


@pytest.mark.parametrize(
    "text",
    ["", "{", "nan", "[" * 100_000 + "]" * 100_000, '{"a": ' * 50_000 + "1" + "}" * 50_000],
)
def test_garbage_and_deeply_nested_json_raise_hfa_error(text: str) -> None:
    with pytest.raises(HFAError):
        HFA.from_json(text)


def test_nested_json_inside_a_valid_document_is_rejected() -> None:
    d = _good()
    deep: Any = 1
    for _ in range(200):
        deep = [deep]
    d["states"][1]["args"] = {"k": deep}
    with pytest.raises(HFAError, match="args"):
        HFA.from_json(json.dumps(d))


_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(),
    st.text(max_size=5),
    st.binary(max_size=5),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


def _paths(v: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(v, dict):
        for k, x in v.items():
            out += _paths(x, (*prefix, k))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            out += _paths(x, (*prefix, i))
    return out


_GOOD = _good()
_GOOD_PATHS = _paths(_GOOD)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(_GOOD_PATHS), _junk)
def test_any_mutation_raises_hfa_error_or_gives_a_valid_hfa(
    path: tuple[Any, ...], junk: Any
) -> None:
    """Replacing any value of a good document with junk never raises anything but HFAError."""
    d = copy.deepcopy(_GOOD)
    _set(list(path), junk)(d)
    try:
        h = HFA.from_dict(d)
    except HFAError:
        return
    # If accepted, it must still round-trip.
    assert HFA.from_dict(h.to_dict()) == h


def test_sample_validation_in_the_constructor() -> None:
    states = (StateSpec("start"), StateSpec("go", "Move"), StateSpec("done", DONE))
    with pytest.raises(HFAError, match="flag state"):
        HFA("T", states=states, samples=(Sample(2, 1, ()),))
    with pytest.raises(HFAError, match="into Start"):
        HFA("T", states=states, samples=(Sample(1, 0, ()),))
    with pytest.raises(HFAError, match="does not fit"):
        HFA("T", states=states, samples=(Sample(1, 3, ()),))
    h = HFA("T", states=states, samples=(Sample(0, 0, ()),))  # Start -> Start is allowed
    assert replace(h, samples=()).samples == ()
