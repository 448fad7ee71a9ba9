"""The pytest plugin's fleet fixtures (swarm_cli/testing): a fleet started by ``swarm up``'s code
on a free loopback port, formed, commanded and trained through its client, stopped cleanly; the
secure profile on request; and the fleet's logs attached to a failing test's report."""

from __future__ import annotations

import pytest

from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.targets import ground
from swarm_cli.testing import Fleet, FleetError, FleetFactory
from tests.integration.harness import REPO

pytest_plugins = ["pytester"]

SMALL = REPO / "deploy/fleets/small.toml"
ROBOTS = {"excavator-0", "infantry-0", "infantry-1", "spotter-0"}


def test_a_fleet_forms_and_is_commanded_trained_and_observed(swarm_fleet: FleetFactory) -> None:
    fleet: Fleet = swarm_fleet(SMALL, cwd=REPO, world="pw", seed=2)
    assert fleet.endpoint.startswith("tcp/127.0.0.1:") and fleet.world == "pw"
    snap = fleet.hierarchy()
    assert snap is not None and snap.root is not None and snap.root["type"] == "Squad"
    assert sum(snap.allocated.values()) == 4
    assert fleet.live() == ROBOTS and set(fleet.states()) == ROBOTS
    assert fleet.sim_info()["tick"] > 0
    fleet.wait_until(lambda: len(fleet.roles()) == 4, 10, "every robot's role")
    roles = fleet.roles()
    assert {r.controller for r in roles.values()} == {"Squad@0"}
    assert fleet.wait_until(lambda: fleet.controller_states().get("Squad@0"), 10, "Squad state")
    # train a robot through the client: the lesson's samples are the robot's measured features
    names = {b["name"] for b in fleet.client.vocabulary()["behaviors"]}
    assert {"GoTo", "Stop"} <= names
    draft = HFA(
        name="Park",
        agent_type="infantry",
        states=(
            StateSpec("start"),
            StateSpec("go", "GoTo", bind=(("target", ground("Home")),)),
            StateSpec("wait", "Stop"),
        ),
        features=(FeatureSpec("home", "DistanceTo", bind=(("target", ground("Home")),)),),
    )
    lesson = fleet.client.start(agent="infantry-1", behavior=draft)

    assert fleet.switch_when_ready(lesson, "go")["state"] == "go"
    assert fleet.wait_until(lambda: fleet.states()["infantry-1"].stack[:1] == ("GoTo",), 10,
                            "infantry-1 running GoTo")  # fmt: skip
    fleet.switch_when_ready(lesson, "wait")
    assert lesson.fit()["samples"] == 4
    saved = lesson.save()
    assert saved["name"] == "Park" and (fleet.library / "Park.v1.json").exists()
    assert not (REPO / "runs/lib-small/Park.v1.json").exists()  # the spec's library untouched
    lesson.stop()  # the robot goes back to its controller's command
    fleet.wait_until(lambda: fleet.states()["infantry-1"].stack[:1] == ("Approach",), 10,
                     "infantry-1 back under Squad@0")  # fmt: skip
    assert "HOST_READY" in "\n".join(fleet.log("host"))
    assert any(line.startswith("AGENT_READY") for line in fleet.log("agent infantry-1"))


def test_the_secure_profile_runs_on_request(swarm_fleet: FleetFactory) -> None:
    fleet: Fleet = swarm_fleet(SMALL, cwd=REPO, secure=True)
    assert "[up] secure: TLS + per-identity access control" in fleet.logs
    assert (fleet.run_dir / "pki" / "robot-infantry-0.pem").exists()
    assert fleet.client.vocabulary()["behaviors"]  # the trainer identity may ask the host
    codes = fleet.stop()
    assert codes and set(codes.values()) == {0}, codes


def test_a_fleet_that_cannot_form_says_what_is_missing(swarm_fleet: FleetFactory) -> None:
    bad = 'type = "spotter"\ncount = 1\nargs = ["--bogus-flag"]'
    spec = SMALL.read_text().replace('type = "spotter"\ncount = 1', bad)
    assert bad in spec
    with pytest.raises(FleetError, match=r"robots not live: spotter-0"):
        swarm_fleet(spec, cwd=REPO, ready_timeout=10, form_timeout=3, check_exit=False)


INNER = """
def test_fails_on_purpose(swarm_fleet):
    fleet = swarm_fleet({spec!r}, cwd={repo!r})
    assert fleet.states() == {{}}, "this inner test fails on purpose"
"""


def test_a_failing_test_gets_the_fleets_logs_in_its_report(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_inner=INNER.format(spec=str(SMALL), repo=str(REPO)))
    # the plugin by module name, whether or not its entry point is installed here
    result = pytester.runpytest_inprocess("-p", "no:hitab_swarm",
                                          "-p", "swarm_cli.testing.pytest_plugin")  # fmt: skip
    result.assert_outcomes(failed=1)
    reprec = result.reprec  # type: ignore[attr-defined]  # set by runpytest_inprocess
    (rep,) = [r for r in reprec.getreports("pytest_runtest_logreport") if r.failed]
    sections = dict(rep.sections)
    log = sections["fleet small log"]
    for line in ("[router] ROUTER_READY", "[host] HOST_READY", "[sim] SIM_READY",
                 "[agent infantry-0] AGENT_READY", "[up] 4 agent processes started"):  # fmt: skip
        assert line in log, log[-3000:]
    assert "fleet.log" in log.splitlines()[0]
    result.stdout.fnmatch_lines(["*this inner test fails on purpose*", "*- fleet small log -*"])


def test_the_examples_of_docs_testing_md_pass(pytester: pytest.Pytester) -> None:
    text = (REPO / "docs/testing.md").read_text("utf-8")
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    # the first example test and the fault example (which uses the first one's SPEC)
    tests = [b for b in blocks if "swarm_fleet(SPEC" in b]
    assert len(tests) == 2 and "fleet.kill(" in tests[1]
    pytester.makepyfile(test_my_fleet="\n\n".join(tests))
    result = pytester.runpytest_inprocess("-p", "no:hitab_swarm",
                                          "-p", "swarm_cli.testing.pytest_plugin")  # fmt: skip
    result.assert_outcomes(passed=2)
