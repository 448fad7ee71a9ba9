"""The sim's network codec: frames survive Sensors bit for bit, actuations round-trip, the
catalogue is validated, robots are selected by id / prefix / count."""

from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np
import pytest

from sim_bridge.mining.world import subset_frame
from sim_bridge.net_hardware import (
    RobotInfo,
    SimInfoError,
    decode_actuate,
    decode_info,
    decode_sensors,
    encode_actuate,
    frame_from_sensors,
    select_robots,
)
from sim_bridge.serve import (
    build_world,
    robot_attributes,
    robot_wire_ids,
    sensors_payloads,
)
from swarm_agent.domains.mining_types import MINING_COLUMNS, Action
from swarm_agent.hardware import ActuatorFrame
from swarm_agent.wire.codec import RejectCounter, packb
from swarm_agent.wire.messages import Actuate, Sensors


def _stepped_world(ticks: int = 40):
    w = build_world("small", 1, "hierarchy", 3)
    rng = np.random.default_rng(0)
    for _ in range(ticks):
        a = ActuatorFrame.zeros(w.n)
        a.vel[:] = rng.normal(size=(w.n, 2))
        w.step(a)
    return w


def test_sensors_rebuild_the_batch_frame_exactly() -> None:
    w = _stepped_world()
    m = w.n_mining
    frame = w.sense()
    rows = np.arange(3, m)  # a subset, as one agent process would host
    # mining's columns set to values that are not their defaults (random walkers attach to none)
    frame.extra["attached"][[3, 5]] = [417, (1 << 31)]
    frame.extra["mining"][5] = True
    frame.extra["ore"][[4, 5]] = [0.1, 2.5e3]
    ids = robot_wire_ids(w.state.type[:m])
    counter = RejectCounter()
    sub_ids = [ids[r] for r in rows]
    decoded = [
        decode_sensors(p, counter, f"sim/w/robot/{rid}/sensors", rid, MINING_COLUMNS)
        for rid, p in zip(sub_ids, sensors_payloads(frame, rows, sub_ids))
    ]
    assert counter.total == 0 and all(d is not None for d in decoded)
    got = frame_from_sensors(frame.tick, rows, decoded, MINING_COLUMNS)  # type: ignore[arg-type]
    ref = subset_frame(frame, rows)
    assert len(ref.p_owner) > 50  # the robots do see things
    for f in dataclasses.fields(ref):
        a, b = getattr(ref, f.name), getattr(got, f.name)
        if f.name == "tick":
            assert a == b
        elif f.name == "extra":  # the domain's columns round-trip bit for bit, dtype too
            assert list(a) == list(b) == [c.name for c in MINING_COLUMNS]
            for name in a:
                assert a[name].dtype == b[name].dtype and np.array_equal(a[name], b[name]), name
        else:
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name


def test_sensors_with_a_wrong_id_or_flag_count_are_rejected() -> None:
    w = build_world("small", 1, "hierarchy", 1)
    frame = w.sense()
    payload = sensors_payloads(frame, np.array([0]), ["infantry-0"])[0]
    counter = RejectCounter()
    assert decode_sensors(payload, counter, "sim/w/robot/infantry-1/sensors", "infantry-1") is None
    m = msgpack.unpackb(payload)
    m["x_pflags"] = [*m["x_pflags"], 1]
    assert decode_sensors(packb(m), counter, "sim/w/robot/infantry-0/sensors") is None
    m["x_pflags"] = "no"
    assert decode_sensors(packb(m), counter, "sim/w/robot/infantry-0/sensors") is None
    assert counter.by_kind() == {"sensors": 3}
    plain = Sensors("a", "infantry", 0, (0.0, 0.0, 0.0)).to_wire()  # another driver: no flags
    got = decode_sensors(plain, counter, "sim/w/robot/a/sensors", "a")
    assert got is not None and len(got[1]) == 0


