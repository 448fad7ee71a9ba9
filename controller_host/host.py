"""``swarm host``: the controller host of a fleet, over Zenoh.

Roster from liveliness tokens (debounced), the scaler on every settled change (agents keep their
slots), a ``HierarchySnapshot`` and a ``Role`` per agent, the controllers' HFAs stepped on the
agents' latest states (:mod:`controller_host.net_subordinates`), joint-behavior ``Command``s
out, ``ControllerState`` per controller, the library served and published, and training over
the network (:mod:`controller_host.training_service`).

Threading: zenoh callbacks only decode and queue (states into a ``LatestMap``, liveliness
samples into a ``FifoInbox``); queryables use FIFO channels. Everything else -- scaling,
stepping, publishing, answering queries -- runs on the one main-loop thread, so the runtime
needs no locks. The loop wakes on any arrival and on its tick deadline.

Reject counters (bad payloads, odd liveliness keys, bad training requests) and the other host
counters are served on ``swarm/<fleet>/host/stats`` (docs/protocol.md, "Host statistics") and
printed on exit.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from controller_host.controllers import controller_library
from controller_host.demo_library import root_behavior_for
from controller_host.demo_library import seed_library as seed_library_demo
from controller_host.host_ops import HostOps
from controller_host.net_subordinates import NetHierarchy
from controller_host.roster import Roster
from controller_host.spec import HierarchySpec, load_spec, spec_from_mapping
from controller_host.training_service import TrainingService
from swarm_agent.errors import EngineError
from swarm_agent.plugins import DEFAULT_DOMAIN, PluginError, load_domain
from swarm_agent.wire import AgentState, RejectCounter, decode_or_count
from swarm_agent.wire.codec import packb
from swarm_agent.wire.keys import (
    KeyFormatError,
    agent_cmd_key,
    agent_key_selector,
    agent_role_key,
    alive_selector,
    controller_state_key,
    controller_state_selector,
    hierarchy_key,
    host_key,
    host_tick_key,
    library_key,
    library_selector,
    parse_agent_key,
    snapshot_key,
    train_op_selector,
)
from swarm_agent.wire.messages import (
    MAX_LIBRARY,
    MAX_MEMBERS,
    Command,
    HierarchySnapshot,
    HostTick,
    LibraryEntry,
    Role,
    Snapshot,
)
from swarm_agent.wire.session import (
    QOS_BULK,
    QOS_COMMAND,
    QOS_LOCKSTEP,
    QOS_TELEMETRY,
    FifoInbox,
    LatestMap,
    ZenohOptions,
    install_signal_handlers,
    open_session,
)

__all__ = ["HostConfig", "HostProcess", "build_config", "host_stats_key", "run_host"]

log = logging.getLogger(__name__)

#: queries each queryable holds for the main loop; past it the oldest is dropped and counted
QUERY_BACKLOG = 1024

#: what a loop step can raise on input that passed the decoders (see HostProcess._guarded)
_LOOP_ERRORS = (EngineError, ValueError, ArithmeticError, TypeError, KeyError, IndexError,
                RecursionError)  # fmt: skip


def host_stats_key(fleet: str) -> str:
    """The host's statistics queryable: ``swarm/<fleet>/host/stats`` (msgpack map)."""
    return host_key(fleet, "stats")


