"""Controllers' subordinates over the network: latest agent states in, Commands out.

:class:`NetSubordinates` is the distributed twin of the batch runtime's ``AgentRunnerSource``:
rows are positions in the host's agent list, ``feature(rows, spec)`` reads the newest
``AgentState`` of those agents (``features[feature_key(spec)]``, flags for ``@done`` /
``@failed``, the top of the stack for ``@behavior``) and ``command(rows, ...)`` emits one
``Command`` per agent with that agent's next sequence number.

States are folded into a column table as they are drained (one dict walk per received
message, which decoding costs anyway); controller ticks then read features with numpy takes.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from controller_host.hierarchy_runtime import HierarchyRuntime
from controller_host.roster import RosterChange
from controller_host.scaler import (
    ControllerNode,
    GroupNode,
    InsufficientAgents,
    ScaledHierarchy,
    assign,
    scale,
)
from controller_host.spec import HierarchySpec
from swarm_agent.engine import group_by
from swarm_agent.errors import EngineError
from swarm_agent.exports import feature_key
from swarm_agent.hfa import FeatureSpec
from swarm_agent.library import Library
from swarm_agent.targets import TargetRef
from swarm_agent.targets.hierarchy import HierarchyView
from swarm_agent.wire import (
    AgentState,
    Command,
    ControllerState,
    EncodeError,
    HierarchySnapshot,
    Role,
)
from swarm_agent.wire.messages import MAX_MEMBERS, MAX_SEQ

__all__ = ["FeatureTable", "NetHierarchy", "NetSubordinates", "SeqCounter"]

log = logging.getLogger(__name__)


class SeqCounter:
    """Per-agent command sequence numbers that keep rising across host restarts.

    Agents drop a command whose ``seq`` is not above the last one they applied, so a restarted
    host must not start from 0 again. Numbers follow the host's clock in microseconds
    (``max(last, now_us) + 1``), which rises across restarts by itself; they are never derived
    from what a robot reports (``AgentState.cmd_seq``): one forged state would otherwise push
    every later number to the top of the range (issue 16 item 18). Robots refuse a ``seq``
    ahead of their own clock by more than the allowed skew (``AgentProcess.seq_skew``), so a
    forged command can hold a robot for at most that long before the host's numbers pass it.

    Args:
        base: a fixed clock (tests): numbers are then ``base + 1, base + 2, ...`` per agent.
        clock: wall-clock source in seconds (default ``time.time``).
    """

    def __init__(
        self, base: int | None = None, *, clock: Callable[[], float] | None = None
    ) -> None:
        if base is not None:
            fixed = int(base)
            self._now: Callable[[], int] = lambda: fixed
        else:
            wall = clock or time.time
            self._now = lambda: int(wall() * 1e6)
        self.base = self._now()
        self._last: dict[str, int] = {}
        #: numbers clamped to MAX_SEQ (the clock passed year 2255, or a test's fixed base)
        self.saturated = 0

    def next(self, agent: str) -> int:
        """The next sequence number for ``agent``: above its last one, at least the clock.

        Never above :data:`MAX_SEQ`: past it the counter stays at MAX_SEQ, counted in
        ``saturated``, rather than produce a number no robot decodes and no Command encodes."""
        seq = max(self._last.get(agent, 0), self._now()) + 1
        if seq > MAX_SEQ:
            seq = MAX_SEQ
            self.saturated += 1
            log.warning("command seq for %s saturated at MAX_SEQ", agent)
        self._last[agent] = seq
        return seq

    def last(self, agent: str) -> int | None:
        """The last number sent to ``agent`` (None before the first)."""
        return self._last.get(agent)

    def snapshot(self, agents: Sequence[str]) -> dict[str, int]:
        """Last sent number of each of ``agents`` that got one (for ``HostTick.seqs``)."""
        return {a: self._last[a] for a in agents if a in self._last}


class FeatureTable:
    """Newest per-agent values as columns: features by key, flags, current behavior, tick."""

    def __init__(self, ids: Sequence[str]) -> None:
        self.ids = list(ids)
        self.row = {a: i for i, a in enumerate(self.ids)}
        n = len(self.ids)
        self.states: list[AgentState | None] = [None] * n
        self.tick = np.full(n, -1, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.failed = np.zeros(n, dtype=bool)
        self.behavior = np.full(n, "", dtype=object)
        self.cmd_seq = np.full(n, -1, dtype=np.int64)
        self._cols: dict[str, np.ndarray] = {}
        self._have: dict[str, np.ndarray] = {}

    def update(self, state: AgentState) -> bool:
        """Fold in one state; False if its agent is not in the table."""
        r = self.row.get(state.id)
        if r is None:
            return False
        self.states[r] = state
        self.tick[r] = state.tick
        self.done[r] = bool(state.flags.get("done", False))
        self.failed[r] = bool(state.flags.get("failed", False))
        self.behavior[r] = state.stack[0] if state.stack else ""
        self.cmd_seq[r] = state.cmd_seq
        for k, col in self._cols.items():
            v = state.features.get(k)
            self._have[k][r] = v is not None
            col[r] = 0.0 if v is None else v
        return True

    def column(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(values, present) of feature ``key`` for every row (built on first use)."""
        col = self._cols.get(key)
        if col is None:
            n = len(self.ids)
            col = np.zeros(n)
            have = np.zeros(n, dtype=bool)
            for r, s in enumerate(self.states):
                v = None if s is None else s.features.get(key)
                if v is not None:
                    col[r], have[r] = v, True
            self._cols[key], self._have[key] = col, have
        return col, self._have[key]


