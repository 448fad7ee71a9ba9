"""Hostile input on every key the host listens to: it stays up, counts, and keeps working."""

from __future__ import annotations

import json
import random
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh

from controller_host.demo_library import SQUAD_SPEC
from controller_host.host import host_stats_key
from swarm_agent.wire import AgentState, HierarchySnapshot, TrainReply, TrainRequest
from swarm_agent.wire.session import open_session
from tests.integration.harness import SWARM, Proc, Procs, RouterHandle, start_router, wait_until

FLEET = "fuzz"
P = f"swarm/{FLEET}"


@pytest.fixture
def host(tmp_path: Path) -> Iterator[tuple[RouterHandle, Proc]]:
    procs = Procs(log_dir=tmp_path / "logs")
    hier = tmp_path / "squad.json"
    hier.write_text(json.dumps(tomllib.loads(SQUAD_SPEC)))
    try:
        router = start_router(procs)
        h = procs.spawn([*SWARM, "host", "--fleet", FLEET, "--hierarchy", str(hier),
                         "--library", str(tmp_path / "lib"), "--seed-library", "demo",
                         "--debounce", "0.2", "--mode", "client", "--connect", router.endpoint],
                        "host")  # fmt: skip
        h.wait_for_line("HOST_READY", 30)
        yield router, h
        assert h.popen.poll() is None, f"host died:\n{h.log()}"
    finally:
        codes = procs.stop_all()
    assert codes["host"] == 0


def _stats(s: zenoh.Session) -> dict[str, Any]:
    for r in s.get(host_stats_key(FLEET), timeout=3.0):
        if r.ok is not None:
            return dict(msgpack.unpackb(r.ok.payload.to_bytes(), raw=False))
    raise AssertionError("no stats reply")


def _train(s: zenoh.Session, key: str, payload: bytes) -> list[TrainReply]:
    return [TrainReply.from_wire(r.ok.payload.to_bytes())
            for r in s.get(key, payload=payload, timeout=3.0) if r.ok is not None]  # fmt: skip


def _garbage(rng: random.Random) -> list[bytes]:
    good = AgentState("infantry-0", "infantry", 1, 0.0).to_map()
    out = [bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 200))) for _ in range(20)]
    out += [
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"v": 1, "t": "cmd", "seq": 1}),  # another message's schema
        msgpack.packb({**good, "v": 2}),
        msgpack.packb({**good, "tick": -5}),
        msgpack.packb({**good, "pose": [0.0, float("nan"), 0.0]}),
        msgpack.packb({**good, "features": {"x": "not a number"}}),
        msgpack.packb({**good, "evil": True}),
        msgpack.packb({**good, "id": "spotter-9"}),  # contradicts its key
        b"\xc1" * 64,
        b"\x00" * (70 * 1024),  # over the size cap
    ]
    return out


def test_garbage_everywhere_is_counted_and_the_host_keeps_working(
    host: tuple[RouterHandle, Proc],
) -> None:
    router, _ = host
    rng = random.Random(7)
    with open_session(router.options()) as s:
        base = _stats(s)
        # 1. agent state keys: random bytes, other schemas, out-of-range fields, odd key ids
        bad = _garbage(rng)
        # BLOCK, not the default DROP: on a busy machine dropped puts would never be counted
        block = {"congestion_control": zenoh.CongestionControl.BLOCK}
        for payload in bad:
            s.put(f"{P}/agent/infantry-0/state", payload, **block)
        s.put(f"{P}/agent/bad id!/state", AgentState("x", "infantry", 0, 0.0).to_wire(), **block)
        # 2. liveliness tokens with keys outside the contract
        odd_keys = (("Infantry", "a1"), ("in-fantry", "a2"), ("spotter", "a b"))
        odd = [s.liveliness().declare_token(f"{P}/alive/{t}/{i}") for t, i in odd_keys]
        # 3. training requests: garbage, wrong schema, wrong session id, bad arguments
        op = f"{P}/train/s1/op"
        replies = []
        for payload in (b"\xff\xfe", msgpack.packb({"v": 1, "t": "state"}),
                        TrainRequest("other", "start", {}).to_wire()):  # fmt: skip
            replies += _train(s, op, payload)
        replies += _train(s, op, TrainRequest("s1", "start", {"behavior": {"name": 3}}).to_wire())
        replies += _train(
            s,
            op,
            TrainRequest(
                "s1", "start", {"controller": "Nope@0", "library": "SquadControl"}
            ).to_wire(),
        )
        replies += _train(s, op, TrainRequest("s1", "fit", {}).to_wire())
        assert len(replies) == 6 and not any(r.ok for r in replies)
        assert "bad request" in replies[0].error and "not in the current" in replies[4].error
        # queries on the serving keys with odd selectors are answered or ignored, never fatal
        list(s.get(f"{P}/library/**/deeper", timeout=1.0))
        list(s.get(f"{P}/controller/*/state", timeout=1.0))

        def counted() -> bool:
            k = _stats(s)["rejects"]
            return (k.get("state", 0) >= len(bad) + 1 and k.get("alive", 0) >= 3
                    and k.get("train_op", 0) >= 3)  # fmt: skip

        assert wait_until(counted, 10), _stats(s)
        after = _stats(s)
        assert after["rejects_total"] >= base["rejects_total"] + len(bad) + 7
        assert after["roster"] == 0  # none of the odd tokens got in
        # 4. the host still does its job: real-looking agents (a token and states) join and get
        # a hierarchy
        agents = (("excavator", "excavator-0"), ("infantry", "infantry-0"),
                  ("spotter", "spotter-0"))  # fmt: skip
        good = [s.liveliness().declare_token(f"{P}/alive/{t}/{i}") for t, i in agents]
        tick = [10]

        def scaled() -> bool:
            tick[0] += 1
            for t, i in agents:  # an agent joins with its states
                s.put(f"{P}/agent/{i}/state", AgentState(i, t, tick[0], time.time()).to_wire())
            for r in s.get(f"{P}/hierarchy", timeout=2.0):
                if r.ok is not None:
                    return HierarchySnapshot.from_wire(r.ok.payload.to_bytes()).root is not None
            return False

        assert wait_until(scaled, 10)
        s.put(
            f"{P}/agent/infantry-0/state",
            AgentState("infantry-0", "infantry", 2, time.time()).to_wire(),
        )
        assert wait_until(lambda: _stats(s)["state_msgs"] > after["state_msgs"], 5)
        for t in odd + good:
            t.undeclare()
