"""Wire messages: exact round trips, strict rejects with named fields, fuzzed decoders."""

from __future__ import annotations

import argparse
import logging
import math
import threading
from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.wire import keys
from swarm_agent.wire.codec import PROTOCOL_VERSION, DecodeError, EncodeError, RejectCounter
from swarm_agent.wire.messages import (
    HOST_OPS,
    MAX_SEQ,
    MAX_TICK,
    MESSAGE_TYPES,
    TRAIN_OPS,
    Action,
    Actuate,
    AgentState,
    Clock,
    Command,
    ControllerState,
    HierarchySnapshot,
    HostRequest,
    HostTick,
    LibraryEntry,
    Message,
    Role,
    Sensors,
    Snapshot,
    TrainEvent,
    TrainReply,
    TrainRequest,
    canonical_hash,
    decode_or_count,
)
from swarm_agent.wire.session import (
    FifoInbox,
    LatestMap,
    LatestSlot,
    ZenohOptions,
)
from swarm_cli.zenoh_args import add_zenoh_args, options_from_args

# --- strategies ---

ids = st.from_regex(keys.ID_RE, fullmatch=True).filter(lambda s: s not in (".", ".."))
types = st.from_regex(keys.TYPE_RE, fullmatch=True)
cids = st.from_regex(keys.CONTROLLER_ID_RE, fullmatch=True)
ctypes = st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,10}", fullmatch=True)
names = st.text(min_size=1, max_size=20)
fin = st.floats(allow_nan=False, allow_infinity=False)
# world coordinates, velocities, angles: |v| <= MAX_COORD (docs/protocol.md, "Ranges")
coord = st.floats(-1e9, 1e9, allow_nan=False)
nonneg = st.floats(min_value=0.0, max_value=1e9, allow_nan=False)
tss = st.floats(min_value=0.0, max_value=1e11, allow_nan=False)
reals = st.floats(-1e15, 1e15, allow_nan=False)
ticks = st.integers(0, MAX_TICK)
stacks = st.lists(st.text(min_size=1, max_size=12), max_size=16).map(tuple)
features = st.dictionaries(names, fin, max_size=8)
flags = st.dictionaries(names, st.booleans(), max_size=8)
vec3 = st.tuples(coord, coord, coord)
vec2 = st.tuples(coord, coord)
scalars = st.one_of(st.text(max_size=20), st.integers(-(2**31), 2**31 - 1), st.booleans(), fin)
free = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), 2**64 - 1),
        fin,
        st.text(max_size=10),
        st.binary(max_size=10),
    ),
    lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(names, kids, max_size=4)),
    max_leaves=20,
)
free_maps = st.dictionaries(names, free, max_size=5)
status = st.one_of(
    st.sampled_from(["ok", "idle", "safe", "training", "failed"]),
    st.builds(lambda b, d: f"{b}:{d}", st.sampled_from(["safe", "failed"]), ids),
)


def _node(depth: int) -> st.SearchStrategy[dict[str, Any]]:
    agent_group = st.fixed_dictionaries(
        {
            "index": st.integers(0, 5),
            "of": types,
            "kind": st.just("agent"),
            "min": st.just(0),
            "pref": st.integers(0, 4),
            "max": st.one_of(st.none(), st.integers(0, 9)),
            "members": st.lists(ids, max_size=3),
        }
    )
    groups = [agent_group]
    if depth > 0:
        groups.append(
            st.fixed_dictionaries(
                {
                    "index": st.integers(0, 5),
                    "of": ctypes,
                    "kind": st.just("controller"),
                    "min": st.just(0),
                    "pref": st.integers(0, 4),
                    "max": st.none(),
                    "members": st.lists(_node(depth - 1), max_size=2),
                }
            )
        )
    return st.fixed_dictionaries(
        {
            "type": ctypes,
            "path": st.from_regex(r"[0-9/]{0,8}", fullmatch=True),
            "groups": st.lists(st.one_of(*groups), max_size=3),
        }
    )