@pytest.mark.parametrize(
    ("code", "target", "kind", "wire_target"),
    [
        (int(Action.ATTACK), 417, "attack", "417"),
        (int(Action.ATTACK), -1, "none", None),  # targeted without a target does nothing
        (int(Action.MINE), 200, "mine", None),
        (int(Action.DETACH), -1, "detach", None),
        (99, 5, "none", None),
    ],
)
def test_actuate_round_trip(code: int, target: int, kind: str, wire_target: str | None) -> None:
    counter = RejectCounter()
    data = encode_actuate("infantry-0", 12, 0.5, float("nan"), code, target, 1.25)
    got = decode_actuate(data, counter, "sim/w/robot/infantry-0/actuate", "infantry-0")
    assert got is not None and counter.total == 0
    msg, face = got
    assert msg.vel == (0.5, 0.0) and msg.tick == 12 and face == 1.25
    assert msg.action.kind == kind and msg.action.target == wire_target
    no_face = encode_actuate("infantry-0", 1, 0.0, 0.0, 0, -1, float("nan"))
    got2 = decode_actuate(no_face, counter, "k", "infantry-0")
    assert got2 is not None and math.isnan(got2[1])
    plain = Actuate("infantry-0", 3).to_wire()  # a driver without the extension
    got3 = decode_actuate(plain, counter, "k", "infantry-0")
    assert got3 is not None and math.isnan(got3[1])
    assert decode_actuate(data, counter, "sim/w/robot/x/actuate", "x") is None  # id mismatch
    assert counter.by_kind() == {"actuate": 1}


def test_wire_ids_count_per_type_and_attributes_follow_the_types() -> None:
    w = build_world("small", 2, "hierarchy", 0)
    m = w.n_mining
    ids = robot_wire_ids(w.state.type[:m])
    assert len(set(ids)) == m == 42
    assert ids.count("excavator-0") == 1 and "excavator-1" in ids and "excavator-2" not in ids
    attrs = robot_attributes(w.config, w.state.type[:m])
    exc = ids.index("excavator-0")
    assert attrs["speed"][exc] == w.config.specs[2].max_speed == 0.75
    assert np.all(attrs["reach"] == w.config.attach_reach)


def _info(robots: list[dict], **more: object) -> bytes:
    m = {"v": 1, "world": "w", "tick": 0, "map_size": 580.0, "robots": robots}
    return packb({**m, **more})


ROBOT = {"id": "infantry-0", "wid": 0, "type": "infantry", "team": 0, "speed": 1.0,
         "attack_range": 40.0, "reach": 12.0, "shield_radius": 15.0}  # fmt: skip


def test_info_is_validated() -> None:
    info = decode_info(_info([ROBOT, {**ROBOT, "id": "spotter-0", "wid": 1, "type": "spotter"}]))
    assert [r.id for r in info["robots"]] == ["infantry-0", "spotter-0"]
    assert info["actions"] is None  # a sim that does not say which actions it carries out
    named = decode_info(_info([ROBOT], actions=["none", "pick_up"]))
    assert named["actions"] == ("none", "pick_up")
    for bad in (
        b"\xc1",
        packb([1]),
        _info([{**ROBOT, "id": "a/b"}]),
        _info([{**ROBOT, "wid": -1}]),
        _info([ROBOT], actions=["none", "Pick Up"]),
        _info([ROBOT], actions="none"),
        _info([ROBOT], actions=["none"] * 257),
    ):
        with pytest.raises(SimInfoError):
            decode_info(bad)


def test_robot_selection() -> None:
    names = [("infantry", 0), ("infantry", 1), ("spotter", 0)]
    robots = [
        RobotInfo({**ROBOT, "id": f"{t}-{k}", "type": t, "wid": i})
        for i, (t, k) in enumerate(names)
    ]
    assert [r.id for r in select_robots(robots, count=2)] == ["infantry-0", "infantry-1"]
    assert [r.id for r in select_robots(robots, count=1, skip=2)] == ["spotter-0"]
    assert [r.id for r in select_robots(robots, prefix="spotter-")] == ["spotter-0"]
    assert [r.id for r in select_robots(robots, agent_type="spotter")] == ["spotter-0"]
    assert [r.id for r in select_robots(robots, ids=["spotter-0"])] == ["spotter-0"]
    with pytest.raises(SimInfoError, match="no robot"):
        select_robots(robots, ids=["excavator-0"])
    with pytest.raises(SimInfoError, match="4 requested"):
        select_robots(robots, count=4)


class _Null:
    def __getattr__(self, name: str) -> object:
        return lambda *a, **k: _Null()


class _Sample:
    def __init__(self, key: str, payload: bytes) -> None:
        import zenoh

        self.kind, self.key_expr, self.payload = zenoh.SampleKind.PUT, key, payload


