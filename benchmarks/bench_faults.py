"""Fault benchmark: the fault suite's scenarios, repeated, with detection and recovery times.

One demo Squad fleet (router, host, sim, seven ``swarm agent`` processes, one per robot, on
loopback: :mod:`tests.faults.scenarios`) takes each fault ``--repeats`` times:

* SIGKILL of 3 of the 7 agents (43 %): ``drop`` (kill -> the hierarchy without them),
  ``rejoin`` (restart -> all back in their slots);
* SIGSTOP of one agent: ``drop`` (stop -> dropped by state age; its token outlives it),
  ``rejoin`` (SIGCONT -> back);
* loss of the excavator: ``dissolve`` (-> no hierarchy), ``safe`` (-> every other robot
  reports safe:watchdog although the host lives on), ``back`` (restart -> all placed);
* host SIGKILL in a training session: ``safe`` (-> every robot safe), ``back`` (restart ->
  hierarchy), every journaled sample resumed;
* router restart: ``back`` (restart -> hierarchy), ``states`` (-> a state from every robot).

Then a flood of ``--fuzz`` hostile payloads per key type (:func:`tests.faults.fuzz.flood`),
each one a reject for its receiver: reported are the messages sent per key type, the rejects
the host, the agents and the sim counted against what they were sent, and the RSS of every
process before and after. The observer stamps messages on arrival (agents publish at 10 Hz,
so times have ~0.1 s resolution); "restart" times include the new process's start-up.

Run: ``python benchmarks/bench_faults.py`` (about 3 minutes; ``--repeats``, ``--fuzz``).
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from swarm_agent.wire import keys  # noqa: E402
from tests.faults import fuzz  # noqa: E402
from tests.faults import scenarios as sc  # noqa: E402
from tests.integration.harness import wait_until  # noqa: E402

FLEET, WORLD = "bfaults", "bfworld"
MAX_PENDING = 1024


def rss_mib(pid: int) -> float:
    """VmRSS of a process, MiB (0 when it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def rss(ff: sc.FaultFleet) -> dict[str, float]:
    """RSS of the host, the sim, the router and each agent process, by role."""
    fl = ff.fleet
    out = {"host": rss_mib(fl.process("host").pid), "router": rss_mib(fl.process("router").pid)}
    if "sim" in fl.processes():
        out["sim"] = rss_mib(fl.process("sim").pid)
    for aid in ff.robots:
        out[aid] = rss_mib(fl.process(f"agent {aid}").pid)
    return out


class RawTotals:
    """The running reject totals processes publish: ``x_rejects`` in agent states and clocks."""

    def __init__(self, ff: sc.FaultFleet) -> None:
        self.agents: dict[str, int] = {}
        self.sim = 0
        self._lock = threading.Lock()
        self.subs = [
            ff.session.declare_subscriber(keys.agent_key_selector(FLEET, "state"), self._state),
            ff.session.declare_subscriber(keys.clock_key(WORLD), self._clock),
        ]
        self.ids = set(ff.robots)

    @staticmethod
    def _x(sample: Any) -> tuple[Any, int] | None:
        try:
            m = msgpack.unpackb(sample.payload.to_bytes())
            return m.get("id"), int(m["x_rejects"])
        except Exception:
            return None  # the flood's own garbage on these keys

    def _state(self, sample: Any) -> None:
        got = self._x(sample)
        if got is not None and got[0] in self.ids:
            with self._lock:
                self.agents[got[0]] = got[1]

    def _clock(self, sample: Any) -> None:
        got = self._x(sample)
        if got is not None:
            with self._lock:
                self.sim = got[1]

    def snapshot(self) -> tuple[dict[str, int], int]:
        with self._lock:
            return dict(self.agents), self.sim

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def _fmt(xs: list[float]) -> str:
    return f"p50 {np.median(xs):5.2f} s  max {max(xs):5.2f} s"


def run_faults(ff: sc.FaultFleet, repeats: int) -> dict[str, dict[str, list[float]]]:
    """Every scenario ``repeats`` times; their timings by scenario and measure."""
    victims = ["infantry-2", "infantry-3", "spotter-1"]
    plan = [
        ("SIGKILL 3/7 agents", lambda r: sc.kill_agents(ff, victims)),
        ("SIGSTOP 1 agent", lambda r: sc.stop_agent(ff, "infantry-1")),
        ("excavator lost", lambda r: sc.lose_excavator(ff)),
        ("host SIGKILL mid-training", lambda r: sc.kill_host(ff, f"bench{r}")),
        ("router restart", lambda r: sc.restart_router(ff)),
    ]
    out: dict[str, dict[str, list[float]]] = {}
    for r in range(repeats):
        for name, run in plan:
            t = run(r)
            for k, v in t.items():
                out.setdefault(name, {}).setdefault(k, []).append(float(v))
            print(f"  [{r + 1}/{repeats}] {name}: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in t.items()), flush=True)  # fmt: skip
    return out


def _host_counts(st: dict[str, Any]) -> dict[str, int]:
    """The host's rejects by kind and by ``kind/reason``."""
    return {**st["rejects"], **st["rejects_by_reason"]}


def run_flood(ff: sc.FaultFleet, n: int) -> dict[str, Any]:
    """The flood, then wait until every process counted it; what was sent and counted."""
    raw = RawTotals(ff)
    assert wait_until(lambda: set(raw.snapshot()[0]) == set(ff.robots), 10)
    a0, s0 = raw.snapshot()
    h0 = _host_counts(ff.stats())
    t0 = time.monotonic()
    out = fuzz.flood(ff, n, seed=16, max_pending=MAX_PENDING)
    t_sent = time.monotonic() - t0
    want_agents = {a: a0[a] + sum(k.values()) for a, k in out["agents"].items()}
    want_sim = s0 + sum(out["sim"].values())

    def counted() -> bool:
        got = _host_counts(ff.stats())
        agents, sim = raw.snapshot()
        return (all(got.get(k, 0) - h0.get(k, 0) >= v for k, v in out["host"].items())
                and all(agents.get(a, 0) >= w for a, w in want_agents.items())
                and sim >= want_sim)  # fmt: skip

    done = wait_until(counted, 120)
    t_counted = time.monotonic() - t0
    st = ff.stats()
    agents, sim = raw.snapshot()
    raw.close()
    for tok in out["tokens"]:
        tok.undeclare()
    return {
        "sent": out["sent"],
        "complete": done,
        "t_sent": t_sent,
        "t_counted": t_counted,
        "host": {k: (_host_counts(st).get(k, 0) - h0.get(k, 0), v) for k, v in out["host"].items()},
        "agents": {
            a: (agents.get(a, 0) - a0[a], sum(k.values())) for a, k in out["agents"].items()
        },
        "sim": (sim - s0, sum(out["sim"].values())),
        "replies": out["replies"],
        "roster": st["roster"],
        "pending": st["roster_pending"],
        "evicted": st["roster_evicted"],
        "ghosts_in_hierarchy": sum(
            len(sc.members(snap) - set(ff.robots)) for _, snap in ff.watch.snaps
        ),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs of each fault")
    ap.add_argument("--fuzz", type=int, default=20_000, help="hostile payloads per key type")
    args = ap.parse_args()
    logging.disable(logging.WARNING)  # the local decoders' reject logs (this process) are noise
    with tempfile.TemporaryDirectory() as d:
        host_args = ["--max-pending", str(MAX_PENDING)]
        with sc.fault_fleet(Path(d), FLEET, WORLD, host_args=host_args) as ff:
            print(f"fleet: {len(ff.robots)} agent processes, host, sim, router (loopback)")
            r0 = rss(ff)
            faults = run_faults(ff, args.repeats)
            ff.wait_healthy()
            r1 = rss(ff)
            flood = run_flood(ff, args.fuzz)
            ff.wait_healthy()
            r2 = rss(ff)
    print(f"\n== faults ({args.repeats} repeats each; seconds, p50 / max) ==")
    for name, measures in faults.items():
        for k, xs in measures.items():
            if k in ("samples", "stale_drops"):
                print(f"  {name:28s} {k:9s} {min(xs):.0f}..{max(xs):.0f}")
            else:
                print(f"  {name:28s} {k:9s} {_fmt(xs)}")
    print(f"\n== flood: {args.fuzz} hostile payloads per key type ==")
    print(f"  sent in {flood['t_sent']:.1f} s, all counted after {flood['t_counted']:.1f} s "
          f"(complete: {flood['complete']})")  # fmt: skip
    print("  sent per key type: " + ", ".join(f"{k} {v}" for k, v in flood["sent"].items()))
    print("  host rejects counted / sent: "
          + ", ".join(f"{k} {c}/{s}" for k, (c, s) in flood["host"].items()))  # fmt: skip
    print("  agent rejects counted / sent: "
          + ", ".join(f"{a} {c}/{s}" for a, (c, s) in flood["agents"].items()))  # fmt: skip
    print(f"  sim rejects counted / sent: {flood['sim'][0]}/{flood['sim'][1]}")
    print(f"  query replies: {flood['replies']}; roster {flood['roster']}, pending "
          f"{flood['pending']}, evicted {flood['evicted']}, ghosts ever in the hierarchy "
          f"{flood['ghosts_in_hierarchy']}")  # fmt: skip
    print("\n== RSS, MiB (start -> after the faults -> after the flood) ==")
    for k in r0:
        print(f"  {k:12s} {r0[k]:6.1f} -> {r1.get(k, 0):6.1f} -> {r2.get(k, 0):6.1f}")
    print("  (host, router and restarted agents are new processes after the faults)")
    return 0 if flood["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
