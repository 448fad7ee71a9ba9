"""Console figures on a real 102-robot fleet on loopback (``swarm up --console``).

1. **Save -> new version on 100 robots.** A lesson on ``spotter-0`` corrects the library's
   ``Approach`` (which the 100 infantry run through ``SquadSearch``); each ``save`` makes a new
   version. Measured from just before the save request to the moment the console has received,
   from every one of the 100 infantry, a state reporting that version (``AgentState.version``;
   the console stamps each state as it arrives). p50 / p99 over ``--saves`` saves. Goal 500 ms.
2. **Console update latency**: an agent's state timestamp (``AgentState.ts``, set when the agent
   publishes) to its arrival in a WebSocket client and in a Playwright page (Chromium), p50 /
   p99, with the frame rate each one saw and the robots per frame.

Run: ``PYTHONPATH=. python benchmarks/bench_console.py`` (about 2 minutes; ``--saves 20``).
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
import threading
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.sync.client import connect

REPO = Path(__file__).resolve().parents[1]
SWARM = (sys.executable, "-m", "swarm_cli.main")
N_INFANTRY = 100


def fleet_toml(lib: Path, per_process: int) -> str:
    """One Squad over 100 infantry, 1 excavator, 1 spotter; a 13-team world (104 infantry)."""
    return f"""
