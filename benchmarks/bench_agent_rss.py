"""Resident memory of ``swarm agent`` processes: one robot, and 100 robots in one process.

Starts a ``swarm router``, a realtime ``swarm sim serve`` (large map, 5 teams = 105 mining
robots) and two agent processes over it (``--count 1`` and ``--count 100``, robots running
Wander), lets them tick, then samples VmRSS from /proc every 0.5 s and prints medians; also the
ticks each agent ran (from its exit line) so a stalled agent is visible. Beside them, the
floor: a process with Python, numpy, msgpack and a zenoh client session used as an agent uses
it, and none of this project's code.

The project's modules are byte-compiled first, as an installed wheel's are: with
``PYTHONDONTWRITEBYTECODE`` set (as on the build machine) an editable install would otherwise
compile every module from source at each start, which leaves ~2 MiB of compiler garbage in
the heap that a deployed robot does not carry. ``--no-compile`` measures that case.

    python benchmarks/bench_agent_rss.py [--seconds 10] [--rate 10]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.integration.harness import SWARM, Procs, start_router

# The floor under any agent: Python + numpy + msgpack + a zenoh client session doing what an
# agent's session does (liveliness token, three callback subscribers, a publisher at 10 Hz, a
# query), and nothing of ours.
FLOOR = """
import signal, sys, threading, numpy, msgpack, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", '["%s"]' % sys.argv[1])
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("transport/shared_memory/enabled", "false")
s = zenoh.open(c)
keep = [s.liveliness().declare_token("swarm/rss/alive/floor/f1")]
keep += [s.declare_subscriber(f"swarm/rss/agent/f1/{k}", lambda x: None) for k in ("cmd", "role")]
keep.append(s.declare_subscriber("sim/rss/clock", lambda x: None))
pub = s.declare_publisher("swarm/rss/agent/f1/state")
list(s.get("swarm/rss/hierarchy", timeout=0.5))
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
print("FLOOR_READY", flush=True)
t = 0
while not stop.wait(0.1):
    t += 1
    pub.put(msgpack.packb({"tick": t, "pose": [float(t), 0.0, 0.0], "features": {}}))
s.close()
"""


def rss_mib(pid: int) -> float:
    """VmRSS of a process, MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for {pid}")


def rss_parts(pid: int) -> str:
    """RssAnon / RssFile / RssShmem of a process, MiB: private heap vs mapped libraries vs SHM."""
    parts = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("RssAnon:", "RssFile:", "RssShmem:")):
            parts[line.split(":")[0][3:].lower()] = int(line.split()[1]) / 1024.0
    return " ".join(f"{k} {v:5.1f}" for k, v in parts.items())


def threads(pid: int) -> int:
    """Number of OS threads of a process."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Threads:"):
            return int(line.split()[1])
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="sampling time after warm-up")
    ap.add_argument("--rate", type=float, default=10.0, help="sim ticks per second")
    ap.add_argument("--no-compile", action="store_true", help="do not byte-compile first")
    args = ap.parse_args()
    if not args.no_compile:
        root = Path(__file__).resolve().parents[1]
        pkgs = [str(root / p) for p in ("swarm_agent", "swarm_cli", "controller_host")]
        subprocess.run([sys.executable, "-m", "compileall", "-q", *pkgs], check=True)
    procs = Procs(log_dir=Path("/tmp/bench-agent-rss"))
    try:
        router = start_router(procs)
        z = ["--mode", "client", "--connect", router.endpoint]
        sim = procs.spawn(
            [*SWARM, "sim", "serve", "--world", "rss", "--map", "large", "--teams", "5",
             "--rate", str(args.rate), *z],
            "sim",
        )  # fmt: skip
        sim.wait_for_line("SIM_READY", 60)
        agents = {}
        light = [sys.executable, "-m", "swarm_cli.agent_cmd"]  # imports the agent only
        runs = [
            ("1 robot", SWARM, ["agent", "--count", "1"]),
            ("1 robot -m", light, ["--skip", "1", "--count", "1"]),
            ("100 robots", light, ["--skip", "2", "--count", "100"]),
        ]
        for name, cmd, extra in runs:
            p = procs.spawn(
                [*cmd, *extra, "--fleet", "rss", "--hardware", "sim:rss", "--behavior",
                 "Wander", "--watchdog", "0", *z],
                name.replace(" ", "_"),
            )  # fmt: skip
            p.wait_for_line("AGENT_READY", 60)
            agents[name] = p
        floor = procs.spawn([sys.executable, "-c", FLOOR, router.endpoint], "floor")
        floor.wait_for_line("FLOOR_READY", 60)
        time.sleep(3.0)  # warm-up: caches, first perception frames
        samples: dict[str, list[float]] = {k: [] for k in (*agents, "floor", "sim", "router")}
        pids = {**{k: p.popen.pid for k, p in agents.items()}, "floor": floor.popen.pid,
                "sim": sim.popen.pid, "router": router.proc.popen.pid}  # fmt: skip
        t_end = time.monotonic() + args.seconds
        while time.monotonic() < t_end:
            for k, pid in pids.items():
                samples[k].append(rss_mib(pid))
            time.sleep(0.5)
        nthreads = {k: threads(pid) for k, pid in pids.items()}
        parts = {k: rss_parts(pid) for k, pid in pids.items()}
        for p in agents.values():
            procs.stop(p)
        ticks = {}
        for k, p in agents.items():
            line = [x for x in p.log().splitlines() if x.startswith("REJECTS ")][-1]
            ticks[k] = json.loads(line[len("REJECTS ") :])["ticks"]
    finally:
        procs.stop_all()
    print("'1 robot': swarm agent; '-m' and '100 robots': python -m swarm_cli.agent_cmd; "
          f"bytecode {'compiled at each start' if args.no_compile else 'precompiled'}")  # fmt: skip
    print(f"swarm agent RSS (median of {len(samples['sim'])} samples over {args.seconds:.0f} s, "
          f"sim at {args.rate:g} Hz, large map, 5 teams)")  # fmt: skip
    for k, v in samples.items():
        extra = f"  ticks {ticks[k]}" if k in ticks else ""
        print(f"  {k:<12} {statistics.median(v):7.1f} MiB  ({parts[k]})  threads {nthreads[k]:3d}"
              f"{extra}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
