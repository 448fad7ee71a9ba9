"""``swarm up FLEETSPEC``: start a whole fleet -- router, host, sim bridge, agents -- at once.

Every part is its own OS process (``swarm router``, ``swarm host``, ``swarm sim serve``, one
``swarm agent`` per robot unless the spec groups them), all clients of the one router with
multicast scouting off. Output is streamed with a prefix per process (``[agent infantry-3]``).
Start order, with readiness checks instead of sleeps: the router (``ROUTER_READY``), then host
and sim (``HOST_READY``, ``SIM_READY``), then the agents (their liveliness tokens, seen through
a session of this process).

With ``--console`` the web console (``swarm console``) starts too, after the host and sim, with
the sim's snapshots turned on (``--snapshot-every``); its URL is printed. While the fleet runs,
a one-line status is printed every ``--status-every`` seconds (agents live, allocated, ore,
rejects).

``--record DIR`` also runs ``swarm record`` (after the host and sim, before the agents, so the
file sees every robot join; stopped after the host and sim), writing ``DIR/<fleet>.mcap``.

Ctrl-C / SIGTERM stops everything cleanly (agents first, router last) and exits 0; if a core
process (router, host, sim) dies, the rest is stopped and the exit status is 1. With
``--duration S`` the fleet runs headless for S seconds, then a summary is printed (roster,
hierarchy, controller states, sim score if reported, reject counters, CPU and memory per role)
and the exit status is 0.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import msgpack
import zenoh

from controller_host.host import host_stats_key
from swarm_agent.wire import ControllerState, HierarchySnapshot
from swarm_agent.wire.keys import alive_selector, controller_state_selector, hierarchy_key
from swarm_agent.wire.session import (
    ZenohOptions,
    free_tcp_port,
    install_signal_handlers,
    open_session,
)
from swarm_cli.certs import (
    CertError,
    FleetPki,
    RouterSite,
    agent_chunks,
    render_fleet,
    robot_identity_name,
)
from swarm_cli.fleet import FleetSpec, FleetSpecError, load_fleet

__all__ = ["ConsoleOptions", "FleetLaunch", "ProcPlan", "plan", "register", "run", "run_fleet"]

SWARM = (sys.executable, "-m", "swarm_cli.main")
CORE = ("router", "host", "sim", "console")
ZC = "--zenoh-config"

EPILOG = """\
examples:
  swarm up deploy/fleets/small.toml --duration 20 --free-port
  swarm up deploy/fleets/small.toml --duration 20 --free-port --insecure   # plain TCP
  swarm up deploy/fleets/small.toml --free-port --console            # open the printed URL
  swarm up deploy/fleets/small.toml --console --http 127.0.0.1:8090
  swarm up deploy/fleets/mining-1team.toml --duration 30
  swarm up deploy/fleets/mining-1team.toml --duration 60 --record runs/rec   # + MCAP
  swarm up deploy/fleets/mining-1team.toml --endpoint tcp/127.0.0.1:7500   # until Ctrl-C
