"""Recording figures on a real 21-agent fleet (deploy/fleets/mining-1team.toml).

Prints: the fleet's CPU (host, agents, sim, router) without and with ``swarm record`` running,
measured in alternating windows (A, B, A, B, ...) because the machine is shared, as medians;
the recorder's own CPU; MiB per minute of recording; and the timing error of ``swarm replay``
of one of the recordings (how late each message went out against its recorded time).

    python benchmarks/bench_record.py --windows 4 --seconds 15
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SWARM = (sys.executable, "-m", "swarm_cli.main")
TICK = os.sysconf("SC_CLK_TCK")


def _cpu(pid: int) -> float:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(stat[11]) + int(stat[12])) / TICK
    except (OSError, IndexError, ValueError):
        return 0.0


def _children(ppid: int) -> dict[int, str]:
    """pid -> role of the processes ``swarm up`` started."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
            if int(stat[1]) != ppid:
                continue
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        words = [c.decode(errors="replace") for c in cmd]
        role = next((w for w in ("host", "agent", "router", "sim") if w in words[3:5]), "other")
        out[int(d.name)] = role
    return out


def _window(pids: dict[int, str], seconds: float, extra: int | None = None) -> dict[str, float]:
    c0 = {p: _cpu(p) for p in pids}
    e0 = _cpu(extra) if extra else 0.0
    t0 = time.monotonic()
    time.sleep(seconds)
    wall = time.monotonic() - t0
    out: dict[str, float] = {}
    for p, role in pids.items():
        out[role] = out.get(role, 0.0) + 100 * (_cpu(p) - c0[p]) / wall
    if extra:
        out["recorder"] = 100 * (_cpu(extra) - e0) / wall
    return out


def _run(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*SWARM, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )


def _done(stdout: str, tag: str) -> dict:
    """The JSON of the ``RECORD_DONE`` / ``REPLAY_DONE`` line."""
    return json.loads(next(x for x in stdout.splitlines() if x.startswith(tag))[len(tag) + 1 :])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--windows", type=int, default=4, help="A/B pairs")
    ap.add_argument("--seconds", type=float, default=15.0, help="length of one window")
    ap.add_argument("--snapshot-every", type=int, default=5, help="sim snapshot interval, ticks")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-record-"))
    text = (REPO / "deploy/fleets/mining-1team.toml").read_text()
    text = text.replace(
        'clock = "realtime"\n\n#',
        f'clock = "realtime"\nargs = ["--snapshot-every", "{args.snapshot_every}"]\n\n#',
        1,
    )
    spec = tmp / "fleet.toml"
    spec.write_text(text)
    from swarm_agent.wire.session import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    up_log = open(tmp / "up.log", "w")
    up = subprocess.Popen(
        # plain TCP: the recorders below join as unauthenticated clients (--connect)
        [
            *SWARM,
            "up",
            str(spec),
            "--endpoint",
            endpoint,
            "--run-dir",
            str(tmp / "run"),
            "--insecure",
        ],
        cwd=REPO,
        env=env,
        stdout=up_log,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 240
        while "robots live" not in (tmp / "up.log").read_text():
            if time.monotonic() > deadline or up.poll() is not None:
                print((tmp / "up.log").read_text()[-3000:])
                return 1
            time.sleep(0.5)
        time.sleep(5)  # let the hierarchy settle
        pids = _children(up.pid)
        print(f"fleet up: {sum(r == 'agent' for r in pids.values())} agent processes")
        a_runs: list[dict[str, float]] = []
        b_runs: list[dict[str, float]] = []
        mib_per_min: list[float] = []
        files: list[Path] = []
        for w in range(args.windows):
            a_runs.append(_window(pids, args.seconds))
            out = tmp / f"rec{w}.mcap"
            rec = subprocess.Popen(
                [
                    *SWARM,
                    "record",
                    "--fleet",
                    "mining",
                    "--world",
                    "w1",
                    "-o",
                    str(out),
                    "--progress",
                    "0",
                    "--mode",
                    "client",
                    "--connect",
                    endpoint,
                ],
                cwd=REPO,
                env=env,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert rec.stdout is not None
            while "RECORD_READY" not in (line := rec.stdout.readline()):
                if not line:
                    print("swarm record exited before RECORD_READY")
                    return 1
            b_runs.append(_window(pids, args.seconds, rec.pid))
            rec.send_signal(signal.SIGTERM)
            done = rec.communicate(timeout=60)[0]
            res = _done(done, "RECORD_DONE")
            mib_per_min.append(res["bytes"] / 2**20 / (res["seconds"] / 60))
            files.append(out)
            print(
                f"window {w}: without {a_runs[-1]}  with {b_runs[-1]}  "
                f"{mib_per_min[-1]:.1f} MiB/min",
                flush=True,
            )
        print(
            f"\nCPU, % of one core, median of {args.windows} alternating windows of "
            f"{args.seconds:g} s (21 agents, host, sim, router on 2 shared cores):"
        )
        for role in ("host", "agent", "sim", "router"):
            a = statistics.median(r.get(role, 0.0) for r in a_runs)
            b = statistics.median(r.get(role, 0.0) for r in b_runs)
            print(f"  {role:<8} without {a:6.1f}   with recorder {b:6.1f}   delta {b - a:+6.1f}")
        print(f"  recorder itself: {statistics.median(r['recorder'] for r in b_runs):.1f}")
        print(
            f"recording size: {statistics.median(mib_per_min):.1f} MiB per minute "
            f"(median; range {min(mib_per_min):.1f}-{max(mib_per_min):.1f})"
        )
        light = tmp / "light.mcap"
        rec = _run(
            env,
            "record",
            "--fleet",
            "mining",
            "--world",
            "w1",
            "-o",
            str(light),
            "--progress",
            "0",
            "--skip",
            "sensors",
            "--duration",
            str(args.seconds),
            "--mode",
            "client",
            "--connect",
            endpoint,
        )
        res = _done(rec.stdout, "RECORD_DONE")
        print(f"with --skip sensors: {res['bytes'] / 2**20 / (res['seconds'] / 60):.1f} MiB/min")
        rp = _run(
            env,
            "replay",
            str(files[-1]),
            "--fleet",
            "mining-replay",
            "--world",
            "w1-replay",
            "--mode",
            "client",
            "--connect",
            endpoint,
        )
        line = next((x for x in rp.stdout.splitlines() if x.startswith("REPLAY_DONE")), None)
        if line is None:
            print(rp.stdout[-2000:], rp.stderr[-2000:])
            return 1
        res = json.loads(line[12:])
        e = res["timing_error_ms"]
        print(
            f"replay of {res['messages']} messages at rate 1 (while the fleet runs): "
            f"timing error median {e['median']} ms, p95 {e['p95']} ms, p99 {e['p99']} ms, "
            f"max {e['max']} ms"
        )
    finally:
        up.send_signal(signal.SIGTERM)
        try:
            up.wait(60)
        except subprocess.TimeoutExpired:
            up.kill()
        up_log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
