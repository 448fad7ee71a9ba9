"""Faults done to a running fleet, each timed: the fault suite asserts on what they return and
``benchmarks/bench_faults.py`` repeats them longer for figures.

A :class:`FaultFleet` is the demo Squad fleet (router, host, sim, one ``swarm agent`` process
per robot, started by the pytest plugin's :func:`swarm_cli.testing.start_fleet`) plus an
observer session (:class:`FleetWatch`) that stamps every hierarchy snapshot and agent state on
arrival. Each scenario returns seconds measured from the fault (or from the repair) to what
the observer saw:

* :func:`kill_agents` -- SIGKILL some agents: dropped from the hierarchy, restarted, back in
  their slots;
* :func:`stop_agent` -- SIGSTOP one agent (its token outlives it: only state age can tell):
  dropped, SIGCONT, back;
* :func:`lose_excavator` -- SIGKILL the one agent the hierarchy cannot do without: it
  dissolves and every other robot goes safe within its watchdog; restarted, all back;
* :func:`kill_host` -- SIGKILL the host in the middle of a training session: every robot goes
  safe, the host restarts, the hierarchy is back and the journal resumes with every sample;
* :func:`restart_router` -- SIGKILL the router and start it again on its port: everyone
  reconnects and the hierarchy forms again.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from controller_host.host import host_stats_key
from swarm_agent.wire import AgentState, DecodeError, HierarchySnapshot, TrainReply, TrainRequest
from swarm_agent.wire.keys import agent_key_selector, hierarchy_key, train_op_key
from swarm_cli.testing import Fleet, start_fleet
from tests.integration.harness import REPO, wait_until

__all__ = [
    "ROBOTS",
    "FaultFleet",
    "FleetWatch",
    "fault_fleet",
    "kill_agents",
    "kill_host",
    "lose_excavator",
    "members",
    "restart_router",
    "stop_agent",
]

#: seven robots in seven processes: the Squad's excavator, 4 infantry and 2 spotters
ROBOTS: tuple[tuple[str, str], ...] = (
    ("excavator", "excavator-0"),
    ("infantry", "infantry-0"),
    ("infantry", "infantry-1"),
    ("infantry", "infantry-2"),
    ("infantry", "infantry-3"),
    ("spotter", "spotter-0"),
    ("spotter", "spotter-1"),
)
SAFE = "safe:watchdog"


def members(snap: HierarchySnapshot | None) -> set[str]:
    """Every agent id placed in ``snap`` (nested groups included)."""
    out: set[str] = set()

    def walk(node: Any) -> None:
        for g in node.get("groups", ()):
            for m in g.get("members", ()):
                if isinstance(m, str):
                    out.add(m)
                else:
                    walk(m)

    if snap is not None and snap.root is not None:
        walk(snap.root)
    return out


def slots(snap: HierarchySnapshot | None) -> dict[str, int]:
    """Agent id -> index of its group under the root (a top-level Squad's slots)."""
    if snap is None or snap.root is None:
        return {}
    groups = snap.root["groups"]
    return {m: i for i, g in enumerate(groups) for m in g["members"] if isinstance(m, str)}


class FleetWatch:
    """Hierarchy snapshots and agent states as an observer sees them, stamped on arrival."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self.s = session
        self.fleet = fleet
        self._lock = threading.Lock()
        self.snaps: list[tuple[float, HierarchySnapshot]] = []
        self.states: dict[str, tuple[float, AgentState]] = {}
        self.safe_at: dict[str, float] = {}  # first safe:watchdog state since the last reset
        self.fine_at: dict[str, float] = {}  # first state not safe since the last reset
        self._subs = [
            session.declare_subscriber(hierarchy_key(fleet), self._on_snap),
            session.declare_subscriber(agent_key_selector(fleet, "state"), self._on_state),
        ]
        self.ask()

    def ask(self) -> None:
        """Query the host's current snapshot (it is published only when it changes)."""
        try:
            for r in self.s.get(hierarchy_key(self.fleet), timeout=1.0):
                if r.ok is not None:
                    self._on_snap(r.ok)
        except zenoh.ZError:
            pass  # no route now (the router is down): the next try

    def close(self) -> None:
        """Undeclare the subscribers."""
        for sub in self._subs:
            sub.undeclare()

    def _on_snap(self, sample: zenoh.Sample) -> None:
        try:
            snap = HierarchySnapshot.from_wire(sample.payload.to_bytes())
        except DecodeError:
            return
        with self._lock:
            self.snaps.append((time.monotonic(), snap))

    def _on_state(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            st = AgentState.from_wire(sample.payload.to_bytes())
        except DecodeError:
            return
        with self._lock:
            self.states[st.id] = (now, st)
            if st.status == SAFE:
                self.safe_at.setdefault(st.id, now)
            else:
                self.fine_at.setdefault(st.id, now)

    def reset_status(self) -> None:
        """Forget when robots were first seen safe / fine (before timing a new fault)."""
        with self._lock:
            self.safe_at.clear()
            self.fine_at.clear()

    def latest(self) -> HierarchySnapshot | None:
        """The newest snapshot by version."""
        with self._lock:
            return max((s for _, s in self.snaps), key=lambda s: s.version, default=None)

    def snap_time(self, since: float, pred: Callable[[HierarchySnapshot], bool]) -> float | None:
        """Arrival time of the first snapshot after ``since`` that satisfies ``pred``."""
        with self._lock:
            return next((t for t, s in self.snaps if t >= since and pred(s)), None)

    def wait_snap(self, since: float, pred: Callable[[HierarchySnapshot], bool], timeout: float,
                  what: str) -> float:  # fmt: skip
        """Seconds from ``since`` to the first snapshot satisfying ``pred`` (or raise, naming
        ``what`` and the newest snapshot)."""
        asked = [time.monotonic()]

        def seen() -> bool:
            if self.snap_time(since, pred) is not None:
                return True
            if time.monotonic() - asked[0] > 0.5:  # a publication missed while reconnecting
                asked[0] = time.monotonic()
                self.ask()
            return False

        if not wait_until(seen, timeout):
            raise AssertionError(f"{what}: not within {timeout} s; newest: {self.latest()}")
        t = self.snap_time(since, pred)
        assert t is not None
        return t - since

    def states_since(self, since: float) -> dict[str, AgentState]:
        """Each robot's newest state if it arrived after ``since``."""
        with self._lock:
            return {a: st for a, (t, st) in self.states.items() if t >= since}


@dataclass
class FaultFleet:
    """A running Squad fleet, its observer, and what was done to it."""

    fleet: Fleet  # its processes: "router", "host", "sim", "agent <id>"
    robots: dict[str, str]  # id -> type
    session: zenoh.Session
    watch: FleetWatch
    restarts: int = 0

    def formed(self, snap: HierarchySnapshot) -> bool:
        """The snapshot places every robot."""
        return members(snap) == set(self.robots)

    def spawn_agent(self, aid: str) -> None:
        """Start robot ``aid``'s process again (not waiting for it: the caller times it)."""
        self.restarts += 1
        self.fleet.restart(f"agent {aid}", wait=False)

    def kill(self, name: str) -> None:
        """SIGKILL one process (``host``, ``router``, ``agent <id>``) and wait for it."""
        self.fleet.kill(name, signal.SIGKILL)

    def wait_healthy(self, timeout: float = 30.0) -> None:
        """Until the newest hierarchy places every robot and each robot's newest state (after
        that snapshot) is not safe."""
        snap_t = 0.0

        def ok() -> bool:
            nonlocal snap_t
            snap = self.watch.latest()
            if snap is None or not self.formed(snap):
                return False
            fresh = self.watch.states_since(time.monotonic() - 0.5)
            return set(fresh) == set(self.robots) and all(
                st.status != SAFE for st in fresh.values()
            )

        assert wait_until(ok, timeout), (
            f"fleet not healthy in {timeout} s: {self.watch.latest()}, "
            f"{ {a: st.status for a, (_, st) in self.watch.states.items()} }"
        )

    def stats(self) -> dict[str, Any]:
        """The host's statistics."""
        for r in self.session.get(host_stats_key(self.fleet.name), timeout=10.0):
            if r.ok is not None:
                return dict(msgpack.unpackb(r.ok.payload.to_bytes(), raw=False))
        raise AssertionError("the host did not answer its stats query")

    def train(self, sid: str, op: str, **args: Any) -> TrainReply:
        """One training op (the reply, or raise when none came)."""
        req = TrainRequest(sid, op, args)
        key = train_op_key(self.fleet.name, sid)
        for r in self.session.get(key, payload=req.to_wire(), timeout=5.0):
            if r.ok is not None:
                return TrainReply.from_wire(r.ok.payload.to_bytes())
        raise AssertionError(f"no reply to {op}")


SQUAD_FLEET = """
fleet = "{fleet}"
world = "{world}"
[host]
seed_library = "demo"
debounce = 0.3
[hierarchy]
root = "Squad"
[hierarchy.controllers.Squad]
groups = [
    {{ of = "excavator", min = 1, pref = 1, max = 1 }},
    {{ of = "infantry", min = 1, pref = 2, max = 4 }},
    {{ of = "spotter", min = 1, pref = 1, max = 3 }},
]
[sim]
map = "small"
seed = 1
"""


def squad_spec(fleet: str, world: str, robots: Sequence[tuple[str, str]]) -> str:
    """The demo Squad fleet's spec (controller_host/demo_library.py's SQUAD_SPEC) with one agent
    process per robot of ``robots`` (ids ``<type>-0``, ``<type>-1``, ... of each type)."""
    counts: dict[str, int] = {}
    for atype, aid in robots:
        assert aid == f"{atype}-{counts.get(atype, 0)}", f"robot ids run <type>-0, -1...: {aid}"
        counts[atype] = counts.get(atype, 0) + 1
    groups = "".join(f'[[agents]]\ntype = "{t}"\ncount = {n}\n' for t, n in counts.items())
    return SQUAD_FLEET.format(fleet=fleet, world=world) + groups


@contextmanager
def fault_fleet(
    tmp: Path,
    fleet: str,
    world: str,
    robots: Sequence[tuple[str, str]] = ROBOTS,
    *,
    host_args: Sequence[str] = (),
) -> Iterator[FaultFleet]:
    """Start the fleet and its observer; on exit stop everything and check nobody died that we
    did not kill (every other process exits 0 on SIGTERM)."""
    spec = squad_spec(fleet, world, robots)
    with start_fleet(spec, run_dir=tmp, host_args=host_args, cwd=REPO) as f:
        watch = FleetWatch(f.session, fleet)
        ff = FaultFleet(f, {aid: t for t, aid in robots}, f.session, watch)
        try:
            ff.wait_healthy(60)
            yield ff
        finally:
            watch.close()
    bad = f.unclean_exits()
    assert not bad, "processes died or exited badly: " + ", ".join(
        f"{n} ({c}): {chr(10).join(f.log(n))[-2000:]}" for n, c in bad.items()
    )


def kill_agents(ff: FaultFleet, victims: Sequence[str], timeout: float = 20.0) -> dict[str, float]:
    """SIGKILL ``victims`` at once, then restart them: ``drop`` (fault -> first snapshot without
    any of them) and ``rejoin`` (restart -> first snapshot with everyone, each in its old slot)."""
    ff.wait_healthy()
    before = slots(ff.watch.latest())
    t0 = time.monotonic()
    for aid in victims:
        ff.kill(f"agent {aid}")
    drop = ff.watch.wait_snap(t0, lambda s: not members(s) & set(victims), timeout, "drop")
    t1 = time.monotonic()
    for aid in victims:
        ff.spawn_agent(aid)
    rejoin = ff.watch.wait_snap(t1, ff.formed, timeout + 20, "rejoin")
    after = slots(ff.watch.latest())
    moved = {a: (before[a], after.get(a)) for a in victims if after.get(a) != before[a]}
    assert not moved, f"restarted agents not back in their slots: {moved}"
    return {"drop": drop, "rejoin": rejoin}


def stop_agent(ff: FaultFleet, victim: str, timeout: float = 8.0) -> dict[str, float]:
    """SIGSTOP ``victim`` until it is dropped (its token stays: the Zenoh lease is 10 s), then
    SIGCONT: ``drop`` (stop -> snapshot without it), ``rejoin`` (cont -> snapshot with all),
    ``stale_drops`` (how many drops the host put down to state age meanwhile)."""
    ff.wait_healthy()
    n0 = ff.stats()["stale_drops"]
    popen = ff.fleet.process(f"agent {victim}")
    t0 = time.monotonic()
    popen.send_signal(signal.SIGSTOP)
    try:
        drop = ff.watch.wait_snap(t0, lambda s: victim not in members(s), timeout, "stale drop")
    finally:
        t1 = time.monotonic()
        popen.send_signal(signal.SIGCONT)
    rejoin = ff.watch.wait_snap(t1, ff.formed, 20.0, "rejoin after SIGCONT")
    return {"drop": drop, "rejoin": rejoin, "stale_drops": ff.stats()["stale_drops"] - n0}


def _all_safe_after(ff: FaultFleet, robots: Sequence[str], t0: float, timeout: float,
                    what: str) -> float:  # fmt: skip
    """Seconds from ``t0`` until every robot of ``robots`` reported safe:watchdog."""

    def safe() -> bool:
        return all(ff.watch.safe_at.get(a, 0.0) >= t0 for a in robots)

    if not wait_until(safe, timeout):
        status = {a: st.status for a, st in ff.watch.states_since(t0).items()}
        raise AssertionError(f"{what}: robots not safe within {timeout} s: {status}")
    return max(ff.watch.safe_at[a] for a in robots) - t0


def lose_excavator(ff: FaultFleet, timeout: float = 10.0) -> dict[str, float]:
    """SIGKILL the excavator (the Squad needs one): ``dissolve`` (fault -> snapshot without a
    hierarchy), ``safe`` (fault -> the last other robot reports safe:watchdog although the host
    is alive), ``back`` (restart -> every robot placed again)."""
    ff.wait_healthy()
    ff.watch.reset_status()
    victim = "excavator-0"
    others = [a for a in ff.robots if a != victim]
    t0 = time.monotonic()
    ff.kill(f"agent {victim}")
    dissolve = ff.watch.wait_snap(t0, lambda s: s.root is None, timeout, "dissolve")
    safe = _all_safe_after(ff, others, t0, timeout, "hierarchy dissolved")
    t1 = time.monotonic()
    ff.spawn_agent(victim)
    back = ff.watch.wait_snap(t1, ff.formed, 40.0, "excavator back")
    return {"dissolve": dissolve, "safe": safe, "back": back}


def kill_host(ff: FaultFleet, sid: str, timeout: float = 10.0) -> dict[str, float]:
    """SIGKILL the host while a trainer teaches the Squad controller, restart it: ``safe``
    (fault -> every robot safe), ``back`` (restart -> hierarchy with every robot), ``samples``
    (demonstrations in the journal, all of them there after the restart)."""
    ff.wait_healthy()
    rep = ff.train(sid, "start", controller="Squad@0", library="SquadControl")
    assert rep.ok, rep.error
    for state in ("regroup", "search"):
        rep = ff.train(sid, "switch", state=state)
        assert rep.ok, rep.error
    rep = ff.train(sid, "keep")
    assert rep.ok, rep.error
    samples = int(rep.data["samples"])
    journal = ff.fleet.library / ".training" / f"{sid}.json"
    ff.watch.reset_status()
    t0 = time.monotonic()
    ff.kill("host")
    safe = _all_safe_after(ff, list(ff.robots), t0, timeout, "host killed")
    on_disk = len(json.loads(journal.read_text("utf-8"))["samples"])
    ff.restarts += 1
    t1 = time.monotonic()
    ff.fleet.restart("host", wait=False)
    back = ff.watch.wait_snap(t1, ff.formed, 40.0, "hierarchy after host restart")
    resumed = ff.train(sid, "start", controller="Squad@0")  # no behavior: resume the journal
    assert resumed.ok, resumed.error
    kept = int(resumed.data["samples"])
    assert ff.train(sid, "stop").ok
    assert on_disk == samples == kept, (samples, on_disk, kept)
    return {"safe": safe, "back": back, "samples": float(kept)}


def restart_router(ff: FaultFleet, timeout: float = 40.0) -> dict[str, float]:
    """SIGKILL the router and start it again on the same port: ``back`` (restart -> hierarchy
    with every robot and a fresh state from each)."""
    ff.wait_healthy()
    ff.kill("router")
    ff.restarts += 1
    t1 = time.monotonic()
    ff.fleet.restart("router")  # on its port, until ROUTER_READY
    back = ff.watch.wait_snap(t1, ff.formed, timeout, "hierarchy after router restart")

    def states() -> bool:
        return set(ff.watch.states_since(t1)) == set(ff.robots)

    assert wait_until(states, timeout), sorted(ff.watch.states_since(t1))
    return {"back": back, "states": time.monotonic() - t1}
