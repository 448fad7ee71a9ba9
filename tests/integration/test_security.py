"""The TLS + mTLS + access-control profile (deploy/zenoh/router-tls-acl.json5), end to end.

Throw-away certificates from deploy/zenoh/mkcerts.sh, ``swarm router`` with the rendered
profile on a free port, client sessions with the host / trainer / robot certificates.
Each "not delivered" check runs only after the same path delivered an allowed sample, so a
pass means the ACL dropped it, not that the network was slow.
"""

from __future__ import annotations

import json
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from controller_host.demo_library import SQUAD_SPEC
from swarm_agent.wire import keys
from swarm_agent.wire.codec import DecodeError
from swarm_agent.wire.messages import (
    AgentState,
    Command,
    HostRequest,
    TrainEvent,
    TrainReply,
    TrainRequest,
)
from swarm_agent.wire.session import ZenohOptions, open_session

from .harness import REPO, SWARM, Procs, secure_profile, start_router, wait_until

pytestmark = pytest.mark.integration

ZDIR = REPO / "deploy" / "zenoh"
FLEET = "f1"
QUIET = 0.6  # seconds a denied sample gets to (not) arrive after the allowed one did


class Inbox:
    """Keys of received samples, thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._keys: list[str] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._keys.append(str(sample.key_expr))

    def has(self, key: str) -> bool:
        with self._lock:
            return key in self._keys

    def count(self, key: str) -> int:
        with self._lock:
            return self._keys.count(key)


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, ZenohOptions]]:
    """A secured router; yields client options per certificate CN (and 'nocert')."""
    tmp = tmp_path_factory.mktemp("sec")
    prof = secure_profile(tmp)
    certs, port = prof.certs, prof.port
    opts = {cn: ZenohOptions(config_file=str(p)) for cn, p in prof.client_configs.items()}
    opts["nocert"] = ZenohOptions(
        mode="client",
        connect=(f"tls/localhost:{port}",),
        scouting_multicast=False,
        overrides=(("transport/link/tls/root_ca_certificate", f'"{certs}/ca.pem"'),),
    )
    procs = Procs(log_dir=tmp / "logs")
    try:
        start_router(procs, config=prof.router_config)
        yield opts
    finally:
        codes = procs.stop_all()
        assert codes == {"router": 0}


def _put_until(session: zenoh.Session, key: str, payload: bytes, inbox: Inbox) -> bool:
    """Put repeatedly until ``inbox`` saw ``key`` (a new subscription needs time to route)."""

    def attempt() -> bool:
        session.put(key, payload)
        return inbox.has(key)

    return wait_until(attempt, timeout=5.0, interval=0.1)


def test_only_host_commands_robots(secure: dict[str, ZenohOptions]) -> None:
    cmd_key = keys.agent_cmd_key(FLEET, "r1")
    state_key = keys.agent_state_key(FLEET, "r2")
    cmd = Command(seq=1, behavior="mine", issued_by="Mining@0", ts=0.0).to_wire()
    at_robot, at_host = Inbox(), Inbox()
    with (
        open_session(secure["host"]) as host,
        open_session(secure["robot"]) as robot,
        open_session(secure["robot"]) as rogue,
    ):
        robot.declare_subscriber(keys.agent_key_selector(FLEET, "cmd"), at_robot)
        host.declare_subscriber(f"swarm/{FLEET}/**", at_host)
        assert _put_until(host, cmd_key, cmd, at_robot), "host's command never reached the robot"
        state = AgentState(id="r2", type="archer", tick=0, ts=0.0).to_wire()
        assert _put_until(rogue, state_key, state, at_host), "robot state never reached the host"
        before, host_before = at_robot.count(cmd_key), at_host.count(cmd_key)
        for _ in range(3):
            rogue.put(cmd_key, Command(seq=99, behavior="flee", ts=0.0).to_wire())
        time.sleep(QUIET)
        assert at_robot.count(cmd_key) == before  # a robot cannot command another robot
        # nor did the router forward it anywhere (the host only sees its own puts, locally)
        assert at_host.count(cmd_key) == host_before
        rogue.put(keys.agent_role_key(FLEET, "r1"), b"x")
        time.sleep(QUIET)
        assert not at_host.has(keys.agent_role_key(FLEET, "r1"))


def test_only_trainer_reaches_training_keys(secure: dict[str, ZenohOptions]) -> None:
    op_key = keys.train_op_key(FLEET, "s1")
    event_key = keys.train_event_key(FLEET, "s1")
    served: list[str] = []

    def serve(query: zenoh.Query) -> None:
        served.append(str(query.key_expr))
        req = TrainRequest.from_wire(query.payload)
        query.reply(query.key_expr, TrainReply.success({"op": req.op}).to_wire())

    at_trainer, at_host = Inbox(), Inbox()
    with (
        open_session(secure["host"]) as host,
        open_session(secure["trainer"]) as trainer,
        open_session(secure["robot"]) as robot,
    ):
        host.declare_queryable(keys.train_op_selector(FLEET), serve)
        host.declare_subscriber(f"swarm/{FLEET}/train/**", at_host)
        trainer.declare_subscriber(keys.train_event_selector(FLEET), at_trainer)
        request = TrainRequest(sid="s1", op="start", args={"agent": "r1"}).to_wire()

        def ask(session: zenoh.Session) -> list[TrainReply]:
            replies = session.get(op_key, payload=request, timeout=1.0)
            return [TrainReply.from_wire(r.ok.payload) for r in replies if r.ok is not None]

        got: list[TrainReply] = []
        assert wait_until(lambda: got.extend(ask(trainer)) or bool(got), timeout=6.0)
        assert got[0] == TrainReply.success({"op": "start"})
        event = TrainEvent(sid="s1", seq=0, kind="started").to_wire()
        assert _put_until(host, event_key, event, at_trainer), "host's event never reached trainer"

        n_served = len(served)
        assert ask(robot) == []  # the robot's query is dropped at the router
        assert len(served) == n_served
        robot.put(event_key, event)
        robot.put(op_key, request)
        time.sleep(QUIET)
        assert at_trainer.count(event_key) == at_host.count(event_key)  # only the host's events
        assert not at_host.has(op_key)


def test_robot_liveliness_is_visible_to_host(secure: dict[str, ZenohOptions]) -> None:
    alive = keys.alive_key(FLEET, "archer", "r3")
    with open_session(secure["host"]) as host, open_session(secure["robot"]) as robot:
        token = robot.liveliness().declare_token(alive)

        def live() -> list[str]:
            replies = host.liveliness().get(keys.alive_selector(FLEET), timeout=1.0)
            return [str(r.ok.key_expr) for r in replies if r.ok is not None]

        assert wait_until(lambda: alive in live(), timeout=5.0)
        token.undeclare()


def test_client_without_certificate_gets_nothing_through(secure: dict[str, ZenohOptions]) -> None:
    at_host = Inbox()
    key = keys.agent_state_key(FLEET, "intruder")
    with open_session(secure["host"]) as host:
        host.declare_subscriber(f"swarm/{FLEET}/**", at_host)
        try:
            intruder = zenoh.open(secure["nocert"].to_config())
        except zenoh.ZError:
            return  # refused at the TLS handshake: the expected outcome
        try:
            for _ in range(3):
                intruder.put(key, b"x")
            time.sleep(QUIET)
        finally:
            intruder.close()
        assert not at_host.has(key)


def test_rendered_profile_paths_exist() -> None:
    # the profile must reference exactly the files mkcerts.sh makes
    text = (ZDIR / "router-tls-acl.json5").read_text()
    for name in ("certs/server.pem", "certs/server.key", "certs/ca.pem"):
        assert f'"{name}"' in text
    assert isinstance(Path(ZDIR / "mkcerts.sh").stat().st_mode, int)


def test_only_trainer_reaches_the_hosts_catalogue_and_library_ops(
    secure: dict[str, ZenohOptions],
) -> None:
    op_key = keys.host_key(FLEET, "op")

    def serve(query: zenoh.Query) -> None:
        query.reply(query.key_expr, TrainReply.success({"sessions": []}).to_wire())

    with (
        open_session(secure["host"]) as host,
        open_session(secure["trainer"]) as trainer,
        open_session(secure["robot"]) as robot,
    ):
        host.declare_queryable(f"swarm/{FLEET}/host/**", serve)
        request = HostRequest("sessions", {}).to_wire()

        def ask(session: zenoh.Session, key: str) -> list[TrainReply]:
            replies = session.get(key, payload=request, timeout=1.0)
            return [TrainReply.from_wire(r.ok.payload) for r in replies if r.ok is not None]

        got: list[TrainReply] = []
        assert wait_until(lambda: got.extend(ask(trainer, op_key)) or bool(got), timeout=6.0)
        assert got[0].data == {"sessions": []}
        assert ask(trainer, keys.host_key(FLEET, "vocabulary"))
        assert ask(robot, op_key) == []  # a robot cannot roll the library back


def test_a_fleet_runs_under_the_profile(secure: dict[str, ZenohOptions], tmp_path: Path) -> None:
    """Host, sim and one agent process (a squad of 4 robots), each with its own certificate:
    the agent gets the sim's catalogue, the host forms the hierarchy and commands every robot."""
    hier = tmp_path / "squad.json"
    hier.write_text(json.dumps(tomllib.loads(SQUAD_SPEC)))
    world = "wsec"
    robots = ["excavator-0", "infantry-0", "infantry-1", "spotter-0"]

    def cfg(cn: str) -> list[str]:
        return ["--zenoh-config", str(secure[cn].config_file)]

    procs = Procs(log_dir=tmp_path / "logs")
    try:
        host = procs.spawn([*SWARM, "host", "--fleet", FLEET, "--hierarchy", str(hier),
                            "--library", str(tmp_path / "lib"), "--seed-library", "demo",
                            "--debounce", "0.3", *cfg("host")], "host")  # fmt: skip
        sim = procs.spawn([*SWARM, "sim", "serve", "--world", world, "--map", "small",
                           "--seed", "1", *cfg("sim")], "sim")  # fmt: skip
        host.wait_for_line("HOST_READY", 30)
        sim.wait_for_line("SIM_READY", 30)
        ids = [a for r in robots for a in ("--id", r)]
        agent = procs.spawn([*SWARM, "agent", "--fleet", FLEET, *ids,
                             "--hardware", f"sim:{world}", *cfg("robot")], "agent")  # fmt: skip
        agent.wait_for_line("AGENT_READY", 40)
        newest: dict[str, AgentState] = {}
        lock = threading.Lock()

        def on_state(sample: zenoh.Sample) -> None:
            try:
                st = AgentState.from_wire(sample.payload)
            except DecodeError:
                return
            with lock:
                newest[st.id] = st

        def commanded() -> bool:
            with lock:
                return all(
                    a in newest and newest[a].commander.startswith("Squad@")
                    and newest[a].status == "ok"
                    for a in robots
                )  # fmt: skip

        with open_session(secure["trainer"]) as watcher:
            watcher.declare_subscriber(keys.agent_key_selector(FLEET, "state"), on_state)
            assert wait_until(commanded, 40), (newest, agent.log()[-2000:])
        assert agent.popen.poll() is None and host.popen.poll() is None
    finally:
        codes = procs.stop_all()
    assert codes == {"host": 0, "sim": 0, "agent": 0}, codes
