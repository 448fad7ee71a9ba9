"""The agent process's side of the wire: subscriptions, publishers, tokens, catch-up queries.

:class:`AgentLink` owns everything ``swarm agent`` declares on its one session. Its callbacks
only decode (``decode_or_count``) and hand messages to inboxes (``FifoInbox`` / ``LatestMap`` /
``LatestSlot``), then set :attr:`AgentLink.wake`; the agent's main loop does the work. Order at
start: subscribers, then catch-up ``get`` s (hierarchy, library), then the liveliness tokens, so
that the host sees an agent only once it listens.

Also here: the wire form of target bindings (:func:`bindings_to_wire` /
:func:`bindings_from_wire`), the target references' own plain-data form.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import zenoh

from swarm_agent.targets import TargetRef
from swarm_agent.wire import keys
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.messages import (
    AgentState,
    Command,
    HierarchySnapshot,
    HostTick,
    LibraryEntry,
    Role,
    decode_or_count,
)
from swarm_agent.wire.session import (
    QOS_LOCKSTEP,
    QOS_TELEMETRY,
    FifoInbox,
    LatestMap,
    LatestSlot,
)

__all__ = ["MAX_PEER_STATES", "PER_KEY_MAX", "AgentLink", "bindings_from_wire", "bindings_to_wire"]

PER_KEY_MAX = 4
"""Up to this many robots, one subscriber per robot key; beyond, shared wildcard subscribers."""
MAX_PEER_STATES = 4096
"""Most other agents' states one agent process keeps (least recently updated evicted)."""


def bindings_to_wire(bindings: Mapping[str, TargetRef]) -> dict[str, dict[str, Any]]:
    """Target bindings as Command.bindings (a ground target's arguments as its ``args`` map)."""
    return {param: ref.to_dict() for param, ref in bindings.items()}


def bindings_from_wire(bindings: Mapping[str, Mapping[str, Any]]) -> dict[str, TargetRef]:
    """Inverse of :func:`bindings_to_wire`; TargetError names a bad binding."""
    return {p: TargetRef.from_dict(d, f"binding {p}") for p, d in bindings.items()}


