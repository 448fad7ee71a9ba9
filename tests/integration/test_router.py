"""`swarm router` as a real process: routing a put, liveliness, and a prompt clean exit."""

from __future__ import annotations

import threading

import pytest
import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.messages import Command
from swarm_agent.wire.session import QOS_COMMAND, FifoInbox, open_session

from .harness import Procs, RouterHandle, router, start_router, wait_until  # noqa: F401

pytestmark = pytest.mark.integration


def test_put_crosses_the_router(router: RouterHandle) -> None:  # noqa: F811
    key = keys.agent_cmd_key("f1", "a1")
    inbox: FifoInbox[Command] = FifoInbox()
    with open_session(router.options()) as sub_s, open_session(router.options()) as pub_s:
        sub = sub_s.declare_subscriber(
            keys.agent_key_selector("f1", "cmd"),
            lambda s: inbox.put(Command.from_wire(s.payload)),
        )
        pub = QOS_COMMAND.declare_publisher(pub_s, key)
        sent = Command(seq=7, behavior="mine", issued_by="Mining@0/0", ts=1.0, ttl=2.0)
        # the subscription needs a moment to reach the publisher through the router
        assert wait_until(lambda: (pub.put(sent.to_wire()), len(inbox) > 0)[1], timeout=5.0)
        got = inbox.get(timeout=1.0)
        assert got == sent
        sub.undeclare()


def test_liveliness_token_appears_and_disappears(router: RouterHandle) -> None:  # noqa: F811
    token_key = keys.alive_key("f1", "archer", "a7")
    events: list[tuple[str, str]] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            events.append((str(sample.key_expr), str(sample.kind)))

    def seen(kind: zenoh.SampleKind) -> bool:
        with lock:
            return (token_key, str(kind)) in events

    with open_session(router.options()) as watcher:
        sub = watcher.liveliness().declare_subscriber(keys.alive_selector("f1"), on_sample)
        holder = zenoh.open(router.options().to_config())
        try:
            # keep a reference: a dropped LivelinessToken object undeclares the token
            token = holder.liveliness().declare_token(token_key)
            assert wait_until(lambda: seen(zenoh.SampleKind.PUT), timeout=5.0)
            replies = list(watcher.liveliness().get(keys.alive_selector("f1"), timeout=2.0))
            live = [keys.parse_alive_key(str(r.ok.key_expr)) for r in replies if r.ok]
            assert live == [("f1", "archer", "a7")]
            assert token is not None
        finally:
            holder.close()  # the token dies with its session: no goodbye message needed
        assert wait_until(lambda: seen(zenoh.SampleKind.DELETE), timeout=5.0)
        sub.undeclare()


def test_router_exits_zero_on_sigterm(tmp_path) -> None:
    procs = Procs(log_dir=tmp_path)
    handle = start_router(procs)
    with open_session(handle.options()) as s:  # a connected client must not delay the exit
        assert s.zid()
        code = procs.stop(handle.proc, timeout=3.0)
    assert code == 0, handle.proc.log()