fleet = "bench"
world = "bench"
[router]
endpoint = "tcp/127.0.0.1:7447"
[host]
library = "{lib}"
seed_library = "demo"
rate = 10.0
debounce = 0.5
[hierarchy]
root = "Squad"
[hierarchy.controllers.Squad]
groups = [
    {{ of = "excavator", min = 1, pref = 1, max = 1 }},
    {{ of = "infantry", min = 1, pref = {N_INFANTRY}, max = {N_INFANTRY} }},
    {{ of = "spotter", min = 1, pref = 1, max = 1 }},
]
[sim]
map = "large"
teams = 13
seed = 1
[[agents]]
type = "excavator"
count = 1
[[agents]]
type = "spotter"
count = 1
[[agents]]
type = "infantry"
count = {N_INFANTRY}
per_process = {per_process}
"""


def pct(xs: list[float], q: float) -> float:
    """The q-quantile (0..1) of xs, nearest rank."""
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


class Watcher:
    """A WebSocket client of the console keeping each robot's version and first-seen times."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.robots: dict[str, dict[str, Any]] = {}
        self.first_seen: dict[tuple[str, int], float] = {}  # (robot, version) -> console recv
        self.latency: list[float] = []
        self.frames = 0
        self.per_frame: list[int] = []
        self.measure = False
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        with connect(self.url, max_size=None) as ws:
            while not self.stop.is_set():
                try:
                    frame = json.loads(ws.recv(timeout=1.0))
                except TimeoutError:
                    continue
                now = time.time()
                with self.lock:
                    self.frames += 1
                    rs = frame.get("robots", {})
                    if self.measure:
                        self.per_frame.append(len(rs))
                    for rid, r in rs.items():
                        if self.measure and r["ts"] > 0:
                            self.latency.append(now - r["ts"])
                        self.robots[rid] = r
                        self.first_seen.setdefault((rid, r["version"]), r["recv"])

    def infantry(self) -> list[dict[str, Any]]:
        with self.lock:
            return [r for k, r in self.robots.items() if k.startswith("infantry-") and r["alive"]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--saves", type=int, default=20, help="saves to time (p50 / p99 over them)")
    ap.add_argument("--per-process", type=int, default=25, help="infantry robots per process")
    ap.add_argument("--latency-seconds", type=float, default=8.0)
    ap.add_argument("--no-browser", action="store_true", help="skip the Playwright page")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-console-"))
    spec = tmp / "bench.toml"
    spec.write_text(fleet_toml(tmp / "lib", args.per_process))
    log = tmp / "up.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)}
    port = _free_port()
    with open(log, "wb") as fh:
        up = subprocess.Popen(
            [*SWARM, "up", str(spec), "--endpoint", f"tcp/127.0.0.1:{port}", "--console",
             "--http", "127.0.0.1:0", "--run-dir", str(tmp / "run"), "--status-every", "0",
             "--ready-timeout", "180"],
            cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True,
        )  # fmt: skip
    try:
        url = _wait_url(log, up)
        base = url.rstrip("/")
        http = httpx.Client(base_url=base, timeout=30.0)
        w = Watcher(base.replace("http://", "ws://") + "/ws")
        t0 = time.monotonic()
        while True:
            inf = w.infantry()
            if len(inf) >= N_INFANTRY and all(r["version"] >= 1 for r in inf):
                break
            if time.monotonic() - t0 > 240 or up.poll() is not None:
                print(log.read_text(errors="replace")[-3000:])
                raise SystemExit(f"fleet not ready: {len(inf)} infantry live")
            time.sleep(0.5)
        print(f"fleet ready: {len(inf)} infantry on Approach v1 ({time.monotonic() - t0:.0f} s)")

        # -- 2. update latency (WS client, then the page)
        w.measure = True
        f0 = w.frames
        time.sleep(args.latency_seconds)
        w.measure = False
        frames = w.frames - f0
        lat = [x * 1000 for x in w.latency]
        print(f"WS client: {frames / args.latency_seconds:.1f} frames/s, "
              f"{statistics.mean(w.per_frame):.0f} robots per frame; state -> client "
              f"p50 {pct(lat, 0.5):.0f} ms, p99 {pct(lat, 0.99):.0f} ms "
              f"(n={len(lat)})")  # fmt: skip
        if not args.no_browser:
            page_latency(base, args.latency_seconds)

        # -- 1. save -> new version on the 100 infantry
        tgt = {"kind": "ground", "name": "ClosestAgent", "args": {"type": "excavator"}}
        body = {"agent": "spotter-0", "library": "Approach", "bindings": {"target": tgt}}
        st = _post(http, "/api/sessions", body)
        sid = st["sid"]
        _post(http, f"/api/sessions/{sid}/switch", {"state": "go"})
        times, replies, firsts = [], [], []
        for _ in range(args.saves):
            _post(http, f"/api/sessions/{sid}/keep", {})
            t_save = time.time()
            v = _post(http, f"/api/sessions/{sid}/save", {})["version"]
            replies.append((time.time() - t_save) * 1000)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                inf = w.infantry()
                with w.lock:
                    got = [w.first_seen.get((r["id"], v)) for r in inf]
                if len(got) >= N_INFANTRY and all(g is not None for g in got):
                    times.append((max(g for g in got if g is not None) - t_save) * 1000)
                    firsts.append((min(g for g in got if g is not None) - t_save) * 1000)
                    break
                time.sleep(0.02)
            else:
                print(f"v{v} did not reach all {N_INFANTRY} infantry in 30 s")
        _post(http, f"/api/sessions/{sid}/stop", {})
        if times:
            print(f"save -> new version on {N_INFANTRY} robots: p50 {pct(times, 0.5):.0f} ms, "
                  f"p99 {pct(times, 0.99):.0f} ms, max {max(times):.0f} ms "
                  f"(n={len(times)}; goal 500 ms)")  # fmt: skip
            # where the time goes: the save request itself (fit, library write, publish, the
            # HTTP -> Zenoh -> host round trip), then the first and the last robot to report it
            print(f"  of which: save reply p50 {pct(replies, 0.5):.0f} ms, p99 "
                  f"{pct(replies, 0.99):.0f} ms; first robot p50 {pct(firsts, 0.5):.0f} ms; "
                  f"first -> last robot p50 "
                  f"{pct([t - f for t, f in zip(times, firsts)], 0.5):.0f} ms, p99 "
                  f"{pct([t - f for t, f in zip(times, firsts)], 0.99):.0f} ms")  # fmt: skip
        stats = http.get("/api/stats").json()["console"]
        print(f"console: {stats['frames_sent']} frames sent, {stats['frames_skipped']} push "
              f"ticks skipped, {stats['state_msgs']} states received, "
              f"{stats['rejects_total']} rejects")  # fmt: skip
        w.stop.set()
        w.thread.join(5)
        return 0
    finally:
        if up.poll() is None:
            up.send_signal(signal.SIGTERM)
            try:
                up.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(up.pid, signal.SIGKILL)


def page_latency(base: str, seconds: float) -> None:
    """State timestamp -> a Chromium page's WebSocket message (the page's own hook)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
        pg = b.new_page(viewport={"width": 1400, "height": 1000})
        pg.goto(base + "/")
        pg.wait_for_function("window.__consoleFrames > 2", timeout=30_000)
        pg.evaluate(
            """() => { window.__lat = []; window.__nframes = 0; window.__nrob = 0;
            window.__onFrame = (f) => { const now = Date.now() / 1000; window.__nframes += 1;
              for (const r of Object.values(f.robots || {})) {
                if (r.ts > 0) window.__lat.push(now - r.ts); window.__nrob += 1; } }; }"""
        )
        pg.wait_for_timeout(seconds * 1000)
        lat, nf, nr = pg.evaluate("[window.__lat, window.__nframes, window.__nrob]")
        b.close()
    ms = [x * 1000 for x in lat]
    if ms:
        print(f"page (Chromium): {nf / seconds:.1f} frames/s, {nr / max(nf, 1):.0f} robots per "
              f"frame; state -> page p50 {pct(ms, 0.5):.0f} ms, p99 {pct(ms, 0.99):.0f} ms "
              f"(n={len(ms)})")  # fmt: skip


def _post(http: httpx.Client, path: str, body: dict[str, Any]) -> dict[str, Any]:
    r = http.post(path, json=body)
    if r.status_code != 200:
        raise SystemExit(f"POST {path}: {r.status_code} {r.text}")
    return r.json()


def _wait_url(log: Path, up: subprocess.Popen[bytes]) -> str:
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("[up] console: "):
                return line.split(": ", 1)[1].strip().split("?")[0]
        if up.poll() is not None:
            break
        time.sleep(0.3)
    raise SystemExit("the console did not start:\n" + log.read_text(errors="replace")[-3000:])


def _free_port() -> int:
    from swarm_agent.wire.session import free_tcp_port

    return free_tcp_port()


if __name__ == "__main__":
    sys.exit(main())
