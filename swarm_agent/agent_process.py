"""``swarm agent``: the robot process. One RobotRuntime over the 1..N robots it hosts.

Each tick (docs/protocol.md, DESIGN.md §3):

1. read a SensorFrame from the hardware (a driver plugin such as ``sim:<world>``, or a
   ``module:Class`` driver), whose codes mean what the ``--domain`` plugin says;
2. ``runtime.observe(frame)``, then publish one ``AgentState`` per robot (stack, flags,
   the features its controller needs, pose, ``cmd_seq``, status);
3. lockstep, robots with a role: wait for ``HostTick(t)`` and for every command the host says
   it sent (``seqs[id]``), up to --lockstep-timeout;
4. apply the newest pending command per robot (``seq`` not above the applied one: dropped and
   counted), ``runtime.step()``, write the actuators back.

Watchdog, per robot: what feeds a robot's watchdog is a command it accepts and, while its
accepted Role says it is allocated, any accepted message from the host (Role heartbeat,
HostTick). Once fed, starving longer than --watchdog seconds (or its last command's ``ttl``)
commands ``Stop`` and reports ``safe:watchdog``; the next feed clears the status, the next
command the behavior. So when the host dies, or the hierarchy dissolves and a robot's role
says unallocated (its controller is gone, its last command is nobody's), the robot goes safe
within the watchdog although the host's heartbeats keep coming. Only what the agent accepts
feeds the watchdog: a command whose seq is fresh and not ahead of the robot's clock by more
than --seq-skew, a Role that agrees with the hierarchy snapshot it names, a HostTick whose seqs
are not ahead of the clock (host-only messages, in the plain profile: docs/protocol.md,
"Host-only messages"). Rejected input is counted: the total rides in every state as
``x_rejects`` and a ``REJECTS {json}`` line (counts by key kind plus statistics) is printed at
exit.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_agent.agent_link import AgentLink, bindings_from_wire
from swarm_agent.context import BatchContext
from swarm_agent.drivers import DriverError, DriverOptions, load_driver
from swarm_agent.errors import EngineError, RegistryError
from swarm_agent.exports import exports_for, feature_key
from swarm_agent.hardware import Hardware, SensorFrame
from swarm_agent.hfa import FeatureSpec
from swarm_agent.library import Library, LibraryError
from swarm_agent.library import LibraryEntry as StoredEntry
from swarm_agent.plugins import DEFAULT_DOMAIN, Domain, PluginError, load_domain
from swarm_agent.robot_runtime import RobotRuntime
from swarm_agent.targets.hierarchy import HierarchyError, HierarchyView, resolve_all
from swarm_agent.wire import keys
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.messages import (
    AgentState,
    Command,
    HierarchySnapshot,
    HostTick,
    LibraryEntry,
    Role,
)
from swarm_agent.wire.session import ZenohOptions

__all__ = ["SAFE_BEHAVIOR", "AgentConfig", "AgentProcess", "release_startup_memory", "run_agent"]

log = logging.getLogger(__name__)

SAFE_BEHAVIOR = "Stop"
"""The mining domain's safe behavior (each domain names its own: ``Domain.safe_behavior``)."""
LIBRARY_KEEP = 4
"""Versions of each behavior a robot keeps (it runs the newest; the host keeps them all)."""
MAX_LIBRARY_NAMES = 1024
"""Most behavior names a robot's library holds: a new name past it is refused and counted."""
_MAX_STACK, _MAX_NAME = 16, 128
#: what reading a frame, taking in messages or stepping can raise on input that passed the
#: decoders but still breaks a computation (an int64 overflow, a wrong type deep in a document):
#: counted as a reject and the loop goes on; a programming error elsewhere still surfaces
_INPUT_ERRORS = (EngineError, ValueError, ArithmeticError, TypeError, KeyError, IndexError)

