"""Key builders, parsers and the controller-id escaping."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.wire import WireError, keys
from swarm_agent.wire.keys import KeyFormatError

ids = st.from_regex(keys.ID_RE, fullmatch=True).filter(lambda s: s not in (".", ".."))
types = st.from_regex(keys.TYPE_RE, fullmatch=True)
controller_ids = st.from_regex(keys.CONTROLLER_ID_RE, fullmatch=True)


@settings(max_examples=100, deadline=None)
@given(fleet=ids, agent_type=types, agent_id=ids)
def test_alive_key_round_trips(fleet: str, agent_type: str, agent_id: str) -> None:
    key = keys.alive_key(fleet, agent_type, agent_id)
    assert keys.parse_alive_key(key) == (fleet, agent_type, agent_id)
    assert zenoh.KeyExpr(keys.alive_selector(fleet)).intersects(zenoh.KeyExpr(key))
    assert keys.key_kind(key) == "alive"


@settings(max_examples=100, deadline=None)
@given(fleet=ids, agent_id=ids, kind=st.sampled_from(["state", "cmd", "role"]))
def test_agent_keys_round_trip(fleet: str, agent_id: str, kind: str) -> None:
    build = {"state": keys.agent_state_key, "cmd": keys.agent_cmd_key, "role": keys.agent_role_key}
    key = build[kind](fleet, agent_id)
    assert keys.parse_agent_key(key) == (fleet, agent_id, kind)
    assert zenoh.KeyExpr(keys.agent_key_selector(fleet, kind)).intersects(zenoh.KeyExpr(key))
    assert keys.key_kind(key) == kind


@settings(max_examples=200, deadline=None)
@given(cid=controller_ids)
def test_controller_id_escaping_is_a_bijection(cid: str) -> None:
    chunk = keys.escape_controller_id(cid)
    assert "/" not in chunk and "@" not in chunk
    assert keys.unescape_controller_id(chunk) == cid
    key = keys.controller_state_key("f", cid)
    zenoh.KeyExpr(key)  # a valid key expression (raises otherwise)
    assert keys.parse_controller_state_key(key) == ("f", cid)


def test_scaler_style_controller_ids() -> None:
    assert keys.escape_controller_id("Mining@0/0/0") == "Mining~0.0.0"
    assert (
        keys.controller_state_key("blue", "Mining@0/1") == "swarm/blue/controller/Mining~0.1/state"
    )
    assert keys.parse_controller_state_key("swarm/blue/controller/Team~/state") == ("blue", "Team@")


@settings(max_examples=100, deadline=None)
@given(world=ids, robot=ids, kind=st.sampled_from(["sensors", "actuate"]))
def test_robot_keys_round_trip(world: str, robot: str, kind: str) -> None:
    key = (keys.sensors_key if kind == "sensors" else keys.actuate_key)(world, robot)
    assert keys.parse_robot_key(key) == (world, robot, kind)
    assert zenoh.KeyExpr(keys.robot_key_selector(world, kind)).intersects(zenoh.KeyExpr(key))


def test_other_keys() -> None:
    assert keys.hierarchy_key("f") == "swarm/f/hierarchy"
    assert keys.parse_library_key(keys.library_key("f", "mine_v2")) == ("f", "mine_v2")
    assert keys.library_selector("f") == "swarm/f/library/**"
    assert keys.parse_train_key(keys.train_op_key("f", "s-1")) == ("f", "s-1", "op")
    assert keys.parse_train_key(keys.train_event_key("f", "s-1")) == ("f", "s-1", "event")
    op = zenoh.KeyExpr(keys.train_op_key("f", "s-1"))
    assert zenoh.KeyExpr(keys.train_op_selector("f")).intersects(op)
    assert keys.clock_key("w") == "sim/w/clock" and keys.snapshot_key("w") == "sim/w/snapshot"
    assert keys.key_kind("sim/w/clock") == "clock"
    assert keys.key_kind("swarm/f/controller/A~0/state") == "controller_state"
    assert keys.key_kind("elsewhere/x") == "unknown"


@pytest.mark.parametrize(
    "bad", ["", "a/b", "a*", "**", "$x", "@v1", "a b", "é", ".", "..", "x" * 65]
)
def test_bad_ids_are_rejected(bad: str) -> None:
    with pytest.raises(KeyFormatError, match="agent id"):
        keys.agent_state_key("fleet", bad)
    with pytest.raises(WireError):
        keys.alive_key(bad, "archer", "a1")


@pytest.mark.parametrize("bad", ["Archer", "1a", "a-b", "", "a" * 33])
def test_bad_types_are_rejected(bad: str) -> None:
    with pytest.raises(KeyFormatError, match="agent type"):
        keys.alive_key("f", bad, "a1")


@pytest.mark.parametrize("bad", ["A.0", "A~0", "A*", "", "A 0"])
def test_bad_controller_ids_are_rejected(bad: str) -> None:
    with pytest.raises(KeyFormatError, match="controller id"):
        keys.escape_controller_id(bad)


@pytest.mark.parametrize(
    "parse, key",
    [
        (keys.parse_alive_key, "swarm/f/alive/archer"),
        (keys.parse_alive_key, "swarm/f/alive/Archer/a1"),
        (keys.parse_alive_key, "swarm/*/alive/archer/a1"),
        (keys.parse_agent_key, "swarm/f/agent/a1/other"),
        (keys.parse_agent_key, "sim/f/agent/a1/state"),
        (keys.parse_robot_key, "sim/w/robot/r1/cmd"),
        (keys.parse_train_key, "swarm/f/train/s1/x"),
        (keys.parse_library_key, "swarm/f/library/a/b"),
        (keys.parse_controller_state_key, "swarm/f/controller/A@0/state"),
    ],
)
def test_parsers_reject_foreign_keys(parse, key: str) -> None:
    with pytest.raises(KeyFormatError):
        parse(key)


def test_parsers_reject_non_strings() -> None:
    with pytest.raises(KeyFormatError, match="string"):
        keys.parse_alive_key(None)  # type: ignore[arg-type]