Sender = Callable[[str, Command], None]


class NetSubordinates:
    """A :class:`~controller_host.controllers.Subordinates` over agent states and Commands.

    Args:
        table: newest agent states (rows = the host's agent list).
        send: ``send(agent_id, command)``; the host queues and publishes it.
        seqs: sequence numbers shared with every other command source (trainer, host).
        issuer: agent id -> the controller id that commands it (``Command.issued_by``).
        ttl: ``Command.ttl`` (None: the agent's own watchdog default).
    """

    def __init__(
        self,
        table: FeatureTable,
        send: Sender,
        seqs: SeqCounter,
        issuer: Mapping[str, str],
        *,
        ttl: float | None = None,
    ) -> None:
        self.table = table
        self.send = send
        self.seqs = seqs
        self.issuer = dict(issuer)
        self.ttl = ttl
        self.missing = 0  # feature reads of agents whose state lacks the feature
        self.unsendable = 0  # commands whose bindings do not fit the wire contract

    def feature(self, rows: np.ndarray, spec: FeatureSpec) -> np.ndarray:
        """Members' values of ``spec``: published features, flags or current behavior."""
        rows = np.asarray(rows, dtype=np.int64)
        t = self.table
        if spec.name == "@done":
            return t.done[rows].astype(np.float64)
        if spec.name == "@failed":
            return t.failed[rows].astype(np.float64)
        if spec.name == "@behavior":
            want = dict(spec.args).get("behavior")
            return (t.behavior[rows] == want).astype(np.float64)
        col, have = t.column(feature_key(spec))
        self.missing += int(len(rows) - np.count_nonzero(have[rows]))
        return col[rows]

    def command(self, rows: np.ndarray, behavior: str, bindings: Mapping[str, TargetRef]) -> None:
        """One Command per member, each with that agent's next sequence number."""
        wire = {k: t.to_dict() for k, t in bindings.items()}
        now = time.time()
        rows = np.asarray(rows, dtype=np.int64)
        try:  # the bindings are the same for every member: check them once, not per agent
            Command(0, behavior, wire, "host", now, self.ttl).to_wire()
        except EncodeError as exc:
            self.unsendable += len(rows)
            log.error("command %s cannot be sent: %s", behavior, exc)
            return
        for r in rows:
            aid = self.table.ids[int(r)]
            seq = self.seqs.next(aid)
            self.send(
                aid, Command(seq, behavior, wire, self.issuer.get(aid, "host"), now, self.ttl)
            )