def _unique_members(node: dict[str, Any]) -> dict[str, Any]:
    """Rename agent members a0, a1, ... (a snapshot places each agent once)."""
    n = [0]

    def walk(x: dict[str, Any]) -> dict[str, Any]:
        groups = []
        for g in x["groups"]:
            if g["kind"] == "agent":
                mem = []
                for _ in g["members"]:
                    mem.append(f"a{n[0]}")
                    n[0] += 1
            else:
                mem = [walk(m) for m in g["members"]]
            groups.append({**g, "members": mem})
        return {**x, "groups": groups}

    return walk(node)


action_names = st.from_regex(r"\A[a-z][a-z0-9_]{0,31}\Z")
actions = st.one_of(
    st.builds(Action, st.sampled_from(["none", "mine"])),
    st.builds(Action, st.sampled_from(["attack", "shield", "attach", "follow"]), ids),
    st.builds(Action, action_names.filter(lambda k: k != "none")),  # any domain's names
    st.builds(Action, action_names.filter(lambda k: k != "none"), ids),
)
percepts = st.tuples(types, ids, coord, coord, nonneg)
deposits = st.tuples(ids, coord, coord, nonneg)


@st.composite
def snapshots(draw: st.DrawFn) -> Snapshot:
    n = draw(st.integers(0, 6))
    col = lambda s: st.lists(s, min_size=n, max_size=n).map(tuple)  # noqa: E731
    return Snapshot(
        draw(ticks),
        draw(nonneg),
        draw(col(ids)),
        draw(col(types)),
        draw(col(coord)),
        draw(col(coord)),
        draw(col(coord)),
        draw(col(reals)),
        draw(st.lists(deposits, max_size=3).map(tuple)),
        draw(col(nonneg)),
        draw(col(st.integers(-1, 8))),
        draw(col(st.booleans())),
        draw(st.lists(nonneg, max_size=4).map(tuple)),
        draw(nonneg),
    )


MESSAGES: dict[type[Message], st.SearchStrategy[Any]] = {
    AgentState: st.builds(
        AgentState,
        ids,
        types,
        ticks,
        tss,
        stacks,
        flags,
        features,
        vec3,
        st.integers(-1, 2**40),
        status,
        st.integers(0, 2**31 - 1),
        st.one_of(st.just(""), cids, st.just("trainer:s1")),
    ),
    Command: st.builds(
        Command,
        st.integers(0, MAX_SEQ),
        ids,
        st.dictionaries(ids, st.dictionaries(names, scalars, max_size=4), max_size=4),
        st.one_of(cids, st.just("host")),
        tss,
        st.one_of(st.none(), st.floats(min_value=1e-3, max_value=3600.0)),
    ),
    Role: st.builds(
        Role,
        ids,
        types,
        st.integers(0, 2**40),
        st.from_regex(r"[0-9/]{0,8}", fullmatch=True),
        st.integers(-1, 99),
        st.integers(-1, 99),
        st.one_of(st.just(""), cids),
    ),
    HierarchySnapshot: st.builds(
        HierarchySnapshot,
        st.integers(0, 2**40),
        st.one_of(st.none(), _node(2).map(_unique_members)),
        st.dictionaries(types, st.integers(0, 10**6), max_size=4),
        st.dictionaries(types, st.integers(0, 10**6), max_size=4),
    ),
    LibraryEntry: st.builds(
        LibraryEntry.create,
        ids,
        st.integers(1, 2**31 - 1),
        st.sampled_from(["hfa", "joint"]),
        free_maps,
    ),
    ControllerState: st.builds(ControllerState, cids, ctypes, ticks, tss, stacks, features, flags),
    Sensors: st.builds(
        Sensors,
        ids,
        types,
        ticks,
        vec3,
        vec2,
        reals,
        nonneg,
        st.booleans(),
        st.lists(percepts, max_size=5).map(tuple),
        st.dictionaries(names, reals, max_size=8),
    ),
    Actuate: st.builds(Actuate, ids, ticks, vec2, actions),
    Clock: st.builds(
        Clock,
        ticks,
        tss,
        st.sampled_from(["realtime", "lockstep"]),
        st.floats(min_value=1e-6, max_value=10.0),
    ),
    Snapshot: snapshots(),
    TrainRequest: st.builds(TrainRequest, ids, st.sampled_from(TRAIN_OPS), free_maps),
    HostRequest: st.builds(HostRequest, st.sampled_from(HOST_OPS), free_maps),
    TrainReply: st.builds(TrainReply, st.booleans(), st.text(max_size=30), free_maps),
    TrainEvent: st.builds(TrainEvent, ids, st.integers(0, 2**40), ids, tss, free_maps),
    HostTick: st.builds(
        HostTick, ticks, tss, st.dictionaries(ids, st.integers(0, 2**40), max_size=5)
    ),
}
any_message = st.one_of(*MESSAGES.values())
msgpackable = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), 2**64 - 1),
        st.floats(),
        st.text(max_size=8),
        st.binary(max_size=8),
    ),
    lambda kids: st.one_of(
        st.lists(kids, max_size=5), st.dictionaries(st.text(max_size=8), kids, max_size=5)
    ),
    max_leaves=30,
)


