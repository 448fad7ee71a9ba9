"""A fleet deployed on two machines, each with its router, and the link between them cut and healed.

The two machines are Linux network namespaces this test creates (``ip netns``, as root), linked
by a veth pair: machine A (``10.231.0.1``) runs router ``a``, the host and the sim; machine B
(``10.231.0.2``) runs router ``b`` and one agent process per robot. Router ``b`` connects to
router ``a`` over the link; every other process connects to its own machine's router on
``127.0.0.1``, as docs/deploy.md lays out. Certificates and configs come from
``swarm certs --router a=10.231.0.1 --router b=10.231.0.2`` (TLS, mTLS, per-identity ACL).

Observed from inside each machine by a small watcher process (``python -m
tests.faults.test_across_machines watch ...``, printing JSON lines): on A the host's stats
(roster, allocation), on B the robots' states.

- the fleet forms across the link: the host allocates all 4 robots, every robot is commanded;
- cutting the link (the veth goes down; no packet, no FIN: a silent loss) makes every robot go
  ``safe:watchdog`` within its watchdog (the agent's log says so: without the sim's sensor
  frames it publishes no state), and the host drops them when the routers' link lease expires
  (``swarm certs --lease-ms``);
- healing it brings every robot back into the hierarchy within 5 s.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.integration.harness import REPO, SWARM, Proc, Procs, wait_until

pytestmark = pytest.mark.integration

FLEET = "xm"
WORLD = "xm"
PORT = 7448  # each machine has its own network stack: the port is free in both
ADDR = {"a": "10.231.0.1", "b": "10.231.0.2"}
ROBOTS = ["excavator-0", "infantry-0", "infantry-1", "spotter-0"]
WATCHDOG = 2.0  # seconds of host silence before an agent goes safe (the host beats every 1 s)
LEASE_MS = 2000  # the routers' link lease: how long a silent link loss takes to notice
HEAL_WITHIN = 5.0  # issue 16: back in the hierarchy within 5 s of the link coming back

SPEC = f"""\
fleet = "{FLEET}"
world = "{WORLD}"
[host]
library = "LIB"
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
[[agents]]
type = "excavator"
count = 1
[[agents]]
type = "infantry"
count = 2
[[agents]]
type = "spotter"
count = 1
"""


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


@dataclass
class Machines:
    """Two network namespaces linked by a veth pair."""

    ns: dict[str, str]
    veth: dict[str, str]

    def run(self, side: str, cmd: list[str]) -> list[str]:
        """``cmd`` run inside machine ``side``'s network namespace."""
        return ["ip", "netns", "exec", self.ns[side], *cmd]

    def cut(self) -> None:
        """Take the link down on both ends: packets stop, no connection is closed."""
        for side in ("a", "b"):
            _ip("-n", self.ns[side], "link", "set", self.veth[side], "down")

    def heal(self) -> None:
        for side in ("a", "b"):
            _ip("-n", self.ns[side], "link", "set", self.veth[side], "up")