@dataclass(frozen=True, slots=True)
class HostConfig:
    """Everything ``swarm host`` needs besides the zenoh session."""

    fleet: str  # fleet name: the swarm/<fleet>/ namespace
    spec: HierarchySpec  # the hierarchy to scale
    library_dir: Path | None  # behavior library folder (None: in memory, tests)
    root_behavior: str = ""  # what the top controller runs ("" : nothing)
    rate: float = 10.0  # controller ticks per second (realtime clock)
    clock: str = "realtime"  # "realtime" | "lockstep" (tick on the agents' states)
    debounce: float = 0.5  # seconds of roster quiet before rescaling
    lockstep_timeout: float = 1.0  # lockstep: step anyway after this long without everyone
    wait_agents: int = 0  # lockstep: hold the first tick until the roster holds this many
    heartbeat: float = 1.0  # seconds between role re-publications (feeds agent watchdogs)
    seed: int = 0  # controllers' random streams
    command_ttl: float | None = None  # Command.ttl (None: agents' own watchdog)
    journal_dir: Path | None = None  # training journals (default: <library>/.training)
    max_training_sessions: int = 8  # open training sessions at once (a start past it: refused)
    training_idle_timeout: float = 600.0  # a session with no op for this long is stopped
    formation_grace: float = 5.0  # seconds after start before an unformable hierarchy warns
    stale_after: float = 1.0  # a member whose states stopped this long (others' did not) leaves
    max_pending: int = 1024  # liveliness tokens kept while waiting for their agent's first state
    world: str | None = None  # a world whose snapshots training episodes keep (None: none)
    domain: str = DEFAULT_DOMAIN  # the robots' domain plugin (what drafts are checked against)

    def __post_init__(self) -> None:
        if self.rate <= 0:
            raise ValueError(f"rate must be > 0 Hz, got {self.rate}")
        if self.clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be realtime or lockstep, got {self.clock!r}")
        if self.training_idle_timeout <= 0:
            raise ValueError(
                f"training_idle_timeout must be > 0 s, got {self.training_idle_timeout}"
            )
        if self.max_training_sessions < 1:
            n = self.max_training_sessions
            raise ValueError(f"max_training_sessions must be >= 1, got {n}")
        if self.world is not None:
            snapshot_key(self.world)  # a name that is not a key chunk: KeyFormatError (ValueError)
        if self.wait_agents < 0:
            raise ValueError(f"wait_agents must be >= 0, got {self.wait_agents}")
        if self.stale_after < 0 or self.max_pending < 1:
            raise ValueError(f"stale_after must be >= 0 s and max_pending >= 1, got "
                             f"{self.stale_after} and {self.max_pending}")  # fmt: skip


