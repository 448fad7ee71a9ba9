"""A small real fleet over loopback: router, sim bridge, host and one process per robot.

Roster, roles, joint-behavior commands and group features flow end to end; training a
controller over the network saves a new library version that is published to the fleet.
Killing, hanging and restarting processes is the fault suite's (tests/faults/).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from controller_host.demo_library import _spot_far
from swarm_agent.exports import feature_key, sub_feature
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import ground
from swarm_agent.wire import (
    AgentState,
    ControllerState,
    HierarchySnapshot,
    LibraryEntry,
    Role,
    TrainReply,
    TrainRequest,
)
from swarm_agent.wire.keys import train_op_key
from swarm_agent.wire.session import open_session
from swarm_cli.testing import Fleet, start_fleet
from tests.integration.harness import REPO, wait_until

FLEET, WORLD = "small", "tworld"  # deploy/fleets/small.toml's fleet, in a world of its own


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    """The shipped small fleet (one Squad over excavator-0, infantry-0/1, spotter-0), started
    by the pytest plugin's runner (swarm up's code) on a free loopback port."""
    run_dir = tmp_path_factory.mktemp("fleet")
    with start_fleet(REPO / "deploy/fleets/small.toml", run_dir=run_dir, world=WORLD,
                     cwd=REPO) as f:  # fmt: skip
        f.wait_formed()
        yield f
    assert f.exit_codes is not None and f.exit_codes["host"] == 0, "host did not exit cleanly"


class Watch:
    """A test session's view of the fleet: newest message per key, decoded."""

    def __init__(self, session: zenoh.Session) -> None:
        self.s = session
        self.snaps: list[tuple[float, HierarchySnapshot]] = []
        self.roles: dict[str, Role] = {}
        self.states: dict[str, list[AgentState]] = {}
        self.cs: list[ControllerState] = []
        self.library: list[LibraryEntry] = []
        p = f"swarm/{FLEET}"
        self.subs = [
            session.declare_subscriber(f"{p}/hierarchy", self._snap),
            session.declare_subscriber(f"{p}/agent/*/role", self._role),
            session.declare_subscriber(f"{p}/agent/*/state", self._state),
            session.declare_subscriber(f"{p}/controller/*/state", self._cs),
            session.declare_subscriber(f"{p}/library/*", self._lib),
        ]

    def _snap(self, s: zenoh.Sample) -> None:
        self.snaps.append((time.monotonic(), HierarchySnapshot.from_wire(s.payload.to_bytes())))

    def _role(self, s: zenoh.Sample) -> None:
        r = Role.from_wire(s.payload.to_bytes())
        self.roles[r.id] = r

    def _state(self, s: zenoh.Sample) -> None:
        st = AgentState.from_wire(s.payload.to_bytes())
        self.states.setdefault(st.id, []).append(st)

    def _cs(self, s: zenoh.Sample) -> None:
        self.cs.append(ControllerState.from_wire(s.payload.to_bytes()))

    def _lib(self, s: zenoh.Sample) -> None:
        self.library.append(LibraryEntry.from_wire(s.payload.to_bytes()))

    def hierarchy(self) -> HierarchySnapshot:
        for r in self.s.get(f"swarm/{FLEET}/hierarchy", timeout=3.0):
            if r.ok is not None:
                return HierarchySnapshot.from_wire(r.ok.payload.to_bytes())
        raise AssertionError("the host did not answer the hierarchy query")


def _members(snap: HierarchySnapshot) -> list[list[str]]:
    assert snap.root is not None
    return [list(g["members"]) for g in snap.root["groups"]]


def _train(s: zenoh.Session, sid: str, op: str, **args: Any) -> TrainReply:
    req = TrainRequest(sid, op, args)
    for r in s.get(train_op_key(FLEET, sid), payload=req.to_wire(), timeout=5.0):
        if r.ok is not None:
            return TrainReply.from_wire(r.ok.payload.to_bytes())
    raise AssertionError(f"no reply to {op}")


