"""The ``sim`` driver plugin (SimNetHardware) passes the driver conformance suite against a
real ``swarm sim serve`` over a loopback router."""

from __future__ import annotations

import pytest

from swarm_agent.drivers import DriverOptions, load_driver
from swarm_agent.hardware_conformance import check_driver
from swarm_agent.plugins import load_domain
from swarm_agent.wire.session import open_session

from .harness import SWARM, Procs, RouterHandle, router  # noqa: F401 - fixtures by name

pytestmark = pytest.mark.integration


def test_the_sim_driver_conforms(procs: Procs, router: RouterHandle) -> None:  # noqa: F811
    sim = procs.spawn(
        [*SWARM, "sim", "serve", "--world", "wconf", "--rate", "20", "--seed", "1",
         "--mode", "client", "--connect", router.endpoint],
        "sim",
    )  # fmt: skip
    sim.wait_for_line("SIM_READY", 30)
    mining = load_domain("mining")
    with open_session(router.options()) as session:
        opts = DriverOptions(session=session, count=3, domain=mining)
        rep = check_driver(
            lambda: load_driver("sim:wconf", opts), domain=mining, reads=20, read_timeout=0.5
        )
    assert rep.robots == 3 and rep.frames == 5
    assert rep.percepts > 0
