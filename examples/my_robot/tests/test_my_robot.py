"""my_robot's tests: the domain and the driver pass hitab-swarm's conformance suites, and a
fleet of two rovers learns Approach from a lesson and runs it, over Zenoh (the ``swarm_fleet``
fixture of hitab-swarm's pytest plugin starts the fleet: router, host, agents, loopback only).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from my_robot.domain import BEACON, DOMAIN, ROVER
from my_robot.driver import BEACON_WID, PointRobotDriver
from my_robot.lesson import deploy, teach

from swarm_agent.domains.conformance import check_domain
from swarm_agent.domains.robot_context import RobotContext, make_frame
from swarm_agent.drivers import DriverOptions
from swarm_agent.hardware_conformance import check_driver
from swarm_agent.plugins import load_domain
from swarm_agent.wire.messages import AgentState
from swarm_cli.testing import FleetFactory

FLEET_SPEC = Path(__file__).resolve().parents[1] / "fleet.toml"
BEACON_AT = (40.0, 30.0)  # fleet.toml's driver_args


def make_context(n: int, seed: int) -> RobotContext:
    """n rovers at random places, most of them seeing a beacon (conformance contexts)."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 100.0, size=(n, 2))
    beacon = rng.uniform(0.0, 100.0, size=2)
    seen = [(i, BEACON, 7, tuple(beacon - pos[i]), 0) for i in range(n) if rng.random() < 0.8]
    frame = make_frame(pos, percepts=seen, ids=np.arange(n), type=np.full(n, ROVER))
    ctx = RobotContext(n, seed=seed, uid=np.arange(n, dtype=np.uint64),
                       type_names=DOMAIN.percepts, speed=rng.uniform(0.5, 2.0, n))  # fmt: skip
    ctx.set_frame(frame)
    return ctx


def test_the_domain_is_installed_and_conforms() -> None:
    assert load_domain("my_robot") is DOMAIN
    rep = check_domain(DOMAIN.registry, make_context)
    assert (rep.targets, rep.features, rep.behaviors) == (2, 2, 2)


def test_the_driver_conforms_and_sees_the_beacon() -> None:
    opts = DriverOptions(count=3, domain=DOMAIN, args={"speed": "1.5"})
    rep = check_driver(lambda: PointRobotDriver(opts), domain=DOMAIN, kinematic=True)
    assert rep.robots == 3 and rep.percepts == 3 * rep.frames  # one beacon each, every frame
    hw = PointRobotDriver(DriverOptions(robot_ids=("rover-4",), domain=DOMAIN))
    f = hw.read(0.0)
    assert f is not None and f.ids.tolist() == [4] and f.p_id.tolist() == [BEACON_WID]


def _dist(state: AgentState) -> float:
    return math.dist(state.pose[:2], BEACON_AT)


def test_a_lesson_teaches_approach_and_the_team_runs_it(swarm_fleet: FleetFactory) -> None:
    fleet = swarm_fleet(FLEET_SPEC, formed=True)
    start = {rid: _dist(st) for rid, st in fleet.states().items()}
    assert set(start) == {"rover-0", "rover-1"} and min(start.values()) > 30

    saved = teach(fleet.client, "rover-0", near=5.0, seconds=40.0)
    assert saved["name"] == "Approach" and saved["version"] >= 1
    assert saved["samples"] >= 3
    trained = fleet.states()["rover-0"]
    assert _dist(trained) < 6.0  # the demonstration drove it to the beacon

    out = deploy(fleet.client, "Approach")
    assert out["running"]

    def arrived() -> bool:  # rover-1 was never demonstrated on: the learned behavior drives it
        st = fleet.states().get("rover-1")
        return st is not None and "Approach" in st.stack and _dist(st) < 6.0

    fleet.wait_until(arrived, 40.0, "rover-1 running Approach near the beacon")
    st = fleet.states()["rover-1"]
    assert st.commander.startswith("Team@0")
    # it stays: the learned transition holds it near the beacon
    fleet.wait_until(lambda: fleet.states()["rover-1"].tick > st.tick + 10, 10.0, "ten ticks")
    assert _dist(fleet.states()["rover-1"]) < 6.0
