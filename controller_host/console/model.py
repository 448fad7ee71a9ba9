"""The console's picture of one fleet, fed by Zenoh callbacks, read as coalesced deltas.

Every input (an agent's state, a controller's state, the hierarchy, the sim's snapshot, the host
statistics, a liveliness token, a training event) replaces what the model held for that thing
and stamps it with the next value of one sequence counter. A reader remembers the last sequence
number it was sent and asks :meth:`FleetModel.delta` for everything stamped after it, so a slow
reader that skips pushes gets one delta with the newest values instead of a queue of stale
frames. Callbacks only decode and store under a short lock; nothing here blocks on the network.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from swarm_agent.wire import (
    AgentState,
    ControllerState,
    HierarchySnapshot,
    RejectCounter,
    Snapshot,
    TrainEvent,
    decode_or_count,
)
from swarm_agent.wire.keys import (
    KeyFormatError,
    parse_agent_key,
    parse_alive_key,
    parse_controller_state_key,
    parse_train_key,
)

__all__ = ["EVENT_HISTORY", "FleetModel", "hierarchy_members"]

EVENT_HISTORY = 200  # training events kept for late joiners


def hierarchy_members(root: dict[str, Any] | None) -> dict[str, tuple[str, int]]:
    """Agent id -> (controller id, group index) for every agent placed in a NODE tree."""
    out: dict[str, tuple[str, int]] = {}

    def walk(node: dict[str, Any]) -> None:
        cid = f"{node['type']}@{node['path']}"
        for g in node["groups"]:
            for m in g["members"]:
                if g["kind"] == "agent":
                    out[m] = (cid, g["index"])
                else:
                    walk(m)

    if root is not None:
        walk(root)
    return out


class FleetModel:
    """The latest known state of a fleet (thread-safe; see the module docstring).

    Args:
        fleet: the fleet name (``swarm/<fleet>/``).
        world: the sim world name (``sim/<world>/``), or ``""`` without a sim.
        clock: wall clock (seconds), replaceable in tests.
    """

    def __init__(self, fleet: str, world: str = "", *, clock: Callable[[], float] = time.time):
        self.fleet, self.world_name = fleet, world
        self._clock = clock
        self._lock = threading.Lock()
        self._seq = 0
        self.rejects = RejectCounter()
        self.robots: dict[str, dict[str, Any]] = {}
        self.controllers: dict[str, dict[str, Any]] = {}
        self.hierarchy: dict[str, Any] | None = None
        self.world: dict[str, Any] | None = None
        self.stats: dict[str, Any] = {}
        self.events: deque[tuple[int, dict[str, Any]]] = deque(maxlen=EVENT_HISTORY)
        self.counters = {"state_msgs": 0, "controller_msgs": 0, "snapshots": 0, "events": 0}
        self._stamp: dict[tuple[str, str], int] = {}  # (kind, id) -> seq of last change
        self._gone: dict[tuple[str, str], int] = {}  # removed robots / controllers: seq
        self._members: dict[str, tuple[str, int]] = {}
        self.library_seq = 0

    # -- bookkeeping ---------------------------------------------------------------------------
    def _touch(self, kind: str, key: str) -> None:
        self._seq += 1
        self._stamp[(kind, key)] = self._seq
        self._gone.pop((kind, key), None)

    def _drop(self, kind: str, key: str) -> None:
        self._seq += 1
        self._stamp.pop((kind, key), None)
        self._gone[(kind, key)] = self._seq

    @property
    def seq(self) -> int:
        """The sequence number of the newest change."""
        return self._seq

    def _robot(self, aid: str, atype: str) -> dict[str, Any]:
        r = self.robots.get(aid)
        if r is None:
            r = self.robots[aid] = {
                "id": aid,
                "type": atype,
                "alive": False,
                "tick": -1,
                "ts": 0.0,
                "recv": 0.0,
                "stack": [],
                "status": "unknown",
                "commander": "",
                "version": 0,
                "pose": [0.0, 0.0, 0.0],
                "flags": {},
                "features": {},
                "controller": "",
                "group": -1,
                "team": None,
                "health": None,
                "max_health": None,
            }
            m = self._members.get(aid)
            if m is not None:
                r["controller"], r["group"] = m
        return r

    # -- inputs (zenoh callbacks) --------------------------------------------------------------
    def on_agent_state(self, key: str, payload: Any) -> None:
        """A ``swarm/<fleet>/agent/<id>/state`` sample."""
        try:
            _, aid, _ = parse_agent_key(key)
        except KeyFormatError as exc:
            self.rejects.count("state", "invalid", f"{key}: {exc}")
            return
        msg = decode_or_count(AgentState, payload, self.rejects, key, expect={"id": aid})
        if msg is None:
            return
        now = self._clock()
        with self._lock:
            self.counters["state_msgs"] += 1
            r = self._robot(aid, msg.type)
            if msg.tick < r["tick"] and now - r["recv"] < 5.0:
                return  # reordered: an older state (a restarted agent counts again after 5 s)
            r.update(
                type=msg.type,
                tick=msg.tick,
                ts=msg.ts,
                recv=now,
                stack=list(msg.stack),
                status=msg.status,
                commander=getattr(msg, "commander", ""),
                version=getattr(msg, "version", 0),
                pose=list(msg.pose),
                flags=dict(msg.flags),
                features=dict(msg.features),
                cmd_seq=msg.cmd_seq,
            )
            self._touch("robot", aid)

    def on_alive(self, key: str, alive: bool) -> None:
        """A liveliness token of ``swarm/<fleet>/alive/<type>/<id>`` appeared or went away."""
        try:
            _, atype, aid = parse_alive_key(key)
        except KeyFormatError as exc:
            self.rejects.count("alive", "invalid", f"{key}: {exc}")
            return
        with self._lock:
            r = self._robot(aid, atype)
            if r["alive"] != alive:
                r["alive"] = alive
                self._touch("robot", aid)

    def forget_robot(self, aid: str) -> None:
        """Drop a robot from the model (it left long ago)."""
        with self._lock:
            if self.robots.pop(aid, None) is not None:
                self._drop("robot", aid)

    def on_controller_state(self, key: str, payload: Any) -> None:
        """A ``swarm/<fleet>/controller/<id>/state`` sample."""
        try:
            _, cid = parse_controller_state_key(key)
        except KeyFormatError as exc:
            self.rejects.count("controller_state", "invalid", f"{key}: {exc}")
            return
        msg = decode_or_count(ControllerState, payload, self.rejects, key, expect={"id": cid})
        if msg is None:
            return
        now = self._clock()
        with self._lock:
            self.counters["controller_msgs"] += 1
            self.controllers[cid] = {
                "id": cid,
                "type": msg.type,
                "tick": msg.tick,
                "ts": msg.ts,
                "recv": now,
                "stack": list(msg.stack),
                "features": dict(msg.features),
                "flags": dict(msg.flags),
            }
            self._touch("controller", cid)

    def on_hierarchy(self, key: str, payload: Any) -> None:
        """The host's ``HierarchySnapshot`` (publication or query reply)."""
        msg = decode_or_count(HierarchySnapshot, payload, self.rejects, key)
        if msg is None:
            return
        with self._lock:
            if self.hierarchy is not None and msg.version < self.hierarchy["version"]:
                return
            self.hierarchy = {
                "version": msg.version,
                "root": msg.root,
                "allocated": dict(msg.allocated),
                "unallocated": dict(msg.unallocated),
            }
            self._touch("hierarchy", "")
            members = hierarchy_members(msg.root)
            for aid in set(self._members) | set(members):
                r = self.robots.get(aid)
                if r is None:
                    continue
                cid, group = members.get(aid, ("", -1))
                if (r["controller"], r["group"]) != (cid, group):
                    r["controller"], r["group"] = cid, group
                    self._touch("robot", aid)
            self._members = members
            # a controller the new hierarchy no longer has stops being shown
            live = _controller_ids(msg.root)
            for cid in [c for c in self.controllers if c not in live]:
                del self.controllers[cid]
                self._drop("controller", cid)

    def on_snapshot(self, key: str, payload: Any) -> None:
        """The sim's ``Snapshot`` on ``sim/<world>/snapshot``."""
        msg = decode_or_count(Snapshot, payload, self.rejects, key)
        if msg is None:
            return
        n = len(msg.ids)
        robots = [i for i in range(n) if msg.types[i] != "archer"]
        archers = [i for i in range(n) if msg.types[i] == "archer"]
        world = {
            "tick": msg.tick,
            "ts": msg.ts,
            "map_size": msg.map_size,
            "ore": list(msg.ore),
            "robots": {
                "ids": [msg.ids[i] for i in robots],
                "types": [msg.types[i] for i in robots],
                "x": [round(msg.x[i], 1) for i in robots],
                "y": [round(msg.y[i], 1) for i in robots],
                "theta": [round(msg.theta[i], 2) for i in robots],
                "team": [msg.team[i] if msg.team else 0 for i in robots],
                "health": [_ratio(msg, i) for i in robots],
                "disabled": [bool(msg.disabled[i]) if msg.disabled else False for i in robots],
            },
            "archers": {
                "x": [round(msg.x[i], 1) for i in archers],
                "y": [round(msg.y[i], 1) for i in archers],
                "disabled": [bool(msg.disabled[i]) if msg.disabled else False for i in archers],
            },
            "deposits": [
                [d[0], round(d[1], 1), round(d[2], 1), round(d[3], 2)] for d in msg.deposits
            ],
        }
        with self._lock:
            self.counters["snapshots"] += 1
            self.world = world
            self._touch("world", "")
            for i in robots:
                r = self.robots.get(msg.ids[i])
                if r is None:
                    continue
                team = msg.team[i] if msg.team else None
                health = round(msg.health[i], 2)
                maxh = msg.max_health[i] if msg.max_health else None
                if (r["team"], r["health"], r["max_health"]) != (team, health, maxh):
                    r.update(team=team, health=health, max_health=maxh)
                    self._touch("robot", r["id"])

    def on_train_event(self, key: str, payload: Any) -> None:
        """A ``swarm/<fleet>/train/<sid>/event`` sample."""
        try:
            _, sid, _ = parse_train_key(key)
        except KeyFormatError as exc:
            self.rejects.count("train_event", "invalid", f"{key}: {exc}")
            return
        msg = decode_or_count(TrainEvent, payload, self.rejects, key, expect={"sid": sid})
        if msg is None:
            return
        with self._lock:
            self.counters["events"] += 1
            self._seq += 1
            self.events.append(
                (
                    self._seq,
                    {"sid": sid, "seq": msg.seq, "kind": msg.kind, "ts": msg.ts, "data": msg.data},
                )
            )

    def touch_library(self, n: int) -> None:
        """The library changed (a publication seen); frames carry ``library_seq`` then."""
        with self._lock:
            self.library_seq = n
            self._touch("library", "")

    def set_stats(self, stats: dict[str, Any]) -> None:
        """The host's statistics map (``swarm/<fleet>/host/stats``), polled."""
        keep = {k: v for k, v in stats.items() if k not in ("v", "t")}
        with self._lock:
            if keep != self.stats:
                self.stats = keep
                self._touch("stats", "")

    # -- outputs -------------------------------------------------------------------------------
    def delta(self, since: int = 0) -> dict[str, Any]:
        """Everything that changed after sequence ``since`` (0: the whole picture).

        Returns a JSON-ready map: ``seq`` (pass it back next time), ``now`` (server clock),
        ``full``, and only the parts that changed: ``robots`` / ``controllers`` (id -> record),
        ``removed`` (``{"robots": [...], "controllers": [...]}``), ``hierarchy``, ``world``,
        ``stats``, ``events`` (new training events, oldest first).
        """
        with self._lock:
            out: dict[str, Any] = {"t": "frame", "seq": self._seq, "now": self._clock(),
                                   "full": since == 0}  # fmt: skip
            robots = {
                k: dict(r)
                for k, r in self.robots.items()
                if self._stamp.get(("robot", k), 0) > since
            }
            ctrls = {
                k: dict(c)
                for k, c in self.controllers.items()
                if self._stamp.get(("controller", k), 0) > since
            }
            if robots:
                out["robots"] = robots
            if ctrls:
                out["controllers"] = ctrls
            if since:
                gone: dict[str, list[str]] = {}
                for (kind, k), s in self._gone.items():
                    if s > since:
                        gone.setdefault(f"{kind}s", []).append(k)
                if gone:
                    out["removed"] = gone
            if self.hierarchy is not None and self._stamp.get(("hierarchy", ""), 0) > since:
                out["hierarchy"] = self.hierarchy
            if self.world is not None and self._stamp.get(("world", ""), 0) > since:
                out["world"] = self.world
            if self.stats and self._stamp.get(("stats", ""), 0) > since:
                out["stats"] = self.stats
            if self._stamp.get(("library", ""), 0) > since:
                out["library_seq"] = self.library_seq
            events = [e for s, e in self.events if s > since]
            if events:
                out["events"] = events
            return out

    def robot(self, aid: str) -> dict[str, Any] | None:
        """A copy of one robot's record, or None."""
        with self._lock:
            r = self.robots.get(aid)
            return None if r is None else dict(r)

    def controller(self, cid: str) -> dict[str, Any] | None:
        """A copy of one controller's record, or None."""
        with self._lock:
            c = self.controllers.get(cid)
            return None if c is None else dict(c)

    def controller_ids(self) -> set[str]:
        """Every controller id of the current hierarchy (states received or not)."""
        with self._lock:
            return _controller_ids(self.hierarchy["root"] if self.hierarchy else None)

    def summary(self) -> dict[str, Any]:
        """One-line status numbers: agents live / allocated, ore, rejects."""
        with self._lock:
            live = sum(1 for r in self.robots.values() if r["alive"])
            allocated = sum(1 for r in self.robots.values() if r["alive"] and r["controller"])
            ore = sum(self.world["ore"]) if self.world else None
            rejects = self.stats.get("rejects_total")
            return {"live": live, "allocated": allocated, "ore": ore, "host_rejects": rejects,
                    "console_rejects": self.rejects.total}  # fmt: skip


def _ratio(msg: Snapshot, i: int) -> float:
    if msg.max_health and msg.max_health[i] > 0:
        return round(min(1.0, msg.health[i] / msg.max_health[i]), 3)
    return round(msg.health[i], 2)


def _controller_ids(root: dict[str, Any] | None) -> set[str]:
    out: set[str] = set()

    def walk(node: dict[str, Any]) -> None:
        out.add(f"{node['type']}@{node['path']}")
        for g in node["groups"]:
            if g["kind"] == "controller":
                for m in g["members"]:
                    walk(m)

    if root is not None:
        walk(root)
    return out
