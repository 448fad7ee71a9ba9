"""The console's Zenoh side: subscriptions that feed the :class:`FleetModel`, polling, training.

The console is an ordinary Zenoh client of the fleet. It subscribes to agents' and controllers'
states, the hierarchy, liveliness tokens, the sim's snapshots, library publications and training
events; it asks the host's queryables once at start (hierarchy, controller states) and polls the
host statistics. Every training and library operation goes through
:class:`controller_host.trainer_client.TrainerClient` (the host's queryables), never a local
import of the domain.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import msgpack
import zenoh

from controller_host.console.model import FleetModel
from swarm_agent.wire.keys import (
    agent_key_selector,
    alive_selector,
    controller_state_selector,
    hierarchy_key,
    library_selector,
    snapshot_key,
    train_event_selector,
)

__all__ = ["FleetLink", "host_stats_key"]

log = logging.getLogger(__name__)


def host_stats_key(fleet: str) -> str:
    """``swarm/<fleet>/host/stats`` (as controller_host.host defines it)."""
    return f"{hierarchy_key(fleet).rsplit('/', 1)[0]}/host/stats"


class FleetLink:
    """Subscriptions and pollers of one console over an open session.

    Args:
        session: an open zenoh session (owned by the caller).
        model: the model the callbacks feed.
        stats_period: seconds between host statistics queries.
        trainer_timeout: seconds a training / library query may take.
    """

    def __init__(
        self,
        session: zenoh.Session,
        model: FleetModel,
        *,
        stats_period: float = 1.0,
        trainer_timeout: float = 5.0,
    ) -> None:
        self.session, self.model = session, model
        self.stats_period = stats_period
        self.trainer_timeout = trainer_timeout
        self.library_seq = 0  # bumped on every library publication (the page refetches)
        self._decl: list[Any] = []
        self._stop = threading.Event()
        self._poller: threading.Thread | None = None
        self._trainer: Any = None
        self._trainer_lock = threading.Lock()

    def start(self) -> None:
        """Declare the subscribers, ask for the current hierarchy and controllers, poll stats."""
        s, m, f = self.session, self.model, self.model.fleet

        def sub(key: str, fn: Any) -> None:
            self._decl.append(
                s.declare_subscriber(key, lambda smp: fn(str(smp.key_expr), smp.payload))
            )

        sub(agent_key_selector(f, "state"), m.on_agent_state)
        sub(controller_state_selector(f), m.on_controller_state)
        sub(hierarchy_key(f), m.on_hierarchy)
        sub(train_event_selector(f), m.on_train_event)
        sub(library_selector(f), self._on_library)
        if m.world_name:
            sub(snapshot_key(m.world_name), m.on_snapshot)
        self._decl.append(
            s.liveliness().declare_subscriber(
                alive_selector(f),
                lambda smp: m.on_alive(str(smp.key_expr), smp.kind == zenoh.SampleKind.PUT),
                history=True,
            )
        )
        self._poller = threading.Thread(target=self._poll, name="console-poll", daemon=True)
        self._poller.start()

    def _on_library(self, key: str, payload: Any) -> None:
        del key, payload  # the page asks the host's library index; this only says "changed"
        self.library_seq += 1
        self.model.touch_library(self.library_seq)

    def _get(self, key: str, fn: Any, timeout: float = 2.0) -> int:
        n = 0
        try:
            for r in self.session.get(key, timeout=timeout):
                if r.ok is not None:
                    fn(str(r.ok.key_expr), r.ok.payload)
                    n += 1
        except zenoh.ZError as exc:
            log.debug("get %s failed: %s", key, exc)
        return n

    def refresh(self) -> None:
        """Ask the host for the hierarchy and controller states (at start, and if missing)."""
        f = self.model.fleet
        self._get(hierarchy_key(f), self.model.on_hierarchy)
        self._get(controller_state_selector(f), self.model.on_controller_state)

    def _stats(self, key: str, payload: Any) -> None:
        try:
            st = msgpack.unpackb(payload.to_bytes(), raw=False, strict_map_key=True)
        except Exception as exc:  # msgpack raises many types on garbage
            self.model.rejects.count("host_stats", "not_msgpack", f"{key}: {exc}")
            return
        if not isinstance(st, dict) or st.get("t") != "host_stats":
            self.model.rejects.count("host_stats", "invalid", f"{key}: not a host_stats map")
            return
        self.model.set_stats(st)

    def _poll(self) -> None:
        f = self.model.fleet
        self.refresh()
        while not self._stop.is_set():
            self._get(host_stats_key(f), self._stats, timeout=max(0.5, self.stats_period))
            if self.model.hierarchy is None:
                self.refresh()
            self._stop.wait(self.stats_period)

    def trainer(self) -> Any:
        """The fleet's :class:`TrainerClient` (created on first use)."""
        with self._trainer_lock:
            if self._trainer is None:
                from controller_host.trainer_client import TrainerClient

                self._trainer = TrainerClient(
                    self.session, self.model.fleet, timeout=self.trainer_timeout
                )
            return self._trainer

    def close(self) -> None:
        """Stop polling and undeclare (the session is closed by its owner)."""
        self._stop.set()
        if self._poller is not None:
            self._poller.join(5.0)
        for d in self._decl:
            try:
                d.undeclare()
            except zenoh.ZError:
                pass
        self._decl.clear()
