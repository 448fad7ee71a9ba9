"""Engine tick of robot processes: one robot, and 100 robots in one process, on learned HFAs.

Frames come from the batch runner (large map, 4 hierarchy teams and 555 archers, after a
warm-up): the sensor frames of the first archer and of the first 100 archers, each tick. A
child process with no numba (what ``swarm agent`` is: the kernels run as plain Python, see
swarm_agent.accel) replays them through a RobotRuntime running the learned AttackMined and
times ``tick``; the same replay runs on the compiled path in this process for comparison.

    python benchmarks/bench_robot_tick.py [--warmup 200] [--ticks 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarm_agent.hardware import SensorFrame  # noqa: E402


def record(path: Path, warmup: int, ticks: int) -> None:
    """Frames of archers [0, 1) and [0, 100) for ``ticks`` ticks, with their attributes."""
    from sim_bridge.mining.robots import robot_attributes
    from sim_bridge.mining.world import slice_frame
    from swarm_cli.mining_batch import build, load_library

    batch = build(map_name="large", teams=4, behavior="hierarchy", seed=1, library=load_library())
    for _ in range(warmup):
        batch.step()
    m, cfg = batch.m, batch.world.config
    out: dict[str, np.ndarray] = {}
    for t in range(ticks):
        frame = batch.world.sense()
        for k in (1, 100):
            fr = slice_frame(frame, m, m + k)
            for f in dataclasses.fields(SensorFrame):
                out[f"{k}/{t}/{f.name}"] = np.asarray(getattr(fr, f.name))
            if t == 0:
                for a, v in robot_attributes(cfg, fr.type).items():
                    out[f"{k}/attr/{a}"] = v
        batch.step()
    out["size"] = np.array([cfg.map_size, cfg.map_size], dtype=np.float64)
    np.savez(path, **out)


def replay(path: Path, k: int, compiled: bool) -> dict[str, float | bool]:
    """Median RobotRuntime.tick over the recorded frames of ``k`` archers."""
    from swarm_agent import accel
    from swarm_agent.library import Library
    from swarm_agent.robot_runtime import RobotRuntime

    accel.force(compiled)
    data = np.load(path)
    ticks = len({key.split("/")[1] for key in data.files if key.startswith(f"{k}/")}) - 1
    attrs = {a.split("/")[2]: data[a] for a in data.files if a.startswith(f"{k}/attr/")}
    frames = []
    for t in range(ticks):
        kw = {f.name: data[f"{k}/{t}/{f.name}"] for f in dataclasses.fields(SensorFrame)}
        kw["tick"] = int(kw["tick"])
        frames.append(SensorFrame(**kw))
    lib = Library(ROOT / "deploy" / "library" / "mining")  # (HFAs only, as a robot holds)
    size = tuple(float(x) for x in data["size"])
    rt = RobotRuntime(frames[0].ids, seed=1, library=lib, attributes=attrs, world_size=size)
    rt.observe(frames[0])
    rt.runner.command(np.arange(k), "AttackMined")
    times = []
    for fr in frames:
        t0 = time.perf_counter()
        rt.tick(fr)
        times.append(time.perf_counter() - t0)
    half = times[len(times) // 4 :]  # (the first ticks load code)
    return {"median_ms": statistics.median(half) * 1e3, "numba": "numba" in sys.modules}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--replay", nargs=3, metavar=("FILE", "K", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.replay:
        f, k, path = args.replay
        print(json.dumps(replay(Path(f), int(k), path == "compiled")))
        return
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "frames.npz"
        record(path, args.warmup, args.ticks)
        print("Robot-process engine tick, learned AttackMined (median ms per tick)")
        print(f"{'robots':>7} {'python path':>12} {'numba loaded':>13} {'compiled':>9}")
        for k in (1, 100):
            child = subprocess.run(
                [sys.executable, __file__, "--replay", str(path), str(k), "python"],
                capture_output=True,
                text=True,
                check=True,
            )
            py = json.loads(child.stdout)
            comp = replay(path, k, compiled=True)
            print(
                f"{k:>7} {py['median_ms']:>9.3f} ms {py['numba']!s:>13} "
                f"{comp['median_ms']:>6.3f} ms"
            )


if __name__ == "__main__":
    main()