def test_every_message_type_has_a_strategy() -> None:
    assert set(MESSAGES) == set(MESSAGE_TYPES)


# --- round trips ---


@settings(max_examples=200, deadline=None)
@given(msg=any_message)
def test_every_message_round_trips_exactly(msg: Message) -> None:
    data = msg.to_wire()
    back = type(msg).from_wire(data)
    assert back == msg
    # once decoded, the encoding is a fixed point (input dict order may differ before)
    again = back.to_wire()
    assert type(msg).from_wire(again).to_wire() == again


@settings(max_examples=50, deadline=None)
@given(doc=free_maps)
def test_canonical_hash_ignores_key_order(doc: dict[str, Any]) -> None:
    reordered = dict(reversed(list(doc.items())))
    assert canonical_hash(reordered) == canonical_hash(doc)
    assert LibraryEntry.create("b", 1, "hfa", doc).sha256 == canonical_hash(doc)


# --- fuzz: nothing but DecodeError ---


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=256))
def test_random_bytes_only_raise_decode_error(data: bytes) -> None:
    for cls in MESSAGE_TYPES:
        with pytest.raises(DecodeError):
            cls.from_wire(data)


@settings(max_examples=200, deadline=None)
@given(obj=msgpackable, tag=st.sampled_from([c.TAG for c in MESSAGE_TYPES]))
def test_random_msgpack_objects_only_raise_decode_error(obj: Any, tag: str) -> None:
    wrapped = {"v": PROTOCOL_VERSION, "t": tag, **obj} if isinstance(obj, dict) else obj
    for payload in (msgpack.packb(obj), msgpack.packb(wrapped)):
        for cls in MESSAGE_TYPES:
            try:
                cls.from_wire(payload)
            except DecodeError:
                pass


@settings(max_examples=300, deadline=None)
@given(msg=any_message, junk=msgpackable, data=st.data())
def test_mutated_valid_messages_only_raise_decode_error(msg: Message, junk: Any, data: Any) -> None:
    m = {"v": PROTOCOL_VERSION, "t": msg.TAG, **msg.to_map()}
    name = data.draw(st.sampled_from(sorted(m)))
    if data.draw(st.booleans()):
        del m[name]
    else:
        m[name] = junk
    try:
        back = type(msg).from_wire(msgpack.packb(m))
    except DecodeError as exc:
        assert exc.field  # every reject names where
    else:
        assert isinstance(back, type(msg))


# --- specific rejects ---


def _state_map(**changes: Any) -> dict[str, Any]:
    m = {"v": 1, "t": "state", **AgentState("a1", "archer", 3, 0.5).to_map()}
    m.update(changes)
    return m