class AgentProcess:
    """The engine side of ``swarm agent``: commands, watchdog, states, one tick at a time.

    Works without a network (``link=None``) so its logic can be tested directly.

    Args:
        hardware: the driver (:class:`~swarm_agent.hardware.Hardware`).
        link: the wire side, or None.
        domain: what the robots are (:mod:`swarm_agent.plugins`; default: the default
            domain, mining).
        seed: run seed (the robots' random streams are keyed by world id and this).
        lockstep: wait for the host's HostTick on robots that have a role.
        watchdog: seconds of host silence before going safe (0: off).
        lockstep_timeout: longest wait for HostTick and commands per tick.
        counter: reject counter shared with the link and the driver.
        clock: monotonic time source (tests pass a fake).
        seq_skew: seconds a command's ``seq`` (the host's clock in microseconds) may be ahead
            of this robot's wall clock; one further ahead is refused and counted, so a forged
            ``seq`` near the top of the range cannot lock the host out (0: no check).
        wall: wall-clock source in seconds (tests pass a fake).
    """

    def __init__(
        self,
        hardware: Hardware,
        link: AgentLink | None = None,
        *,
        domain: Domain | None = None,
        seed: int = 0,
        lockstep: bool = False,
        watchdog: float = 0.0,
        lockstep_timeout: float = 5.0,
        counter: RejectCounter | None = None,
        clock: Callable[[], float] = time.monotonic,
        seq_skew: float = 10.0,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.hw = hardware
        self.seq_skew = float(seq_skew)
        self.wall = wall
        self.link = link
        self.counter = counter or RejectCounter()
        self.clock = clock
        robots = hardware.robots()
        self.ids = [r.id for r in robots]
        self.types = [r.type for r in robots]
        self.wids = np.array([r.wid for r in robots], dtype=np.int64)
        self.n = len(robots)
        self.row_of = {a: i for i, a in enumerate(self.ids)}
        self.lockstep = lockstep
        self.watchdog = float(watchdog)
        self.lockstep_timeout = float(lockstep_timeout)
        self.library = Library(None, keep=LIBRARY_KEEP)
        self.domain = domain or load_domain()
        self.safe_behavior = self.domain.safe_behavior
        self.runtime = RobotRuntime(
            self.wids,
            seed=seed,
            library=self.library,
            domain=self.domain,
            attributes=hardware.attributes(),
            world_size=hardware.world_size(),
            hier_resolver=self._hier_resolver,
            lookup=self._lookup,
        )
        self.runner = self.runtime.runner
        # agent id <-> world id of every robot we can name (ours, and the sim's catalogue)
        known = dict(hardware.known_ids())
        known.update(zip(self.ids, self.wids.tolist()))
        self.wid_of: dict[str, int] = known
        self.id_of_wid = {w: a for a, w in known.items()}
        if link is not None:  # other agents' states are kept only for ids it can look up
            link.want_state = self.wid_of.__contains__
        self.applied_seq = np.full(self.n, -1, dtype=np.int64)
        self.received_seq = np.full(self.n, -1, dtype=np.int64)
        self.pending: dict[int, Command] = {}
        self.last_host: float | None = None  # the newest feed of any robot's watchdog
        self.cmd_ttl: float | None = None  # the ttl of the newest accepted command
        #: per robot: when its watchdog was last fed (nan: never, the watchdog is not armed),
        #: the ttl of its last accepted command (nan: --watchdog) and whether it went safe
        self.fed = np.full(self.n, np.nan)
        self.ttl = np.full(self.n, np.nan)
        self.safe_rows = np.zeros(self.n, dtype=bool)
        self.tick = -1
        self._lib_version = 0
        #: (controller type, group) -> exported feature specs, for the library as it is now
        #: (cleared on every library change: keys come from roles, i.e. from the network)
        self._exports: dict[tuple[str, int], list[FeatureSpec]] = {}
        self._exports_version = 0
        #: per robot, the Role accepted (it agrees with the hierarchy snapshot it names)
        self.roles: dict[str, Role] = {}
        self._pending_roles: dict[str, Role] = {}  # naming a snapshot not received yet
        self._snap: HierarchySnapshot | None = None  # the snapshot accepted
        self._snap_seen: HierarchySnapshot | None = None  # the newest one looked at
        self._held_tree: tuple[Any, ...] | None = None  # another tree, same version: once
        self._held_view: HierarchyView | None = None
        self._last_index: dict[str, tuple[int, str]] | None = None  # previous library index
        self._fetched: dict[str, float] = {}  # behavior name -> when it was last fetched
        self._host_tick: HostTick | None = None  # the HostTick accepted
        self._ht_seen: HostTick | None = None
        #: per robot, features its current command asks it to report (a trainer's draft)
        self._reported: list[list[FeatureSpec]] = [[] for _ in range(self.n)]
        self._view: HierarchyView | None = None
        #: per robot, Command.issued_by of its last applied command ("" before the first)
        self.commander: list[str] = [""] * self.n
        #: behavior name -> library version the runner runs (a refused hot push keeps the old)
        self.running_version: dict[str, int] = {}
        self.stats: dict[str, int] = {
            "ticks": 0,
            "commands_applied": 0,
            "stale_commands": 0,
            "superseded_commands": 0,
            "bad_commands": 0,
            "watchdog_trips": 0,
            "host_tick_timeouts": 0,
            "feature_errors": 0,
            "step_errors": 0,
            "library_ignored": 0,
            "library_refused": 0,
            "tick_errors": 0,
            "seq_ahead": 0,
            "roles_refused": 0,
            "roles_stale": 0,
            "hierarchy_refused": 0,
            "host_ticks_refused": 0,
            "library_rolled_back": 0,
            "hierarchy_held": 0,
        }

    # -- commands -----------------------------------------------------------------------------
    @property
    def safe(self) -> bool:
        """Whether any robot is in watchdog safe mode."""
        return bool(self.safe_rows.any())

    def host_spoke(self, now: float | None = None, rows: Sequence[int] | None = None) -> None:
        """Feed the watchdog of ``rows`` (default: every robot): the host commanded them, or
        spoke while they hold an allocated role."""
        now = self.clock() if now is None else now
        idx = np.arange(self.n) if rows is None else np.asarray(rows, dtype=np.int64)
        if len(idx) == 0:
            return
        self.last_host = now if self.last_host is None else max(self.last_host, now)
        self.fed[idx] = now
        if self.safe_rows[idx].any():
            self.safe_rows[idx] = False
            log.info("host is back for %d robot(s): watchdog cleared", len(idx))

    def offer(self, row: int, cmd: Command, now: float | None = None) -> bool:
        """Queue ``cmd`` for robot ``row``; False (and counted) if its seq is stale.

        Only an accepted command feeds the watchdog and sets its ttl: a replayed or forged
        stale one (anyone can put on the cmd key) must not keep robots out of safe mode."""
        prev = self.pending.get(row)
        if cmd.seq <= self.applied_seq[row] or (prev is not None and cmd.seq <= prev.seq):
            self.stats["stale_commands"] += 1
            return False
        if cmd.seq > self.seq_horizon():
            # the host numbers commands by its clock: a seq far ahead of ours is forged (or the
            # host's clock is off), and applying it would make every later host command stale
            self.stats["seq_ahead"] += 1
            self._refuse("cmd", "ahead", f"command seq {cmd.seq} for {self.ids[row]} is more "
                         f"than {self.seq_skew:g} s ahead of this robot's clock")  # fmt: skip
            return False
        self.host_spoke(now, [row])
        self.cmd_ttl = cmd.ttl
        self.ttl[row] = np.nan if cmd.ttl is None else cmd.ttl
        if prev is not None:
            self.stats["superseded_commands"] += 1
        self.received_seq[row] = max(int(self.received_seq[row]), cmd.seq)
        self.pending[row] = cmd
        return True

    def seq_horizon(self) -> int:
        """The largest command seq this robot accepts now (its clock plus the skew, in us)."""
        if self.seq_skew <= 0:
            return 1 << 62
        return int((self.wall() + self.seq_skew) * 1e6)

    def _refuse(self, kind: str, reason: str, error: str) -> None:
        self.counter.count(kind, reason, error)
        emit, suppressed = self.counter.should_log(kind)
        if emit:
            more = f" (+{suppressed} suppressed)" if suppressed else ""
            log.warning("refused %s%s: %s", kind, more, error)

    def apply_pending(self) -> None:
        """Run the newest pending command of each robot (robots sharing one, in one call)."""
        if not self.pending:
            return
        groups: dict[tuple[str, str], list[int]] = {}  # same behavior, bindings and report
        for row in sorted(self.pending):
            c = self.pending[row]
            key = (c.behavior, json.dumps([c.bindings, c.report], sort_keys=True))
            groups.setdefault(key, []).append(row)
        for rows in groups.values():
            cmd = self.pending[rows[0]]
            if self._command(rows, cmd):
                self.applied_seq[rows] = [self.pending[r].seq for r in rows]
                self.stats["commands_applied"] += len(rows)
        self.pending.clear()

    def _command(self, rows: list[int], cmd: Command) -> bool:
        try:
            report = [FeatureSpec.from_dict(d, f"report[{i}]") for i, d in enumerate(cmd.report)]
            for spec in report:  # unknown feature names fail here, not at every tick
                if not spec.name.startswith("@"):
                    self.runner.registry.get_feature(spec.name)
            for r in rows:
                self._reported[r] = report
                self.commander[r] = cmd.issued_by
            bindings = bindings_from_wire(cmd.bindings)
            for ref in bindings.values():
                if ref.kind == "ground":  # the engine checks these only when it resolves them
                    self.runner.registry.get_target(ref.name)
            try:
                self.runner.command(rows, cmd.behavior, bindings)
            except RegistryError:
                if self.link is None:
                    raise
                self.link.fetch_library(cmd.behavior)  # a behavior published while we started
                self._absorb_library()
                self.runner.command(rows, cmd.behavior, bindings)
            return True
        except (EngineError, ValueError) as exc:
            self.stats["bad_commands"] += len(rows)
            log.warning("command %r (seq %d) for %d robot(s) failed: %s",
                        cmd.behavior, cmd.seq, len(rows), exc)  # fmt: skip
            return False

    def check_watchdog(self, now: float | None = None) -> bool:
        """Stop the robots whose watchdog starved too long; True when one trips now."""
        now = self.clock() if now is None else now
        limit = np.where(np.isnan(self.ttl), self.watchdog, self.ttl)
        with np.errstate(invalid="ignore"):  # nan (never fed) compares False: not armed
            starving = (now - self.fed > limit) & (limit > 0) & ~self.safe_rows
        rows = np.flatnonzero(starving)
        if len(rows) == 0:
            return False
        for r in rows.tolist():
            self.pending.pop(r, None)
        self.runner.command(rows, self.safe_behavior)
        self.safe_rows[rows] = True
        self.stats["watchdog_trips"] += 1
        log.warning("%d robot(s) unfed for %.1f s (no host, or no role): %s, status safe:watchdog",
                    len(rows), now - float(np.nanmin(self.fed[rows])),
                    self.safe_behavior)  # fmt: skip
        return True

    # -- library and hierarchy -----------------------------------------------------------------
    def add_library_entry(self, msg: LibraryEntry) -> bool:
        """Install a behavior received from the host (HFAs only; joint behaviors are ignored)."""
        if msg.kind != "hfa":
            self.stats["library_ignored"] += 1
            return False
        if msg.name not in self.library and len(self.library.names()) >= MAX_LIBRARY_NAMES:
            self.stats["library_refused"] += 1
            self._refuse("library", "full", f"{msg.name} v{msg.version}: the robot's library "
                         f"already holds {MAX_LIBRARY_NAMES} behaviors")  # fmt: skip
            return False
        try:
            added = self.library.add_entry(
                StoredEntry(msg.name, msg.version, msg.kind, msg.doc, msg.sha256)
            )
        except LibraryError as exc:
            self.counter.count("library", "invalid", f"{msg.name}: {exc}")
            log.warning("library entry %s v%d rejected: %s", msg.name, msg.version, exc)
            return False
        if added:
            self._lib_version += 1
            hfa = self.library.get_hfa(msg.name)
            newest = self.library.entry(msg.name)
            if hfa is not None and newest is not None:
                try:  # robots running it move to it (restarting from Start if its states changed)
                    self.runner.refresh(hfa)
                except EngineError as exc:  # never a crash: they keep running the old version
                    self.stats["library_refused"] += 1
                    self.counter.count("library", "unusable", f"{msg.name} v{msg.version}: {exc}")
                    kept = self.running_version.get(msg.name, 0)
                    log.warning("library %s v%d refused (robots keep v%d): %s",
                                msg.name, msg.version, kept, exc)  # fmt: skip
                else:
                    self.running_version[msg.name] = newest.version
        return added

    def _absorb_library(self) -> None:
        if self.link is not None:
            for msg in self.link.library.drain():
                self.add_library_entry(msg)

    def _hierarchy(self) -> HierarchyView | None:
        """The view of the accepted hierarchy snapshot (see docs/protocol.md, "Host-only
        messages"): the newest one that passes :meth:`_snapshot_problem`; one with the accepted
        version but another tree is taken only once it arrives twice in a row (the host
        re-publishes its snapshot every heartbeat, a one-shot forgery does not; a restarted
        host's first version does). A refused one is counted and the previous one kept."""
        if self.link is None:
            return None
        snap = self.link.hierarchy.latest()
        if snap is None or snap is self._snap_seen:
            return self._view
        self._snap_seen = snap
        tree = self._tree(snap)
        if self._snap is not None and tree == self._tree(self._snap):
            self._snap = snap  # the same hierarchy (its library index may be newer)
            self._held_tree = None  # the host spoke again: a held tree must arrive twice anew
            self._library_index(snap)
            return self._view
        view = None
        try:
            problem = self._snapshot_problem(snap)
            if problem is None and snap.root is not None:
                view = HierarchyView(snap.root)
        except (HierarchyError, ValueError, KeyError, TypeError) as exc:
            problem = str(exc)
        if problem is not None:
            self.stats["hierarchy_refused"] += 1
            self._refuse("hierarchy", "mismatch", f"snapshot v{snap.version}: {problem}")
            return self._view
        held, self._held_tree = self._held_tree, None
        if self._snap is not None and snap.version == self._snap.version and held != tree:
            self._held_tree = tree  # another tree under the version we run: wait for a second
            self._held_view = view
            self.stats["hierarchy_held"] += 1
            return self._view
        self._snap, self._view = snap, view
        self._library_index(snap)
        return self._view

    @staticmethod
    def _tree(snap: HierarchySnapshot) -> tuple[Any, ...]:
        return (snap.version, snap.root, snap.allocated, snap.unallocated)

    def _library_index(self, snap: HierarchySnapshot) -> None:
        """Check the library against the index of two snapshots in a row that agree (so a
        forged index alone changes nothing)."""
        index, self._last_index = self._last_index, snap.library
        if index == snap.library:
            self._check_library(snap)

    def _check_library(self, snap: HierarchySnapshot) -> None:
        """Versions never stay past what the host issued: the snapshot lists the newest version
        and hash of each behavior the host has. A robot drops a version above it (or at it with
        another hash) and runs the host's again, and fetches a version it lacks. A name the
        host does not list is left alone (nothing of the host's commands it)."""
        now = self.clock()
        for name, (wv, ws) in snap.library.items():
            newest = self.library.entry(name)
            if newest is not None and newest.kind != "hfa":
                continue
            if newest is not None and (newest.version, newest.sha256) == (wv, ws):
                continue
            if newest is not None and newest.version >= wv:

                def issued_not(e: StoredEntry, wv: int = wv, ws: str = ws) -> bool:
                    return e.version > wv or (e.version == wv and e.sha256 != ws)

                gone = self.library.discard(name, issued_not)
                self.stats["library_rolled_back"] += 1
                dropped = [e.version for e in gone]
                self._refuse("library", "not_issued",
                             f"{name}: dropped v{dropped}, the host's newest is v{wv}")  # fmt: skip
                self._lib_version += 1
            if self.library.entry(name, wv) is None:
                if self.link is None or now < self._fetched.get(name, -math.inf) + 5.0:
                    continue  # asked recently: the reply (or the next publication) will come
                if len(self._fetched) > 2 * MAX_LIBRARY_NAMES:
                    self._fetched.clear()
                self._fetched[name] = now
                try:  # the host's version, which this robot missed or a forged one displaced
                    self.link.fetch_library(name, timeout=0.5)
                except Exception as exc:  # zenoh.ZError: no route now; a later heartbeat retries
                    log.debug("fetching %s: %s", name, exc)
                self._absorb_library()
            if self.library.entry(name, wv) is None:
                continue
            hfa = self.library.get_hfa(name)
            if hfa is not None and self.running_version.get(name) != wv:
                try:
                    self.runner.refresh(hfa)
                    self.running_version[name] = wv
                except EngineError as exc:
                    log.warning("library %s v%d: robots keep what they run: %s", name, wv, exc)

    def _snapshot_problem(self, snap: HierarchySnapshot) -> str | None:
        """Why ``snap`` cannot be the host's (checked against what this agent knows: its own
        robots' types, and the snapshot's own counts), or None."""
        placed: dict[str, str] = {}  # agent id -> the type of the group it is in

        def walk(node: dict[str, Any]) -> None:
            for g in node["groups"]:
                if g["kind"] == "agent":
                    placed.update(dict.fromkeys(g["members"], g["of"]))
                else:
                    for sub in g["members"]:
                        walk(sub)

        if snap.root is not None:
            walk(snap.root)
        if sum(snap.allocated.values()) != len(placed):
            return f"allocated counts {snap.allocated} disagree with its {len(placed)} members"
        for aid, t in zip(self.ids, self.types):
            if aid in placed and placed[aid] != t:
                return f"it places {aid} (a {t}) in a group of {placed[aid]}"
        return None

    def _take_host_messages(self) -> None:
        """Accept the roles and host ticks that pass the plain profile's checks."""
        link = self.link
        assert link is not None
        self._hierarchy()
        fresh = link.roles.drain_updated()
        for aid, role in (*self._pending_roles.items(), *fresh.items()):
            verdict = self._role_verdict(aid, role)
            self._pending_roles.pop(aid, None)
            if verdict == "ok":
                self.roles[aid] = role
                # the host vouches for the robots it gave a slot (not for the others: item 10)
                self.host_spoke(None, self._allocated_rows())
            elif verdict == "pending":
                self._pending_roles[aid] = role
            elif verdict == "stale":
                self.stats["roles_stale"] += 1
            else:
                self.stats["roles_refused"] += 1
                self._refuse("role", "mismatch", f"role of {aid}: {verdict}")
        ht = link.host_tick.latest()
        if ht is not None and ht is not self._ht_seen:
            self._ht_seen = ht
            horizon = self.seq_horizon()
            ahead = [a for a, q in ht.seqs.items() if q > horizon]
            if ahead:
                self.stats["host_ticks_refused"] += 1
                self._refuse("host_tick", "ahead", f"host tick {ht.tick}: seqs of {ahead[:4]} "
                             f"are ahead of this robot's clock")  # fmt: skip
            else:
                self._host_tick = ht
                self.host_spoke(None, self._allocated_rows())

    def _role_verdict(self, aid: str, role: Role) -> str:
        """``ok``, ``pending`` (its snapshot has not arrived), ``stale`` (an older snapshot's),
        or what contradicts the accepted snapshot."""
        row = self.row_of.get(aid)
        if row is None or role.type != self.types[row]:
            return f"type {role.type!r} is not this robot's"
        snap = self._snap
        if snap is None or role.hierarchy_version > snap.version:
            return "pending"
        if role.hierarchy_version < snap.version:
            return "stale"
        problem = self._role_problem(aid, role, self._view)
        if problem is None:
            return "ok"
        if self._held_tree is not None and self._role_problem(aid, role, self._held_view) is None:
            return "pending"  # it fits the tree held for a second arrival (a restarted host)
        return f"{problem} in snapshot v{snap.version}"

    @staticmethod
    def _role_problem(aid: str, role: Role, view: HierarchyView | None) -> str | None:
        pos = view.position(aid) if view is not None and aid in view else None
        if not role.allocated:
            return None if pos is None else "unallocated, but the snapshot places it"
        want = None if pos is None else (pos[0], pos[0].split("@", 1)[-1], pos[1], pos[2])
        got = (role.controller, role.path, role.group, role.index)
        return None if got == want else f"{got} is not its place {want}"

    def _hier_resolver(
        self, ctx: BatchContext, idx: np.ndarray, level: int, subpath: str
    ) -> list[np.ndarray]:
        view = self._hierarchy()
        empty = np.zeros(0, dtype=np.int64)
        if view is None:
            return [empty] * len(idx)
        table = resolve_all(view, level, subpath)
        out = []
        for i in np.asarray(idx).tolist():
            names = table.get(self.ids[i], ())
            out.append(np.array([self.wid_of[m] for m in names if m in self.wid_of], np.int64))
        return out

    def _lookup(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ctx = self.runtime.ctx
        pos, valid = ctx.frame_lookup(ids)
        if self.link is not None and not valid.all():
            for j in np.flatnonzero(~valid).tolist():
                aid = self.id_of_wid.get(int(ids[j]))
                st = None if aid is None else self.link.states.get(aid)
                if st is not None:
                    pos[j] = st.pose[:2]
                    valid[j] = True
        return pos, valid

    # -- states -------------------------------------------------------------------------------
    def _export_specs(self, row: int) -> list[FeatureSpec]:
        role = self.roles.get(self.ids[row])
        if role is None or not role.allocated:
            return []
        if self._exports_version != self._lib_version:
            self._exports.clear()
            self._exports_version = self._lib_version
        ctype = role.controller.split("@", 1)[0]
        key = (ctype, role.group)
        specs = self._exports.get(key)
        if specs is None:
            hfas = [h for n in self.library.names() if (h := self.library.get_hfa(n)) is not None]
            specs = self._exports[key] = exports_for(hfas, ctype, role.group)
        return specs

    def features(self) -> list[dict[str, float]]:
        """Per robot, the features its controller reads and those its current command asks to
        report (finite by construction)."""
        out: list[dict[str, float]] = [{} for _ in range(self.n)]
        by_spec: dict[str, tuple[FeatureSpec, list[int]]] = {}
        for row in range(self.n):
            for spec in (*self._export_specs(row), *self._reported[row]):
                by_spec.setdefault(feature_key(spec), (spec, []))[1].append(row)
        for fk, (spec, rows) in by_spec.items():
            try:
                vals = self.runner.feature_values(spec, np.asarray(rows, dtype=np.int64))
            except (EngineError, ValueError) as exc:
                self.stats["feature_errors"] += 1
                log.debug("feature %s: %s", fk, exc)
                continue
            vals = np.nan_to_num(np.asarray(vals, dtype=np.float64), nan=0.0, posinf=1e6,
                                 neginf=-1e6)  # fmt: skip
            for r, v in zip(rows, vals.tolist()):
                out[r][fk] = v
        return out

    def status(self, row: int) -> str:
        """``safe:watchdog``, ``training:<sid>`` (a trainer commands it), ``idle`` or ``ok``."""
        if self.safe_rows[row]:
            return "safe:watchdog"
        by = self.commander[row]
        if by.startswith("trainer:"):
            return f"training:{by[8:]}"
        return "idle" if self.runner.root_of[row] < 0 else "ok"

    def version(self, row: int) -> int:
        """Library version of the top-level behavior robot ``row`` runs (0: none / atomic)."""
        r = int(self.runner.root_of[row])
        if r < 0:
            return 0
        name = self.runner.roots[r].hfa.name
        v = self.running_version.get(name)
        if v is None:
            e = self.library.entry(name)
            v = 0 if e is None or e.kind != "hfa" else e.version
        return v

    def state_payloads(self, frame: SensorFrame, ts: float) -> list[bytes]:
        """One AgentState payload per robot for the observed ``frame``."""
        feats = self.features()
        pos, head = frame.pos.tolist(), frame.heading.tolist()
        done, failed = self.runner.done.tolist(), self.runner.failed.tolist()
        extra = {"x_rejects": self.counter.total}
        safe = self.safe_rows.tolist()
        out = []
        for i in range(self.n):
            stack = [s[:_MAX_NAME] for s in self.runner.stack(i) if s][:_MAX_STACK]
            pose = [_finite(pos[i][0]), _finite(pos[i][1]), _finite(head[i])]
            state = AgentState(
                id=self.ids[i],
                type=self.types[i],
                tick=max(0, int(frame.tick)),
                ts=ts,
                stack=tuple(stack),
                flags={"done": done[i], "failed": failed[i], "safe": safe[i]},
                features=feats[i],
                pose=(pose[0], pose[1], pose[2]),
                cmd_seq=int(self.applied_seq[i]),
                status=self.status(i),
                version=self.version(i),
                commander=self.commander[i],
            )
            # values valid by construction (names capped, poses finite): the size cap still holds
            out.append(state.to_wire(check=False, extra=extra))
        return out

    # -- the loop -----------------------------------------------------------------------------
    def service(self) -> None:
        """Take in what the callbacks queued: library, commands, host liveness."""
        link = self.link
        if link is None:
            return
        link.wake.clear()
        try:
            self._absorb_library()
        except _INPUT_ERRORS as exc:
            self._input_error("library", exc)
        for row, cmd in link.commands.drain():
            try:
                self.offer(row, cmd)
            except _INPUT_ERRORS as exc:
                self._input_error("cmd", exc)
        try:
            self._take_host_messages()
        except _INPUT_ERRORS as exc:
            self._input_error("role", exc)

    def _wait(self, done: Callable[[], bool], timeout: float, stop: threading.Event) -> bool:
        deadline = self.clock() + timeout
        while True:
            self.service()
            if done():
                return True
            remaining = deadline - self.clock()
            if remaining <= 0 or stop.is_set():
                return False
            if self.link is not None:
                self.link.wake.wait(min(remaining, 0.05))
            else:
                stop.wait(min(remaining, 0.05))

    def _roles_known(self) -> bool:
        return self.link is not None and all(a in self.roles for a in self.ids)

    def _allocated_rows(self) -> list[int]:
        if self.link is None:
            return []
        return [i for i, a in enumerate(self.ids) if (r := self.roles.get(a)) and r.allocated]

    def _host_ready(self, tick: int, rows: Sequence[int]) -> bool:
        assert self.link is not None
        ht = self._host_tick
        if ht is None or ht.tick < tick:
            return False
        return all(self.received_seq[r] >= ht.seqs.get(self.ids[r], -1) for r in rows)

    def step(self, frame: SensorFrame, stop: threading.Event) -> None:
        """One tick on ``frame``: observe, publish states, [wait for the host], command, act."""
        frame.check_columns(self.domain.columns)  # FrameError (counted): not the domain's frame
        self.runtime.observe(frame)
        self.tick = int(frame.tick)
        self.service()
        self.check_watchdog()
        if self.link is not None:
            for row, data in enumerate(self.state_payloads(frame, time.time())):
                self.link.publish_state(row, data)
        if self.lockstep and self.link is not None:
            rows = self._allocated_rows()
            if rows and not self._wait(
                lambda: self._host_ready(frame.tick, rows), self.lockstep_timeout, stop
            ):
                self.stats["host_tick_timeouts"] += 1
                log.warning("tick %d: no HostTick/commands within %.1f s", frame.tick,
                            self.lockstep_timeout)  # fmt: skip
        self.service()
        self.apply_pending()
        try:
            act = self.runtime.step()
        except _INPUT_ERRORS as exc:  # a behavior that cannot run must not kill us
            self.stats["step_errors"] += 1
            self.counter.count("tick", "step", f"tick {frame.tick}: {type(exc).__name__}: {exc}")
            log.error("tick %d: behaviors failed (%s): robots stopped", frame.tick, exc)
            try:
                self.runner.stop(np.arange(self.n))
            except _INPUT_ERRORS:
                self.runner.root_of[:] = -1
            act = self.runtime.act
            act.clear()
        self.hw.write(frame.tick, act)
        self.stats["ticks"] += 1

    def run(self, stop: threading.Event, *, rate: float = 10.0, role_timeout: float = 0.0) -> None:
        """Tick until ``stop``: paced by the hardware if it is clocked, else at ``rate`` Hz."""
        clocked = bool(getattr(self.hw, "clocked", False))
        period = 1.0 / rate
        next_tick = self.clock()
        first = True
        while not stop.is_set():
            try:
                self.service()
                self.check_watchdog()
                if clocked:
                    frame = self.hw.read(0.1)
                else:
                    wait = next_tick - self.clock()
                    if wait > 0 and stop.wait(wait):
                        break
                    next_tick = max(next_tick + period, self.clock() - period)
                    frame = self.hw.read(0.0)
                if frame is None or stop.is_set():
                    continue
                if first and self.lockstep and self.link is not None and role_timeout > 0:
                    # the first tick decides whether we wait for the host: learn our role first
                    self._await_roles(frame, role_timeout, stop)
                first = False
                self.step(frame, stop)
            except _INPUT_ERRORS as exc:  # one hostile reading or message costs one tick
                self._input_error("tick", exc)

    def _await_roles(self, frame: SensorFrame, timeout: float, stop: threading.Event) -> None:
        """Wait up to ``timeout`` for every robot's Role. The host admits an agent on its token
        *and* its states, so this frame's states go out meanwhile, again every 0.5 s (a host
        that starts later misses the first); the tick publishes them once more."""
        assert self.link is not None
        self.runtime.observe(frame)
        deadline = self.clock() + timeout
        while not stop.is_set():
            for row, data in enumerate(self.state_payloads(frame, time.time())):
                self.link.publish_state(row, data)
            left = deadline - self.clock()
            if left <= 0 or self._wait(self._roles_known, min(0.5, left), stop):
                return

    def _input_error(self, kind: str, exc: BaseException) -> None:
        """Count (as a reject of ``kind``) and log, rate-limited, what broke one tick."""
        self.stats["tick_errors"] += 1
        error = f"{type(exc).__name__}: {exc}"
        self.counter.count(kind, "error", error)
        emit, suppressed = self.counter.should_log(kind)
        if emit:
            more = f" (+{suppressed} suppressed)" if suppressed else ""
            log.error("tick %d: input broke the tick, skipped%s: %s", self.tick, more, error)

    def report(self) -> dict[str, Any]:
        """Reject counts by key kind and statistics (the REJECTS line)."""
        return {"rejects": self.counter.by_kind(), "rejects_total": self.counter.total,
                **self.stats}  # fmt: skip


def _finite(v: float) -> float:
    return v if math.isfinite(v) else 0.0


# ---------------------------------------------------------------------------------------------
# the process (swarm_cli.agent_cmd parses the command line into an AgentConfig)


@dataclass(frozen=True, slots=True)
class AgentConfig:
    """Everything ``swarm agent`` needs: which robots, on which driver, of which domain."""

    driver: str  # an installed driver NAME[:TARGET] ("sim:w1", "loopback") or module:Class
    fleet: str = "f1"  # fleet name: the swarm/<fleet> namespace
    domain: str = DEFAULT_DOMAIN  # the domain plugin (what type and action codes mean)
    robot_ids: tuple[str, ...] = ()  # robots to host by id (else count / id_prefix / skip)
    agent_type: str | None = None  # type filter (sim) or the type to create (drivers)
    count: int = 0  # host this many robots
    id_prefix: str = ""  # only robots whose id starts with this
    skip: int = 0  # skip the first k matching robots
    driver_args: Mapping[str, str] = field(default_factory=dict)  # driver options
    lockstep: bool = False  # wait for the host's HostTick on robots with a role
    rate: float = 10.0  # ticks/s for unclocked drivers
    watchdog: float = 2.0  # host silence before safe (0: off)
    lockstep_timeout: float = 5.0  # longest wait for HostTick and commands per tick
    role_timeout: float = 5.0  # lockstep: how long the first tick waits for the roles
    seq_skew: float = 10.0  # how far (s) a command's seq may be ahead of our clock (0: off)
    seed: int = 0  # run seed
    behavior: str | None = None  # run this behavior from the start (no host)
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def __post_init__(self) -> None:
        if self.rate <= 0 or self.lockstep_timeout <= 0 or self.watchdog < 0 or self.count < 0:
            raise ValueError("--rate/--lockstep-timeout must be > 0, --watchdog/--count >= 0")
        keys.validate_name(self.fleet)
        for i in self.robot_ids:
            keys.validate_id(i)


def run_agent(cfg: AgentConfig, stop: threading.Event | None = None) -> int:
    """Run ``swarm agent`` until ``stop`` (default: SIGINT/SIGTERM); the exit status (0 ok,
    1 zenoh failed, 2 bad configuration: a message on stderr)."""
    from swarm_agent.wire.session import install_signal_handlers, open_session

    try:
        domain = load_domain(cfg.domain)
    except PluginError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if domain.context != "robot":
        print(f"error: domain {domain.name!r} runs in its own batch world, not on robots: "
              "swarm agent needs a robot domain", file=sys.stderr)  # fmt: skip
        return 2
    if stop is None:
        stop = threading.Event()
        restore = install_signal_handlers(stop)
    else:
        restore = lambda: None  # noqa: E731
    counter = RejectCounter()
    proc: AgentProcess | None = None
    try:
        with open_session(cfg.zenoh) as session:
            opts = DriverOptions(
                session=session,
                robot_ids=tuple(cfg.robot_ids),
                count=cfg.count,
                id_prefix=cfg.id_prefix,
                skip=cfg.skip,
                agent_type=cfg.agent_type,
                lockstep=cfg.lockstep,
                seed=cfg.seed,
                counter=counter,
                args=dict(cfg.driver_args),
                domain=domain,
            )
            try:
                hw = load_driver(cfg.driver, opts)
            except (DriverError, ValueError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            robots = [(r.id, r.type) for r in hw.robots()]
            link = AgentLink(session, cfg.fleet, robots, lockstep=cfg.lockstep, counter=counter)
            try:
                proc = AgentProcess(
                    hw,
                    link,
                    domain=domain,
                    seed=cfg.seed,
                    lockstep=cfg.lockstep,
                    watchdog=cfg.watchdog,
                    lockstep_timeout=cfg.lockstep_timeout,
                    counter=counter,
                    seq_skew=cfg.seq_skew,
                )
                link.catch_up()
                proc.service()
                if cfg.behavior:
                    proc.runner.command(np.arange(proc.n), cfg.behavior)
                link.announce()
                release_startup_memory()
                print(f"AGENT_READY fleet={cfg.fleet} n={proc.n} ids={','.join(proc.ids)}",
                      flush=True)  # fmt: skip
                proc.run(stop, rate=cfg.rate, role_timeout=cfg.role_timeout)
            except (EngineError, ValueError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            finally:
                link.close()
                hw.close()
    except Exception as exc:  # zenoh.ZError and friends: report, do not trace back
        if type(exc).__name__ != "ZError":
            raise
        print(f"swarm agent: zenoh: {exc}", file=sys.stderr)
        return 1
    finally:
        restore()
        if proc is not None:
            print(f"REJECTS {json.dumps(proc.report(), sort_keys=True)}", flush=True)
    return 0


def release_startup_memory() -> None:
    """Hand back to the OS what start-up (imports, library fetch and decode) left free.

    A robot's agent lives for days; the heap pages freed after start-up would otherwise stay
    resident. ``malloc_trim`` exists on glibc only; elsewhere this is a garbage collection.
    """
    import ctypes
    import gc

    gc.collect()
    try:
        trim = getattr(ctypes.CDLL(None), "malloc_trim", None)  # the process's own symbols
    except OSError:
        trim = None
    if trim is not None:
        trim(0)
