"""Hot-push benchmark: from a trainer's ``save`` to the new version running on 100 robots.

A real ``swarm router`` and ``swarm host`` run a one-controller hierarchy over 100 infantry
robots (4 ``swarm agent`` processes x 25 kinematic loopback robots, no simulator), whose root
joint behavior makes every robot run the library HFA ``Pace``. A :class:`TrainerClient` lesson
on one robot demonstrates a new ``Pace`` and saves it; each round alternates a two-state and a
three-state automaton, so every push changes the states (the robots recompile and restart it
from Start: the costly path). Timed: from just before the ``save`` request to the first
``AgentState`` of each of the 99 other robots reporting the new ``version`` (their state
publication rate, 10 Hz, bounds the resolution at ~100 ms). Reported: p50 / p99 / max of the
slowest robot per round and of every robot, over ``--rounds`` rounds.

Run: ``python benchmarks/bench_hot_push.py`` (about a minute; ``--rounds``, ``--robots``).
"""

from __future__ import annotations

import argparse
import json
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
from controller_host.trainer_client import TrainerClient, TrainerError  # noqa: E402
from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec  # noqa: E402
from swarm_agent.training import fit_hfa  # noqa: E402
from swarm_agent.wire import AgentState  # noqa: E402
from swarm_agent.wire.session import ZenohOptions, free_tcp_port, open_session  # noqa: E402

SWARM = [sys.executable, "-m", "swarm_cli.main"]


def pace(states: int) -> HFA:
    """``Pace`` with ``states`` states after Start: Wander, then (three) Stop."""
    body = [StateSpec("walk", "Wander"), StateSpec("rest", "Stop")][: states - 1]
    return HFA(
        "Pace",
        agent_type="infantry",
        states=(StateSpec("start"), *body),
        features=(FeatureSpec("t", "@time"),),
    )


def run(tmp: Path, robots: int, rounds: int, per_proc: int) -> dict[str, list[float]]:
    port = free_tcp_port()
    lib = controller_library(tmp / "lib")
    lib.put(fit_hfa(pace(3).with_samples([Sample(0, 1, (0.0,)), Sample(1, 1, (0.0,), True)])))
    lib.put(JointBehavior("TeamPace", "Team", (JointGroup(0, "Pace"),)).to_dict(), kind="joint")
    spec = {
        "root": "Team",
        "controllers": {
            "Team": {"groups": [{"of": "infantry", "min": 1, "pref": robots, "max": robots}]}
        },
    }
    (tmp / "team.json").write_text(json.dumps(spec))
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ["--mode", "client", "--connect", endpoint]
    procs = [_spawn([*SWARM, "router", "--listen", endpoint])]
    try:
        _wait_line(procs[0], "ROUTER_READY")
        procs.append(
            _spawn(
                [
                    *SWARM,
                    "host",
                    "--fleet",
                    "push",
                    "--hierarchy",
                    str(tmp / "team.json"),
                    "--library",
                    str(tmp / "lib"),
                    "--root-behavior",
                    "TeamPace",
                    "--debounce",
                    "0.3",
                    *client,
                ]
            )
        )
        _wait_line(procs[-1], "HOST_READY")
        for k in range(0, robots, per_proc):
            procs.append(
                _spawn(
                    [
                        *SWARM,
                        "agent",
                        "--fleet",
                        "push",
                        "--type",
                        "infantry",
                        "--hardware",
                        "swarm_agent.drivers:LoopbackDriver",
                        "--count",
                        str(min(per_proc, robots - k)),
                        "--id-prefix",
                        f"inf{k // per_proc}-",
                        *client,
                    ]
                )
            )
        for p in procs[2:]:
            _wait_line(p, "AGENT_READY")
        seen: dict[str, tuple[int, float]] = {}  # robot -> (version, first time seen)
        lock = threading.Lock()

        def on_state(sample: object) -> None:
            st = AgentState.from_wire(sample.payload.to_bytes())  # type: ignore[attr-defined]
            now = time.perf_counter()
            with lock:
                old = seen.get(st.id)
                if old is None or old[0] != st.version:
                    seen[st.id] = (st.version, now)

        opts = ZenohOptions(mode="client", connect=(endpoint,), scouting_multicast=False)
        worst, every = [], []
        with open_session(opts) as s:
            sub = s.declare_subscriber("swarm/push/agent/*/state", on_state)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                with lock:
                    if len(seen) == robots and all(v == 1 for v, _ in seen.values()):
                        break
                time.sleep(0.1)
            else:
                raise RuntimeError(f"only {len(seen)} robots run Pace v1")
            tc = TrainerClient(s, "push", timeout=10.0)
            trainee = sorted(seen)[0]
            others = [r for r in seen if r != trainee]
            for k in range(rounds):
                lesson = tc.start(agent=trainee, behavior=pace(2 if k % 2 == 0 else 3))
                for _ in range(100):
                    try:
                        lesson.switch("walk")
                        break
                    except TrainerError:
                        time.sleep(0.05)  # the robot's first state with the draft's feature
                for _ in range(k % 3):
                    lesson.keep()  # distinct samples: every save is a new version
                t0 = time.perf_counter()
                version = lesson.save()["version"]
                end = time.monotonic() + 20
                while time.monotonic() < end:
                    with lock:
                        if all(seen[r][0] == version for r in others):
                            lat = [seen[r][1] - t0 for r in others]
                            break
                    time.sleep(0.01)
                else:
                    raise RuntimeError(f"round {k}: v{version} did not reach every robot")
                worst.append(max(lat))
                every.extend(lat)
                lesson.stop()
                time.sleep(0.5)
            sub.undeclare()
        return {"worst": worst, "every": every}
    finally:
        _stop(procs[::-1])


def _pct(xs: list[float]) -> str:
    a = np.asarray(xs) * 1000
    return (
        f"p50 {np.percentile(a, 50):6.0f} ms  p99 {np.percentile(a, 99):6.0f} ms  "
        f"max {a.max():6.0f} ms  (n={len(a)})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--per-process", type=int, default=25, help="robots per agent process")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = run(Path(d), a.robots, a.rounds, a.per_process)
    print(
        f"hot push, save -> new version on {a.robots - 1} robots ({a.rounds} rounds, "
        f"every push changes the states)"
    )
    print(f"  slowest robot per round: {_pct(out['worst'])}")
    print(f"  every robot:             {_pct(out['every'])}")


if __name__ == "__main__":
    main()
