"""A scripted lesson: teach a robot of a live fleet a two-state behavior, over Zenoh.

``Guard`` (for infantry): *go* to the nearest excavator, *hold* once within ``--near``, go again
past ``--far``. The script plays the trainer the way a person at the console would: it watches
the distance the robot reports, presses *go* / *hold* / *keep*, then saves the behavior (every
robot gets the new version) and, with ``--deploy``, makes the squad's infantry run it through a
new joint behavior. Run it against the ``small`` fleet::

    swarm up deploy/fleets/small.toml --free-port        # prints the router endpoint
    python examples/lessons/approach.py --fleet small --connect tcp/127.0.0.1:PORT --deploy

It prints one JSON line: the saved version and what was demonstrated.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from typing import Any

from controller_host.controllers import JOINT_SCHEMA
from controller_host.demo_library import approach_hfa
from controller_host.trainer_client import Lesson, TrainerClient, TrainerError
from swarm_agent.hfa import HFA
from swarm_agent.targets import ground
from swarm_agent.wire.session import ZenohOptions, open_session

EXCAVATOR = ground("ClosestAgent", type="excavator")


def guard_draft(name: str = "Guard") -> HFA:
    """The untrained behavior: the demo Approach's states, feature and target slot (start, go
    to the target, hold), for infantry, without its samples."""
    return replace(approach_hfa(), name=name, agent_type="infantry", samples=(), models=(),
                   doc="Go to the target, hold near it, go again when it gets away.")  # fmt: skip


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
    name: str = "Guard",
    near: float = 30.0,
    far: float = 60.0,
    seconds: float = 20.0,
    period: float = 0.2,
) -> dict[str, Any]:
    """Demonstrate ``name`` on ``robot`` for up to ``seconds``; returns the saved version."""
    lesson = tc.start(agent=robot, behavior=guard_draft(name), bindings={"target": EXCAVATOR})
    try:
        dist = _first_switch(lesson, "go", 15.0)["features"].get("dist", far)
        end = time.monotonic() + seconds
        held = 0
        while time.monotonic() < end and held < 5:
            time.sleep(period)
            rep = lesson.status()
            dist, state = rep["values"].get("dist", dist), rep["state"]
            if state == "go" and dist < near:
                lesson.switch("hold")  # arrived: the trainer presses "hold"
            elif state == "hold" and dist > far:
                lesson.switch("go")
            else:
                lesson.keep()  # "keep doing this": a default sample
                held += state == "hold"
        if lesson.status()["state"] != "hold":
            lesson.switch("hold")  # never got near in time: still show where to stop
        samples = len(lesson.status()["samples"])
        saved = lesson.save()
    finally:
        lesson.stop()  # the robot goes back to its controller
    return {**saved, "samples": samples, "robot": robot}


def deploy(tc: TrainerClient, name: str, controller: str = "Squad@0") -> dict[str, Any]:
    """A joint behavior for the squad: infantry run ``name`` on the excavator, the others stay
    (excavator) and wander (spotters); the controller runs it."""
    joint = {
        "schema": JOINT_SCHEMA, "v": 1, "name": f"Squad{name}", "controller_type": "Squad",
        "groups": [{"group": 0, "behavior": "Stop", "bind": {}},
                   {"group": 1, "behavior": name, "bind": {"target": EXCAVATOR.to_dict()}},
                   {"group": 2, "behavior": "Wander", "bind": {}}],
        "doc": f"infantry run {name}",
    }  # fmt: skip
    made = tc.put_joint(joint)
    return {"joint": made, "running": tc.set_behavior(controller, made["name"])}


def main(argv: list[str] | None = None) -> int:
    """Run the lesson; 0 when the behavior was saved (and deployed)."""
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example:\n  python examples/lessons/approach.py --fleet small "
        "--connect tcp/127.0.0.1:7447 --deploy",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--fleet", default="small")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the fleet's router")
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a client config, e.g. the trainer's of a secure fleet "
        "(runs/up-small/pki/configs/trainer.json5); its endpoints are used, not --connect",
    )
    p.add_argument("--robot", default="infantry-0", help="the robot to demonstrate on")
    p.add_argument("--name", default="Guard", help="the behavior's library name")
    p.add_argument("--seconds", type=float, default=20.0, help="longest demonstration")
    p.add_argument("--deploy", action="store_true", help="make the squad's infantry run it")
    a = p.parse_args(argv)
    if a.zenoh_config:
        opts = ZenohOptions(mode="client", config_file=a.zenoh_config)
    else:
        opts = ZenohOptions(mode="client", connect=(a.connect,))
    try:
        with open_session(opts) as s:
            tc = TrainerClient(s, a.fleet)
            out = teach(tc, a.robot, name=a.name, seconds=a.seconds)
            if a.deploy:
                out.update(deploy(tc, a.name))
    except TrainerError as exc:
        print(f"lesson: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(out, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
