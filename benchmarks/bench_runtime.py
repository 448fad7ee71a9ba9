"""Distributed runtime benchmark: joint-command fan-out latency and host CPU under load.

1. **Joint-behavior command latency.** A real ``swarm host`` (router: ``swarm router``) runs a
   flat one-team hierarchy (8 infantry, 5 shield, 1 excavator, 7 spotter = 21 agents) whose
   root HFA ``Blink`` switches joint behaviors every 5 ticks at 10 Hz, so every 0.5 s one joint
   behavior sends a Command to all 21 agents. The agents are lightweight publisher processes
   (3 processes x 7 client sessions: liveliness token, AgentState at 10 Hz, a cmd subscriber).
   Each stamps a Command's arrival against ``Command.ts`` (same host clock; decoded after the
   run, so co-hosted agents do not queue behind each other's decoding). In the same run,
   this process does raw Zenoh puts of a same-size payload to one key per agent, every 0.5 s,
   to the very same sessions: the raw fan-out baseline. Reported: p50 / p99 of both.
2. **Host CPU with 100 agents at 10 Hz.** 10 processes x 10 sessions publish AgentState at
   10 Hz (with the group feature the controllers read); the host runs the mining hierarchy
   (deploy/hierarchies/mining.toml, demo library) over them. Reported: host CPU % of one core
   and RSS, from /proc, over 10 s.

Run: ``python benchmarks/bench_runtime.py`` (about 40 s; prints medians and percentiles).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from _procs import spawn as _spawn  # noqa: E402
from _procs import stop as _stop  # noqa: E402
from _procs import wait_line as _wait_line  # noqa: E402

from controller_host.controllers import JointBehavior, JointGroup, controller_library  # noqa: E402
from controller_host.demo_library import _spot_far, blink_hfa  # noqa: E402
from swarm_agent.exports import feature_key, sub_feature  # noqa: E402
from swarm_agent.wire import AgentState, Command  # noqa: E402
from swarm_agent.wire.session import ZenohOptions, free_tcp_port, open_session  # noqa: E402

SWARM = [sys.executable, "-m", "swarm_cli.main"]
TEAM = {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}
TEAM_SPEC = {
    "root": "Team",
    "controllers": {"Team": {"groups": [
        {"of": t, "min": 1, "pref": n, "max": n} for t, n in TEAM.items()
    ]}},
}  # fmt: skip
RAW = "bench/raw"


def _opts(port: int) -> ZenohOptions:
    return ZenohOptions(mode="client", connect=(f"tcp/127.0.0.1:{port}",), scouting_multicast=False)


# -- worker: N lightweight agents in one process -------------------------------------------------
def worker(port: int, fleet: str, agents: list[tuple[str, str]], seconds: float) -> None:
    """Agents that publish state at 10 Hz and stamp command / raw arrivals (JSON on stdout)."""
    import zenoh

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    got_cmd: list[tuple[float, bytes]] = []
    lat_raw: list[float] = []
    sessions, keep = [], []
    spot_key = feature_key(sub_feature(_spot_far(1)))
    for atype, aid in agents:
        s = zenoh.open(_opts(port).to_config())
        sessions.append(s)

        def on_cmd(sample: zenoh.Sample) -> None:
            # Stamp and keep the bytes; decode after the run. Seven agents share this process
            # (and its GIL): decoding here would delay the other six callbacks, a cost a real
            # fleet (one agent per process) does not have and the raw baseline does not pay.
            got_cmd.append((time.time(), sample.payload.to_bytes()))

        def on_raw(sample: zenoh.Sample) -> None:
            now = time.time()
            lat_raw.append(now - float(sample.payload.to_bytes()[:24].decode()))

        keep += [
            s.liveliness().declare_token(f"swarm/{fleet}/alive/{atype}/{aid}"),
            s.declare_subscriber(f"swarm/{fleet}/agent/{aid}/cmd", on_cmd),
            s.declare_subscriber(f"{RAW}/{aid}", on_raw),
        ]
    pubs = [s.declare_publisher(f"swarm/{fleet}/agent/{aid}/state")
            for s, (_, aid) in zip(sessions, agents)]  # fmt: skip
    t_end = time.monotonic() + seconds
    tick = 0
    while not stop.is_set() and time.monotonic() < t_end:
        tick += 1
        for pub, (atype, aid) in zip(pubs, agents):
            feats = {spot_key: 100.0 + tick % 50} if atype == "spotter" else {}
            st = AgentState(aid, atype, tick, time.time(), ("Wander", "start"), {}, feats)
            pub.put(st.to_wire(check=False))
        stop.wait(0.1)
    for k in keep:
        k.undeclare()
    for s in sessions:
        s.close()
    lat_cmd = [now - Command.from_wire(b).ts for now, b in got_cmd]  # every one still decoded
    print(json.dumps({"cmd": lat_cmd, "raw": lat_raw}), flush=True)


# -- orchestration -------------------------------------------------------------------------------


def _cpu(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _rss(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(f[21]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _stats(s: object, fleet: str) -> dict:
    import msgpack

    from controller_host.host import host_stats_key

    for r in s.get(host_stats_key(fleet), timeout=3.0):  # type: ignore[attr-defined]
        if r.ok is not None:
            return dict(msgpack.unpackb(r.ok.payload.to_bytes(), raw=False))
    raise RuntimeError("host stats did not answer")


def _workers(port: int, fleet: str, ids: list[tuple[str, str]], per: int, secs: float
             ) -> list[subprocess.Popen[str]]:  # fmt: skip
    out = []
    for i in range(0, len(ids), per):
        chunk = json.dumps(ids[i : i + per])
        out.append(subprocess.Popen(
            [sys.executable, __file__, "--worker", str(port), fleet, chunk, str(secs)],
            stdout=subprocess.PIPE, text=True, cwd=REPO,
            env={**os.environ, "PYTHONPATH": str(REPO)},
        ))  # fmt: skip
    return out


def latency(tmp: Path, seconds: float = 14.0) -> None:
    port = free_tcp_port()
    lib = controller_library(tmp / "lib")
    groups = range(len(TEAM))
    for name, beh in (("TeamA", "Wander"), ("TeamB", "Stop")):
        joint = JointBehavior(name, "Team", tuple(JointGroup(g, beh) for g in groups))
        lib.put(joint.to_dict(), kind="joint")
    lib.put(blink_hfa("Team", "TeamA", "TeamB", period=5))
    (tmp / "team.json").write_text(json.dumps(TEAM_SPEC))
    router = _spawn([*SWARM, "router", "--listen", f"tcp/127.0.0.1:{port}"])
    _wait_line(router, "ROUTER_READY")
    host = _spawn([*SWARM, "host", "--fleet", "bench", "--hierarchy", str(tmp / "team.json"),
                   "--library", str(tmp / "lib"), "--root-behavior", "Blink", "--debounce", "0.3",
                   "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"])  # fmt: skip
    _wait_line(host, "HOST_READY")
    ids = [(t, f"{t}-{k}") for t, n in TEAM.items() for k in range(n)]
    ws = _workers(port, "bench", ids, 7, seconds)
    size = len(Command(1 << 50, "TeamA", {}, "Team@0", time.time()).to_wire())
    with open_session(_opts(port)) as s:
        pubs = [s.declare_publisher(f"{RAW}/{aid}") for _, aid in ids]
        time.sleep(3.0)  # joins, rescale, first commands
        t_end = time.monotonic() + seconds - 4.0
        while time.monotonic() < t_end:
            time.sleep(0.25)  # between the host's joint commands (every 0.5 s)
            stamp = f"{time.time():<24.6f}".encode()
            payload = stamp + b"x" * max(0, size - len(stamp))
            for p in pubs:
                p.put(payload)
            time.sleep(0.25)
        res = [json.loads(w.communicate(timeout=30)[0].strip().splitlines()[-1]) for w in ws]
    _stop([host, router])
    cmd = np.array([x for r in res for x in r["cmd"]]) * 1e3
    raw = np.array([x for r in res for x in r["raw"]]) * 1e3
    print(f"joint command host -> 21 agents (3 procs x 7 sessions, via router), payload {size} B")
    for name, v in (("host Command", cmd), ("raw Zenoh put", raw)):
        print(f"  {name:<14} n={len(v):5d}  p50 {np.percentile(v, 50):6.2f} ms  "
              f"p99 {np.percentile(v, 99):6.2f} ms")  # fmt: skip
    ratio = np.percentile(cmd, 50) / np.percentile(raw, 50)
    print(f"  ratio p50 {ratio:.2f}  p99 {np.percentile(cmd, 99) / np.percentile(raw, 99):.2f}")


def host_cpu(tmp: Path, seconds: float = 16.0) -> None:
    port = free_tcp_port()
    mix = {"infantry": 38, "shield": 24, "excavator": 5, "spotter": 33}
    ids = [(t, f"{t}-{k}") for t, n in mix.items() for k in range(n)]
    ids = [ids[i] for i in np.random.default_rng(0).permutation(len(ids))]
    router = _spawn([*SWARM, "router", "--listen", f"tcp/127.0.0.1:{port}"])
    _wait_line(router, "ROUTER_READY")
    host = _spawn([*SWARM, "host", "--fleet", "cpu", "--hierarchy",
                   str(REPO / "deploy/hierarchies/mining.toml"), "--library", str(tmp / "mlib"),
                   "--seed-library", "demo", "--debounce", "0.5",
                   "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"])  # fmt: skip
    _wait_line(host, "HOST_READY")
    ws = _workers(port, "cpu", ids, 10, seconds)
    with open_session(_opts(port)) as s:
        time.sleep(4.0)
        st0 = _stats(s, "cpu")
        c0, t0 = _cpu(host.pid), time.monotonic()
        r0 = _cpu(router.pid)
        time.sleep(10.0)
        dt = time.monotonic() - t0
        cpu, rcpu, rss = (_cpu(host.pid) - c0) / dt, (_cpu(router.pid) - r0) / dt, _rss(host.pid)
        st1 = _stats(s, "cpu")
    for w in ws:
        w.communicate(timeout=30)
    _stop([host, router])
    print("host with 100 agents at 10 Hz (10 procs x 10 sessions, mining hierarchy, 4 teams)")
    rate = (st1["state_msgs"] - st0["state_msgs"]) / dt
    print(
        f"  roster {st1['roster']}, allocated {sum(st1['allocated'].values())}, "
        f"{st1['controllers']} controllers, states folded {rate:.0f}/s, tick {st1['tick']}"
    )
    print(
        f"  host CPU {100 * cpu:5.1f} % of a core, RSS {rss:.0f} MiB; router CPU {100 * rcpu:.1f} %"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--part", choices=("all", "latency", "cpu"), default="all")
    a = ap.parse_args()
    if a.worker:
        port, fleet, chunk, secs = a.worker
        worker(int(port), fleet, [tuple(x) for x in json.loads(chunk)], float(secs))
        return
    with tempfile.TemporaryDirectory() as d:
        if a.part in ("all", "latency"):
            latency(Path(d))
        if a.part in ("all", "cpu"):
            host_cpu(Path(d))


if __name__ == "__main__":
    main()