class AgentLink:
    """Declarations of one agent process on its session.

    Args:
        session: the process's zenoh session.
        fleet: fleet name.
        robots: ``(agent id, agent type)`` of each hosted robot (rows).
        lockstep: whether states go out reliably (the lockstep host waits for them).
        counter: where rejects are counted.
    """

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        robots: Sequence[tuple[str, str]],
        *,
        lockstep: bool,
        counter: RejectCounter,
    ) -> None:
        self.session = session
        self.fleet = keys.validate_name(fleet)
        self.ids = [keys.validate_id(i) for i, _ in robots]
        self.types = [keys.validate_type(t) for _, t in robots]
        self.row_of = {a: i for i, a in enumerate(self.ids)}
        self.counter = counter
        self.wake = threading.Event()
        self.commands: FifoInbox[tuple[int, Command]] = FifoInbox(maxlen=16 * len(self.ids) + 64)
        self.roles: LatestMap[Role] = LatestMap()
        self.host_tick: LatestSlot[HostTick] = LatestSlot()
        self.hierarchy: LatestSlot[HierarchySnapshot] = LatestSlot()
        self.library: FifoInbox[LibraryEntry] = FifoInbox(maxlen=4096)
        #: other agents' states, by id: only those ``want_state`` names (the agent process
        #: keeps the ids it can look up), at most MAX_PEER_STATES: forged ids cost nothing
        self.states: LatestMap[AgentState] = LatestMap(maxlen=MAX_PEER_STATES)
        self.want_state: Callable[[str], bool] | None = None
        self._subs: list[Any] = []
        if len(self.ids) <= PER_KEY_MAX:
            for row, aid in enumerate(self.ids):
                self._subs.append(
                    session.declare_subscriber(keys.agent_cmd_key(fleet, aid), self._on_cmd(row))
                )
                self._subs.append(
                    session.declare_subscriber(keys.agent_role_key(fleet, aid), self._on_role(aid))
                )
        else:
            # every callback subscriber costs a Python thread: many robots share two wildcard
            # subscribers and drop other agents' keys before decoding anything
            for kind, cb in (("cmd", self._on_any_cmd), ("role", self._on_any_role)):
                sel = keys.agent_key_selector(fleet, kind)
                self._subs.append(session.declare_subscriber(sel, cb))
        self._subs.append(session.declare_subscriber(keys.host_tick_key(fleet), self._on_tick))
        self._subs.append(session.declare_subscriber(keys.hierarchy_key(fleet), self._on_hier))
        self._subs.append(
            session.declare_subscriber(keys.library_selector(fleet), self._on_library)
        )
        self._subs.append(
            session.declare_subscriber(keys.agent_key_selector(fleet, "state"), self._on_state)
        )
        qos = QOS_LOCKSTEP if lockstep else QOS_TELEMETRY
        self._state_pubs = [
            qos.declare_publisher(session, keys.agent_state_key(fleet, a)) for a in self.ids
        ]
        self._tokens: list[Any] = []

    # -- callbacks: decode, enqueue, wake ----------------------------------------------------
    def _on_cmd(self, row: int) -> Any:
        def cb(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            msg = decode_or_count(Command, sample.payload, self.counter, str(sample.key_expr))
            if msg is not None:
                # not _heard_host(): only a command the agent accepts (fresh seq) feeds the
                # watchdog, and only the agent knows which seq it applied (AgentProcess.offer)
                self.commands.put((row, msg))
                self.wake.set()

        return cb

    def _ours(self, sample: zenoh.Sample) -> str | None:
        try:
            _, aid, _ = keys.parse_agent_key(str(sample.key_expr))
        except keys.KeyFormatError:
            return None
        return aid if aid in self.row_of else None

    def _on_any_cmd(self, sample: zenoh.Sample) -> None:
        aid = self._ours(sample)
        if aid is not None:
            self._on_cmd(self.row_of[aid])(sample)

    def _on_any_role(self, sample: zenoh.Sample) -> None:
        aid = self._ours(sample)
        if aid is not None:
            self._on_role(aid)(sample)

    def _on_role(self, aid: str) -> Any:
        def cb(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            msg = decode_or_count(Role, sample.payload, self.counter, key, expect={"id": aid})
            if msg is not None:  # checked against the hierarchy by the agent's main loop
                self.roles.put(aid, msg)
                self.wake.set()

        return cb

    def _on_tick(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        msg = decode_or_count(HostTick, sample.payload, self.counter, str(sample.key_expr))
        if msg is not None:  # checked (seqs against the clock) by the agent's main loop
            self.host_tick.put(msg)
            self.wake.set()

    def _on_hier(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        msg = decode_or_count(HierarchySnapshot, sample.payload, self.counter, key)
        if msg is not None:
            self.hierarchy.put(msg)
            self.wake.set()

    def _on_library(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        self._library_sample(str(sample.key_expr), sample.payload)

    def _library_sample(self, key: str, payload: Any) -> None:
        try:
            _, name = keys.parse_library_key(key)
        except keys.KeyFormatError:
            name = None
        expect = None if name is None else {"name": name}
        msg = decode_or_count(LibraryEntry, payload, self.counter, key, expect=expect)
        if msg is not None:
            self.library.put(msg)
            self.wake.set()

    def _on_state(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        try:
            _, aid, _ = keys.parse_agent_key(key)
        except keys.KeyFormatError:
            aid = None
        if aid in self.row_of:
            return  # our own state echoed back: nothing to learn
        msg = decode_or_count(
            AgentState,
            sample.payload,
            self.counter,
            key,
            expect=None if aid is None else {"id": aid},
        )
        want = self.want_state
        if msg is not None and aid is not None and (want is None or want(aid)):
            self.states.put(aid, msg)  # (not an id it never looks up: another world's, forged)

    # -- main-loop calls ----------------------------------------------------------------------
    def catch_up(self, timeout: float = 2.0) -> None:
        """Query the hierarchy and the library (the host may not be up: that is fine)."""
        try:
            for reply in self.session.get(keys.hierarchy_key(self.fleet), timeout=timeout):
                if reply.ok is not None:
                    key = str(reply.ok.key_expr)
                    msg = decode_or_count(HierarchySnapshot, reply.ok.payload, self.counter, key)
                    if msg is not None:
                        self.hierarchy.put(msg)
            self.fetch_library(None, timeout)
        except zenoh.ZError:
            pass  # no route yet: the subscriptions will catch the next publication

    def fetch_library(self, name: str | None, timeout: float = 1.0) -> None:
        """``get`` one library behavior (or, with None, the whole library) into the inbox."""
        sel = (
            keys.library_selector(self.fleet)
            if name is None
            else keys.library_key(self.fleet, name)
        )
        for reply in self.session.get(sel, timeout=timeout):
            if reply.ok is not None:
                self._library_sample(str(reply.ok.key_expr), reply.ok.payload)

    def announce(self) -> None:
        """Declare one liveliness token per robot (kept referenced: dropping one undeclares it)."""
        lv = self.session.liveliness()
        self._tokens = [
            lv.declare_token(keys.alive_key(self.fleet, t, a)) for a, t in zip(self.ids, self.types)
        ]

    def publish_state(self, row: int, payload: bytes) -> None:
        """Put one robot's AgentState payload."""
        self._state_pubs[row].put(payload)

    def close(self) -> None:
        """Undeclare tokens and subscribers (the session close does the rest)."""
        for tok in self._tokens:
            tok.undeclare()
        self._tokens = []
        for s in self._subs:
            s.undeclare()
        self._subs = []
