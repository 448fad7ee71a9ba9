"""Processes of a real fleet killed, hung and restarted (issue 16's fault suite).

One Squad fleet of seven robots in seven ``swarm agent`` processes, a host, a sim and a router
on loopback (:mod:`tests.faults.scenarios`) takes, in turn: SIGKILL of 3 of its 7 agents
(43 %) and their restart; SIGSTOP of one agent, which only state age can detect (its token
outlives it); the loss of the excavator the hierarchy cannot do without; SIGKILL of the host in
the middle of a training session; and a router restart. After each the fleet is whole again,
and at the end every process we did not kill exits 0. Timings are bounded generously here
(the machine is shared); ``benchmarks/bench_faults.py`` measures them.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator

import pytest

from swarm_agent.wire.keys import alive_key
from tests.faults import scenarios as sc
from tests.integration.harness import wait_until

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def ff(tmp_path_factory: pytest.TempPathFactory) -> Iterator[sc.FaultFleet]:
    with sc.fault_fleet(tmp_path_factory.mktemp("faults"), "ffleet", "fworld") as f:
        yield f


def test_sigkill_of_30_percent_of_the_agents_then_their_restart(ff: sc.FaultFleet) -> None:
    victims = ["infantry-2", "infantry-3", "spotter-1"]
    assert len(victims) / len(ff.robots) >= 0.3
    t = sc.kill_agents(ff, victims)  # each back in its old slot, or it raises
    # the tokens go with the processes: the roster, not the state age, drops them
    assert t["drop"] < 5.0 and t["rejoin"] < 30.0, t


def test_a_hung_agent_is_dropped_by_state_age_and_rejoins_on_sigcont(ff: sc.FaultFleet) -> None:
    t = sc.stop_agent(ff, "infantry-1")
    # the token lives on (the lease is 10 s): only the host's state-age check could drop it
    assert t["stale_drops"] >= 1, t
    assert t["drop"] < 8.0, t  # well inside the lease; the benchmark times it (about 1.1 s)


def test_when_the_hierarchy_dissolves_the_robots_go_safe(ff: sc.FaultFleet) -> None:
    t = sc.lose_excavator(ff)
    # the host is alive and keeps sending (unallocated) roles: they must not feed watchdogs
    assert t["safe"] < 10.0, t
    ff.wait_healthy()


def test_host_sigkill_mid_training_robots_go_safe_and_the_journal_resumes(
    ff: sc.FaultFleet,
) -> None:
    t = sc.kill_host(ff, "faults1")  # the journal's samples are all there, or it raises
    assert t["samples"] >= 2 and t["safe"] < 10.0, t
    ff.wait_healthy()


def test_an_agent_whose_token_was_forgotten_in_a_token_flood_is_taken_back_by_its_states(
    ff: sc.FaultFleet,
) -> None:
    """A hung agent is pending again; 1,100 forged tokens push it out of the bounded pending
    table (1,024). When it resumes, its states make the host ask for its token: it rejoins."""
    ff.wait_healthy()
    victim, n = "spotter-0", 1100
    evicted0 = ff.stats()["roster_evicted"]
    popen = ff.fleet.process(f"agent {victim}")
    live = ff.session.liveliness()
    ghosts: list[object] = []
    t0 = time.monotonic()
    popen.send_signal(signal.SIGSTOP)
    try:
        ff.watch.wait_snap(t0, lambda s: victim not in sc.members(s), 8.0, "stale drop")
        ghosts += [live.declare_token(alive_key("ffleet", "spotter", f"g-{i}")) for i in range(n)]
        # the victim was the oldest pending id: it goes first
        assert wait_until(lambda: ff.stats()["roster_evicted"] - evicted0 >= n + 1 - 1024, 20)
    finally:
        t1 = time.monotonic()
        popen.send_signal(signal.SIGCONT)
    try:
        ff.watch.wait_snap(t1, ff.formed, 20.0, "rejoin of an agent whose token was forgotten")
        assert all(sc.members(snap) <= set(ff.robots) for _, snap in ff.watch.snaps)
    finally:
        for g in ghosts:
            g.undeclare()  # type: ignore[attr-defined]


def test_router_restart_the_fleet_forms_again(ff: sc.FaultFleet) -> None:
    t = sc.restart_router(ff)
    assert t["back"] < 40.0, t
    ff.wait_healthy()


def test_nothing_else_died(ff: sc.FaultFleet) -> None:
    alive = {n for n in ff.fleet.processes() if ff.fleet.process(n).poll() is None}
    expected = {"router", "host", "sim"} | {f"agent {aid}" for aid in ff.robots}
    assert expected == alive, (expected - alive, ff.fleet.log_path)
