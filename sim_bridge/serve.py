"""``swarm sim serve``: the mining world exposed on the network as robot hardware.

Mining robots appear exactly as real robots' drivers would: each tick the server publishes
``Sensors`` for every robot on ``sim/<world>/robot/<id>/sensors`` and then ``Clock``; agents
answer with ``Actuate`` on ``.../actuate``. Archers are the adversary and run in-process
(scripted AttackMined, seeded like ``swarm sim run``). A queryable ``sim/<world>/info`` tells
agents the robots' ids, world ids and attributes.

Robot ids on the wire are ``<type>-<k>`` (k counts per type across teams, in world row order);
percept ids and action targets are decimal world ids. See sim_bridge/net_hardware.py for the
encoding (including the ``x_pflags`` / ``x_face`` extension fields).

Clock modes:

* ``realtime``: one tick every 1/--rate s; each robot moves by its newest actuation (one older
  than 3 ticks counts as none: the robot stands still);
* ``lockstep``: tick t+1 starts only when every live robot's Actuate(t) arrived, or after
  --lockstep-timeout (missing robots stand still, are counted, and stop being waited for until
  they speak again). While waiting, Sensors(t) is re-sent every 0.5 s to robots that have not
  answered, so a late or lost message never stalls the run. ``--wait-robots`` holds tick 0 until
  that many robots answered (``-1``: all of them), up to --start-timeout.

Output: a ``SIM_READY`` line at start, ``SIM_DONE`` after --steps ticks, and a
``REJECTS {json}`` line at exit (reject counts by key kind, plus run statistics). Every Clock
message carries the running reject total as ``x_rejects``.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.policies import AttackMined
from sim_bridge.mining.world import MiningWorld, slice_actuators, slice_frame
from sim_bridge.net_hardware import (
    ACTION_CODES,
    ACTION_NAMES,
    TARGETED_ACTIONS,
    decode_actuate,
    info_key,
)
from swarm_agent.domains.mining_types import ObjType, type_name
from swarm_agent.hardware import ActuatorFrame, SensorFrame
from swarm_agent.rng import run_seeds
from swarm_agent.wire import keys
from swarm_agent.wire.codec import PROTOCOL_VERSION, RejectCounter, packb
from swarm_agent.wire.messages import Clock, Sensors, Snapshot
from swarm_agent.wire.session import (
    QOS_BULK,
    QOS_LOCKSTEP,
    QOS_TELEMETRY,
    FifoInbox,
    ZenohOptions,
    install_signal_handlers,
    open_session,
)

__all__ = [
    "MAX_PERCEPTS",
    "ServeConfig",
    "SimServer",
    "build_world",
    "robot_attributes",
    "robot_wire_ids",
    "sensors_payloads",
    "serve",
]

log = logging.getLogger(__name__)

MAX_PERCEPTS = 512  # Sensors.perception cap of the wire contract
STALE_TICKS = 3  # realtime: an actuation older than this many ticks is ignored
RESEND_S = 0.5  # lockstep: re-send Sensors(t) to silent robots this often
_TYPE_NAMES = [t.name.lower() for t in ObjType]


def build_world(map_name: str, teams: int, allocation: str, seed: int) -> MiningWorld:
    """The world ``swarm sim serve`` runs for these options."""
    from sim_bridge.simulate import ALLOCATIONS, MAPS

    if map_name not in MAPS:
        raise ValueError(f"unknown map {map_name!r} (known: {', '.join(sorted(MAPS))})")
    if allocation not in ALLOCATIONS:
        raise ValueError(f"unknown allocation {allocation!r} (known: {sorted(ALLOCATIONS)})")
    if teams < 1:
        raise ValueError(f"--teams must be >= 1, got {teams}")
    return MiningWorld(MAPS[map_name](), [ALLOCATIONS[allocation]] * teams, seed)


def robot_wire_ids(type_codes: np.ndarray) -> list[str]:
    """``<type>-<k>`` per row, k counting rows of that type in row order."""
    seen: dict[int, int] = {}
    out = []
    for c in type_codes.tolist():
        k = seen.get(c, 0)
        seen[c] = k + 1
        out.append(f"{type_name(c)}-{k}")
    return out


def robot_attributes(config: MiningConfig, type_codes: np.ndarray) -> dict[str, np.ndarray]:
    """RobotContext attributes of robots by type (what the info reply advertises)."""
    codes = np.asarray(type_codes, dtype=np.int64)
    specs = config.specs
    return {
        "speed": np.array([specs[c].max_speed for c in codes], dtype=np.float64),
        "attack_range": np.array([specs[c].attack_range for c in codes], dtype=np.float64),
        "reach": np.full(len(codes), config.attach_reach),
        "shield_radius": np.full(len(codes), config.shield_radius),
    }


def sensors_payloads(frame: SensorFrame, rows: np.ndarray, ids: list[str]) -> list[bytes]:
    """One Sensors payload per row of ``frame`` in ``rows`` (ids: wire id per row of ``rows``).

    Built as plain maps (valid by construction); percepts beyond MAX_PERCEPTS are cut, nearest
    kept.
    """
    off = frame.percept_slices().tolist()
    names = _TYPE_NAMES
    p_type = frame.p_type.tolist()
    p_id = frame.p_id.tolist()
    p_rel = frame.p_rel.tolist()
    p_dist = frame.p_dist.tolist()
    p_flags = frame.p_flags.tolist()
    pos, head, vel = frame.pos.tolist(), frame.heading.tolist(), frame.vel.tolist()
    health, maxh = frame.health.tolist(), frame.max_health.tolist()
    dis, team = frame.disabled.tolist(), frame.team.tolist()
    cols = [(name, [float(v) for v in col.tolist()]) for name, col in frame.extra.items()]
    types = frame.type.tolist()
    out = []
    for rid, r in zip(ids, rows.tolist()):
        a, b = off[r], off[r + 1]
        sel: list[int] | range = range(a, b)
        if b - a > MAX_PERCEPTS:
            sel = sorted(sel, key=lambda j: (p_dist[j], p_id[j]))[:MAX_PERCEPTS]
            sel = sorted(sel)
        out.append(
            packb(
                {
                    "v": PROTOCOL_VERSION,
                    "t": Sensors.TAG,
                    "id": rid,
                    "type": names[types[r]],
                    "tick": frame.tick,
                    "pose": [pos[r][0], pos[r][1], head[r]],
                    "vel": vel[r],
                    "health": health[r],
                    "max_health": maxh[r],
                    "disabled": dis[r],
                    "perception": [
                        [names[p_type[j]], str(p_id[j]), p_rel[j][0], p_rel[j][1], p_dist[j]]
                        for j in sel
                    ],
                    "extra": {"team": float(team[r]), **{name: v[r] for name, v in cols}},
                    "x_pflags": [p_flags[j] for j in sel],
                }
            )
        )
    return out


class SimServer:
    """One served world: publishes sensors and clock, collects actuations, steps.

    Args:
        session: the process's zenoh session.
        world_name: the ``sim/<world>`` namespace.
        world: the mining world.
        lockstep: clock mode.
        rate: ticks per second (realtime pace; ``dt`` of the Clock in both modes).
        seed: world seed (archers' policy seed derives from it).
    """

    def __init__(
        self,
        session: zenoh.Session,
        world_name: str,
        world: MiningWorld,
        *,
        lockstep: bool,
        rate: float,
        seed: int,
        lockstep_timeout: float = 5.0,
        start_timeout: float = 60.0,
        wait_robots: int = 0,
        snapshot_every: int = 0,
        trace: str | None = None,
    ) -> None:
        self.session = session
        self.name = keys.validate_name(world_name, "world name")
        self.world = world
        self.lockstep = lockstep
        self.dt = 1.0 / rate
        self.lockstep_timeout = lockstep_timeout
        self.start_timeout = start_timeout
        self.snapshot_every = snapshot_every
        self.trace_path = trace
        m, n = world.n_mining, world.n
        self.m, self.n = m, n
        self.mining_rows = np.arange(m, dtype=np.int64)
        self.ids = robot_wire_ids(world.state.type[:m])
        self.row_of = {rid: i for i, rid in enumerate(self.ids)}
        self.wait_robots = m if wait_robots < 0 else min(wait_robots, m)
        self.archers = AttackMined(world.config, run_seeds(seed).archers)
        self.counter = RejectCounter()
        self.stats = {
            "ticks": 0,
            "lockstep_timeouts": 0,
            "missing_actuations": 0,
            "future_actuations": 0,
            "resends": 0,
            "info_queries": 0,
        }
        qos = QOS_LOCKSTEP if lockstep else QOS_TELEMETRY
        self._sensor_pubs = [
            qos.declare_publisher(session, keys.sensors_key(self.name, rid)) for rid in self.ids
        ]
        self._clock_pub = QOS_LOCKSTEP.declare_publisher(session, keys.clock_key(self.name))
        snap_qos = QOS_BULK if lockstep else QOS_TELEMETRY
        self._snap_pub = snap_qos.declare_publisher(session, keys.snapshot_key(self.name))
        self.inbox: FifoInbox[tuple[int, int, np.ndarray]] = FifoInbox(maxlen=64 * max(m, 1))
        self._sub = session.declare_subscriber(keys.actuate_selector(self.name), self._on_actuate)
        # A ring, not a FIFO: a flood of queries drops the oldest (their askers time out)
        # instead of blocking zenoh's network thread, which would also hang shutdown.
        self._queryable = session.declare_queryable(
            info_key(self.name), zenoh.handlers.RingChannel(256)
        )
        # latest actuation per robot row: tick, vel(2), face, action, target
        self.act_tick = np.full(m, -1, dtype=np.int64)
        self.act_vel = np.zeros((m, 2))
        self.act_face = np.full(m, np.nan)
        self.act_code = np.zeros(m, dtype=np.int64)
        self.act_target = np.full(m, -1, dtype=np.int64)
        self.live = np.zeros(m, dtype=bool)  # lockstep: robots waited for
        self.out = ActuatorFrame.zeros(n)
        self._archer_out = slice_actuators(self.out, m, n)
        self._trace: list[np.ndarray] = [world.state.pos.copy()]
        self._trace_health: list[np.ndarray] = [world.state.health.copy()]
        attrs = robot_attributes(world.config, world.state.type[:m])
        team = world.state.team[:m].tolist()
        self._robots_info = [
            {
                "id": rid,
                "wid": i,
                "type": type_name(int(world.state.type[i])),
                "team": team[i],
                **{k: float(v[i]) for k, v in attrs.items()},
            }
            for i, rid in enumerate(self.ids)
        ]

    # -- inputs (callbacks decode and enqueue only) -----------------------------------------
    def _on_actuate(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        try:
            _, rid, _ = keys.parse_robot_key(key)
        except keys.KeyFormatError as exc:  # the selector's '*' matches chunks no id may be
            self._reject(key, "bad_key", str(exc))
            return
        row = self.row_of.get(rid)
        if row is None:
            self._reject(key, "unknown_robot", f"{key}: no robot {rid!r} in world {self.name}")
            return
        got = decode_actuate(sample.payload, self.counter, key, rid)
        if got is None:
            return
        msg, face = got
        code, target = self._action(key, msg.action.kind, msg.action.target)
        self.inbox.put((row, msg.tick, np.array([msg.vel[0], msg.vel[1], face, code, target])))

    def _action(self, key: str, kind: str, target_id: str | None) -> tuple[int, int]:
        """The world's action code and target for a wire action. An action this world does not
        carry out (not one of ``ACTION_NAMES``; a targeted one without a target, another with
        one) is refused: counted as an ``actuate`` reject naming it, done as none; the
        actuation's velocity still applies, so the robot keeps moving and lockstep keeps its
        answer for this tick."""
        code = ACTION_CODES.get(kind)
        if code is None:
            known = ", ".join(ACTION_NAMES)
            self._reject(key, "unknown_action",
                         f"{key}: action {kind!r} is not an action of world {self.name} "
                         f"(known: {known})")  # fmt: skip
            return 0, -1
        if (kind in TARGETED_ACTIONS) != (target_id is not None):
            need = "needs a target" if target_id is None else "takes no target"
            self._reject(key, "bad_target", f"{key}: action {kind!r} {need}")
            return 0, -1
        return code, self._target(target_id)

    def _reject(self, key: str, reason: str, error: str) -> None:
        self.counter.count("actuate", reason, error)
        emit, suppressed = self.counter.should_log("actuate")
        if emit:
            more = f" (+{suppressed} suppressed)" if suppressed else ""
            log.warning("rejected actuate%s: %s", more, error)

    def _target(self, text: str | None) -> int:
        if text is None:
            return -1
        if text.isdigit() and len(text) <= 12:
            t = int(text)
            return t if t < self.n + len(self.world.state.dep_pos) else -1
        return self.row_of.get(text, -1)  # a robot's wire id also names it

    def _drain(self) -> None:
        for item in self.inbox.drain():
            self._handle(item)

    def _handle(self, item: tuple[int, int, np.ndarray]) -> None:
        row, tick, v = item
        if tick < self.act_tick[row]:
            return  # older than what we hold: latest wins
        if tick > self.world.tick:
            self.stats["future_actuations"] += 1  # answers a tick that did not happen yet
            return
        self.act_tick[row] = tick
        self.act_vel[row] = v[:2]
        self.act_face[row] = v[2]
        self.act_code[row] = int(v[3])
        self.act_target[row] = int(v[4])
        if self.lockstep and tick == self.world.tick:
            self.live[row] = True

    def _serve_queries(self) -> None:
        while True:
            q = self._queryable.try_recv()
            if q is None:
                return
            self.stats["info_queries"] += 1
            q.reply(info_key(self.name), self.info_payload())
            del q  # finalizes the reply

    def info_payload(self) -> bytes:
        """The info reply: world, tick, map size and every robot's catalogue entry."""
        return packb(
            {
                "v": PROTOCOL_VERSION,
                "world": self.name,
                "tick": self.world.tick,
                "map_size": float(self.world.config.map_size),
                "actions": list(ACTION_NAMES),
                "robots": self._robots_info,
                "rejects": self.counter.total,
                "ore": float(self.world.state.ore_team.sum()),
                "ore_per_team": [float(x) for x in self.world.state.ore_team],
            }
        )

    # -- outputs ------------------------------------------------------------------------------
    def _publish(self, frame: SensorFrame, rows: np.ndarray | None = None) -> None:
        rows = self.mining_rows if rows is None else rows
        ids = [self.ids[r] for r in rows.tolist()]
        for r, data in zip(rows.tolist(), sensors_payloads(frame, rows, ids)):
            self._sensor_pubs[r].put(data)

    def _clock(self, tick: int) -> None:
        clock = Clock(tick, tick * self.dt, "lockstep" if self.lockstep else "realtime", self.dt)
        self._clock_pub.put(packb({"v": 1, "t": "clock", **clock.to_map(),
                                   "x_rejects": self.counter.total}))  # fmt: skip

    def _snapshot(self) -> None:
        s = self.world.state
        n_arch = self.n - self.m
        snap = Snapshot(
            tick=s.tick,
            ts=s.tick * self.dt,
            ids=(*self.ids, *(f"archer-{k}" for k in range(n_arch))),
            types=tuple(type_name(c) for c in s.type.tolist()),
            x=tuple(s.pos[:, 0].tolist()),
            y=tuple(s.pos[:, 1].tolist()),
            theta=tuple(s.heading.tolist()),
            health=tuple(s.health.tolist()),
            deposits=tuple(
                (str(self.n + k), float(p[0]), float(p[1]), float(o))
                for k, (p, o) in enumerate(zip(s.dep_pos.tolist(), s.dep_ore.tolist()))
            ),
            max_health=tuple(s.table.max_health.tolist()),
            team=tuple(s.team.tolist()),
            disabled=tuple(s.disabled.tolist()),
            ore=tuple(float(x) for x in s.ore_team.tolist()),
            map_size=float(self.world.config.map_size),
        )
        self._snap_pub.put(snap.to_wire(check=False))

    # -- the loop -----------------------------------------------------------------------------
    def _wait_lockstep(self, frame: SensorFrame, stop: threading.Event) -> None:
        t = self.world.tick
        starting = self.stats["ticks"] == 0 and self.wait_robots > 0
        timeout = self.start_timeout if starting else self.lockstep_timeout
        deadline = time.monotonic() + timeout
        last_send = time.monotonic()
        while not stop.is_set():
            self._drain()
            self._serve_queries()
            answered = self.act_tick == t
            if starting:
                if int(answered.sum()) >= self.wait_robots:
                    return
            elif bool(answered[self.live].all()):
                return
            now = time.monotonic()
            if now >= deadline:
                missing = self.live & ~answered
                self.stats["lockstep_timeouts"] += 1
                self.stats["missing_actuations"] += int(missing.sum())
                self.live &= answered  # stop waiting for silent robots until they speak
                log.warning("tick %d: %d robot(s) did not answer in time", t, int(missing.sum()))
                return
            if now - last_send >= RESEND_S:
                silent = np.flatnonzero(~answered)
                if len(silent):
                    self._publish(frame, silent)
                    self._clock(t)
                    self.stats["resends"] += 1
                last_send = now
            got = self.inbox.get(timeout=0.01)
            if got is not None:
                self._handle(got)

    def _wait_realtime(self, until: float, stop: threading.Event) -> None:
        while not stop.is_set():
            self._drain()
            self._serve_queries()
            remaining = until - time.monotonic()
            if remaining <= 0:
                return
            stop.wait(min(remaining, 0.01))

    def _actuators(self, frame: SensorFrame) -> ActuatorFrame:
        out = self.out
        out.clear()
        m, t = self.m, self.world.tick
        ok = (self.act_tick == t) if self.lockstep else (self.act_tick >= t - STALE_TICKS)
        rows = np.flatnonzero(ok)
        out.vel[rows] = self.act_vel[rows]
        out.face[rows] = self.act_face[rows]
        out.action[rows] = self.act_code[rows]
        out.target[rows] = self.act_target[rows]
        if self.n > m:
            self.archers.act(slice_frame(frame, m, self.n), self._archer_out)
        return out

    def run(self, stop: threading.Event, steps: int = 0) -> None:
        """Serve until ``stop`` is set or ``steps`` ticks (0: forever) have run."""
        next_tick = time.monotonic()
        while not stop.is_set() and (steps <= 0 or self.stats["ticks"] < steps):
            frame = self.world.sense()
            self._publish(frame)
            self._clock(frame.tick)
            if self.snapshot_every > 0 and frame.tick % self.snapshot_every == 0:
                self._snapshot()
            if self.lockstep:
                self._wait_lockstep(frame, stop)
            else:
                next_tick += self.dt
                self._wait_realtime(next_tick, stop)
                next_tick = max(next_tick, time.monotonic() - self.dt)  # no catch-up bursts
            if stop.is_set():
                break
            self._drain()
            self.world.step(self._actuators(frame))
            self.stats["ticks"] += 1
            if self.trace_path:
                self._trace.append(self.world.state.pos.copy())
                self._trace_health.append(self.world.state.health.copy())

    def close(self) -> None:
        """Undeclare (after dropping queries still queued) and write the trace."""
        self._sub.undeclare()
        while self._queryable.try_recv() is not None:
            pass
        self._queryable.undeclare()
        if self.trace_path:
            np.savez(
                Path(self.trace_path),
                pos=np.array(self._trace),
                health=np.array(self._trace_health),
                n_mining=self.m,
            )

    def report(self) -> dict[str, Any]:
        """Reject counts by key kind plus run statistics (the REJECTS line)."""
        return {
            "rejects": self.counter.by_kind(),
            "rejects_total": self.counter.total,
            **self.stats,
        }


# ---------------------------------------------------------------------------------------------
# the process (swarm_cli.sim_cmd parses ``swarm sim serve``'s flags into a ServeConfig)


@dataclass(frozen=True, slots=True)
class ServeConfig:
    """Everything ``swarm sim serve`` needs."""

    world: str = "w1"  # world name: the sim/<world> namespace
    map: str = "small"  # "small" (580) or "large" (1080)
    teams: int = 1  # mining teams (>= 1)
    allocation: str = "hierarchy"  # Table 1 column
    seed: int = 0  # world seed (the archers' seed derives)
    lockstep: bool = False  # wait for every robot's Actuate each tick
    rate: float = 10.0  # ticks per second (and Clock dt)
    lockstep_timeout: float = 5.0  # per-tick wait
    wait_robots: int = 0  # lockstep: hold tick 0 until N robots answered (-1: all)
    start_timeout: float = 60.0
    snapshot_every: int = 0  # publish a Snapshot every K ticks (0: off)
    steps: int = 0  # stop after this many ticks (0: never)
    trace: str | None = None  # write positions per tick at exit (.npz)
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def __post_init__(self) -> None:
        if self.rate <= 0 or not math.isfinite(self.rate) or self.lockstep_timeout <= 0:
            raise ValueError("--rate and --lockstep-timeout must be > 0")
        keys.validate_name(self.world, "world name")


def serve(cfg: ServeConfig, stop: threading.Event | None = None) -> int:
    """Run the world as networked robot hardware until ``stop`` (default: SIGINT/SIGTERM) or
    ``steps``; the exit status (0 ok, 1 zenoh failed, 2 bad configuration)."""
    try:
        world = build_world(cfg.map, cfg.teams, cfg.allocation, cfg.seed)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if stop is None:
        stop = threading.Event()
        restore = install_signal_handlers(stop)
    else:
        restore = lambda: None  # noqa: E731
    server: SimServer | None = None
    try:
        with open_session(cfg.zenoh) as session:
            server = SimServer(
                session,
                cfg.world,
                world,
                lockstep=cfg.lockstep,
                rate=cfg.rate,
                seed=cfg.seed,
                lockstep_timeout=cfg.lockstep_timeout,
                start_timeout=cfg.start_timeout,
                wait_robots=cfg.wait_robots,
                snapshot_every=cfg.snapshot_every,
                trace=cfg.trace,
            )
            world.sense()  # first call may JIT-compile kernels: before agents are told to come
            clock = "lockstep" if cfg.lockstep else "realtime"
            print(
                f"SIM_READY world={cfg.world} robots={server.m} archers={server.n - server.m} "
                f"clock={clock}",
                flush=True,
            )
            try:
                server.run(stop, cfg.steps)
                if cfg.steps > 0 and server.stats["ticks"] >= cfg.steps:
                    print(f"SIM_DONE ticks={server.stats['ticks']}", flush=True)
            finally:
                server.close()
    except zenoh.ZError as exc:
        print(f"swarm sim serve: zenoh: {exc}", file=sys.stderr)
        return 1
    finally:
        restore()
        if server is not None:
            print(f"REJECTS {json.dumps(server.report(), sort_keys=True)}", flush=True)
    return 0