"""


@dataclass(frozen=True, slots=True)
class ProcPlan:
    """One process to start: its display name, role and command line."""

    name: str  # prefix in the streamed log ("agent infantry-3")
    role: str  # router | host | sim | console | agent
    cmd: tuple[str, ...]


@dataclass(frozen=True, slots=True, kw_only=True)
class ConsoleOptions:
    """``swarm up --console``: where the console serves and how often the sim snapshots."""

    http: str = "127.0.0.1:8080"
    snapshot_every: int = 2  # sim ticks between Snapshots (10 Hz sim: 5 map updates a second)
    token: str | None = None


def _client(spec: FleetSpec, endpoint: str, config_flag: str, pki: FleetPki | None = None,
            identity: str = "") -> list[str]:  # fmt: skip
    if pki is not None:  # the identity's own config: its certificate, TLS to the router
        return [config_flag, str(pki.config(identity))]
    out = ["--mode", "client", "--connect", endpoint]
    if spec.router.client_config:
        out += [config_flag, spec.router.client_config]
    return out


def secure_endpoint(endpoint: str) -> RouterSite:
    """The TLS router of a secured fleet at ``endpoint``'s address and port (tcp/ becomes tls/).

    Raises ValueError for an endpoint that is not ``tcp/HOST:PORT`` or ``tls/HOST:PORT``.
    """
    scheme, sep, rest = endpoint.partition("/")
    host, colon, port = rest.rpartition(":")
    if not sep or scheme not in ("tcp", "tls") or not colon or not port.isdigit() or not host:
        raise ValueError(f"router endpoint {endpoint!r} is not tcp/HOST:PORT")
    return RouterSite("router", host.strip("[]"), int(port))


def prepare_pki(spec: FleetSpec, endpoint: str, run_dir: Path) -> FleetPki:
    """The fleet CA, one certificate per process (made on first start under ``run_dir/pki``,
    reused after) and one config per identity for a router at ``endpoint``."""
    return render_fleet(spec, run_dir / "pki", [secure_endpoint(endpoint)])


def plan(
    spec: FleetSpec,
    endpoint: str,
    run_dir: Path,
    console: ConsoleOptions | None = None,
    record: Path | None = None,
    pki: FleetPki | None = None,
) -> list[ProcPlan]:
    """Every process of ``spec`` in start order (the inline hierarchy is written to run_dir).

    With ``record`` (a folder), ``swarm record`` writes the fleet and its world to
    ``record/<fleet>.mcap`` (and the sim publishes snapshots, so the world can be drawn).
    With ``pki`` (a secured fleet), the router runs its rendered TLS + ACL config as it is (no
    ``--listen``, which would replace the TLS listener) and every process its own identity's.
    """
    if pki is not None:
        router = [*SWARM, "router", "--config", str(pki.routers["router"])]
    else:
        router = [*SWARM, "router", "--listen", endpoint]
        if spec.router.config:
            router += ["--config", spec.router.config]
    out = [ProcPlan("router", "router", tuple(router))]
    h = spec.host
    if spec.hierarchy_inline is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        hier = run_dir / "hierarchy.json"
        hier.write_text(json.dumps(spec.hierarchy_inline, indent=1), "utf-8")
        hier_path = str(hier)
    else:
        hier_path = str(h.hierarchy)
    host = [*SWARM, "host", "--fleet", spec.fleet, "--hierarchy", hier_path,
            "--library", h.library, "--seed-library", h.seed_library, "--rate", str(h.rate),
            "--clock", h.clock, "--debounce", str(h.debounce)]  # fmt: skip
    if h.root_behavior is not None:
        host += ["--root-behavior", h.root_behavior]
    if h.clock == "lockstep" and "--wait-agents" not in h.args:
        # a lockstep run starts once the whole fleet is in the roster, not with its first part
        host += ["--wait-agents", str(sum(g.count for g in spec.agents))]
    if spec.domain is not None:
        host += ["--domain", spec.domain]
    if spec.sim is not None and "--world" not in h.args:
        host += ["--world", spec.world]  # live training episodes keep the world's snapshots
    out.append(
        ProcPlan("host", "host", (*host, *h.args, *_client(spec, endpoint, ZC, pki, "host")))
    )
    if spec.sim is not None:
        s = spec.sim
        sim = [*SWARM, "sim", "serve", "--world", spec.world, "--map", s.map,
               "--teams", str(s.teams), "--allocation", s.allocation, "--seed", str(s.seed),
               "--clock", s.clock, "--rate", str(s.rate)]  # fmt: skip
        if console is not None and "--snapshot-every" not in s.args:
            sim += ["--snapshot-every", str(console.snapshot_every)]
        elif "--snapshot-every" not in s.args:
            # recordings and the host's training episodes keep the world's snapshots
            sim += ["--snapshot-every", "5"]
        out.append(
            ProcPlan("sim", "sim", (*sim, *s.args, *_client(spec, endpoint, ZC, pki, "sim")))
        )
    if record is not None:
        rec = [*SWARM, "record", "--fleet", spec.fleet, "-o", str(record / f"{spec.fleet}.mcap"),
               "--progress", "30"]  # fmt: skip
        if spec.sim is not None:
            rec += ["--world", spec.world]
        out.append(
            ProcPlan("record", "record", (*rec, *_client(spec, endpoint, ZC, pki, "record")))
        )
    if console is not None:
        con = [*SWARM, "console", "--fleet", spec.fleet, "--http", console.http]
        if spec.sim is not None:
            con += ["--world", spec.world]
        if console.token:
            con += ["--token", console.token]
        client = _client(spec, endpoint, ZC, pki, "console")
        out.append(ProcPlan("console", "console", (*con, *client)))
    for g, chunk in agent_chunks(spec):
        if g.hardware == "sim":
            drive = ["--hardware", f"sim:{spec.world}"]
        elif ":" in g.hardware:  # module:Class
            drive = ["--hardware", g.hardware]
        else:  # a driver plugin
            drive = ["--driver", g.hardware]
        for item in g.driver_args:
            drive += ["--driver-arg", item]
        if spec.domain is not None:
            drive += ["--domain", spec.domain]
        if len(chunk) == 1:
            who = ["--type", g.type, "--id", chunk[0]]
            name = f"agent {chunk[0]}"
        else:
            who = ["--type", g.type, "--count", str(len(chunk)), "--id-prefix", f"{g.type}-",
                   "--skip", chunk[0].rsplit("-", 1)[1]]  # fmt: skip
            name = f"agent {chunk[0]}..{chunk[-1]}"
        cmd = [*SWARM, "agent", "--fleet", spec.fleet, *who, *drive,
               "--clock", g.clock, "--rate", str(g.rate)]  # fmt: skip
        client = _client(spec, endpoint, ZC, pki, robot_identity_name(chunk[0]))
        out.append(ProcPlan(name, "agent", (*cmd, *g.args, *client)))
    return out


class _Child:
    """A started process whose output is streamed with a prefix."""

    def __init__(
        self,
        p: ProcPlan,
        out: TextIO,
        lock: threading.Lock,
        env: Mapping[str, str] | None = None,
        cwd: Path | None = None,
    ) -> None:
        self.plan = p
        self.popen = subprocess.Popen(
            list(p.cmd),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            cwd=cwd,
            start_new_session=True,  # our Ctrl-C goes to us; we stop children in order
            text=True,
            errors="replace",
        )
        self.lines: list[str] = []
        self._out, self._lock = out, lock
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            del self.lines[:-200]  # keep a tail for readiness checks and errors
            with self._lock:
                print(f"[{self.plan.name}] {line}", file=self._out, flush=True)

    def seen(self, text: str) -> bool:
        return any(text in x for x in list(self.lines))

    def alive(self) -> bool:
        return self.popen.poll() is None

    def cpu_rss(self) -> tuple[float, float]:
        """(CPU seconds, RSS MiB) from /proc; zeros once the process is gone."""
        try:
            stat = Path(f"/proc/{self.popen.pid}/stat").read_text().rsplit(")", 1)[1].split()
            cpu = (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
            rss = int(stat[21]) * os.sysconf("SC_PAGE_SIZE") / 2**20
            return cpu, rss
        except (OSError, IndexError, ValueError):
            return 0.0, 0.0


def _wait(pred: Any, timeout: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + timeout
    while not stop.is_set():
        if pred():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return False


def _count_alive(session: zenoh.Session, fleet: str) -> int:
    ids = set()
    for r in session.liveliness().get(alive_selector(fleet), timeout=2.0):
        if r.ok is not None:
            ids.add(str(r.ok.key_expr))
    return len(ids)


def _get_one(session: zenoh.Session, key: str) -> bytes | None:
    for r in session.get(key, timeout=3.0):
        if r.ok is not None:
            return bytes(r.ok.payload.to_bytes())
    return None


def _summary(session: zenoh.Session, spec: FleetSpec, children: list[_Child],
             cpu0: dict[int, float], wall: float, out: TextIO) -> None:  # fmt: skip
    print("=" * 72, file=out)
    print(f"swarm up summary: fleet {spec.fleet}, {wall:.1f} s", file=out)
    print(f"roster: {_count_alive(session, spec.fleet)} live agents "
          f"(spec: {spec.robot_count})", file=out)  # fmt: skip
    raw = _get_one(session, hierarchy_key(spec.fleet))
    if raw is not None:
        snap = HierarchySnapshot.from_wire(raw)
        root = snap.root["type"] + "@" + snap.root["path"] if snap.root else "none"
        print(f"hierarchy: v{snap.version} root {root} allocated {snap.allocated} "
              f"unallocated {snap.unallocated}", file=out)  # fmt: skip
    states = []
    for r in session.get(controller_state_selector(spec.fleet), timeout=3.0):
        if r.ok is not None:
            states.append(ControllerState.from_wire(r.ok.payload.to_bytes()))
    print(f"controllers: {len(states)}", file=out)
    for cs in sorted(states, key=lambda c: c.id)[:12]:
        feats = " ".join(f"{k}={v:g}" for k, v in list(cs.features.items())[:4])
        print(f"  {cs.id:<28} tick {cs.tick:<6} {'/'.join(cs.stack)}  {feats}", file=out)
    if len(states) > 12:
        print(f"  ... and {len(states) - 12} more", file=out)
    raw = _get_one(session, host_stats_key(spec.fleet))
    if raw is not None:
        st = msgpack.unpackb(raw, raw=False)
        print(f"host: rejects {st.get('rejects_total')} {st.get('rejects')} "
              f"missing_features {st.get('missing_features')} commands "
              f"{st.get('commands_sent')} rescales {st.get('rescales')}", file=out)  # fmt: skip
    if spec.sim is not None:
        raw = _get_one(session, f"sim/{spec.world}/info")
        info = msgpack.unpackb(raw, raw=False) if raw else {}
        ore = next((info[k] for k in ("ore", "ore_mined", "score") if k in info), None)
        print(f"sim: tick {info.get('tick', '?')} ore mined "
              f"{ore if ore is not None else 'not reported by the sim'}", file=out)  # fmt: skip
    roles: dict[str, list[float]] = {}
    for c in children:
        cpu, rss = c.cpu_rss()
        acc = roles.setdefault(c.plan.role, [0.0, 0.0, 0.0])
        acc[0] += cpu - cpu0.get(c.popen.pid, 0.0)
        acc[1] += rss
        acc[2] += 1
    total = [0.0, 0.0]
    for role, (cpu, rss, n) in roles.items():
        print(f"resources {role:<6} x{int(n):<3} CPU {100 * cpu / wall:6.1f} % of a core, "
              f"RSS {rss:7.1f} MiB", file=out)  # fmt: skip
        total[0] += cpu
        total[1] += rss
    print(f"resources total      CPU {100 * total[0] / wall:6.1f} % of a core, "
          f"RSS {total[1]:7.1f} MiB", file=out)  # fmt: skip


def _status_line(session: zenoh.Session, spec: FleetSpec) -> str:
    """``[up] status``: agents live, allocated, ore, rejects (a query each; ~ms on loopback)."""
    live = _count_alive(session, spec.fleet)
    raw = _get_one(session, host_stats_key(spec.fleet))
    st = msgpack.unpackb(raw, raw=False) if raw else {}
    allocated = sum(st.get("allocated", {}).values()) if st else "?"
    ore = "-"
    if spec.sim is not None:
        raw = _get_one(session, f"sim/{spec.world}/info")
        info = msgpack.unpackb(raw, raw=False) if raw else {}
        if "ore" in info:
            ore = f"{info['ore']:g}"
    rejects = st.get("rejects_total", "?") if st else "?"
    tick = st.get("tick", "?") if st else "?"
    return (f"[up] status: {live}/{spec.robot_count} agents live, {allocated} allocated, "
            f"ore {ore}, host rejects {rejects}, host tick {tick}")  # fmt: skip


def _stop(children: list[_Child], timeout: float = 8.0) -> None:
    """SIGTERM in reverse start order by role (agents, console, host/sim, recorder, router)."""
    for roles in (("agent",), ("console",), ("host", "sim"), ("record",), ("router",)):
        batch = [c for c in children if c.plan.role in roles and c.alive()]
        for c in batch:
            c.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for c in batch:
            try:
                c.popen.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.popen.kill()
                c.popen.wait(5)
    for c in children:
        c.thread.join(2.0)
        if c.popen.stdout is not None and not c.thread.is_alive():
            c.popen.stdout.close()  # the pump read it to its end


class FleetLaunch:
    """Start and stop a fleet's processes: what ``swarm up`` runs, also used by the pytest
    plugin's fleets (``swarm_cli.testing``).

    Making one prepares the secure profile (unless ``insecure`` or the spec brings its own
    router / client configs); :meth:`start` starts the processes in order with readiness checks
    and :meth:`stop` stops them in reverse order. Every process's output goes to ``out`` with a
    ``[name]`` prefix, and the newest 200 lines of each stay in its ``lines``.

    Raises CertError, ValueError or OSError when the fleet's certificates cannot be made.
    """

    def __init__(self, spec: FleetSpec, endpoint: str, *, run_dir: Path, out: TextIO = sys.stdout,
                 console: ConsoleOptions | None = None, record: Path | None = None,
                 insecure: bool = False, env: Mapping[str, str] | None = None,
                 cwd: Path | None = None) -> None:  # fmt: skip
        self.spec, self.endpoint, self.out = spec, endpoint, out
        self.env, self.cwd = env, cwd
        self.pki: FleetPki | None = None
        if insecure:
            self.note = "insecure: plain TCP, no authentication, no access control (--insecure)"
        elif spec.router.config or spec.router.client_config:
            self.note = "the spec's own router / client configs ([router] config, client_config)"
        else:
            self.pki = prepare_pki(spec, endpoint, run_dir)
            root = self.pki.root
            self.note = (f"secure: TLS + per-identity access control, certificates in {root} "
                         f"(client configs in {root / 'configs'})")  # fmt: skip
        self.lock = threading.Lock()
        self.children: list[_Child] = []
        self.procs = plan(spec, endpoint, run_dir, console, record, self.pki)
        self.console_url: str | None = None
        self.all_live = False

    def say(self, text: str) -> None:
        """Print an ``[up]`` line among the processes' output."""
        with self.lock:
            print(f"[up] {text}", file=self.out, flush=True)

    def options(self, identity: str = "up") -> ZenohOptions:
        """Session options for one of the fleet's client identities (``up``, ``trainer``,
        ``console``, ``record``; with the secure profile, its certificate)."""
        if self.pki is not None:
            return ZenohOptions(config_file=str(self.pki.config(identity)))
        return ZenohOptions(mode="client", connect=(self.endpoint,), scouting_multicast=False,
                            config_file=self.spec.router.client_config)  # fmt: skip

    def _start(self, role_names: tuple[str, ...]) -> list[_Child]:
        new = [_Child(p, self.out, self.lock, self.env, self.cwd)
               for p in self.procs if p.role in role_names]  # fmt: skip
        self.children.extend(new)
        return new

    def core_dead(self) -> _Child | None:
        """A core process (router, host, sim, console) that has exited, if any."""
        return next((c for c in self.children if c.plan.role in CORE and not c.alive()), None)

    def start(self, ready_timeout: float = 60.0, stop: threading.Event | None = None) -> None:
        """Start every process in order, each waited for by its ready line; the agents last,
        waited for (up to ``ready_timeout``) until every robot is live (``all_live``).

        Raises RuntimeError naming the process that did not become ready (or ``stop`` was set).
        """
        stop = stop or threading.Event()
        spec = self.spec

        def ready(c: _Child, word: str, what: str) -> None:
            if not _wait(lambda: c.seen(word) or not c.alive(), ready_timeout, stop):
                raise RuntimeError(f"{what} did not print {word}")
            if not c.alive():
                raise RuntimeError(f"{what} exited at start (see its output above)")

        (router,) = self._start(("router",))
        ready(router, "ROUTER_READY", "the router")
        for c in self._start(("host", "sim")):
            ready(c, "HOST_READY" if c.plan.role == "host" else "SIM_READY", c.plan.name)
        for c in self._start(("record",)):  # before the agents: the file sees every robot join
            ready(c, "RECORD_READY", "swarm record")
        for c in self._start(("console",)):
            ready(c, "CONSOLE_READY", "the console")
            line = next(x for x in c.lines if "CONSOLE_READY" in x)
            self.console_url = line.split("url=")[1].split()[0]
            self.say(f"console: {self.console_url}")
        with open_session(self.options()) as session:
            if spec.sim is not None:  # agents ask the sim's info first; make sure it answers
                info = f"sim/{spec.world}/info"
                if not _wait(lambda: _get_one(session, info) is not None, ready_timeout, stop):
                    raise RuntimeError(f"the sim does not answer {info}")
            n = len(self._start(("agent",)))
            self.all_live = _wait(lambda: _count_alive(session, spec.fleet) >= spec.robot_count
                                  or self.core_dead() is not None, ready_timeout, stop)  # fmt: skip
        self.say(f"{n} agent processes started, {'all' if self.all_live else 'not all'} "
                 "robots live")  # fmt: skip

    def child(self, name: str) -> _Child:
        """The running (or last) process named ``name`` (``router``, ``host``, ``agent x-0``)."""
        for c in self.children:
            if c.plan.name == name:
                return c
        known = ", ".join(c.plan.name for c in self.children)
        raise KeyError(f"no process {name!r} in the fleet (processes: {known})")

    def restart(self, name: str) -> _Child:
        """Start the exited process ``name`` again with its own command line (a router on its
        port); it takes the old one's place in the stop order. Raises RuntimeError if the old
        one still runs."""
        old = self.child(name)
        if old.alive():
            raise RuntimeError(f"{name} is still running (pid {old.popen.pid})")
        old.thread.join(2.0)
        if old.popen.stdout is not None and not old.thread.is_alive():
            old.popen.stdout.close()
        new = _Child(old.plan, self.out, self.lock, self.env, self.cwd)
        self.children[self.children.index(old)] = new
        return new

    def stop(self, timeout: float = 8.0) -> dict[str, int]:
        """Stop every process (agents first, router last); returns each one's exit code."""
        _stop(self.children, timeout)
        return {c.plan.name: int(c.popen.returncode) for c in self.children}


