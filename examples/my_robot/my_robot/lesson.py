"""A scripted lesson: teach a rover of a live fleet ``Approach`` (go to the beacon, stop near
it), through the training API, over Zenoh.

The script plays the trainer the way a person at the console would: it starts a session on one
robot with an untrained draft (states ``go`` = ``GoTo(target)`` and ``hold`` = ``Stop``, one
feature ``dist`` = ``DistanceTo(target)``), presses *go*, watches the distance the robot
reports, presses *hold* once it is within ``--near``, then saves the behavior: the host fits the
transitions from the recorded samples and every robot gets the new version. With ``--deploy``
the fleet's controller then makes every rover run it. Against the example fleet::

    swarm up examples/my_robot/fleet.toml --free-port --insecure   # prints the router endpoint
    python -m my_robot.lesson --fleet rovers --connect tcp/127.0.0.1:PORT --deploy

It prints one JSON line: the saved version and what was demonstrated.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from controller_host.controllers import JOINT_SCHEMA
from controller_host.trainer_client import Lesson, TrainerClient, TrainerError
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.targets import ground, param
from swarm_agent.wire.session import ZenohOptions, open_session

__all__ = ["BEACON", "approach_draft", "deploy", "teach"]

BEACON = ground("Beacon")


def approach_draft(name: str = "Approach") -> HFA:
    """The untrained behavior: start, go to the target, hold; no samples yet."""
    target = (("target", param("target")),)
    return HFA(
        name=name,
        agent_type="rover",
        params=("target",),
        states=(
            StateSpec("start"),
            StateSpec("go", "GoTo", bind=target),
            StateSpec("hold", "Stop"),
        ),
        features=(FeatureSpec("dist", "DistanceTo", bind=target),),
        doc="Go to the target and stop near it.",
    )


def _first_switch(lesson: Lesson, state: str, timeout: float) -> dict[str, Any]:
    """The robot publishes the draft's features a tick or two after start: retry until then."""
    end = time.monotonic() + timeout
    while True:
        try:
            return lesson.switch(state)
        except TrainerError as exc:
            if "does not publish" not in str(exc) and "no state" not in str(exc):
                raise
            if time.monotonic() > end:
                raise
            time.sleep(0.1)


def teach(
    tc: TrainerClient,
    robot: str,
    *,
    name: str = "Approach",
    near: float = 5.0,
    seconds: float = 30.0,
    period: float = 0.2,
) -> dict[str, Any]:
    """Demonstrate ``name`` on ``robot`` for up to ``seconds``; returns the saved version."""
    lesson = tc.start(agent=robot, behavior=approach_draft(name), bindings={"target": BEACON})
    try:
        _first_switch(lesson, "go", 15.0)
        end = time.monotonic() + seconds
        held = 0
        while time.monotonic() < end and held < 5:
            time.sleep(period)
            rep = lesson.status()
            dist, state = rep["values"].get("dist"), rep["state"]
            if state == "go" and dist is not None and dist < near:
                lesson.switch("hold")  # arrived: the trainer presses "hold"
            else:
                lesson.keep()  # "keep doing this": a default sample in the current state
                held += state == "hold"
        if lesson.status()["state"] != "hold":
            lesson.switch("hold")  # never got near in time: still show where to stop
        samples = len(lesson.status()["samples"])
        saved = lesson.save()
    finally:
        lesson.stop()  # the robot goes back to its controller
    return {**saved, "samples": samples, "robot": robot}


def deploy(tc: TrainerClient, name: str, controller: str = "Team@0") -> dict[str, Any]:
    """A joint behavior for the team: every rover runs ``name`` on the beacon; the controller
    runs it."""
    joint = {
        "schema": JOINT_SCHEMA, "v": 1, "name": f"Team{name}", "controller_type": "Team",
        "groups": [{"group": 0, "behavior": name, "bind": {"target": BEACON.to_dict()}}],
        "doc": f"every rover runs {name} on the beacon",
    }  # fmt: skip
    made = tc.put_joint(joint)
    return {"joint": made, "running": tc.set_behavior(controller, made["name"])}


def main(argv: list[str] | None = None) -> int:
    """Run the lesson; 0 when the behavior was saved (and deployed)."""
    p = argparse.ArgumentParser(
        prog="python -m my_robot.lesson",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--fleet", default="rovers")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the fleet's router")
    p.add_argument("--zenoh-config", metavar="FILE", help="a client config (secure fleets)")
    p.add_argument("--robot", default="rover-0", help="the robot to demonstrate on")
    p.add_argument("--name", default="Approach", help="the behavior's library name")
    p.add_argument("--near", type=float, default=5.0, help="where the trainer presses hold")
    p.add_argument("--seconds", type=float, default=30.0, help="longest demonstration")
    p.add_argument("--deploy", action="store_true", help="make every rover run it")
    a = p.parse_args(argv)
    if a.zenoh_config:
        opts = ZenohOptions(mode="client", config_file=a.zenoh_config)
    else:
        opts = ZenohOptions(mode="client", connect=(a.connect,))
    try:
        with open_session(opts) as s:
            tc = TrainerClient(s, a.fleet)
            out = teach(tc, a.robot, name=a.name, near=a.near, seconds=a.seconds)
            if a.deploy:
                out.update(deploy(tc, a.name))
    except TrainerError as exc:
        print(f"lesson: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(out, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