def test_actuations_on_malformed_keys_or_for_unknown_robots_are_counted() -> None:
    from sim_bridge.serve import SimServer

    world = build_world("small", 1, "hierarchy", 3)
    srv = SimServer(_Null(), "w1", world, lockstep=False, rate=10.0, seed=0)  # type: ignore[arg-type]
    rid = srv.ids[0]
    good = encode_actuate(rid, 0, 0.5, 0.0, 0, -1, math.nan)
    srv._on_actuate(_Sample(f"sim/w1/robot/{rid}/actuate", good))  # type: ignore[arg-type]
    assert srv.counter.total == 0 and len(srv.inbox.drain()) == 1
    bad = [
        ("sim/w1/robot/a:b/actuate", good),  # the selector's '*' matches chunks ids may not be
        ("sim/w1/robot/%2F/actuate", good),
        ("sim/w1/robot/ghost-9/actuate", encode_actuate("ghost-9", 0, 0.0, 0.0, 0, -1, 0.0)),
    ]
    for key, payload in bad:
        srv._on_actuate(_Sample(key, payload))  # type: ignore[arg-type]
    assert srv.inbox.drain() == []
    assert srv.counter.by_kind() == {"actuate": 3}, srv.counter.counts()
    assert {r for _, r in srv.counter.counts()} == {"bad_key", "unknown_robot"}


def test_actions_the_world_does_not_carry_out_are_refused_and_counted() -> None:
    from sim_bridge.serve import SimServer

    world = build_world("small", 1, "hierarchy", 3)
    srv = SimServer(_Null(), "w1", world, lockstep=False, rate=10.0, seed=0)  # type: ignore[arg-type]
    rid, other = srv.ids[0], srv.ids[1]
    key = f"sim/w1/robot/{rid}/actuate"

    def send(robot: str, tick: int, action: dict[str, str]) -> None:
        m = {"v": 1, "t": "actuate", "id": robot, "tick": tick, "vel": [0.5, 0.25],
             "action": action}  # fmt: skip
        srv._on_actuate(_Sample(f"sim/w1/robot/{robot}/actuate", packb(m)))  # type: ignore[arg-type]

    send(rid, 0, {"kind": "teleport"})  # another domain's name: valid on the wire
    error = srv.counter.last_error
    assert f"{key}: action 'teleport' is not an action of world w1" in error
    assert "known: none, attack, shield, attach, mine, detach" in error
    send(rid, 0, {"kind": "attack"})  # the world's targeted action without a target
    send(rid, 0, {"kind": "mine", "target": "3"})  # and an untargeted one with one
    send(other, 0, {"kind": "attack", "target": "1"})
    assert srv.counter.by_kind() == {"actuate": 3}, srv.counter.counts()
    assert {r for _, r in srv.counter.counts()} == {"unknown_action", "bad_target"}
    got = srv.inbox.drain()
    assert len(got) == 4  # refused actions still bring the robot's velocity and tick
    for row, tick, v in got[:3]:
        assert (row, tick, v[3], v[4]) == (0, 0, 0, -1) and tuple(v[:2]) == (0.5, 0.25)
    assert got[3][0] == 1 and tuple(got[3][2][3:]) == (int(Action.ATTACK), 1)
    for item in got:
        srv._handle(item)
    assert srv.act_code[:2].tolist() == [0, int(Action.ATTACK)]
    assert srv.act_vel[0].tolist() == [0.5, 0.25] and srv.act_tick[0] == 0
    out = srv._actuators(world.sense())  # the refused robot moves, doing nothing else
    assert out.action[0] == 0 and out.vel[0].tolist() == [0.5, 0.25]
    assert out.action[1] == int(Action.ATTACK) and out.target[1] == 1
    assert decode_info(srv.info_payload())["actions"] == (
        "none", "attack", "shield", "attach", "mine", "detach")  # fmt: skip


class _InfoSession:
    """A session whose only use is answering the driver's info query (no network)."""

    def __init__(self, payload: bytes) -> None:
        self.payload = payload

    def get(self, key: str, timeout: float) -> list[object]:
        class _Reply:
            ok = type("Ok", (), {"payload": self.payload})()

        return [_Reply()]


def test_the_sim_driver_refuses_a_domain_whose_actions_the_world_lacks() -> None:
    from sim_bridge.net_hardware import SimNetHardware
    from swarm_agent.drivers import DriverOptions
    from swarm_agent.plugins import Domain
    from swarm_agent.registry import Registry

    reg = Registry("kicker")

    @reg.behavior("Stop")
    def _stop(ctx: object, idx: np.ndarray, targets: object) -> None:
        pass

    domain = Domain("kicker", reg, percepts=("infantry",), actions=("none", "kick", "mine"))
    info = _info([ROBOT], actions=["none", "attack", "shield", "attach", "mine", "detach"])
    opts = DriverOptions(target="w", session=_InfoSession(info), domain=domain)
    with pytest.raises(ValueError, match=r"domain 'kicker': actions \['kick'\] are not actions "
                       r"of sim world 'w' \(it carries out: none, attack, "):  # fmt: skip
        SimNetHardware(opts)
