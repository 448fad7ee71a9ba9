"""DESIGN.md §3: a lockstep distributed run gives the batch run's world trajectory, bit for bit.

Stage 1 (no controllers): ``swarm sim serve`` + two ``swarm agent`` processes over a router; the
test plays the host (Roles, Commands with sequence numbers, HostTick per tick). The batch
reference is the same world, one RobotRuntime over every mining row, the same commands at the
same ticks, and the archers' AttackMined.

Stage 2 (controllers): ``swarm host`` runs a two-group hierarchy whose controller HFA switches
joint behaviors on a timer; the batch reference is HierarchyRuntime over the same spec and
library.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zenoh

from sim_bridge.mining.policies import AttackMined
from sim_bridge.mining.world import MiningWorld, slice_actuators, slice_frame
from sim_bridge.serve import build_world, robot_attributes, robot_wire_ids
from swarm_agent.agent_link import bindings_to_wire
from swarm_agent.hardware import ActuatorFrame
from swarm_agent.library import Library
from swarm_agent.rng import run_seeds
from swarm_agent.robot_runtime import RobotRuntime
from swarm_agent.targets import TargetRef, ground
from swarm_agent.wire import keys
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.messages import (
    AgentState,
    Command,
    HierarchySnapshot,
    HostTick,
    Role,
    decode_or_count,
)
from swarm_agent.wire.session import QOS_COMMAND, QOS_LOCKSTEP, open_session

from .harness import SWARM, Procs, RouterHandle, rejects_line, router, wait_until  # noqa: F401

pytestmark = pytest.mark.integration

SEED, AGENT_SEED, STEPS = 5, 7, 300
FLEET, WORLD = "det", "wdet"


def _plan(ids: list[str]) -> dict[int, dict[str, tuple[str, dict[str, TargetRef]]]]:
    """Commands per tick: {tick: {robot id: (behavior, bindings)}} (ground args included)."""
    first: dict[str, tuple[str, dict[str, TargetRef]]] = {}
    for rid in ids:
        if rid.startswith("excavator"):
            first[rid] = ("GoTo", {"target": ground("ClosestOre")})
        elif rid.startswith("shield"):
            first[rid] = ("Follow", {"target": ground("ClosestAgent", type="infantry")})
        else:
            first[rid] = ("Wander", {})
    later = {r: ("GoTo", {"target": ground("Home")}) for r in ids if r.startswith("infantry")}
    return {0: first, 150: later}


def batch_trajectory(
    world: MiningWorld,
    steps: int,
    setup: Callable[[RobotRuntime], Callable[[int], None]],
    library: Library | None = None,
) -> np.ndarray:
    """Positions (steps + 1, n, 2) of the in-process reference run (DESIGN.md tick order).

    ``setup(runtime)`` returns the per-tick hook run between observe and step (commands, or
    the controllers' step).
    """
    m, n = world.n_mining, world.n
    cfg = world.config
    rt = RobotRuntime(
        np.arange(m),
        seed=AGENT_SEED,
        library=library if library is not None else Library(None),
        attributes=robot_attributes(cfg, world.state.type[:m]),
        world_size=(cfg.map_size, cfg.map_size),
    )
    on_tick = setup(rt)
    archers = AttackMined(cfg, run_seeds(SEED).archers)
    out = ActuatorFrame.zeros(n)
    arch_out = slice_actuators(out, m, n)
    traj = [world.state.pos.copy()]
    for t in range(steps):
        frame = world.sense()
        rt.observe(slice_frame(frame, 0, m))
        on_tick(t)
        act = rt.step()
        out.clear()
        out.vel[:m], out.face[:m] = act.vel, act.face
        out.action[:m], out.target[:m] = act.action, act.target
        archers.act(slice_frame(frame, m, n), arch_out)
        world.step(out)
        traj.append(world.state.pos.copy())
    return np.array(traj)


class StateWatch:
    """Newest AgentState tick per agent id (callback-safe), with a wait for 'all at tick t'."""

    def __init__(self, ids: list[str]) -> None:
        self.ticks = dict.fromkeys(ids, -1)
        self.cond = threading.Condition()
        self.counter = RejectCounter()

    def callback(self, sample: zenoh.Sample) -> None:
        msg = decode_or_count(AgentState, sample.payload, self.counter, str(sample.key_expr))
        if msg is not None and msg.id in self.ticks:
            with self.cond:
                self.ticks[msg.id] = max(self.ticks[msg.id], msg.tick)
                self.cond.notify_all()

    def wait_all(self, tick: int, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: min(self.ticks.values()) >= tick, timeout)


def _spawn_world(procs: Procs, rt: RouterHandle, trace: Path, agents: list[list[str]]) -> None:
    z = ["--mode", "client", "--connect", rt.endpoint]
    sim = procs.spawn(
        [*SWARM, "sim", "serve", "--world", WORLD, "--seed", str(SEED), "--clock", "lockstep",
         "--wait-robots", "-1", "--steps", str(STEPS), "--trace", str(trace),
         "--lockstep-timeout", "20", *z],
        "sim",
    )  # fmt: skip
    sim.wait_for_line("SIM_READY", 30)
    for k, extra in enumerate(agents):
        a = procs.spawn(
            [*SWARM, "agent", "--fleet", FLEET, "--hardware", f"sim:{WORLD}", "--clock",
             "lockstep", "--seed", str(AGENT_SEED), "--lockstep-timeout", "20",
             "--role-timeout", "30", "--watchdog", "0", *extra, *z],
            f"agent{k}",
        )  # fmt: skip
        a.wait_for_line("AGENT_READY", 30)


def test_stage1_commands_only(tmp_path: Path, router: RouterHandle) -> None:  # noqa: F811
    world = build_world("small", 1, "hierarchy", SEED)
    m = world.n_mining
    ids = robot_wire_ids(world.state.type[:m])
    plan = _plan(ids)
    procs = Procs(log_dir=tmp_path / "logs")
    trace = tmp_path / "trace.npz"
    try:
        # two agent processes split the team: rows 0..10 and 11..20
        _spawn_world(procs, router, trace, [["--count", "11"], ["--skip", "11", "--count", "10"]])
        watch = StateWatch(ids)
        with open_session(router.options()) as s:
            sub = s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), watch.callback)
            cmd_pub = {
                r: QOS_COMMAND.declare_publisher(s, keys.agent_cmd_key(FLEET, r)) for r in ids
            }
            tick_pub = QOS_LOCKSTEP.declare_publisher(s, keys.host_tick_key(FLEET))
            # the host's part: a snapshot and roles that agree with it (robots refuse a role
            # the snapshot they name contradicts), one group per robot type
            by_type: dict[str, list[str]] = {}
            for r in ids:
                by_type.setdefault(r.rsplit("-", 1)[0], []).append(r)
            groups = [
                {"index": g, "of": t, "kind": "agent", "min": 0, "pref": len(m), "max": len(m),
                 "members": m}
                for g, (t, m) in enumerate(sorted(by_type.items()))
            ]  # fmt: skip
            snap = HierarchySnapshot(
                0, {"type": "Test", "path": "0", "groups": groups},
                {t: len(m) for t, m in by_type.items()}, {},
            ).to_wire()  # fmt: skip
            roles = {
                r: Role(r, g["of"], 0, "0", g["index"], k, "Test@0").to_wire()
                for g in groups
                for k, r in enumerate(g["members"])
            }
            # roles until every agent has observed tick 0 (they wait for their role first)
            for _ in range(30):
                s.put(keys.hierarchy_key(FLEET), snap, **QOS_COMMAND.put_kwargs())
                for r, data in roles.items():
                    s.put(keys.agent_role_key(FLEET, r), data, **QOS_COMMAND.put_kwargs())
                if watch.wait_all(0, 1.0):
                    break
            seqs: dict[str, int] = {}
            for t in range(STEPS):
                assert watch.wait_all(t, 20.0), f"states of tick {t} missing: {watch.ticks}"
                for rid, (beh, bind) in plan.get(t, {}).items():
                    seqs[rid] = seqs.get(rid, 0) + 1
                    cmd = Command(seqs[rid], beh, bindings_to_wire(bind), "Test@0", 0.0, None)
                    cmd_pub[rid].put(cmd.to_wire())
                tick_pub.put(HostTick(t, 0.0, dict(seqs)).to_wire())
            sim = procs.procs[0]
            sim.wait_for_line("SIM_DONE", 30)
            assert wait_until(lambda: sim.popen.poll() is not None, 10)
            sub.undeclare()
        assert watch.counter.total == 0
    finally:
        codes = procs.stop_all()
    assert all(c == 0 for c in codes.values()), codes
    logs = {p: (tmp_path / "logs" / f"{p}.log").read_text() for p in codes}
    agent_stats = [rejects_line(logs[f"agent{k}"]) for k in range(2)]
    assert sum(a["commands_applied"] for a in agent_stats) == sum(len(v) for v in plan.values())
    assert all(a["host_tick_timeouts"] == 0 and a["rejects_total"] == 0 for a in agent_stats)
    sim_stats = rejects_line(logs["sim"])
    assert sim_stats["lockstep_timeouts"] == 0 and sim_stats["missing_actuations"] == 0

    rows = {rid: i for i, rid in enumerate(ids)}

    def setup(rt: RobotRuntime) -> Callable[[int], None]:
        def commands(t: int) -> None:
            by: dict[str, list[int]] = {}
            for rid, (beh, bind) in plan.get(t, {}).items():
                key = json.dumps([beh, {k: v.to_dict() for k, v in bind.items()}])
                by.setdefault(key, []).append(rows[rid])
            for key, rs in by.items():
                beh, bind = json.loads(key)
                rt.runner.command(rs, beh, {k: TargetRef.from_dict(v) for k, v in bind.items()})

        return commands

    ref = batch_trajectory(build_world("small", 1, "hierarchy", SEED), STEPS, setup)
    _assert_same(np.load(trace)["pos"], ref, world.n, m)


def _assert_same(got: np.ndarray, ref: np.ndarray, n: int, m: int) -> None:
    assert got.shape == ref.shape == (STEPS + 1, n, 2)
    moved = np.linalg.norm(ref[-1, :m] - ref[0, :m], axis=1)
    assert (moved > 5.0).sum() >= m // 2  # the commanded robots really moved
    diverged = [t for t in range(STEPS + 1) if not np.array_equal(got[t], ref[t])]
    assert not diverged, f"trajectories differ from tick {diverged[0]}"


TEAM_SPEC = """
root = "Team"
[controllers.Team]
groups = [
    { of = "infantry", min = 1, pref = 8, max = 8 },
    { of = "spotter", min = 1, pref = 7, max = 7 },
]
"""


def _team_library(root: Path) -> Library:
    """Blink (switch joint behaviors every 40 ticks) over TeamA / TeamB, saved under ``root``."""
    from controller_host.controllers import JointBehavior, JointGroup, controller_library
    from controller_host.demo_library import blink_hfa

    lib = controller_library(root)
    home = (("target", ground("Home")),)
    a = JointBehavior("TeamA", "Team", (JointGroup(0, "Wander"), JointGroup(1, "Stop")))
    b = JointBehavior("TeamB", "Team", (JointGroup(0, "GoTo", home), JointGroup(1, "Wander")))
    lib.put(a.to_dict(), kind="joint")
    lib.put(b.to_dict(), kind="joint")
    lib.put(blink_hfa("Team", "TeamA", "TeamB", period=40))
    return lib


def test_stage2_with_controllers(tmp_path: Path, router: RouterHandle) -> None:  # noqa: F811
    from controller_host.hierarchy_runtime import HierarchyRuntime
    from swarm_agent.wire.messages import HierarchySnapshot

    host_seed = 11
    spec = tmp_path / "team.toml"
    spec.write_text(TEAM_SPEC)
    library = _team_library(tmp_path / "lib")
    world = build_world("small", 1, "hierarchy", SEED)
    m = world.n_mining
    ids = robot_wire_ids(world.state.type[:m])
    procs = Procs(log_dir=tmp_path / "logs")
    trace = tmp_path / "trace.npz"
    z = ["--mode", "client", "--connect", router.endpoint]
    snapshot: list[HierarchySnapshot] = []
    try:
        # agents first; the host's roster may still settle on one process's robots first (a
        # late state under load), so its first tick waits for all of them (--wait-agents)
        _spawn_world(procs, router, trace, [["--count", "11"], ["--skip", "11", "--count", "10"]])
        host = procs.spawn(
            [*SWARM, "host", "--fleet", FLEET, "--hierarchy", str(spec), "--library",
             str(tmp_path / "lib"), "--root-behavior", "Blink", "--clock", "lockstep",
             "--lockstep-timeout", "20", "--debounce", "0.5", "--seed", str(host_seed),
             "--wait-agents", str(m), *z],
            "host",
        )  # fmt: skip
        sim = procs.procs[0]
        sim.wait_for_line("SIM_DONE", 240)
        assert wait_until(lambda: sim.popen.poll() is not None, 10)
        with open_session(router.options()) as s:
            for reply in s.get(keys.hierarchy_key(FLEET), timeout=5.0):
                if reply.ok is not None:
                    snapshot.append(HierarchySnapshot.from_wire(reply.ok.payload))
        assert host.popen.poll() is None, host.log()
    finally:
        codes = procs.stop_all()
    assert all(c == 0 for c in codes.values()), codes
    assert snapshot and snapshot[0].root is not None
    logs = {p: (tmp_path / "logs" / f"{p}.log").read_text() for p in codes}
    agent_stats = [rejects_line(logs[f"agent{k}"]) for k in range(2)]
    assert all(a["host_tick_timeouts"] == 0 and a["rejects_total"] == 0 for a in agent_stats)
    # Blink switches every 40 ticks: 8 switches of 15 robots in 300 ticks, the first at tick 0
    assert sum(a["commands_applied"] for a in agent_stats) >= 15 * 7
    sim_stats = rejects_line(logs["sim"])
    assert sim_stats["lockstep_timeouts"] == 0 and sim_stats["missing_actuations"] == 0

    rows = {rid: i for i, rid in enumerate(ids)}

    def setup(rt: RobotRuntime) -> Callable[[int], None]:
        hr = HierarchyRuntime(snapshot[0].root, rt.runner, rows, library, seed=host_seed)
        hr.command_root("Blink")
        return hr.step_controllers

    ref = batch_trajectory(build_world("small", 1, "hierarchy", SEED), STEPS, setup, library)
    _assert_same(np.load(trace)["pos"], ref, world.n, m)