@pytest.mark.parametrize(
    "changes, field, reason",
    [
        ({"pose": [0.0, 0.0, math.nan]}, "state.pose[2]", "invalid"),
        ({"pose": [0.0, 0.0]}, "state.pose", "invalid"),
        ({"tick": -1}, "state.tick", "invalid"),
        ({"tick": True}, "state.tick", "invalid"),
        ({"tick": 2**63 - 1}, "state.tick", "invalid"),  # above MAX_TICK (issue 16)
        ({"tick": MAX_TICK + 1}, "state.tick", "invalid"),
        ({"id": "a/b"}, "state.id", "invalid"),
        ({"type": "Archer"}, "state.type", "invalid"),
        ({"stack": ["x"] * 17}, "state.stack", "invalid"),
        ({"features": {"f": "1"}}, "state.features['f']", "invalid"),
        ({"status": "panic"}, "state.status", "invalid"),
        ({"surprise": 1}, "state.surprise", "unknown_field"),
        ({"v": 2}, "state.v", "version"),
        ({"t": "cmd"}, "state.t", "tag"),
    ],
)
def test_state_rejects_name_the_field(changes: dict[str, Any], field: str, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        AgentState.from_wire(msgpack.packb(_state_map(**changes)))
    assert info.value.field == field
    assert info.value.reason == reason
    assert str(info.value).startswith(f"{field}: ")


def test_missing_field_and_extension_fields() -> None:
    m = _state_map()
    del m["pose"]
    with pytest.raises(DecodeError, match=r"state\.pose: missing field"):
        AgentState.from_wire(msgpack.packb(m))
    assert AgentState.from_wire(msgpack.packb(_state_map(x_battery=0.7))).id == "a1"


def test_oversized_payload_is_rejected_before_decoding() -> None:
    with pytest.raises(DecodeError) as info:
        Clock.from_wire(b"\x00" * (Clock.LIMITS.max_bytes + 1))
    assert info.value.reason == "too_large"


def test_msgpack_limits_apply_per_type() -> None:
    m = {
        "v": 1,
        "t": "actuate",
        "id": "r",
        "tick": 0,
        "vel": [0.0] * 50,
        "action": {"kind": "none"},
    }
    with pytest.raises(DecodeError, match="not a valid msgpack"):
        Actuate.from_wire(msgpack.packb(m))


def test_library_hash_mismatch_is_rejected() -> None:
    entry = LibraryEntry.create("forage", 2, "hfa", {"states": ["wander", "grab"]})
    m = {"v": 1, "t": "library", **entry.to_map(), "doc": {"states": ["wander"]}}
    with pytest.raises(DecodeError) as info:
        LibraryEntry.from_wire(msgpack.packb(m))
    assert (info.value.field, info.value.reason) == ("library.sha256", "mismatch")
    with pytest.raises(EncodeError, match="sha256"):
        LibraryEntry("forage", 2, "hfa", {"a": 1}, "0" * 64).to_wire()


def test_action_names_are_the_domains_and_checked_only_for_shape() -> None:
    base = {"v": 1, "t": "actuate", "id": "r", "tick": 0, "vel": [0.0, 0.0]}

    def decode(action: object) -> Actuate:
        return Actuate.from_wire(msgpack.packb({**base, "action": action}))

    # any domain's names travel, with or without a target: which need one is the domain's
    for action in ({"kind": "teleport"}, {"kind": "pick_up", "target": "7"},
                   {"kind": "attack"}, {"kind": "mine", "target": "o1"}):  # fmt: skip
        got = decode(action).action
        assert (got.kind, got.target) == (action["kind"], action.get("target"))
    # "none" is every domain's do-nothing: it acts on nothing
    with pytest.raises(DecodeError, match=r"actuate\.action\.target: unknown"):
        decode({"kind": "none", "target": "o1"})
    with pytest.raises(EncodeError, match=r"actuate\.action\.target"):
        Actuate("r", 0, action=Action("none", "o1")).to_wire()
    hostile = [
        ("x" * 33, "length 33"),  # too long
        ("Pick_Up", "does not match"),  # not a name
        ("pick up", "does not match"),
        ("", "does not match"),
        ("9lives", "does not match"),
        (7, "not a string"),
        (None, "not a string"),
        (["attack"], "not a string"),
    ]
    for kind, why in hostile:
        with pytest.raises(DecodeError, match=r"actuate\.action\.kind") as info:
            decode({"kind": kind})
        assert info.value.field == "actuate.action.kind" and why in str(info.value), kind
        with pytest.raises(EncodeError, match=r"actuate\.action\.kind"):
            Actuate("r", 0, action=Action(kind)).to_wire()  # type: ignore[arg-type]
    with pytest.raises(DecodeError, match=r"actuate\.action\.target"):
        decode({"kind": "attack", "target": "a/b"})


def test_a_domains_own_actions_round_trip() -> None:
    from swarm_agent.plugins import load_domain

    for name in ("mining", "forage"):
        for kind in load_domain(name).actions:
            for target in ((None,) if kind == "none" else (None, "17")):
                msg = Actuate("r-1", 3, (0.5, -0.25), Action(kind, target))
                assert Actuate.from_wire(msg.to_wire()) == msg


def test_snapshot_columns_must_have_equal_length() -> None:
    s = Snapshot(
        1, 0.0, ("a", "b"), ("archer", "archer"), (0.0, 1.0), (0.0, 1.0), (0.0, 0.0), (1.0, 1.0)
    )
    m = {"v": 1, "t": "snapshot", **s.to_map(), "health": [1.0]}
    with pytest.raises(DecodeError, match=r"snapshot\.health: 1 items, expected 2"):
        Snapshot.from_wire(msgpack.packb(m))
    m["health"] = [1.0, math.inf]
    with pytest.raises(DecodeError, match=r"snapshot\.health\[1\]: not a finite number"):
        Snapshot.from_wire(msgpack.packb(m))


def test_snapshot_team_columns_and_ore_are_checked() -> None:
    s = Snapshot(
        1, 0.0, ("a", "b"), ("miner", "archer"), (0.0, 1.0), (0.0, 1.0), (0.0, 0.0), (1.0, 1.0),
        (), (1.0, 1.0), (0, -1), (False, True), (3.5,), 580.0,
    )  # fmt: skip
    assert Snapshot.from_wire(s.to_wire()) == s
    base = {"v": 1, "t": "snapshot", **s.to_map()}
    with pytest.raises(DecodeError, match=r"snapshot\.team: 1 items, expected 2"):
        Snapshot.from_wire(msgpack.packb({**base, "team": [0]}))
    with pytest.raises(DecodeError, match=r"snapshot\.team\[1\]"):
        Snapshot.from_wire(msgpack.packb({**base, "team": [0, -2]}))
    with pytest.raises(DecodeError, match=r"snapshot\.disabled\[0\]: not a bool"):
        Snapshot.from_wire(msgpack.packb({**base, "disabled": [1, 0]}))
    with pytest.raises(DecodeError, match=r"snapshot\.ore\[0\]"):
        Snapshot.from_wire(msgpack.packb({**base, "ore": [-1.0]}))
    with pytest.raises(DecodeError, match=r"snapshot\.map_size"):
        Snapshot.from_wire(msgpack.packb({**base, "map_size": -5.0}))


def test_hierarchy_shape_is_checked_recursively() -> None:
    leaf = {
        "type": "Team",
        "path": "0/0",
        "groups": [
            {
                "index": 0,
                "of": "archer",
                "kind": "agent",
                "min": 1,
                "pref": 2,
                "max": 3,
                "members": ["a1", "a/2"],
            }
        ],
    }
    root = {
        "type": "Mining",
        "path": "0",
        "groups": [
            {
                "index": 0,
                "of": "Team",
                "kind": "controller",
                "min": 1,
                "pref": 1,
                "max": None,
                "members": [leaf],
            }
        ],
    }
    m = {
        "v": 1,
        "t": "hierarchy",
        "version": 1,
        "root": root,
        "allocated": {},
        "unallocated": {},
        "library": {},
    }
    with pytest.raises(
        DecodeError,
        match=r"hierarchy\.root\.groups\[0\]\.members\[0\]\.groups\[0\]"
        r"\.members\[1\]",
    ):
        HierarchySnapshot.from_wire(msgpack.packb(m))
    deep: dict[str, Any] = {"type": "T", "path": "", "groups": []}
    for _ in range(20):
        deep = {
            "type": "T",
            "path": "",
            "groups": [
                {
                    "index": 0,
                    "of": "T",
                    "kind": "controller",
                    "min": 0,
                    "pref": 0,
                    "max": None,
                    "members": [deep],
                }
            ],
        }
    with pytest.raises(DecodeError, match="deeper than"):
        HierarchySnapshot.from_wire(msgpack.packb({**m, "root": deep}))


def test_encode_refuses_out_of_contract_values() -> None:
    with pytest.raises(EncodeError, match=r"cmd\.ttl"):
        Command(1, "mine", ttl=0.0).to_wire()
    with pytest.raises(EncodeError, match=r"clock\.dt"):
        Clock(0, 0.0, "lockstep", 0.0).to_wire()
    with pytest.raises(EncodeError, match=r"state\.id"):
        AgentState("bad id", "archer", 0, 0.0).to_wire()


def test_zbytes_like_payloads_are_accepted() -> None:
    class FakeZBytes:
        def __init__(self, b: bytes) -> None:
            self._b = b

        def to_bytes(self) -> bytes:
            return self._b

    c = Clock(5, 0.5, "lockstep", 0.1)
    assert Clock.from_wire(FakeZBytes(c.to_wire())) == c
    with pytest.raises(DecodeError):
        Clock.from_wire(12)


# --- decode_or_count / RejectCounter ---


def test_decode_or_count_counts_and_rate_limits_logs(caplog: pytest.LogCaptureFixture) -> None:
    counter = RejectCounter()
    key = keys.agent_state_key("f", "a1")
    good = AgentState("a1", "archer", 0, 0.0)
    assert decode_or_count(AgentState, good.to_wire(), counter, key) == good
    with caplog.at_level(logging.WARNING, logger="swarm_agent.wire.messages"):
        for _ in range(5):
            assert decode_or_count(AgentState, b"\xc1", counter, key) is None
    assert counter.counts() == {("state", "not_msgpack"): 5}
    assert counter.total == 5
    assert counter.last_error.startswith(key)
    assert len([r for r in caplog.records if "rejected state" in r.message]) == 1


def test_decode_or_count_checks_the_key() -> None:
    counter = RejectCounter()
    key = keys.agent_state_key("f", "a1")
    other = AgentState("a2", "archer", 0, 0.0).to_wire()
    assert decode_or_count(AgentState, other, counter, key, expect={"id": "a1"}) is None
    assert counter.counts() == {("state", "mismatch"): 1}
    assert decode_or_count(Clock, b"", counter, "not/a/contract/key") is None
    assert counter.by_kind() == {"state": 1, "clock": 1}


def test_reject_counter_is_thread_safe() -> None:
    counter = RejectCounter()

    def hammer() -> None:
        for _ in range(2000):
            counter.count("cmd", "invalid", "e")

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert counter.counts() == {("cmd", "invalid"): 8000}


# --- session helpers (pure Python parts) ---


def test_latest_slot_keeps_only_the_newest() -> None:
    slot: LatestSlot[int] = LatestSlot()
    assert slot.take() is None and slot.latest() is None and slot.age() is None
    for i in range(3):
        slot.put(i)
    assert slot.take() == 2
    assert slot.take() is None  # nothing new since
    assert slot.latest() == 2 and slot.count == 3
    threading.Timer(0.05, slot.put, (7,)).start()
    assert slot.wait(timeout=5.0) == 7
    assert slot.wait(timeout=0.01) is None


def test_fifo_inbox_drops_oldest_when_full() -> None:
    box: FifoInbox[int] = FifoInbox(maxlen=3)
    for i in range(5):
        box.put(i)
    assert box.dropped == 2
    assert box.get(timeout=0) == 2
    assert box.drain() == [3, 4]
    assert box.get(timeout=0.01) is None


def test_latest_map_tracks_updates() -> None:
    lm: LatestMap[int] = LatestMap()
    lm.put("a", 1)
    lm.put("a", 2)
    lm.put("b", 3)
    assert lm.drain_updated() == {"a": 2, "b": 3}
    assert lm.drain_updated() == {}
    assert lm.pop("a") == 2 and lm.snapshot() == {"b": 3}


def test_zenoh_options_apply_only_explicit_overrides(tmp_path) -> None:
    cfg = tmp_path / "c.json5"
    cfg.write_text(
        '{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:7000"]}, '
        "scouting: {multicast: {enabled: true}}}"
    )
    conf = ZenohOptions(config_file=str(cfg)).to_config()
    assert conf.get_json("mode") == '"client"'
    assert conf.get_json("scouting/multicast/enabled") == "true"  # the file wins when no flag
    conf = ZenohOptions(
        config_file=str(cfg), connect=("tcp/127.0.0.1:7001",), scouting_multicast=False
    ).to_config()
    assert "7001" in conf.get_json("connect/endpoints")
    assert conf.get_json("scouting/multicast/enabled") == "false"
    plain = ZenohOptions().to_config()
    assert plain.get_json("mode") == '"peer"'
    assert plain.get_json("scouting/multicast/enabled") == "false"
    with pytest.raises(ValueError, match="mode"):
        ZenohOptions(mode="broker")


def test_zenoh_shared_memory_is_off_unless_asked_for(tmp_path) -> None:
    key = "transport/shared_memory/enabled"
    assert ZenohOptions().to_config().get_json(key) == "false"
    assert ZenohOptions(shared_memory=True).to_config().get_json(key) == "true"
    cfg = tmp_path / "c.json5"
    cfg.write_text("{transport: {shared_memory: {enabled: true}}}")
    assert ZenohOptions(config_file=str(cfg)).to_config().get_json(key) == "true"  # file wins
    assert ZenohOptions(config_file=str(cfg), shared_memory=False).to_config().get_json(key) == (
        "false"
    )
    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    assert options_from_args(parser.parse_args(["--shared-memory"])).shared_memory is True
    assert options_from_args(parser.parse_args([])).shared_memory is None


def test_command_bindings_carry_ground_target_arguments() -> None:
    ref = {"kind": "ground", "name": "ClosestAgent", "args": {"type": "excavator", "enabled": True}}
    cmd = Command(3, "Follow", {"target": ref}, "Mining@0", 1.5)
    assert Command.from_wire(cmd.to_wire()).bindings["target"]["args"]["type"] == "excavator"
    bad = Command(3, "Follow", {"target": dict(ref, args={"type": [1, 2]})}, "Mining@0", 1.5)
    with pytest.raises(EncodeError):
        bad.to_wire()


def test_agent_state_version_and_commander_are_checked() -> None:
    ok = AgentState("a1", "miner", 0, 0.0, version=3, commander="trainer:s1",
                    status="training:s1")  # fmt: skip
    assert AgentState.from_wire(ok.to_wire()) == ok
    with pytest.raises(EncodeError, match="version"):
        AgentState("a1", "miner", 0, 0.0, version=-1).to_wire()
    with pytest.raises(EncodeError, match="commander"):
        AgentState("a1", "miner", 0, 0.0, commander="no spaces allowed").to_wire()


def test_host_request_refuses_unknown_ops() -> None:
    assert HostRequest.from_wire(HostRequest("rollback", {"name": "A"}).to_wire()).op == "rollback"
    with pytest.raises(EncodeError, match="op"):
        HostRequest("drop_tables", {}).to_wire()


@pytest.mark.parametrize("seq", [2**63 - 1, 2**53])
def test_a_command_seq_above_the_documented_range_is_rejected(seq: int) -> None:
    m = {"v": 1, "t": "cmd", **Command(1, "Stop").to_map(), "seq": seq}
    with pytest.raises(DecodeError) as info:
        Command.from_wire(msgpack.packb(m))
    assert info.value.field == "cmd.seq"
    with pytest.raises(DecodeError):  # nor may a robot report one
        AgentState.from_wire(msgpack.packb(_state_map(cmd_seq=seq)))
    ht = {"v": 1, "t": "host_tick", **HostTick(1, 0.0).to_map(), "seqs": {"a": seq}}
    with pytest.raises(DecodeError):
        HostTick.from_wire(msgpack.packb(ht))