class NetHierarchy:
    """The host's hierarchy side: scaled tree, roles, controller runtime over the network.

    Owned by the host's main loop (single-threaded). ``rescale`` runs the scaler on a settled
    roster and rebuilds the controller runtime; ``step`` ticks the controllers; commands they
    emit queue up until the host takes and publishes them.

    Args:
        spec: the hierarchy spec.
        library: behaviors (HFAs and joint behaviors).
        root_behavior: what the top controller is commanded to run after every rescale.
        seed: controllers' random streams.
        ttl: ``Command.ttl`` for controller commands.
        lockstep_timeout: seconds to wait for every agent's state of a tick.
        wait_agents: lockstep: hold the first tick until the roster holds this many agents
            (0: start with whoever is there). A fleet started process by process settles its
            roster in parts; a run that must equal the batch run starts with all of it.
        formation_grace: seconds after start during which an unformable hierarchy is normal
            (agents are still connecting): logged once at info instead of a warning.
        clock: monotonic time source (tests pass a fake).
    """

    def __init__(
        self,
        spec: HierarchySpec,
        library: Library,
        *,
        root_behavior: str = "",
        seed: int = 0,
        ttl: float | None = None,
        lockstep_timeout: float = 1.0,
        wait_agents: int = 0,
        formation_grace: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.spec = spec
        self.clock = clock
        self.started = clock()
        self.formation_grace = float(formation_grace)
        self.unformable = ""  # why the last rescale formed no hierarchy ("" when it did)
        self._told_forming = False
        self._warned_unformable = ""
        self.root_bindings: dict[str, TargetRef] = {}
        self.library = library
        self.root_behavior = root_behavior
        self.seed = seed
        self.ttl = ttl
        self.lockstep_timeout = lockstep_timeout
        if wait_agents < 0:
            raise ValueError(f"wait_agents must be >= 0, got {wait_agents}")
        self.wait_agents = int(wait_agents)
        self.seqs = SeqCounter()
        self.version = 0
        self.tick = -1  # no tick stepped yet: lockstep must step tick 0 too
        self.members: dict[str, str] = {}  # roster: id -> type
        self.assigned: ScaledHierarchy | None = None
        self.view: HierarchyView | None = None
        self.allocated: dict[str, int] = {}
        self.runtime: HierarchyRuntime | None = None
        self.table = FeatureTable([])
        self.subs: NetSubordinates | None = None
        self.memory: dict[str, tuple[str, int]] = {}  # agent -> last slot (path, group)
        self.controller_errors = 0
        self.lockstep_timeouts = 0
        self._missing_before = 0
        self._unsendable_before = 0
        self._cmds: list[tuple[str, Command]] = []
        self._cs: dict[str, bytes] = {}
        self._roles: dict[str, bytes] = {}
        self._pending_t: tuple[int, float] | None = None
        self._last_error = ""
        self.snapshot_wire = HierarchySnapshot(0, None).to_wire()

    # -- rescaling -------------------------------------------------------------------------
    def rescale(self, change: RosterChange, states: Mapping[str, AgentState]) -> bytes:
        """Scale to the settled roster, assign sticky slots, rebuild; returns the snapshot."""
        self.members = dict(change.members)
        known = set(self.spec.agent_types)
        ids = {t: v for t, v in change.ids_by_type().items() if t in known}
        foreign = {t: len(v) for t, v in change.ids_by_type().items() if t not in known}
        counts = {t: len(v) for t, v in ids.items()}
        self.version += 1
        try:
            scaled = scale(self.spec, counts)
            self.assigned = assign(scaled, ids, previous=self._remembered())
        except InsufficientAgents as exc:
            self._unformable(str(exc))
            self.assigned = None
        if self.assigned is None:
            snap = HierarchySnapshot(self.version, None, {}, {**counts, **foreign})
            self.view = None
            self.allocated = {}
        else:
            self.unformable = ""
            d = self.assigned.to_dict()
            d["unallocated"] = {**d["unallocated"], **foreign}
            snap = HierarchySnapshot(self.version, **d)
            self.view = HierarchyView(d["root"], validate=False)
            self.allocated = dict(self.assigned.allocated)
            for aid, slot in self.assigned.placement().items():
                self.memory.pop(aid, None)  # re-inserted last: the dict is oldest-placed first
                self.memory[aid] = slot
            while len(self.memory) > MAX_MEMBERS:  # ids come from tokens: bounded (issue 16)
                del self.memory[next(iter(self.memory))]
        self.snapshot_wire = snap.to_wire()
        self._build(states)
        self._roles = self._role_payloads()
        return self.snapshot_wire

    def _unformable(self, why: str) -> None:
        """No hierarchy can be formed: within the grace period after start (agents are still
        connecting) say so once at info; after it, warn (once per distinct reason)."""
        self.unformable = why
        if self.clock() - self.started < self.formation_grace:
            if not self._told_forming:
                self._told_forming = True
                log.info("hierarchy v%d: waiting for agents to connect (%s)", self.version, why)
        elif why != self._warned_unformable:
            self._warned_unformable = why
            log.warning("hierarchy v%d: no hierarchy (%s)", self.version, why)

    def check_formation(self) -> None:
        """Warn once the grace period is over if the hierarchy is still unformable."""
        if self.unformable and self.assigned is None:
            self._unformable(self.unformable)

    def _remembered(self) -> ScaledHierarchy | None:
        """The last assignment plus every absent agent's last slot, for sticky re-admission."""
        prev = self.assigned
        if prev is None:
            return None
        placed = set(prev.placement())
        extra: dict[tuple[str, int], list[str]] = {}
        for aid, slot in self.memory.items():
            if aid not in placed:
                extra.setdefault(slot, []).append(aid)
        if not extra:
            return prev

        def widen(n: ControllerNode) -> ControllerNode:
            gs = []
            for g in n.groups:
                if g.kind == "agent":
                    mem: tuple[Any, ...] = (*g.members, *extra.get((n.path, g.index), ()))
                else:
                    mem = tuple(widen(m) for m in g.members)
                gs.append(GroupNode(g.index, g.of, g.kind, g.min, g.pref, g.max, g.size, mem))
            return ControllerNode(n.type, n.path, tuple(gs))

        return ScaledHierarchy(widen(prev.root), prev.allocated, prev.unallocated, prev.spec)

    def _build(self, states: Mapping[str, AgentState]) -> None:
        if self.subs is not None:
            self._missing_before += self.subs.missing
            self._unsendable_before += self.subs.unsendable
        self._cs = {}
        if self.view is None or self.assigned is None:
            self.runtime, self.subs, self.table = None, None, FeatureTable([])
            return
        agents = list(self.view.agents)
        self.table = FeatureTable(agents)
        for s in states.values():
            self.table.update(s)
        issuer = {a: self.view.position(a)[0] for a in agents}  # type: ignore[index]
        self.subs = NetSubordinates(self.table, self._queue, self.seqs, issuer, ttl=self.ttl)
        try:
            self.runtime = HierarchyRuntime(
                self.assigned.to_dict()["root"],
                None,
                {a: i for i, a in enumerate(agents)},
                self.library,
                seed=self.seed,
                agent_source=self.subs,
            )
            if self.root_behavior:
                self.runtime.command_root(self.root_behavior, self.root_bindings)
        except (EngineError, ValueError) as exc:
            self._error(f"cannot run root behavior {self.root_behavior!r}: {exc}")

    def _queue(self, aid: str, cmd: Command) -> None:
        self._cmds.append((aid, cmd))

    def _error(self, text: str) -> None:
        self.controller_errors += 1
        if text != self._last_error:  # one line per distinct problem, not one per tick
            log.error("%s", text)
            self._last_error = text

    # -- ticking ---------------------------------------------------------------------------
    def update_states(self, states: Iterable[AgentState]) -> None:
        """Fold newly received agent states into the feature table."""
        for s in states:
            self.table.update(s)

    def step(self, t: int) -> None:
        """One tick of every controller (top-down) at tick ``t``."""
        self.tick = int(t)
        if self.runtime is None:
            return
        try:
            self.runtime.step_controllers(self.tick)
        except (EngineError, ValueError) as exc:
            self._error(f"controller step failed: {exc}")
        self._cs = {}

    def lockstep_ready(self, now: float) -> int | None:
        """Lockstep: the tick to step now (every agent's state of it arrived, or timed out)."""
        tk = self.table.tick
        if len(tk) == 0:
            return None
        if self.tick < 0 and len(self.members) < self.wait_agents:
            return None  # the first tick waits for the whole fleet (``wait_agents``)
        newest = int(tk.max())
        if newest <= self.tick:
            return None
        if self._pending_t is None or self._pending_t[0] != newest:
            self._pending_t = (newest, now)
        if int(tk.min()) >= newest:
            self._pending_t = None
            return newest
        if now - self._pending_t[1] >= self.lockstep_timeout:
            self.lockstep_timeouts += 1
            self._pending_t = None
            return newest
        return None

    def take_commands(self) -> list[tuple[str, Command]]:
        """Commands queued since the last take, oldest first."""
        out, self._cmds = self._cmds, []
        return out

    def send_command(
        self,
        aid: str,
        behavior: str,
        bindings: Mapping[str, Any],
        issued_by: str,
        report: tuple[dict[str, Any], ...] = (),
    ) -> Command:
        """Queue a command from outside the controllers (a trainer), same sequence numbers;
        ``report`` are feature specs the agent publishes while it holds (the draft's)."""
        cmd = Command(self.seqs.next(aid), behavior, dict(bindings), issued_by,
                      time.time(), self.ttl, report)  # fmt: skip
        cmd.to_wire()
        self._cmds.append((aid, cmd))
        return cmd

    def seq_snapshot(self) -> dict[str, int]:
        """Newest sequence number sent to each hierarchy agent (``HostTick.seqs``)."""
        return self.seqs.snapshot(self.table.ids)

    # -- reporting -------------------------------------------------------------------------
    def controller_ids(self) -> list[str]:
        """Every controller id of the current hierarchy."""
        return [] if self.view is None else list(self.view.controllers)

    def controller_states(self) -> dict[str, ControllerState]:
        """One ControllerState per controller: stack, HFA features (by label), flags."""
        out: dict[str, ControllerState] = {}
        if self.runtime is None:
            return out
        now = time.time()
        for ctype, runner in self.runtime.controller_runners.items():
            ids = self.runtime.ids[ctype]
            feats: list[dict[str, float]] = [{} for _ in ids]
            for r, rows in group_by(runner.root_of, np.arange(len(ids))):
                node = runner.roots[r] if r >= 0 else None
                if node is None or not node.features:
                    continue
                try:
                    x = runner.features(node, rows)
                except (EngineError, ValueError) as exc:
                    self._error(f"{ctype} features: {exc}")
                    continue
                labels = [f.label for f in node.features][:_MAX_STATE_FEATURES]
                for i, row in enumerate(rows):
                    feats[int(row)] = {lb: float(v) for lb, v in zip(labels, x[i])}
            for row, cid in enumerate(ids):
                flags = {"done": bool(runner.done[row]), "failed": bool(runner.failed[row])}
                stack = tuple(s[:128] for s in runner.stack(row)[:16])
                out[cid] = ControllerState(cid, ctype, self.tick, now, stack, feats[row], flags)
        return out

    def controller_payloads(self, *, cached: bool = False) -> dict[str, bytes]:
        """Wire form of :meth:`controller_states` (``cached``: reuse this tick's)."""
        if not (cached and self._cs):
            self._cs = {cid: cs.to_wire() for cid, cs in self.controller_states().items()}
        return self._cs

    def _role_payloads(self) -> dict[str, bytes]:
        out: dict[str, bytes] = {}
        for aid, atype in self.members.items():
            pos = None
            if self.view is not None and aid in self.view:
                pos = self.view.position(aid)
            if pos is None:
                role = Role(aid, atype, self.version)
            else:
                cid, group, index = pos
                role = Role(aid, atype, self.version, cid.split("@", 1)[1], group, index, cid)
            out[aid] = role.to_wire()
        return out

    def roles(self) -> dict[str, bytes]:
        """The Role payload of every roster agent (unallocated ones included)."""
        return self._roles

    def missing_features(self) -> int:
        """Feature reads that found no value in the agent's state (read as 0.0)."""
        return self._missing_before + (self.subs.missing if self.subs else 0)

    def unsendable(self) -> int:
        """Commands dropped because their bindings do not fit the wire contract."""
        return self._unsendable_before + (self.subs.unsendable if self.subs else 0)


_MAX_STATE_FEATURES = 256
