"""Helpers for integration tests that run real processes over loopback Zenoh, one at a time.

A whole fleet (router, host, sim, agents) for a test comes from the pytest plugin,
:mod:`swarm_cli.testing` (the ``swarm_fleet`` fixture, ``start_fleet``; docs/testing.md), which
starts it with ``swarm up``'s own code. What is here is for tests that start processes by hand:

- :func:`loopback_options` builds client/peer options that connect only to one local port,
  with multicast scouting off (tests never see each other or the LAN);
- :class:`Procs` spawns subprocesses with output captured to log files and stops them all
  (SIGTERM, then SIGKILL after a timeout); the ``procs`` fixture gives a test its own;
- :func:`wait_until` polls a predicate;
- :func:`start_router` / the ``router`` fixture run ``swarm router`` on a free port;
- :func:`secure_profile` renders a fleet's certificates and configs (``swarm certs``'s code);
- :func:`start_sim_and_wanderers`: a sim and one agent process of wandering robots, the target
  of the hostile-message tests.

Import the fixture into a test module (or a conftest) with
``from tests.integration.harness import router  # noqa: F401``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from swarm_agent.wire.session import ZenohOptions, free_tcp_port

__all__ = [
    "REPO",
    "SWARM",
    "Proc",
    "Procs",
    "RouterHandle",
    "free_tcp_port",
    "loopback_options",
    "router",
    "start_router",
    "wait_until",
]

REPO = Path(__file__).resolve().parents[2]
SWARM: tuple[str, ...] = tuple(
    os.environ["SWARM_CMD"].split()
    if os.environ.get("SWARM_CMD")
    else (sys.executable, "-m", "swarm_cli.main")
)
"""The ``swarm`` command: this interpreter's ``swarm_cli.main`` (no reliance on PATH), or the
space-separated ``SWARM_CMD`` environment variable (e.g. an installed ``swarm``)."""


def loopback_options(port: int, mode: str = "client", *, scheme: str = "tcp") -> ZenohOptions:
    """Options connecting only to ``<scheme>/127.0.0.1:<port>``, multicast scouting off.

    Peers also listen on an OS-chosen loopback port so other peers can link to them.
    """
    listen = ("tcp/127.0.0.1:0",) if mode == "peer" else ()
    return ZenohOptions(
        mode=mode,
        connect=(f"{scheme}/127.0.0.1:{port}",),
        listen=listen,
        scouting_multicast=False,
    )


def wait_until(pred: Callable[[], object], timeout: float = 5.0, interval: float = 0.02) -> bool:
    """Poll ``pred`` until truthy or ``timeout`` s elapse; returns whether it became true."""
    deadline = time.monotonic() + timeout
    while True:
        if pred():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)


@dataclass
class Proc:
    """One spawned process and its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        """Everything the process wrote so far (stdout and stderr interleaved)."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def wait_for_line(self, text: str, timeout: float = 10.0) -> str:
        """Wait until a log line contains ``text``; returns that line or raises with the log."""
        found: list[str] = []

        def seen() -> bool:
            for line in self.log().splitlines():
                if text in line:
                    found.append(line)
                    return True
            return False

        if not wait_until(lambda: seen() or self.popen.poll() is not None, timeout) or not found:
            if not seen():
                raise RuntimeError(
                    f"{self.name}: no line with {text!r} after {timeout} s "
                    f"(exit code {self.popen.poll()}); log:\n{self.log()}"
                )
        return found[0]


@dataclass
class Procs:
    """A set of spawned processes stopped together."""

    log_dir: Path | None = None
    procs: list[Proc] = field(default_factory=list)

    def spawn(
        self,
        cmd: Sequence[str],
        name: str,
        env: Mapping[str, str] | None = None,
        cwd: str | Path | None = None,
    ) -> Proc:
        """Start ``cmd`` with stdout+stderr to ``<log_dir>/<name>.log``; env adds to os.environ."""
        log_dir = self.log_dir or Path(os.environ.get("TMPDIR", "/tmp")) / "swarm-test-logs"
        log_dir.mkdir(parents=True, exist_ok=True)
        log_path = log_dir / f"{name}.log"
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        pythonpath = full_env.get("PYTHONPATH", "")
        full_env["PYTHONPATH"] = f"{REPO}{os.pathsep}{pythonpath}" if pythonpath else str(REPO)
        with open(log_path, "wb") as fh:
            popen = subprocess.Popen(
                list(cmd),
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=full_env,
                cwd=str(cwd or REPO),
                start_new_session=True,
            )
        proc = Proc(name, popen, log_path)
        self.procs.append(proc)
        return proc

    def stop(self, proc: Proc, timeout: float = 5.0) -> int:
        """SIGTERM ``proc``, SIGKILL it after ``timeout`` s; returns its exit code."""
        if proc.popen.poll() is None:
            proc.popen.send_signal(signal.SIGTERM)
            try:
                proc.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.popen.kill()
                proc.popen.wait(timeout)
        return int(proc.popen.returncode)

    def stop_all(self, timeout: float = 5.0) -> dict[str, int]:
        """Stop every process (SIGTERM all, then SIGKILL stragglers); returns exit codes."""
        for p in self.procs:
            if p.popen.poll() is None:
                p.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for p in self.procs:
            try:
                p.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait(timeout)
        codes = {p.name: int(p.popen.returncode) for p in self.procs}
        self.procs.clear()
        return codes


@dataclass(frozen=True)
class RouterHandle:
    """A running ``swarm router``: its endpoint, port and process."""

    endpoint: str
    port: int
    proc: Proc

    def options(self, mode: str = "client") -> ZenohOptions:
        """Loopback options for a session talking to this router."""
        return loopback_options(self.port, mode)


def start_router(
    procs: Procs,
    *,
    name: str = "router",
    config: str | Path | None = None,
    port: int | None = None,
    scheme: str = "tcp",
    timeout: float = 10.0,
) -> RouterHandle:
    """Run ``swarm router`` on ``port`` (a free one by default) and wait for ROUTER_READY.

    With ``config``, the file's listen endpoints are used unless ``port`` is given.
    """
    cmd = [*SWARM, "router"]
    if config is not None:
        cmd += ["--config", str(config)]
    if port is None and config is None:
        port = free_tcp_port()
    if port is not None:
        cmd += ["--listen", f"{scheme}/127.0.0.1:{port}"]
    proc = procs.spawn(cmd, name)
    proc.wait_for_line("ROUTER_READY", timeout)
    endpoint = f"{scheme}/127.0.0.1:{port}" if port is not None else ""
    return RouterHandle(endpoint, port or 0, proc)


@pytest.fixture
def router(tmp_path: Path) -> Iterator[RouterHandle]:
    """A ``swarm router`` on a free loopback port for one test; stopped afterwards."""
    procs = Procs(log_dir=tmp_path / "logs")
    try:
        yield start_router(procs)
    finally:
        procs.stop_all()


def rejects_line(log: str) -> dict[str, Any]:
    """The ``REJECTS {json}`` line a process prints on exit (agents and the sim), parsed."""
    for line in reversed(log.splitlines()):
        if line.startswith("REJECTS "):
            return json.loads(line[len("REJECTS ") :])  # type: ignore[no-any-return]
    raise AssertionError(f"no REJECTS line in:\n{log}")


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    """Processes of one test, logged under tmp_path and all stopped at the end."""
    p = Procs(log_dir=tmp_path / "logs")
    try:
        yield p
    finally:
        p.stop_all()


def start_sim_and_wanderers(
    procs: Procs, router: RouterHandle, fleet: str, world: str, count: int
) -> tuple[Proc, Proc, list[str]]:
    """A 20 Hz sim and one agent process of ``count`` robots wandering on it, no watchdog
    (nothing commands them): the target of the hostile-message tests. Returns (sim, agent,
    robot ids)."""
    z = ["--mode", "client", "--connect", router.endpoint]
    sim = procs.spawn([*SWARM, "sim", "serve", "--world", world, "--rate", "20", *z], "sim")
    sim.wait_for_line("SIM_READY", 30)
    agent = procs.spawn(
        [*SWARM, "agent", "--fleet", fleet, "--count", str(count), "--hardware", f"sim:{world}",
         "--watchdog", "0", "--behavior", "Wander", *z],
        "agent",
    )  # fmt: skip
    ids = agent.wait_for_line("AGENT_READY", 30).split("ids=", 1)[1].strip().split(",")
    return sim, agent, ids


@dataclass(frozen=True)
class SecureProfile:
    """A fleet's TLS + per-identity ACL profile rendered for one test (``swarm certs``'s
    renderer): certificates, the router's config on a free loopback port, and one client config
    per identity (``host``, ``sim``, ``trainer``, ``console``, ``record``, ``up``,
    ``robot-<id>`` per agent process)."""

    port: int
    certs: Path
    router_config: Path
    client_configs: dict[str, Path]

    def options(self, identity: str) -> ZenohOptions:
        """Session options presenting ``identity``'s certificate."""
        return ZenohOptions(config_file=str(self.client_configs[identity]))


