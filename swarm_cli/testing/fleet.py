"""A whole simulated fleet for a test: :func:`start_fleet` and the :class:`Fleet` handle.

The fleet is started by :class:`swarm_cli.up.FleetLaunch`, the code behind ``swarm up``: the
router on a free ``127.0.0.1`` port, then the host and the sim bridge, then one agent process per
robot (or per ``per_process`` robots), each waited for by its ready line. Every process is a
client of that router with multicast scouting off, so concurrent tests never see each other.
Example::

    from swarm_cli.testing import start_fleet

    with start_fleet("deploy/fleets/small.toml", run_dir=tmp_path) as fleet:
        fleet.wait_formed()
        fleet.client.vocabulary()                 # a TrainerClient on the fleet
        fleet.wait_until(lambda: fleet.states().get("infantry-0"), what="a state")

What a test can use:

- ``fleet.client``: a :class:`controller_host.trainer_client.TrainerClient` (command, train:
  ``start`` a lesson, ``switch``, ``save``, ``rollback``, ``set_behavior``, ``put_joint``);
- ``fleet.session``: its open zenoh session (declare your own subscribers, queries);
- ``wait_formed(timeout)``: every robot live, publishing states and placed in the hierarchy;
- ``switch_when_ready(lesson, state)``: a lesson's ``switch`` once the robot publishes the
  draft's features;
- observers: ``states()`` (newest ``AgentState`` per robot), ``roles()``,
  ``controller_states()``, ``events()`` (training events), ``hierarchy()``, ``host_stats()``,
  ``sim_info()``, ``live()``; ``wait_until(pred, timeout, what)`` polls one;
- ``logs`` (every process's output, ``[name] line``), ``log("host")`` (one process's lines),
  ``log_path``;
- ``options(identity)``: options for another session of the fleet (``trainer``, ``console``,
  ``record``, ``up``: with ``secure=True`` the identity's certificate);
- fault injection: ``processes()``, ``process(name)`` (the Popen), ``kill(name, sig)``
  (SIGKILL by default; SIGSTOP / SIGCONT hang and resume), ``restart(name)``;
- ``stop()``: agents first, router last; returns the exit codes (also ``exit_codes``).

The spec's own paths (hierarchy file) are taken from ``cwd`` (default: the current directory);
the host's library is a copy of the spec's library folder under ``run_dir``, so a test never
writes into the spec's library. The spec's router endpoint and router configs are replaced: the
fleet always runs on a free loopback port, plain TCP by default (fast) or with the secure
profile (TLS, one certificate and ACL identity per process) with ``secure=True``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO, TypeVar

import msgpack
import zenoh

from controller_host.host import host_stats_key
from controller_host.trainer_client import Lesson, TrainerClient, TrainerError
from swarm_agent.wire import (
    AgentState,
    ControllerState,
    DecodeError,
    HierarchySnapshot,
    Role,
    TrainEvent,
)
from swarm_agent.wire.keys import (
    KeyFormatError,
    agent_key_selector,
    alive_selector,
    controller_state_selector,
    hierarchy_key,
    parse_alive_key,
    train_event_selector,
)
from swarm_agent.wire.session import ZenohOptions, free_tcp_port, open_session
from swarm_cli.certs import CertError
from swarm_cli.fleet import FleetSpec, FleetSpecError, RouterSpec, load_fleet, parse_fleet
from swarm_cli.up import FleetLaunch

__all__ = ["Fleet", "FleetError", "FleetFactory", "load_spec", "prepare_fleet", "start_fleet"]

T = TypeVar("T")

FleetFactory = Callable[..., "Fleet"]

_READY = {"router": "ROUTER_READY", "host": "HOST_READY", "sim": "SIM_READY",
          "agent": "AGENT_READY", "record": "RECORD_READY", "console": "CONSOLE_READY"}  # fmt: skip
"""The type of the ``swarm_fleet`` fixture: ``swarm_fleet(spec, **options) -> Fleet``."""


class FleetError(AssertionError):
    """The fleet did not start, did not form, or a waited-for condition did not come true.

    An AssertionError, so pytest reports it as a test failure (with the fleet's logs).
    """


def load_spec(spec: FleetSpec | str | os.PathLike[str]) -> FleetSpec:
    """A fleet spec: as given, read from a file path, or parsed from TOML text (a string with a
    newline). Raises FleetSpecError naming the problem."""
    if isinstance(spec, FleetSpec):
        return spec
    if isinstance(spec, str) and "\n" in spec:
        return parse_fleet(spec, source="<fleet spec text>")
    return load_fleet(Path(spec))


def _for_test(spec: FleetSpec, *, world: str | None, seed: int | None, library: Path,
              host_args: Sequence[str]) -> FleetSpec:  # fmt: skip
    """The spec with the test's overrides: world name, sim seed, library folder, host flags, and
    no router endpoint or router configs of its own (the fleet picks a free port)."""
    host = dataclasses.replace(spec.host, library=str(library),
                               args=(*spec.host.args, *host_args))  # fmt: skip
    sim = spec.sim
    if seed is not None:
        if sim is None:
            raise FleetSpecError(f"{spec.source}: seed given but the spec has no [sim] table")
        sim = dataclasses.replace(sim, seed=int(seed))
    out = dataclasses.replace(spec, host=host, sim=sim, router=RouterSpec())
    if world is not None:
        out = dataclasses.replace(out, world=world)
    return out


class Fleet:
    """A running fleet of one test (see the module docstring). Use :func:`start_fleet`."""

    def __init__(self, spec: FleetSpec, *, run_dir: Path, secure: bool = False,
                 env: Mapping[str, str] | None = None, cwd: Path | None = None,
                 ready_timeout: float = 60.0) -> None:  # fmt: skip
        self.spec = spec
        self.name = spec.fleet
        self.world = spec.world
        self.secure = secure
        self.run_dir = Path(run_dir)
        self.log_path = self.run_dir / "fleet.log"
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.robots: tuple[str, ...] = tuple(i for g in spec.agents for i in g.ids())
        self.exit_codes: dict[str, int] | None = None
        self.killed: set[str] = set()  # processes the test stopped or killed (kill())
        self.rejects = 0  # messages on the fleet's keys this handle could not decode
        self._env, self._cwd, self._ready_timeout = env, cwd, ready_timeout
        self._log: TextIO | None = None
        self._launch: FleetLaunch | None = None
        self._stack = contextlib.ExitStack()
        self._lock = threading.Lock()
        self._states: dict[str, AgentState] = {}
        self._roles: dict[str, Role] = {}
        self._cs: dict[str, ControllerState] = {}
        self._events: list[TrainEvent] = []
        self._session: zenoh.Session | None = None
        self._client: TrainerClient | None = None

    # -- lifecycle -----------------------------------------------------------------------------
    def start(self) -> Fleet:
        """Start every process and open the test's session; raises FleetError (the fleet is
        stopped again) when a process does not become ready."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "a", encoding="utf-8", errors="replace")
        try:
            self._launch = FleetLaunch(self.spec, self.endpoint, run_dir=self.run_dir,
                                       out=self._log, insecure=not self.secure, env=self._env,
                                       cwd=self._cwd)  # fmt: skip
        except (CertError, ValueError, OSError) as exc:
            self.stop()
            raise FleetError(f"fleet {self.name}: cannot make its certificates: {exc}") from None
        self._launch.say(self._launch.note)
        try:
            self._launch.start(self._ready_timeout)
            self._session = self._stack.enter_context(open_session(self.options("trainer")))
        except (RuntimeError, zenoh.ZError) as exc:
            self._launch.say(f"error: {exc}")
            self.stop()
            raise FleetError(
                f"fleet {self.name} did not start: {exc} (log: {self.log_path})"
            ) from None
        f = self.name
        for key, cb in ((agent_key_selector(f, "state"), self._on_state),
                        (agent_key_selector(f, "role"), self._on_role),
                        (controller_state_selector(f), self._on_cs),
                        (train_event_selector(f), self._on_event)):  # fmt: skip
            sub = self._session.declare_subscriber(key, cb)
            self._stack.callback(sub.undeclare)
        self._client = TrainerClient(self._session, f)
        return self

    def stop(self, timeout: float = 8.0) -> dict[str, int]:
        """Close the test's session, stop every process (agents first, router last); returns the
        exit codes by process name (``router``, ``host``, ``sim``, ``agent <id>``). Idempotent."""
        if self.exit_codes is not None:
            return self.exit_codes
        try:
            self._stack.close()
        finally:
            self._session = self._client = None
            codes = self._launch.stop(timeout) if self._launch is not None else {}
            self.exit_codes = codes
            if self._log is not None:
                self._log.close()
        return codes

    @property
    def library(self) -> Path:
        """The host's library folder (new versions saved by lessons land here)."""
        return Path(self.spec.host.library)

    def unclean_exits(self) -> dict[str, int]:
        """Processes that did not exit with status 0 when the fleet stopped, except those the
        test killed itself (empty while running)."""
        codes = (self.exit_codes or {}).items()
        return {k: v for k, v in codes if v != 0 and k not in self.killed}

    # -- processes (fault tests) ---------------------------------------------------------------
    def processes(self) -> list[str]:
        """The fleet's process names in start order: ``router``, ``host``, ``sim``, then
        ``agent <first id>`` (``agent <first>..<last>`` for several robots in one process)."""
        return [c.plan.name for c in self._running().children]

    def process(self, name: str) -> subprocess.Popen[str]:
        """The process ``name`` (its pid, ``poll()``, ``send_signal``); after a restart, the new
        one. Raises KeyError naming the fleet's processes."""
        return self._running().child(name).popen

    def kill(self, name: str, sig: int = signal.SIGKILL, timeout: float = 10.0) -> int | None:
        """Send ``sig`` to process ``name``; for SIGKILL and SIGTERM wait until it exited and
        return its exit status (it is then left out of the clean-exit check), else None (e.g.
        SIGSTOP / SIGCONT to hang and resume it)."""
        popen = self.process(name)
        popen.send_signal(sig)
        if sig not in (signal.SIGKILL, signal.SIGTERM):
            return None
        self.killed.add(name)
        return int(popen.wait(timeout))

    def restart(self, name: str, *, wait: bool = True) -> None:
        """Start the exited process ``name`` again, same command line (a router on its port);
        with ``wait``, until it printed its ready line (FleetError if it does not)."""
        launch = self._running()
        try:
            child = launch.restart(name)
        except RuntimeError as exc:
            raise FleetError(f"fleet {self.name}: cannot restart: {exc}") from None
        self.killed.discard(name)
        if wait:
            word = _READY[child.plan.role]
            self.wait_until(lambda: child.seen(word) or not child.alive(), self._ready_timeout,
                            f"{name}'s {word}")  # fmt: skip
            if not child.alive():
                raise FleetError(f"fleet {self.name}: {name} exited at restart "
                                 f"({child.popen.returncode})")  # fmt: skip

    def _running(self) -> FleetLaunch:
        if self._launch is None or self.exit_codes is not None:
            raise FleetError(f"fleet {self.name} is not running")
        return self._launch

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        self.stop()

    # -- the test's handles --------------------------------------------------------------------
    @property
    def session(self) -> zenoh.Session:
        """The test's open zenoh session (identity ``trainer`` of the secure profile)."""
        if self._session is None:
            raise FleetError(f"fleet {self.name} is not running")
        return self._session

    @property
    def client(self) -> TrainerClient:
        """A TrainerClient on the fleet: command, train, roll back (raises TrainerError)."""
        if self._client is None:
            raise FleetError(f"fleet {self.name} is not running")
        return self._client

    def options(self, identity: str = "trainer") -> ZenohOptions:
        """Options for another session on this fleet, as ``identity`` (``trainer``, ``console``,
        ``record``, ``up``); loopback only, multicast scouting off."""
        if self._launch is None:
            raise FleetError(f"fleet {self.name} is not started")
        return self._launch.options(identity)

    # -- logs ----------------------------------------------------------------------------------
    @property
    def logs(self) -> str:
        """Every process's output so far, one ``[name] line`` a line, in arrival order."""
        try:  # every line is written with a flush
            return self.log_path.read_text("utf-8", errors="replace")
        except FileNotFoundError:
            return ""

    def log(self, name: str) -> list[str]:
        """The lines of one process (``router``, ``host``, ``sim``, ``agent infantry-0``), without
        the prefix."""
        head = f"[{name}] "
        return [x[len(head) :] for x in self.logs.splitlines() if x.startswith(head)]

    # -- observing -----------------------------------------------------------------------------
    def _decode(self, sample: zenoh.Sample, cls: Any) -> Any:
        try:
            return cls.from_wire(sample.payload.to_bytes())
        except DecodeError:
            with self._lock:
                self.rejects += 1
            return None

    def _on_state(self, sample: zenoh.Sample) -> None:
        if (m := self._decode(sample, AgentState)) is not None:
            with self._lock:
                self._states[m.id] = m

    def _on_role(self, sample: zenoh.Sample) -> None:
        if (m := self._decode(sample, Role)) is not None:
            with self._lock:
                self._roles[m.id] = m

    def _on_cs(self, sample: zenoh.Sample) -> None:
        if (m := self._decode(sample, ControllerState)) is not None:
            with self._lock:
                self._cs[m.id] = m

    def _on_event(self, sample: zenoh.Sample) -> None:
        if (m := self._decode(sample, TrainEvent)) is not None:
            with self._lock:
                self._events.append(m)

    def states(self) -> dict[str, AgentState]:
        """The newest AgentState of each robot heard from since the fleet started."""
        with self._lock:
            return dict(self._states)

    def roles(self) -> dict[str, Role]:
        """The newest Role the host sent each robot."""
        with self._lock:
            return dict(self._roles)

    def controller_states(self) -> dict[str, ControllerState]:
        """The newest ControllerState of each controller (``Squad@0``, ...)."""
        with self._lock:
            return dict(self._cs)

    def events(self) -> list[TrainEvent]:
        """Every training event the host published, in order."""
        with self._lock:
            return list(self._events)

    def _get_one(self, key: str, timeout: float = 3.0) -> bytes | None:
        for r in self.session.get(key, timeout=timeout):
            if r.ok is not None:
                return bytes(r.ok.payload.to_bytes())
        return None

    def hierarchy(self) -> HierarchySnapshot | None:
        """The host's hierarchy as it is now (a query), or None if the host does not answer."""
        raw = self._get_one(hierarchy_key(self.name))
        return None if raw is None else HierarchySnapshot.from_wire(raw)

    def host_stats(self) -> dict[str, Any]:
        """The host's statistics (ticks, rejects, allocated, commands sent); {} if silent."""
        raw = self._get_one(host_stats_key(self.name))
        return {} if raw is None else dict(msgpack.unpackb(raw, raw=False))

    def sim_info(self) -> dict[str, Any]:
        """The sim bridge's ``sim/<world>/info`` (tick, robots, ore); {} without a sim."""
        if self.spec.sim is None:
            return {}
        raw = self._get_one(f"sim/{self.world}/info")
        return {} if raw is None else dict(msgpack.unpackb(raw, raw=False))

    def live(self) -> set[str]:
        """Ids of the robots whose liveliness token is up now."""
        ids = set()
        for r in self.session.liveliness().get(alive_selector(self.name), timeout=2.0):
            if r.ok is not None:
                try:
                    ids.add(parse_alive_key(str(r.ok.key_expr))[2])
                except KeyFormatError:
                    continue
        return ids

    def wait_until(self, pred: Callable[[], T], timeout: float = 10.0, what: str = "",
                   interval: float = 0.05) -> T:  # fmt: skip
        """Poll ``pred`` until it returns something truthy (returned); raises FleetError saying
        ``what`` was awaited after ``timeout`` seconds, or at once if a core process died."""
        deadline = time.monotonic() + timeout
        while True:
            got = pred()
            if got:
                return got
            dead = self._launch.core_dead() if self._launch is not None else None
            if dead is not None:
                code = dead.popen.returncode
                raise FleetError(f"fleet {self.name}: {dead.plan.name} exited ({code}) "
                                 f"while waiting for {what or pred}")  # fmt: skip
            if time.monotonic() >= deadline:
                raise FleetError(f"fleet {self.name}: no {what or pred} after {timeout} s")
            time.sleep(interval)

    def switch_when_ready(self, lesson: Lesson, state: str, timeout: float = 15.0
                          ) -> dict[str, Any]:  # fmt: skip
        """``lesson.switch(state)`` once the robot publishes the draft's features (a state or
        two after the lesson started, or after a new feature was added); returns its reply.
        Any other refusal raises TrainerError at once."""
        reply: dict[str, Any] = {}

        def ok() -> bool:
            try:
                reply.update(lesson.switch(state))
                return True
            except TrainerError as exc:
                if "does not publish" in str(exc) or "no state" in str(exc):
                    return False
                raise

        self.wait_until(ok, timeout, f"lesson {lesson.sid}: switch to {state!r}")
        return reply

    def formed(self) -> str:
        """Why the fleet is not formed yet ('' once it is): see :meth:`wait_formed`."""
        missing = sorted(set(self.robots) - self.live())
        if missing:
            return f"robots not live: {', '.join(missing[:8])}"
        silent = sorted(set(self.robots) - set(self.states()))
        if silent:
            return f"robots without a state yet: {', '.join(silent[:8])}"
        snap = self.hierarchy()
        if snap is None:
            return "the host does not answer the hierarchy query"
        placed = sum(snap.allocated.values()) + sum(snap.unallocated.values())
        if snap.root is None or placed < len(self.robots):
            return f"the hierarchy has {placed} of {len(self.robots)} robots (v{snap.version})"
        return ""

    def wait_formed(self, timeout: float = 60.0) -> HierarchySnapshot:
        """Wait until every robot of the spec is live, has published its state, and the host's
        hierarchy has a root and accounts for every robot (allocated or not); returns that
        hierarchy. Raises FleetError with what is still missing."""
        why = [""]

        def ok() -> bool:
            why[0] = self.formed()
            return not why[0]

        try:
            self.wait_until(ok, timeout, "formed fleet", interval=0.2)
        except FleetError as exc:
            raise FleetError(f"{exc}: {why[0]} (log: {self.log_path})") from None
        snap = self.hierarchy()
        assert snap is not None
        return snap


