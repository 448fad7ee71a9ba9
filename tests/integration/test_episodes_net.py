"""A lesson over the network is kept as an episode beside the library it saved to, and
``swarm demos check`` replays it: the host's TrainingService hooks (ops, the robot's features,
the world's snapshots)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from controller_host.demo_library import SQUAD_SPEC
from controller_host.trainer_client import TrainerClient, TrainerError
from swarm_agent.episodes import history, load_episodes
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.targets import ground, param
from swarm_agent.wire.keys import snapshot_key
from swarm_agent.wire.session import open_session
from swarm_cli.main import main
from tests.integration.harness import SWARM, Procs, start_router, wait_until

pytestmark = pytest.mark.integration

FLEET, WORLD = "epfleet", "epworld"


def _approach() -> HFA:
    return HFA(
        name="Approach",
        agent_type="infantry",
        params=("target",),
        states=(StateSpec("start"), StateSpec("go", "GoTo", bind=(("target", param("target")),))),
        features=(FeatureSpec("dist", "DistanceTo", bind=(("target", param("target")),)),),
    )


def test_a_network_lesson_is_kept_as_an_episode_and_replays(tmp_path: Path) -> None:
    procs = Procs(log_dir=tmp_path / "logs")
    hier = tmp_path / "squad.json"
    hier.write_text(json.dumps(tomllib.loads(SQUAD_SPEC)))
    lib = tmp_path / "lib"
    try:
        router = start_router(procs)
        cl = ["--mode", "client", "--connect", router.endpoint]
        host = procs.spawn(
            [
                *SWARM,
                "host",
                "--fleet",
                FLEET,
                "--hierarchy",
                str(hier),
                "--library",
                str(lib),
                "--seed-library",
                "demo",
                "--world",
                WORLD,
                *cl,
            ],
            "host",
        )
        sim = procs.spawn(
            [*SWARM, "sim", "serve", "--world", WORLD, "--seed", "1", "--snapshot-every", "2", *cl],
            "sim",
        )
        host.wait_for_line("HOST_READY", 30)
        sim.wait_for_line("SIM_READY", 30)
        with open_session(router.options()) as s:
            assert wait_until(lambda: any(r.ok for r in s.get(f"sim/{WORLD}/info", timeout=2)), 30)
            snaps: list[int] = []
            sub = s.declare_subscriber(snapshot_key(WORLD), lambda _: snaps.append(1))
            agents = [
                procs.spawn(
                    [
                        *SWARM,
                        "agent",
                        "--fleet",
                        FLEET,
                        "--type",
                        t,
                        "--id",
                        a,
                        "--hardware",
                        f"sim:{WORLD}",
                        *cl,
                    ],
                    a,
                )
                for t, a in (("excavator", "excavator-0"), ("infantry", "infantry-0"))
            ]
            for p in agents:
                p.wait_for_line("AGENT_READY", 30)
            tc = TrainerClient(s, FLEET)
            lesson = tc.start(
                agent="infantry-0",
                behavior=_approach(),
                sid="ep1",
                bindings={"target": ground("ClosestAgent", type="excavator")},
            )

            def switched() -> bool:
                try:
                    lesson.switch("go")
                    return True
                except TrainerError as exc:  # until the robot publishes the draft's features
                    assert "does not publish" in str(exc) or "no state" in str(exc), exc
                    return False

            assert wait_until(switched, 20)
            assert len(tc.train_op("ep1", "status")["samples"]) == 2  # the HiTAB pair
            with pytest.raises(TrainerError):
                lesson.switch("nowhere")  # refused: kept in the episode as not ok
            lesson.keep()
            seen = len(snaps)  # the session lasts a few of the world's snapshots
            assert wait_until(lambda: len(snaps) >= seen + 10, 20)
            saved = lesson.save()
            lesson.stop()
            sub.undeclare()
    finally:
        procs.stop_all()
    (ep,) = load_episodes(lib, "Approach")
    assert ep.version == saved["version"] and ep.sha256 == saved["sha256"]
    assert ep.target == "infantry-0" and ep.target_type == "infantry" and ep.fleet == FLEET
    assert ep.world == WORLD and ep.snapshots  # the world as it was during the lesson
    for snap in ep.snapshots:
        assert {"ts", "sim_ts", "tick", "ids", "x", "y"} <= set(snap)
        assert "infantry-0" in snap["ids"] and len(snap["x"]) == len(snap["ids"])
    assert [x["ts"] for x in ep.snapshots] == sorted(x["ts"] for x in ep.snapshots)
    assert ep.started <= ep.snapshots[0]["ts"] <= ep.ended
    ops = [(o["op"], o["state"], o["next"]) for o in ep.ops if o["ok"]]
    assert ops[:2] == [("switch", "start", "go"), ("keep", "go", "go")] and ops[-1][0] == "save"
    refused = [o for o in ep.ops if not o["ok"]]  # kept, and never counted as decisions
    assert refused and refused[-1]["state"] == "go" and "nowhere" in refused[-1]["error"]
    assert [d["op"] for d in ep.decisions()] == ["switch", "keep"]
    assert all(d["x"][0] > 0 for d in ep.decisions())  # the distance the samples used
    assert ep.stream and {r["state"] for r in ep.stream} <= {"start", "go"}
    h = history(lib, "Approach")
    assert [v["episodes"] for v in h["versions"] if v["version"] == saved["version"]] == [
        [f"{saved['version']}/ep1.json"]
    ]
    assert main(["demos", "check", str(lib), "--behavior", "Approach", "--json"]) == 0