def run_fleet(spec: FleetSpec, endpoint: str, *, duration: float | None, run_dir: Path,
              ready_timeout: float = 60.0, out: TextIO = sys.stdout,
              console: ConsoleOptions | None = None, status_every: float = 5.0,
              record: Path | None = None, insecure: bool = False) -> int:  # fmt: skip
    """Start ``spec``'s processes, run, stop; returns the exit status.

    Unless ``insecure``, the fleet runs with TLS and per-identity access control (certificates
    under ``run_dir/pki``), or with the spec's own ``[router] config`` / ``client_config``.
    """
    try:
        fl = FleetLaunch(spec, endpoint, run_dir=run_dir, out=out, console=console,
                         record=record, insecure=insecure)  # fmt: skip
    except (CertError, ValueError, OSError) as exc:
        print(f"[up] error: cannot secure the fleet: {exc}", file=out, flush=True)
        return 1
    print(f"[up] {fl.note}", file=out, flush=True)
    stop = threading.Event()
    restore = install_signal_handlers(stop)
    status = 0
    try:
        fl.start(ready_timeout, stop)
        with open_session(fl.options()) as session:
            t0 = time.monotonic()
            next_status = t0 + status_every
            cpu0 = {c.popen.pid: c.cpu_rss()[0] for c in fl.children}
            while not stop.is_set():
                dead = fl.core_dead()
                if dead is not None:
                    fl.say(f"{dead.plan.name} exited ({dead.popen.returncode}); "
                           "stopping the fleet")  # fmt: skip
                    status = 1
                    break
                if duration is not None and time.monotonic() - t0 >= duration:
                    with fl.lock:
                        _summary(session, spec, fl.children, cpu0, time.monotonic() - t0, out)
                    break
                if status_every > 0 and time.monotonic() >= next_status:
                    line = _status_line(session, spec)
                    with fl.lock:
                        print(line, file=out, flush=True)
                    next_status = time.monotonic() + status_every
                stop.wait(0.2)
    except RuntimeError as exc:
        fl.say(f"error: {exc}")
        status = 1
    finally:
        fl.stop()
        restore()
    return status


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``up`` subcommand."""
    p = subparsers.add_parser(
        "up",
        help="start a whole fleet (router, host, sim bridge, agents) from a fleet spec",
        description=__doc__.split("\n\n")[0],
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("fleetspec", help="fleet spec TOML (deploy/fleets/*.toml)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="run headless for S seconds, print a summary, exit 0")  # fmt: skip
    g = p.add_mutually_exclusive_group()
    g.add_argument("--endpoint", default=None, help="router endpoint (overrides the spec)")
    g.add_argument("--free-port", action="store_true", help="router on a free 127.0.0.1 port")
    p.add_argument("--run-dir", default=None, metavar="DIR",
                   help="scratch files and the fleet's certificates, DIR/pki "
                        "(default runs/up-<fleet>)")  # fmt: skip
    p.add_argument("--insecure", action="store_true",
                   help="plain TCP without certificates or access control (default: TLS and "
                        "one certificate and ACL identity per process)")  # fmt: skip
    p.add_argument("--ready-timeout", type=float, default=60.0, metavar="SEC")
    p.add_argument(
        "--console",
        action="store_true",
        help="also start the web console (swarm console) and print its URL",
    )
    p.add_argument(
        "--http",
        default="127.0.0.1:8080",
        metavar="HOST:PORT",
        help="with --console: where it serves (port 0: a free one)",
    )
    p.add_argument(
        "--console-token",
        default=None,
        metavar="TOKEN",
        help="with --console: require this token (needed off loopback)",
    )
    p.add_argument(
        "--snapshot-every",
        type=int,
        default=2,
        metavar="K",
        help="with --console: sim ticks between world snapshots (default 2)",
    )
    p.add_argument(
        "--record",
        default=None,
        metavar="DIR",
        help="also record the fleet and its world to DIR/<fleet>.mcap (swarm record)",
    )
    p.add_argument(
        "--status-every",
        type=float,
        default=5.0,
        metavar="SEC",
        help="print a one-line fleet status this often (0: never)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``swarm up``."""
    try:
        spec = load_fleet(args.fleetspec)
    except FleetSpecError as exc:
        print(f"swarm up: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None and args.duration <= 0:
        print("swarm up: --duration must be > 0", file=sys.stderr)
        return 2
    endpoint = args.endpoint or spec.router.endpoint
    if args.free_port:
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    if args.snapshot_every < 1:
        print("swarm up: --snapshot-every must be >= 1", file=sys.stderr)
        return 2
    console = None
    if args.console:
        console = ConsoleOptions(http=args.http, snapshot_every=args.snapshot_every,
                                 token=args.console_token)  # fmt: skip
    run_dir = Path(args.run_dir or f"runs/up-{spec.fleet}")
    record = None if args.record is None else Path(args.record)
    return run_fleet(spec, endpoint, duration=args.duration, run_dir=run_dir,
                     ready_timeout=args.ready_timeout, console=console,
                     status_every=args.status_every, record=record,
                     insecure=args.insecure)  # fmt: skip