SECURE_FLEET = """\
fleet = "{fleet}"
world = "{world}"
[hierarchy]
root = "Squad"
[hierarchy.controllers.Squad]
groups = [{{ of = "infantry", min = 1, pref = 1, max = 4 }}]
[sim]
map = "small"
{agents}
"""


def secure_profile(
    tmp: Path,
    *,
    fleet: str = "f1",
    world: str = "w1",
    agents: Sequence[tuple[str, int, int]] = (("archer", 2, 1),),
) -> SecureProfile:
    """Certificates and configs of a fleet ``fleet`` in world ``world`` whose agent groups are
    ``(type, count, robots per process)`` (robot ids ``<type>-<n>``), for a router on a free
    127.0.0.1 port."""
    from swarm_cli.certs import RouterSite, render_fleet
    from swarm_cli.fleet import load_fleet

    groups = "".join(
        f'[[agents]]\ntype = "{t}"\ncount = {n}\nper_process = {k}\n' for t, n, k in agents
    )
    tmp.mkdir(parents=True, exist_ok=True)
    spec_path = tmp / "secure-fleet.toml"
    spec_path.write_text(SECURE_FLEET.format(fleet=fleet, world=world, agents=groups))
    port = free_tcp_port()
    pki = render_fleet(
        load_fleet(spec_path), tmp / "pki", [RouterSite("router", "127.0.0.1", port)]
    )
    return SecureProfile(port, pki.root, pki.routers["router"], dict(pki.configs))