@pytest.fixture
def machines() -> Iterator[Machines]:
    """Machines ``a`` and ``b``: namespaces with loopback up, linked by veth (10.231.0.0/30)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.fail("this test creates network namespaces: it must run as root with iproute2")
    tag = f"{os.getpid() % 100000}"
    m = Machines({s: f"swx{tag}{s}" for s in "ab"}, {s: f"swx{tag}{s}" for s in "ab"})
    made: list[str] = []
    try:
        for s in "ab":
            _ip("netns", "add", m.ns[s])
            made.append(m.ns[s])
            _ip("-n", m.ns[s], "link", "set", "lo", "up")
            # Give up on an unanswered TCP connection after ~3 s of retransmissions instead of
            # Linux's ~15 min: when a TLS link dies with its send buffer full, Zenoh's lease
            # expires but the link's close waits for the blocked write (eclipse-zenoh/zenoh
            # #1886, #1896), so the router would keep the far robots' tokens until the kernel
            # gives up. docs/deploy.md recommends the same setting for routers' machines.
            with open(os.devnull, "w") as null:
                subprocess.run(["ip", "netns", "exec", m.ns[s], "sysctl", "-qw",
                                "net.ipv4.tcp_retries2=3"], check=True, stdout=null)  # fmt: skip
        _ip("link", "add", m.veth["a"], "netns", m.ns["a"], "type", "veth", "peer", "name",
            m.veth["b"], "netns", m.ns["b"])  # fmt: skip
        for s in "ab":
            _ip("-n", m.ns[s], "addr", "add", f"{ADDR[s]}/30", "dev", m.veth[s])
            _ip("-n", m.ns[s], "link", "set", m.veth[s], "up")
        yield m
    finally:
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


class Watch:
    """The JSON lines a watcher process prints, parsed as they come."""

    def __init__(self, proc: Proc) -> None:
        self.proc = proc
        self._lock = threading.Lock()
        self.latest: dict[str, dict[str, Any]] = {}

    def refresh(self) -> None:
        for line in self.proc.log().splitlines():
            if line.startswith("{"):
                try:
                    d = json.loads(line)
                except ValueError:
                    continue
                self.latest[d["id"]] = d

    def get(self, key: str) -> dict[str, Any] | None:
        self.refresh()
        return self.latest.get(key)


def _wait_for(pred: Callable[[], bool], timeout: float) -> float | None:
    """Seconds until ``pred`` held (None if it did not within ``timeout``)."""
    t0 = time.monotonic()
    if wait_until(pred, timeout, 0.05):
        return time.monotonic() - t0
    return None


def test_a_fleet_across_two_machines_survives_a_cut_link(machines: Machines, tmp_path: Path
                                                          ) -> None:  # fmt: skip
    spec = tmp_path / "xm.toml"
    spec.write_text(SPEC.replace("LIB", str(tmp_path / "lib")))
    pki = tmp_path / "pki"
    certs = subprocess.run(
        [*SWARM, "certs", str(spec), "--out", str(pki), "--router", f"a={ADDR['a']}",
         "--router", f"b={ADDR['b']}", "--port", str(PORT), "--lease-ms", str(LEASE_MS)],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert certs.returncode == 0, certs.stderr
    cfg = pki / "configs"
    procs = Procs(log_dir=tmp_path / "logs")
    m = machines

    def swarm(side: str, name: str, *args: str) -> Proc:
        return procs.spawn(m.run(side, [*SWARM, *args]), name)

    try:
        for side in "ab":
            r = swarm(
                side, f"router-{side}", "router", "--config", str(cfg / f"router-{side}.json5")
            )
            r.wait_for_line("ROUTER_READY", 20)
        host = swarm("a", "host", "host", "--fleet", FLEET, "--hierarchy",
                     str(_hierarchy(tmp_path)), "--library", str(tmp_path / "lib"),
                     "--seed-library", "demo", "--debounce", "0.3",
                     "--zenoh-config", str(cfg / "host.json5"))  # fmt: skip
        sim = swarm("a", "sim", "sim", "serve", "--world", WORLD, "--map", "small", "--seed", "1",
                    "--zenoh-config", str(cfg / "sim.json5"))  # fmt: skip
        host.wait_for_line("HOST_READY", 30)
        sim.wait_for_line("SIM_READY", 30)
        agents = [swarm("b", r, "agent", "--fleet", FLEET, "--type", r.split("-")[0], "--id", r,
                        "--hardware", f"sim:{WORLD}", "--watchdog", str(WATCHDOG),
                        "--zenoh-config", str(cfg / f"robot-{r}.json5"))
                  for r in ROBOTS]  # fmt: skip
        for a in agents:
            a.wait_for_line("AGENT_READY", 60)  # the sim's catalogue came across the link
        py = [sys.executable, "-m", "tests.faults.test_across_machines", "watch"]
        host_side = Watch(procs.spawn(m.run("a", [*py, "host", str(cfg / "up.json5")]), "watch-a"))
        robot_side = Watch(procs.spawn(m.run("b", [*py, "robots", str(cfg / "record.json5")]),
                                       "watch-b"))  # fmt: skip

        def allocated() -> int:
            st = host_side.get("host")
            return int(st["allocated"]) if st else -1

        def robots(pred: Callable[[dict[str, Any]], bool]) -> bool:
            return all((s := robot_side.get(r)) is not None and pred(s) for r in ROBOTS)

        def in_hierarchy(s: dict[str, Any]) -> bool:
            return s["status"] == "ok" and s["commander"].startswith("Squad@") and s["fresh"]

        formed = _wait_for(lambda: allocated() == 4 and robots(in_hierarchy), 60)
        assert formed is not None, (host_side.latest, robot_side.latest, host.log()[-1500:])

        # cut off from the sim too, the agents get no sensor frames and so publish no states:
        # their own log says when each went safe
        tripped = "status safe:watchdog"
        before = [a.log().count(tripped) for a in agents]
        m.cut()

        def all_safe() -> bool:
            return all(a.log().count(tripped) > n for a, n in zip(agents, before))

        t_safe = _wait_for(all_safe, WATCHDOG + 2.0)
        assert t_safe is not None, [a.log()[-300:] for a in agents]  # each went safe on its own

        def host_dropped() -> bool:
            st = host_side.get("host")
            return st is not None and st["roster"] == 0 and st["allocated"] == 0

        t_drop = _wait_for(host_dropped, LEASE_MS / 1000 + 8.0)
        assert t_drop is not None, host_side.latest  # and the host let them go

        m.heal()
        t_back = _wait_for(lambda: allocated() == 4 and robots(in_hierarchy), HEAL_WITHIN)
        assert t_back is not None, (host_side.latest, robot_side.latest)
        print(f"across machines: formed {formed:.2f} s; cut -> all safe {t_safe:.2f} s "
              f"(watchdog {WATCHDOG} s), host roster 0 after {t_drop:.2f} s (lease "
              f"{LEASE_MS} ms); heal -> back in the hierarchy {t_back:.2f} s")  # fmt: skip
        assert all(p.popen.poll() is None for p in (host, sim, *agents))
    finally:
        codes = procs.stop_all(timeout=10)
    assert set(codes.values()) == {0}, codes


def _hierarchy(tmp: Path) -> Path:
    import tomllib

    path = tmp / "squad.json"
    path.write_text(json.dumps(tomllib.loads(SPEC.replace("LIB", ""))["hierarchy"]))
    return path


def _watch(argv: list[str]) -> int:
    """``watch host CONFIG``: print the host's stats every 0.2 s as ``{"id": "host", ...}``;
    ``watch robots CONFIG``: print each robot's newest state (status, commander) every 0.2 s,
    ``fresh`` meaning a state arrived in the last 0.5 s."""
    import msgpack
    import zenoh

    from controller_host.host import host_stats_key
    from swarm_agent.wire import keys
    from swarm_agent.wire.codec import DecodeError
    from swarm_agent.wire.messages import AgentState
    from swarm_agent.wire.session import ZenohOptions, open_session

    what, config = argv
    newest: dict[str, tuple[float, AgentState]] = {}
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        try:
            st = AgentState.from_wire(sample.payload)
        except DecodeError:
            return
        with lock:
            newest[st.id] = (time.monotonic(), st)

    with open_session(ZenohOptions(config_file=config)) as s:
        if what == "robots":
            s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), on_state)
        while True:
            if what == "host":
                for r in s.get(host_stats_key(FLEET), timeout=0.5):
                    if r.ok is not None:
                        st = msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
                        print(json.dumps({"id": "host", "roster": st["roster"], "t": time.time(),
                                          "allocated": sum(st["allocated"].values())}),
                              flush=True)  # fmt: skip
            else:
                now = time.monotonic()
                with lock:
                    rows = [{"id": i, "status": st.status, "commander": st.commander,
                             "fresh": now - t < 0.5} for i, (t, st) in newest.items()]  # fmt: skip
                for row in rows:
                    print(json.dumps(row), flush=True)
            time.sleep(0.2)


if __name__ == "__main__":
    if sys.argv[1:2] == ["watch"]:
        import signal

        signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
        sys.exit(_watch(sys.argv[2:]))
