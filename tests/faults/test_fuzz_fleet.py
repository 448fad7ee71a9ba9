"""A flood of hostile messages on every key type of a running fleet (issue 16's fault suite).

10,000 payloads per key type (cmd, role, sensors, actuate, state, hierarchy, host tick,
library, training and host-op queries, liveliness tokens), each checked beforehand to be a
reject for the process that receives it (:mod:`tests.faults.fuzz`): random bytes, other
schemas, fields out of range or of the wrong type, ids contradicting keys, truncated and
oversized payloads, 5,000 tokens with keys outside the contract and 5,000 ghosts' tokens. No
process dies, the fleet keeps its hierarchy (no ghost ever enters it), and every process's
reject counters rise by exactly what it was sent.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh

from swarm_agent.wire.keys import agent_key_selector
from tests.faults import fuzz
from tests.faults import scenarios as sc
from tests.integration.harness import rejects_line, wait_until

pytestmark = pytest.mark.integration

N = 10_000
MAX_PENDING = 256
ROBOTS = (("excavator", "excavator-0"), ("infantry", "infantry-0"), ("spotter", "spotter-0"))


def test_hostile_messages_on_every_key_kill_nothing_and_every_reject_is_counted(
    tmp_path: Path,
) -> None:
    args = ["--max-pending", str(MAX_PENDING)]
    with sc.fault_fleet(tmp_path, "fzf", "fzw", ROBOTS, host_args=args) as ff:
        totals: dict[str, int] = {}
        lock = threading.Lock()

        def on_state(sample: zenoh.Sample) -> None:  # the agents' running reject totals
            try:
                m = msgpack.unpackb(sample.payload.to_bytes())
                aid, x = m["id"], m["x_rejects"]
            except Exception:
                return  # our own garbage on a state key
            if aid in ff.robots and isinstance(x, int):
                with lock:
                    totals[aid] = x

        sub = ff.session.declare_subscriber(agent_key_selector("fzf", "state"), on_state)
        st0 = ff.stats()
        base = {**st0["rejects"], **st0["rejects_by_reason"]}
        out = fuzz.flood(ff, N, seed=16, max_pending=MAX_PENDING)
        assert all(v >= N for v in out["sent"].values()) and len(out["sent"]) == 11, out["sent"]
        assert out["replies"] == 2 * N  # every query answered (with a failure)

        def delta(st: dict[str, Any]) -> dict[str, int]:
            now = {**st["rejects"], **st["rejects_by_reason"]}
            return {k: now.get(k, 0) - base.get(k, 0) for k in out["host"]}

        def host_counted() -> bool:
            return all(delta(ff.stats())[k] >= v for k, v in out["host"].items())

        assert wait_until(host_counted, 60), (ff.stats()["rejects"], out["host"])
        got = delta(ff.stats())
        exact = {k: v for k, v in out["host"].items() if k != "alive"}
        assert {k: got[k] for k in exact} == exact
        # alive: the bad keys and every pending id forgotten, each counted once; at least the
        # ghosts past the bound are forgotten (a real agent dropped by state age under this
        # load, pending again meanwhile, may be too: it comes back by its states, below)
        st = ff.stats()
        evicted = st["roster_evicted"] - st0["roster_evicted"]
        assert got["alive"] == N // 2 + evicted, (got, evicted)
        assert evicted >= N - N // 2 - MAX_PENDING
        # 5,000 ghosts' tokens: bounded pending, none in the roster or the hierarchy
        assert st["roster_pending"] <= MAX_PENDING, st
        assert all(sc.members(snap) <= set(ff.robots) for _, snap in ff.watch.snaps)
        want = {a: sum(k.values()) for a, k in out["agents"].items()}
        assert wait_until(lambda: all(totals.get(a, 0) >= w for a, w in want.items()), 60), (
            totals,
            want,
        )
        for t in out["tokens"]:
            t.undeclare()
        sub.undeclare()
        ff.wait_healthy(60)  # the fleet still works, every real agent back in it
        assert ff.stats()["roster"] == len(ROBOTS)
        fl = ff.fleet
        assert all(fl.process(n).poll() is None for n in fl.processes()), "a process died"
        assert "sim" in fl.processes()
        for aid in ff.robots:
            log = "\n".join(fl.log(f"agent {aid}"))
            assert fl.kill(f"agent {aid}", signal.SIGTERM) == 0, log[-3000:]
            kinds = rejects_line("\n".join(fl.log(f"agent {aid}")))["rejects"]
            assert {k: kinds.get(k, 0) for k in out["agents"][aid]} == out["agents"][aid], aid
        assert fl.kill("sim", signal.SIGTERM) == 0
        sim_kinds = rejects_line("\n".join(fl.log("sim")))["rejects"]
        assert {k: sim_kinds.get(k, 0) for k in out["sim"]} == out["sim"]