class HostProcess:
    """The host's state and main loop over one open session (see the module docstring)."""

    def __init__(self, config: HostConfig, session: zenoh.Session) -> None:
        self.cfg = config
        self.session = session
        #: the robots' domain: training drafts and joint behaviors are checked against its
        #: vocabulary (PluginError naming the installed domains if unknown)
        self.domain = load_domain(config.domain)
        self.agent_registry = self.domain.registry
        self.rejects = RejectCounter()
        self.library = controller_library(config.library_dir)
        self.roster = Roster(
            config.fleet,
            debounce=config.debounce,
            stale_after=config.stale_after,
            max_pending=config.max_pending,
            rejects=self.rejects,
        )
        self.hs = NetHierarchy(
            config.spec,
            self.library,
            root_behavior=config.root_behavior,
            seed=config.seed,
            ttl=config.command_ttl,
            lockstep_timeout=config.lockstep_timeout,
            wait_agents=config.wait_agents,
            formation_grace=config.formation_grace,
        )
        #: newest state per roster agent: a state whose id holds no live token is dropped (and
        #: counted) in the callback, and the map is bounded anyway, so forged ids cost nothing
        self.states: LatestMap[AgentState] = LatestMap(maxlen=MAX_MEMBERS)
        self._alive: FifoInbox[tuple[str, bool]] = FifoInbox(65536)
        self._unknown: FifoInbox[str] = FifoInbox(1024)  # ids of states with no known token
        self._wake = threading.Event()
        self._lib_out: list[Any] = []
        self.library.listeners.append(self._lib_out.append)
        self._lib_wire: dict[tuple[str, int], bytes] = {}
        self._hier_wire: tuple[Any, bytes] = (None, b"")
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.counters = {"state_msgs": 0, "commands_sent": 0, "commands_held": 0, "queries": 0,
                         "rescales": 0, "loop_errors": 0}  # fmt: skip
        #: queries waiting for the main loop, per queryable: bounded, the oldest dropped and
        #: counted (``queries_dropped``) so a query flood never stalls zenoh's network thread
        self._query_inbox: dict[str, FifoInbox[Any]] = {}
        self.training = TrainingService(self)
        self.ops = HostOps(self)
        #: per robot, the newest command a controller sent it (handed back after training)
        self.last_commands: dict[str, Command] = {}
        self._decl: list[Any] = []
        self._queryables: dict[str, Any] = {}
        self._asked: OrderedDict[str, float] = OrderedDict()  # token queries by id (_ask_token)
        self._ask_window = (0, 0)  # (second, token queries in it)
        #: ids whose token sample arrived, as the zenoh thread sees them (see _heard_token)
        self._heard: dict[str, None] = {}
        self._heard_cap = config.max_pending + MAX_MEMBERS
        #: the world's newest snapshot (HostConfig.world), for training episodes
        self.world_snapshot: Snapshot | None = None

    # -- setup -----------------------------------------------------------------------------
    def start(self) -> None:
        """Declare subscribers and queryables, catch up on liveliness, publish the first state."""
        s, f = self.session, self.cfg.fleet
        self._decl.append(s.declare_subscriber(agent_key_selector(f, "state"), self._on_state))
        live = s.liveliness()
        self._decl.append(live.declare_subscriber(alive_selector(f), self._on_alive, history=True))
        if self.cfg.world:
            key = snapshot_key(self.cfg.world)
            self._decl.append(s.declare_subscriber(key, self._on_world_snapshot))
        for name, key in (
            ("hierarchy", hierarchy_key(f)),
            ("library", library_selector(f)),
            ("controller", controller_state_selector(f)),
            ("stats", host_stats_key(f)),
            ("train", train_op_selector(f)),
            ("vocabulary", host_key(f, "vocabulary")),
            ("library_index", host_key(f, "library_index")),
            ("op", host_key(f, "op")),
        ):
            self._declare_queryable(name, key)
        for reply in live.get(alive_selector(f), timeout=2.0):
            if reply.ok is not None:
                self._alive.put((str(reply.ok.key_expr), True))
        self._apply_alive()
        self._rescale(self.roster.settle_now())
        for e in self.library.entries():
            self._lib_out.append(e)

    def _declare_queryable(self, name: str, key: str) -> None:
        inbox: FifoInbox[Any] = FifoInbox(QUERY_BACKLOG)
        self._query_inbox[name] = inbox
        # a dropped query is finalized as it is let go: its querier gets no reply, at once
        self._queryables[name] = self.session.declare_queryable(key, inbox.put)

    def close(self) -> None:
        """Undeclare everything this host declared (the session is closed by its owner)."""
        self.training.close()
        for obj in [*self._decl, *self._queryables.values(), *self._pubs.values()]:
            try:
                obj.undeclare()
            except zenoh.ZError:
                pass
        self._decl.clear()
        self._queryables.clear()
        self._pubs.clear()

    # -- callbacks (zenoh threads: decode, queue, wake; never block) -------------------------
    def _on_state(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            _, aid, _ = parse_agent_key(key)
        except KeyFormatError as exc:
            self.rejects.count("state", "invalid", f"{key}: {exc}")
            return
        if not self.roster.is_live(aid) and aid not in self._heard:
            self.rejects.count("state", "unknown_agent", f"{key}: no live token for {aid!r}")
            self._unknown.put(aid)  # the main loop may ask for its token (_ask_token)
            return
        msg = decode_or_count(AgentState, sample.payload, self.rejects, key, expect={"id": aid})
        if msg is not None:
            self.states.put(aid, msg)
            self._wake.set()

    def _on_world_snapshot(self, sample: zenoh.Sample) -> None:
        # only the newest matters: episodes keep one every EpisodeRecorder.snapshot_every
        msg = decode_or_count(Snapshot, sample.payload, self.rejects, str(sample.key_expr))
        if msg is not None:
            self.world_snapshot = msg

    def _on_alive(self, sample: zenoh.Sample) -> None:
        key, put = str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
        self._heard_token(key, put)
        self._alive.put((key, put))
        self._wake.set()

    def _heard_token(self, key: str, put: bool) -> None:
        # The roster applies tokens in the main loop; an agent's first states can arrive in
        # between, and must not be taken for states of an id with no token (nor counted so).
        aid = key.rsplit("/", 1)[-1]
        if not put:
            self._heard.pop(aid, None)
        elif len(self._heard) < self._heard_cap:  # a token flood fills it: the roster decides
            self._heard[aid] = None

    # -- main loop -------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set."""
        period = 1.0 / self.cfg.rate
        next_tick = time.monotonic()
        next_beat = time.monotonic() + self.cfg.heartbeat
        while not stop.is_set():
            now = time.monotonic()
            self._guarded("poll", self.poll_once)
            if self.cfg.clock == "realtime" and now >= next_tick:
                self._guarded("tick", self.tick, self.hs.tick + 1)
                next_tick += period
                if next_tick < now:  # fell behind (a slow tick): skip, never burst to catch up
                    next_tick = now + period
            elif self.cfg.clock == "lockstep":
                t = self.hs.lockstep_ready(now)
                if t is not None:
                    self._guarded("tick", self.tick, t)
            if now >= next_beat:
                self._guarded("heartbeat", self.heartbeat)
                next_beat = now + self.cfg.heartbeat
            wait = max(0.0, min(next_tick, next_beat) - time.monotonic())
            if self.cfg.clock == "lockstep":
                wait = min(wait, 0.02)
            self._wake.wait(min(wait, 0.05))
            self._wake.clear()

    def _guarded(self, what: str, fn: Any, *args: Any) -> None:
        """Run one step of the loop; what input that passed the decoders can still raise in it
        (an overflow, a document the engine chokes on) is counted as a ``host`` reject and the
        loop goes on: one message must not stop the fleet's host."""
        try:
            fn(*args)
        except _LOOP_ERRORS as exc:
            self.counters["loop_errors"] += 1
            error = f"{what}: {type(exc).__name__}: {exc}"
            self.rejects.count("host", "error", error)
            emit, suppressed = self.rejects.should_log("host")
            if emit:
                more = f" (+{suppressed} suppressed)" if suppressed else ""
                log.error("host loop step failed, skipped%s: %s", more, error)

    def heartbeat(self) -> None:
        """Re-publish the roles and the hierarchy snapshot (agents' watchdogs and, in the plain
        profile, the repair of a forged snapshot or role within one heartbeat); expire idle
        training sessions."""
        self._put(hierarchy_key(self.cfg.fleet), self.hierarchy_wire(), QOS_BULK)
        self._publish_roles()
        self.training.expire_idle()

    def hierarchy_wire(self) -> bytes:
        """The hierarchy snapshot as published: the scaler's, plus the library as it is now
        (newest version and hash per behavior), so robots drop versions the host never issued.
        Cached until the hierarchy or the library changes."""
        lib = tuple((e.name, e.version, e.sha256) for e in self.library.entries())
        key = (self.hs.snapshot_wire, lib)
        if self._hier_wire[0] != key:
            snap = HierarchySnapshot.from_wire(self.hs.snapshot_wire)
            issued = {n: (v, h) for n, v, h in lib[:MAX_LIBRARY]}
            self._hier_wire = (key, replace(snap, library=issued).to_wire())
        return self._hier_wire[1]

    def poll_once(self) -> None:
        """Roster changes, new states, queries and library publications (no controller tick)."""
        self._apply_alive()
        for aid in self._unknown.drain():
            self._ask_token(aid)
        updated = self.states.drain_updated()
        for aid, st in updated.items():  # a token joins the roster with its agent's states
            if not self.roster.heard(aid, st.type) and self.roster.type_of(aid) is None:
                self._ask_token(aid)
        self.roster.check_stale()
        change = self.roster.poll()
        if change is not None:
            self._rescale(change)
        self.counters["state_msgs"] += len(updated)
        self.hs.update_states(updated.values())
        self.training.on_states(updated)
        self._serve_queries()
        while self._lib_out:
            entry = self._lib_out.pop(0)
            self._publish_library(entry)
            self._refresh_controllers(entry)
        self.hs.check_formation()

    def _apply_alive(self) -> None:
        """Liveliness samples into the roster (a new token is pending until its states come)."""
        for key, alive in self._alive.drain():
            self.roster.apply(key, alive)

    def _put_role(self, aid: str, atype: str) -> None:
        """An unallocated Role to an id that is pending again (dropped by state age): a plain
        put, no declared publisher."""
        role = Role(aid, atype, self.hs.version).to_wire()
        self.session.put(agent_role_key(self.cfg.fleet, aid), role, **QOS_COMMAND.put_kwargs())

    def _ask_token(self, aid: str) -> None:
        """States from an id whose token we do not know (forgotten past the pending bound while
        forged tokens flooded in, or a liveliness sample we missed): ask for that one token,
        at most once per id every 5 s, for a bounded set of ids, and 50 asks a second."""
        now = time.monotonic()
        last = self._asked.get(aid)
        if last is not None and now - last < 5.0:
            return
        second, n = self._ask_window
        if int(now) == second and n >= 50:
            return
        self._ask_window = (int(now), n + 1 if int(now) == second else 1)
        self._asked[aid] = now
        self._asked.move_to_end(aid)
        while len(self._asked) > 1024:
            self._asked.popitem(last=False)
        # any type: the id came from a state key (parsed, so no wildcard in it)
        key = f"{alive_selector(self.cfg.fleet).rsplit('/', 1)[0]}/{aid}"
        try:
            self.session.liveliness().get(key, self._on_token_reply, timeout=2.0)
        except zenoh.ZError as exc:  # closing, or no route now: the next state asks again
            log.debug("token query for %s failed: %s", aid, exc)

    def _on_token_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self._heard_token(str(reply.ok.key_expr), True)
            self._alive.put((str(reply.ok.key_expr), True))
            self._wake.set()

    def _refresh_controllers(self, entry: Any) -> None:
        """A new HFA version reaches the controllers running it (as it reaches the robots); a
        new joint-behavior version restarts, from Start, the behaviors that use it."""
        rt = self.hs.runtime
        if rt is None:
            return
        hfa = self.library.get_hfa(entry.name) if entry.kind == "hfa" else None
        for ctype, runner in rt.controller_runners.items():
            try:
                if hfa is not None:
                    runner.refresh(hfa)
                elif entry.kind == "joint" and entry.version > 1:
                    _recommand_users(runner, entry.name)
            except (EngineError, ValueError) as exc:
                self.rejects.count("library", "unusable", f"{entry.name} v{entry.version}: {exc}")
                log.warning("%s controllers keep running the old %s: %s", ctype, entry.name, exc)
        self.flush_commands()

    def tick(self, t: int) -> None:
        """One controller tick at ``t``: step, send commands, publish controller states."""
        self.hs.step(t)
        self.flush_commands()
        for cid, payload in self.hs.controller_payloads().items():
            self._put(controller_state_key(self.cfg.fleet, cid), payload, QOS_TELEMETRY)
        if self.cfg.clock == "lockstep":
            ht = HostTick(t, time.time(), self.hs.seq_snapshot())
            self._put(host_tick_key(self.cfg.fleet), ht.to_wire(), QOS_LOCKSTEP)

    def flush_commands(self) -> None:
        """Publish every queued Command (latest-wins per agent on the agent side)."""
        for aid, cmd in self.hs.take_commands():
            if not cmd.issued_by.startswith("trainer:"):
                self.last_commands[aid] = cmd
                if self.training.owns_agent(aid):  # the session owns it: held until the stop
                    self.training.hold(aid, cmd)
                    self.counters["commands_held"] += 1
                    continue
            self._put(agent_cmd_key(self.cfg.fleet, aid), cmd.to_wire(check=False), QOS_COMMAND)
            self.counters["commands_sent"] += 1

    # -- rescaling -------------------------------------------------------------------------
    def _rescale(self, change: Any) -> None:
        self.hs.rescale(change, self.states.snapshot())
        self.counters["rescales"] += 1
        for aid in change.left:
            self.states.pop(aid)
            self.last_commands.pop(aid, None)
            for key in (agent_cmd_key(self.cfg.fleet, aid), agent_role_key(self.cfg.fleet, aid)):
                pub = self._pubs.pop(key, None)  # per-id state goes with the agent
                if pub is not None:
                    pub.undeclare()
            atype = self.roster.type_of(aid)
            if atype is not None:  # dropped by state age, token still there: no slot any more
                self._put_role(aid, atype)
        self._put(hierarchy_key(self.cfg.fleet), self.hierarchy_wire(), QOS_BULK)
        self._publish_roles()
        self.flush_commands()
        self.training.on_rescale()
        log.info(
            "hierarchy v%d: %d agents live, joined %s, left %s",
            self.hs.version, len(change.members), list(change.joined), list(change.left),
        )  # fmt: skip

    def _publish_roles(self) -> None:
        for aid, role in self.hs.roles().items():
            self._put(agent_role_key(self.cfg.fleet, aid), role, QOS_COMMAND)

    # -- publishing ------------------------------------------------------------------------
    def _put(self, key: str, payload: bytes, qos: Any) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = qos.declare_publisher(self.session, key)
        pub.put(payload)

    def library_wire(self, entry: Any) -> bytes:
        """The wire form of a library entry (cached: entries are immutable)."""
        k = (entry.name, entry.version)
        w = self._lib_wire.get(k)
        if w is None:
            w = self._lib_wire[k] = LibraryEntry.create(
                entry.name, entry.version, entry.kind, entry.doc
            ).to_wire()
        return w

    def _publish_library(self, entry: Any) -> None:
        self.session.put(
            library_key(self.cfg.fleet, entry.name),
            self.library_wire(entry),
            **QOS_BULK.put_kwargs(),
        )

    def stats(self) -> dict[str, Any]:
        """Counters for the stats queryable, ``--duration`` summaries and the exit log."""
        return {
            "v": 1,
            "t": "host_stats",
            "fleet": self.cfg.fleet,
            "hierarchy_version": self.hs.version,
            "tick": self.hs.tick,
            "roster": len(self.roster.live),
            "roster_pending": len(self.roster.pending),
            "stale_drops": self.roster.stale_drops,
            "roster_evicted": self.roster.evicted,
            "allocated": dict(self.hs.allocated),
            "controllers": len(self.hs.controller_ids()),
            "rejects_total": self.rejects.total,
            "rejects": self.rejects.by_kind(),
            "rejects_by_reason": {f"{k}/{r}": n for (k, r), n in self.rejects.counts().items()},
            "last_reject": self.rejects.last_error[:256],
            "missing_features": self.hs.missing_features(),
            "unsendable_commands": self.hs.unsendable(),
            "controller_errors": self.hs.controller_errors,
            "lockstep_timeouts": self.hs.lockstep_timeouts,
            "library": {e.name: e.version for e in self.library.entries()},
            "library_problems": len(self.library.problems),  # files skipped at load
            "training_sessions": self.training.active(),
            "training_expired": self.training.expired,
            **self.counters,
            "queries_dropped": sum(q.dropped for q in self._query_inbox.values()),
        }

    # -- queries ---------------------------------------------------------------------------
    def _serve_queries(self) -> None:
        f = self.cfg.fleet
        for name, inbox in self._query_inbox.items():
            for query in inbox.drain():
                self.counters["queries"] += 1
                try:
                    if name == "hierarchy":
                        query.reply(hierarchy_key(f), self.hierarchy_wire())
                    elif name == "library":
                        for e in self.library.entries():
                            k = library_key(f, e.name)
                            if zenoh.KeyExpr(k).intersects(query.key_expr):
                                query.reply(k, self.library_wire(e))
                    elif name == "controller":
                        for cid, payload in self.hs.controller_payloads(cached=True).items():
                            k = controller_state_key(f, cid)
                            if zenoh.KeyExpr(k).intersects(query.key_expr):
                                query.reply(k, payload)
                    elif name == "stats":
                        query.reply(host_stats_key(f), packb(self.stats()))
                    elif name == "train":
                        self.training.handle(query)
                    else:
                        self.ops.handle(name, query)
                except zenoh.ZError as exc:  # the querier went away: nothing to do
                    log.debug("reply to %s failed: %s", query.key_expr, exc)
                finally:
                    query.drop()


def _recommand_users(runner: Any, joint: str) -> None:
    """Recompile the roots whose states run joint behavior ``joint`` (compiled with its old
    version) and restart their controllers on them; a row under training keeps its draft."""
    for r, root in list(enumerate(runner.roots)):  # (re-commanding appends the new roots)
        uses = any(
            st.behavior is not None and st.behavior.name == joint
            for node in root.walk()
            for st in node.states
        )
        if not uses:
            continue
        name, binds = runner._key_of_root[r]
        runner._root_keys.pop((name, binds), None)
        rows = [i for i in np.flatnonzero(runner.root_of == r).tolist() if not runner.manual[i]]
        if rows:
            runner.command(rows, name, dict(binds))


# -- CLI ---------------------------------------------------------------------------------------
def build_config(
    *,
    fleet: str,
    hierarchy: str | Path,
    library: str | Path | None = None,
    seed_library: str = "none",
    root_behavior: str | None = None,
    **options: Any,
) -> HostConfig:
    """A :class:`HostConfig` from a hierarchy spec file (.toml, or .json) and a library folder,
    seeding the library with the demo behaviors if ``seed_library == "demo"`` and choosing the
    demo's root behavior when ``root_behavior`` is None and the library has it. ``options``:
    the other HostConfig fields. Raises OSError / ValueError naming the problem."""
    path = Path(hierarchy)
    if path.suffix == ".json":
        spec = spec_from_mapping(json.loads(path.read_text("utf-8")))
    else:
        spec = load_spec(path)
    lib = Path(library) if library else None
    if seed_library not in ("none", "demo"):
        raise ValueError(f"seed_library must be 'none' or 'demo', got {seed_library!r}")
    if seed_library == "demo":
        if lib is None:
            raise ValueError("--seed-library demo needs --library DIR")
        if seed_library_demo(lib, spec):
            log.warning("seeded %s with the demo library", lib)
    root = root_behavior
    if root is None:
        root = root_behavior_for(spec)
        if root and not (lib and any(lib.glob(f"{root}.v*.json"))):
            root = ""
    return HostConfig(fleet=fleet, spec=spec, library_dir=lib, root_behavior=root, **options)


def run_host(cfg: HostConfig, zenoh_options: ZenohOptions, stop: threading.Event | None = None
             ) -> int:  # fmt: skip
    """Run the host until ``stop`` (default: SIGINT/SIGTERM); exit 0 after a clean close, 1 if
    zenoh failed, 2 for an unknown domain."""
    if stop is None:
        stop = threading.Event()
        restore = install_signal_handlers(stop)
    else:
        restore = lambda: None  # noqa: E731
    try:
        with open_session(zenoh_options) as session:
            try:
                host = HostProcess(cfg, session)
            except PluginError as exc:
                print(f"swarm host: {exc}", file=sys.stderr)
                return 2
            try:
                host.start()
                print(
                    f"HOST_READY fleet={cfg.fleet} zid={session.zid()} "
                    f"roster={len(host.roster.live)} hierarchy=v{host.hs.version} "
                    f"library={len(host.library.names())}",
                    flush=True,
                )
                host.run(stop)
            finally:
                st = host.stats()
                host.close()
                print(
                    f"HOST_STATS rejects={st['rejects_total']} {st['rejects']} "
                    f"missing_features={st['missing_features']} "
                    f"commands={st['commands_sent']} rescales={st['rescales']}",
                    flush=True,
                )
    except zenoh.ZError as exc:
        print(f"swarm host: zenoh: {exc}", file=sys.stderr)
        return 1
    finally:
        restore()
    return 0