def prepare_fleet(
    spec: FleetSpec | str | os.PathLike[str],
    *,
    run_dir: str | os.PathLike[str],
    world: str | None = None,
    seed: int | None = None,
    secure: bool = False,
    library: str | os.PathLike[str] | None = None,
    host_args: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    cwd: str | os.PathLike[str] | None = None,
    ready_timeout: float = 60.0,
) -> Fleet:
    """The fleet of ``spec`` (a FleetSpec, a spec file, or TOML text) for a test, not started
    yet (call its ``start()``; :func:`start_fleet` does both).

    Args:
        run_dir: the fleet's folder: its log (``fleet.log``), library copy, certificates.
        world: the sim world's name instead of the spec's.
        seed: the sim's world seed instead of the spec's.
        secure: TLS and per-identity access control (``swarm up``'s default); plain TCP if not.
        library: the host's library folder, used as it is; by default a copy of the spec's
            library (empty if it does not exist) under ``run_dir/lib``.
        host_args: extra ``swarm host`` flags (e.g. ``("--max-training-sessions", "3")``).
        env: environment variables added to every process's.
        cwd: where the processes run and the spec's relative paths start (default: here).
        ready_timeout: seconds each process may take to become ready.

    Raises FleetSpecError for a bad spec.
    """
    base = Path(cwd) if cwd is not None else Path.cwd()
    loaded = load_spec(spec)
    rd = Path(run_dir)
    if library is None:
        lib = rd / "lib"
        src = Path(loaded.host.library)
        src = src if src.is_absolute() else base / src
        if src.is_dir() and not lib.exists():
            shutil.copytree(src, lib, ignore=shutil.ignore_patterns(".training"))
        lib.mkdir(parents=True, exist_ok=True)
    else:
        lib = Path(library)
    spec2 = _for_test(loaded, world=world, seed=seed, library=lib.resolve(), host_args=host_args)
    return Fleet(spec2, run_dir=rd, secure=secure, env=env, cwd=base, ready_timeout=ready_timeout)


def start_fleet(spec: FleetSpec | str | os.PathLike[str], *, run_dir: str | os.PathLike[str],
                **options: Any) -> Fleet:  # fmt: skip
    """Start the fleet of ``spec`` for a test (the options of :func:`prepare_fleet`).

    Returns the running :class:`Fleet` (not yet formed: call ``wait_formed``). Raises FleetError
    if a process does not become ready (the fleet is stopped again) and FleetSpecError for a bad
    spec.
    """
    return prepare_fleet(spec, run_dir=run_dir, **options).start()
