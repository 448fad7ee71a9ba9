"""TLS + mTLS + per-identity access control (swarm_cli/certs.py, as ``swarm up`` and ``swarm
certs`` render it), end to end.

A ``swarm router`` with the rendered profile on a free port; client sessions presenting the
certificates of the fleet's identities: ``host``, ``sim``, ``trainer``, ``robot-excavator-0``,
``robot-infantry-0`` (one agent process hosting infantry-0 and infantry-1), ``robot-spotter-0``.
Each "not delivered" check runs only after the same path delivered an allowed sample, so a
pass means the ACL dropped it, not that the network was slow.
"""

from __future__ import annotations

import json
import threading
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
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

from .harness import (
    SWARM,
    Procs,
    SecureProfile,
    rejects_line,
    secure_profile,
    start_router,
    wait_until,
)

pytestmark = pytest.mark.integration

FLEET = "f1"
WORLD = "wsec"
QUIET = 0.6  # seconds a denied sample gets to (not) arrive after the allowed one did
ROBOTS = ["excavator-0", "infantry-0", "infantry-1", "spotter-0"]


class Inbox:
    """Keys and payloads of received samples, thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._got: list[tuple[str, bytes]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._got.append((str(sample.key_expr), bytes(sample.payload.to_bytes())))

    def has(self, key: str, payload: bytes | None = None) -> bool:
        with self._lock:
            return any(k == key and (payload is None or p == payload) for k, p in self._got)

    def count(self, key: str, payload: bytes | None = None) -> int:
        with self._lock:
            return sum(k == key and (payload is None or p == payload) for k, p in self._got)


@dataclass
class Secure:
    prof: SecureProfile
    other: SecureProfile  # another fleet's CA: valid-looking certificates, wrong issuer
    nocert: ZenohOptions

    def __getitem__(self, identity: str) -> ZenohOptions:
        return self.prof.options(identity)


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Secure]:
    """A secured router of fleet f1; yields options per identity (and without a certificate)."""
    tmp = tmp_path_factory.mktemp("sec")
    groups = (("excavator", 1, 1), ("infantry", 2, 2), ("spotter", 1, 1))
    prof = secure_profile(tmp / "f1", fleet=FLEET, world=WORLD, agents=groups)
    other = secure_profile(tmp / "other", fleet=FLEET, world=WORLD, agents=groups)
    nocert = ZenohOptions(
        mode="client",
        connect=(f"tls/127.0.0.1:{prof.port}",),
        scouting_multicast=False,
        overrides=(("transport/link/tls/root_ca_certificate", f'"{prof.certs}/ca.pem"'),),
    )
    procs = Procs(log_dir=tmp / "logs")
    try:
        start_router(procs, config=prof.router_config)
        yield Secure(prof, other, nocert)
    finally:
        codes = procs.stop_all()
        assert codes == {"router": 0}


def _put_until(session: zenoh.Session, key: str, payload: bytes, inbox: Inbox) -> bool:
    """Put repeatedly until ``inbox`` saw ``key`` (a new subscription needs time to route)."""

    def attempt() -> bool:
        session.put(key, payload)
        return inbox.has(key, payload)

    return wait_until(attempt, timeout=5.0, interval=0.1)


def _live(session: zenoh.Session) -> set[str]:
    replies = session.liveliness().get(keys.alive_selector(FLEET), timeout=1.0)
    return {str(r.ok.key_expr) for r in replies if r.ok is not None}


def test_only_the_host_commands_robots(secure: Secure) -> None:
    cmd_key = keys.agent_cmd_key(FLEET, "infantry-0")
    role_key = keys.agent_role_key(FLEET, "infantry-0")
    cmd = Command(seq=1, behavior="mine", issued_by="Mining@0", ts=0.0).to_wire()
    at_robot = Inbox()
    with (
        open_session(secure["host"]) as host,
        open_session(secure["robot-infantry-0"]) as robot,
        open_session(secure["robot-spotter-0"]) as peer,
        open_session(secure["sim"]) as sim,
        open_session(secure["trainer"]) as trainer,
    ):
        robot.declare_subscriber(keys.agent_key_selector(FLEET, "cmd"), at_robot)
        robot.declare_subscriber(keys.agent_key_selector(FLEET, "role"), at_robot)
        assert _put_until(host, cmd_key, cmd, at_robot), "host's command never reached the robot"
        assert _put_until(host, role_key, b"role", at_robot), "host's role never reached it"
        forged = Command(seq=99, behavior="flee", ts=0.0).to_wire()
        for rogue in (peer, sim, trainer):  # another robot, the sim, a trainer
            for _ in range(3):
                rogue.put(cmd_key, forged)
                rogue.put(role_key, b"forged")
        time.sleep(QUIET)
        assert at_robot.count(cmd_key, forged) == 0
        assert at_robot.count(role_key, b"forged") == 0


def test_a_robot_puts_only_its_own_state_sensors_actuation_and_token(secure: Secure) -> None:
    at_host, at_sim, at_robot = Inbox(), Inbox(), Inbox()
    with (
        open_session(secure["host"]) as host,
        open_session(secure["sim"]) as sim,
        open_session(secure["robot-excavator-0"]) as victim,
        open_session(secure["robot-infantry-0"]) as pair,  # hosts infantry-0 and infantry-1
        open_session(secure["robot-spotter-0"]) as rogue,
    ):
        host.declare_subscriber(keys.agent_key_selector(FLEET, "state"), at_host)
        sim.declare_subscriber(keys.actuate_selector(WORLD), at_sim)
        victim.declare_subscriber(keys.sensors_selector(WORLD), at_robot)
        own = keys.agent_state_key(FLEET, "spotter-0")
        assert _put_until(rogue, own, b"mine", at_host), "a robot's own state never arrived"
        assert _put_until(rogue, keys.actuate_key(WORLD, "spotter-0"), b"mine", at_sim)
        # an agent process hosting two robots may publish for both of them
        assert _put_until(pair, keys.agent_state_key(FLEET, "infantry-1"), b"mine", at_host)
        assert _put_until(sim, keys.sensors_key(WORLD, "excavator-0"), b"sim", at_robot)
        forged = {
            keys.agent_state_key(FLEET, "excavator-0"): at_host,
            keys.actuate_key(WORLD, "excavator-0"): at_sim,
            keys.sensors_key(WORLD, "excavator-0"): at_robot,
        }
        for _ in range(3):
            for key in forged:
                rogue.put(key, b"forged")
                pair.put(key, b"forged")
        own_token = keys.alive_key(FLEET, "spotter", "spotter-0")
        tokens = [rogue.liveliness().declare_token(own_token)]
        ghosts = [keys.alive_key(FLEET, "excavator", "excavator-0"),
                  keys.alive_key(FLEET, "spotter", "spotter-9")]  # fmt: skip
        tokens += [rogue.liveliness().declare_token(g) for g in ghosts]
        assert wait_until(lambda: own_token in _live(host), timeout=5.0)
        time.sleep(QUIET)
        for key, inbox in forged.items():
            assert inbox.count(key, b"forged") == 0, key
        assert not set(ghosts) & _live(host)
        for t in tokens:
            t.undeclare()


def test_the_sim_and_the_host_cannot_forge_each_others_keys(secure: Secure) -> None:
    at_robot, at_watch = Inbox(), Inbox()
    with (
        open_session(secure["host"]) as host,
        open_session(secure["sim"]) as sim,
        open_session(secure["robot-excavator-0"]) as robot,
        open_session(secure["trainer"]) as watcher,
        open_session(secure["sim"]) as sim2,
    ):
        robot.declare_subscriber(keys.sensors_selector(WORLD), at_robot)
        watcher.declare_subscriber(keys.agent_key_selector(FLEET, "state"), at_watch)
        assert _put_until(sim, keys.sensors_key(WORLD, "excavator-0"), b"ok", at_robot)
        state_key = keys.agent_state_key(FLEET, "excavator-0")
        assert _put_until(robot, state_key, b"ok", at_watch)
        sim_sub = Inbox()  # another sim session: a session's own puts are delivered locally
        sim2.declare_subscriber(keys.actuate_selector(WORLD), sim_sub)
        assert _put_until(robot, keys.actuate_key(WORLD, "excavator-0"), b"ok", sim_sub)
        for _ in range(3):
            host.put(keys.sensors_key(WORLD, "excavator-0"), b"forged")  # the host is no sim
            host.put(state_key, b"forged")  # nor a robot
            sim.put(keys.actuate_key(WORLD, "excavator-0"), b"forged")  # the sim is no robot
            sim.put(state_key, b"forged")
        time.sleep(QUIET)
        assert at_robot.count(keys.sensors_key(WORLD, "excavator-0"), b"forged") == 0
        assert at_watch.count(state_key, b"forged") == 0
        assert sim_sub.count(keys.actuate_key(WORLD, "excavator-0"), b"forged") == 0


def test_only_a_trainer_asks_and_only_the_host_sends_training_events(secure: Secure) -> None:
    op_key = keys.train_op_key(FLEET, "s1")
    event_key = keys.train_event_key(FLEET, "s1")
    served: list[str] = []

    def serve(query: zenoh.Query) -> None:
        served.append(str(query.key_expr))
        req = TrainRequest.from_wire(query.payload)
        query.reply(query.key_expr, TrainReply.success({"op": req.op}).to_wire())

    at_trainer = Inbox()
    with (
        open_session(secure["host"]) as host,
        open_session(secure["trainer"]) as trainer,
        open_session(secure["console"]) as other_trainer,
        open_session(secure["robot-infantry-0"]) as robot,
        open_session(secure["sim"]) as sim,
    ):
        host.declare_queryable(keys.train_op_selector(FLEET), serve)
        trainer.declare_subscriber(keys.train_event_selector(FLEET), at_trainer)
        request = TrainRequest(sid="s1", op="start", args={"agent": "infantry-0"}).to_wire()

        def ask(session: zenoh.Session) -> list[TrainReply]:
            replies = session.get(op_key, payload=request, timeout=1.0)
            return [TrainReply.from_wire(r.ok.payload) for r in replies if r.ok is not None]

        got: list[TrainReply] = []
        assert wait_until(lambda: got.extend(ask(trainer)) or bool(got), timeout=6.0)
        assert got[0] == TrainReply.success({"op": "start"})
        event = TrainEvent(sid="s1", seq=0, kind="started").to_wire()
        assert _put_until(host, event_key, event, at_trainer), "host's event never reached trainer"

        n_served = len(served)
        assert ask(robot) == [] and ask(sim) == []  # dropped at the router
        assert len(served) == n_served
        forged = TrainEvent(sid="s1", seq=7, kind="stopped").to_wire()
        for rogue in (other_trainer, robot, sim):  # a trainer cannot forge the host's events
            rogue.put(event_key, forged)
            rogue.put(op_key, request)
        time.sleep(QUIET)
        assert at_trainer.count(event_key, forged) == 0


def test_clients_without_the_fleets_certificate_get_nothing_through(secure: Secure) -> None:
    at_host = Inbox()
    key = keys.agent_state_key(FLEET, "excavator-0")
    with open_session(secure["host"]) as host, open_session(secure["robot-excavator-0"]) as ok:
        host.declare_subscriber(keys.agent_key_selector(FLEET, "state"), at_host)
        assert _put_until(ok, key, b"ok", at_host)
        # no certificate, and a certificate of the same name from another fleet's CA
        for opts in (secure.nocert, secure.other.options("robot-excavator-0")):
            conf = opts.to_config()
            conf.insert_json5(
                "connect/endpoints", json.dumps([f"tls/127.0.0.1:{secure.prof.port}"])
            )
            try:
                intruder = zenoh.open(conf)
            except zenoh.ZError:
                continue  # refused at the TLS handshake: the expected outcome
            try:
                for _ in range(3):
                    intruder.put(key, b"intruder")
                time.sleep(QUIET)
            finally:
                intruder.close()
        assert at_host.count(key, b"intruder") == 0


def test_only_a_trainer_reaches_the_hosts_catalogue_and_library_ops(secure: Secure) -> None:
    op_key = keys.host_key(FLEET, "op")

    def serve(query: zenoh.Query) -> None:
        query.reply(query.key_expr, TrainReply.success({"sessions": []}).to_wire())

    with (
        open_session(secure["host"]) as host,
        open_session(secure["trainer"]) as trainer,
        open_session(secure["robot-infantry-0"]) as robot,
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


def test_a_fleet_runs_under_the_profile_and_a_hostile_client_gets_nothing_accepted(
    secure: Secure, tmp_path: Path
) -> None:
    """Host, sim and three agent processes (a squad of 4 robots), each with its own identity:
    the host forms the hierarchy and commands every robot. Then valid certificates of the wrong
    identity (another robot, the sim, a trainer) send commands, states, sensors, tokens and
    training: none is accepted (no robot follows, no ghost, no session, 0 rejects counted)."""
    hier = tmp_path / "squad.json"
    hier.write_text(json.dumps(tomllib.loads(SQUAD_SPEC)))

    def cfg(identity: str) -> list[str]:
        return ["--zenoh-config", str(secure.prof.client_configs[identity])]

    procs = Procs(log_dir=tmp_path / "logs")
    try:
        host = procs.spawn([*SWARM, "host", "--fleet", FLEET, "--hierarchy", str(hier),
                            "--library", str(tmp_path / "lib"), "--seed-library", "demo",
                            "--debounce", "0.3", *cfg("host")], "host")  # fmt: skip
        sim = procs.spawn([*SWARM, "sim", "serve", "--world", WORLD, "--map", "small",
                           "--seed", "1", *cfg("sim")], "sim")  # fmt: skip
        host.wait_for_line("HOST_READY", 30)
        sim.wait_for_line("SIM_READY", 30)
        agents = {}
        for ident, ids in (("robot-excavator-0", ["excavator-0"]),
                           ("robot-infantry-0", ["infantry-0", "infantry-1"]),
                           ("robot-spotter-0", ["spotter-0"])):  # fmt: skip
            who = [a for r in ids for a in ("--id", r)]
            agents[ident] = procs.spawn([*SWARM, "agent", "--fleet", FLEET, *who, "--hardware",
                                         f"sim:{WORLD}", *cfg(ident)], ident)  # fmt: skip
        for p in agents.values():
            p.wait_for_line("AGENT_READY", 40)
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
                    for a in ROBOTS
                )  # fmt: skip

        witness = Witness(set(FORGED.values()))
        with open_session(secure["trainer"]) as watcher, open_session(secure["record"]) as rec:
            watcher.declare_subscriber(keys.agent_key_selector(FLEET, "state"), on_state)
            rec.declare_subscriber(f"swarm/{FLEET}/**", witness)  # sees all that is routed
            rec.declare_subscriber(f"sim/{WORLD}/**", witness)
            assert wait_until(commanded, 40), (newest, agents["robot-infantry-0"].log()[-2000:])
            seen_before = witness.legit
            _attack(secure, n=200)
            time.sleep(1.0)  # the agents step on what (did not) arrive
            assert witness.legit > seen_before  # the witness was listening during the attack
            assert witness.forged == {}, witness.forged  # no forged sample was routed anywhere
            assert commanded(), newest  # every robot still follows the Squad, none fled
            assert _live(watcher) == {keys.alive_key(FLEET, r.split("-")[0], r) for r in ROBOTS}
            reply = next(iter(watcher.get(keys.host_key(FLEET, "op"),
                                          payload=HostRequest("sessions", {}).to_wire(),
                                          timeout=5.0)))  # fmt: skip
            assert TrainReply.from_wire(reply.ok.payload).data == {"sessions": []}
        assert all(p.popen.poll() is None for p in (host, sim, *agents.values()))
    finally:
        codes = procs.stop_all()
    assert set(codes.values()) == {0}, codes
    for ident, p in agents.items():  # nothing forged even reached a decoder or the seq check
        report = rejects_line(p.log())
        bad = ("rejects_total", "bad_commands", "stale_commands", "library_refused")
        assert all(report[k] == 0 for k in bad), (ident, report)


FORGED = {
    "cmd": Command(seq=2**40, behavior="Stop", issued_by="Evil@0", ts=0.0, ttl=3600.0).to_wire(),
    "state": AgentState(id="infantry-0", type="infantry", tick=0, ts=0.5).to_wire(),
    "junk": b"\x93\x00forged",
    "event": TrainEvent(sid="evil", seq=0, kind="started").to_wire(),
}


class Witness:
    """Counts routed samples whose payload is one of the forged ones (by key), and the rest."""

    def __init__(self, forged: set[bytes]) -> None:
        self._forged_payloads = forged
        self._lock = threading.Lock()
        self.forged: dict[str, int] = {}
        self.legit = 0

    def __call__(self, sample: zenoh.Sample) -> None:
        payload = bytes(sample.payload.to_bytes())
        with self._lock:
            if payload in self._forged_payloads:
                key = str(sample.key_expr)
                self.forged[key] = self.forged.get(key, 0) + 1
            else:
                self.legit += 1


def _attack(secure: Secure, *, n: int) -> None:
    """``n`` rounds of well-formed and malformed messages from identities that do not own them:
    commands and roles (robot, sim, trainer certificates), robot states, sensors and actuation
    (another robot, the host), liveliness tokens of robots and ghosts, training requests and
    events (robot, sim; a trainer forging the host's events)."""
    target = "infantry-0"
    cmd, state, junk, event = FORGED["cmd"], FORGED["state"], FORGED["junk"], FORGED["event"]
    train = TrainRequest(sid="evil", op="start", args={"agent": target}).to_wire()
    with (
        open_session(secure["robot-spotter-0"]) as robot,
        open_session(secure["sim"]) as sim,
        open_session(secure["trainer"]) as trainer,
        open_session(secure["host"]) as host,
    ):
        tokens = [robot.liveliness().declare_token(keys.alive_key(FLEET, "infantry", t))
                  for t in ("infantry-0", "infantry-7", "infantry-8")]  # fmt: skip
        for _ in range(n):
            for s in (robot, sim, trainer):
                s.put(keys.agent_cmd_key(FLEET, target), cmd)
                s.put(keys.agent_role_key(FLEET, target), junk)
                s.put(keys.hierarchy_key(FLEET), junk)
                s.put(keys.library_key(FLEET, "SquadControl"), junk)
                s.put(keys.train_event_key(FLEET, "evil"), event)
            for s in (robot, host, trainer):
                s.put(keys.agent_state_key(FLEET, target), state)
                s.put(keys.sensors_key(WORLD, target), junk)
                s.put(keys.actuate_key(WORLD, target), junk)
            sim.put(keys.agent_state_key(FLEET, target), junk)
        for s in (robot, sim):
            for _ in range(5):
                list(s.get(keys.train_op_key(FLEET, "evil"), payload=train, timeout=0.3))
        for t in tokens:
            t.undeclare()