def test_roster_roles_commands_and_group_features(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        w = Watch(s)
        assert wait_until(lambda: (snap := w.hierarchy()).root is not None
                          and sum(map(len, _members(snap))) == 4, 15)  # fmt: skip
        assert _members(w.hierarchy()) == [["excavator-0"], ["infantry-0", "infantry-1"],
                                           ["spotter-0"]]  # fmt: skip
        # every robot gets its Role (re-published every heartbeat)
        assert wait_until(lambda: len(w.roles) == 4, 5)
        assert {r.id: (r.controller, r.group) for r in w.roles.values()} == {
            "excavator-0": ("Squad@0", 0), "infantry-0": ("Squad@0", 1),
            "infantry-1": ("Squad@0", 1), "spotter-0": ("Squad@0", 2),
        }  # fmt: skip

        # the controller entered a joint behavior: the robots' stacks show what it sent
        def stacks_ok() -> bool:
            top = {a: v[-1].stack[:1] for a, v in w.states.items() if v}
            return (top.get("infantry-0") == ("Approach",) and top.get("excavator-0") == ("Stop",)
                    and (top.get("spotter-0") or ("",))[0] in ("Wander", "Approach"))  # fmt: skip

        assert wait_until(stacks_ok, 10), {a: v[-1].stack for a, v in w.states.items() if v}
        # the group feature is the spotter's published sub-feature (max over one spotter)
        key = feature_key(sub_feature(_spot_far(2)))
        assert wait_until(lambda: any(key in st.features for st in w.states["spotter-0"]), 5)
        assert wait_until(lambda: len(w.cs) > 5, 5)

        def same_values() -> bool:  # the newest controller values are values the spotter sent
            sent = {round(s.features[key], 6) for s in w.states["spotter-0"] if key in s.features}
            seen = [round(c.features["spot_far"], 6) for c in w.cs[-3:]]
            return all(v in sent for v in seen)

        assert wait_until(same_values, 5), [c.features for c in w.cs[-3:]]
        assert w.cs[-1].stack[0] == "SquadControl"


def test_training_a_controller_over_the_network_saves_a_published_version(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        w = Watch(s)
        assert wait_until(lambda: w.hierarchy().root is not None, 15)
        bad = _train(s, "t1", "switch", state="regroup")
        assert not bad.ok and "no training session" in bad.error
        rep = _train(s, "t1", "start", controller="Squad@0", library="SquadControl")
        assert rep.ok, rep.error
        assert rep.data["states"] == ["start", "search", "regroup"]
        n0 = rep.data["samples"]
        rep = _train(s, "t1", "switch", state="regroup")
        assert rep.ok and rep.data["state"] == "regroup", rep.error
        assert _train(s, "t1", "keep").data["samples"] == n0 + 3
        assert _train(s, "t1", "undo").data["samples"] == n0 + 2
        journal = fleet.library / ".training" / "t1.json"
        assert len(json.loads(journal.read_text())["samples"]) == n0 + 2  # on disk already
        assert _train(s, "t1", "fit").ok
        saved = _train(s, "t1", "save")
        assert saved.ok and saved.data["name"] == "SquadControl" and saved.data["version"] == 2
        assert wait_until(lambda: any(e.name == "SquadControl" and e.version == 2
                                      for e in w.library), 5)  # fmt: skip
        replies = s.get(f"swarm/{FLEET}/library/SquadControl", timeout=3.0)
        got = [LibraryEntry.from_wire(r.ok.payload.to_bytes()) for r in replies if r.ok]
        assert [e.version for e in got] == [2]
        assert _train(s, "t1", "stop").ok
        assert (fleet.library / "SquadControl.v2.json").exists()


def test_training_a_robot_over_the_network_reads_its_features_from_its_states(
    fleet: Fleet,
) -> None:
    draft = HFA(
        name="Approach",
        agent_type="infantry",
        states=(
            StateSpec("start"),
            StateSpec("go", "GoTo", bind=(("target", ground("Home")),)),
            StateSpec("wait", "Stop"),
        ),
        features=(
            FeatureSpec(
                "home", "DistanceTo", FeatureKind.CONTINUOUS, (("target", ground("Home")),)
            ),
        ),
    )
    with open_session(fleet.options()) as s:
        rep = _train(s, "r1", "start", agent="infantry-1", behavior=draft.to_dict())
        assert rep.ok, rep.error

        def switched() -> bool:  # the robot's state must carry the draft's feature first
            return _train(s, "r1", "switch", state="go").ok

        assert wait_until(switched, 10)
        assert wait_until(lambda: _train(s, "r1", "switch", state="wait").ok, 10)
        fit = _train(s, "r1", "fit")
        assert fit.ok, fit.error
        assert fit.data["samples"] == 4  # two HiTAB pairs, at the robot's measured features
        assert _train(s, "r1", "stop").ok
