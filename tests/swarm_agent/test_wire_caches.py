"""Every cache a robot feeds from the network is bounded and evicted (issue 16 item 15):
compiled behaviors per binding, report features, hierarchy-target resolutions, library
entries by name and versions per name."""

from __future__ import annotations

import threading

from swarm_agent.agent_process import LIBRARY_KEEP, MAX_LIBRARY_NAMES, AgentProcess
from swarm_agent.drivers import DriverOptions, LoopbackDriver
from swarm_agent.engine import MAX_IDLE_ROOTS
from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import hier
from swarm_agent.targets.hierarchy import HierarchyView, resolve_all
from swarm_agent.training import fit_hfa
from swarm_agent.wire.messages import Command, LibraryEntry


def _proc(n: int = 2) -> tuple[AgentProcess, LoopbackDriver]:
    hw = LoopbackDriver(DriverOptions(count=n, agent_type="infantry"))
    return AgentProcess(hw, watchdog=0.0), hw


def _tick(p: AgentProcess, hw: LoopbackDriver) -> None:
    frame = hw.read(0.0)
    assert frame is not None
    p.step(frame, threading.Event())


def test_commands_with_ever_new_bindings_reuse_compiled_roots() -> None:
    p, hw = _proc(2)
    for seq in range(1, 400):
        target = {"kind": "hier", "level": 0, "subpath": f"0[{seq}]", "select": "closest"}
        assert p.offer(seq % 2, Command(seq, "GoTo", {"target": target}, "host"))
        _tick(p, hw)
    assert p.stats["commands_applied"] == 399 and p.stats["bad_commands"] == 0
    assert len(p.runner.roots) <= p.n + MAX_IDLE_ROOTS
    assert p.runner.current_behavior([0, 1]) == ["GoTo", "GoTo"]


def test_report_features_from_commands_are_bounded() -> None:
    p, _ = _proc(1)
    for seq in range(1, 1300):
        spec = FeatureSpec(
            "_sub", "DistanceTo", FeatureKind.CONTINUOUS,
            (("target", hier(0, f"0[{seq}]")),),
        )  # fmt: skip
        assert p.offer(0, Command(seq, "Wander", {}, "host", report=(spec.to_dict(),)))
        p.apply_pending()
        p.features()
    assert len(p.runner._loose) <= 1024


def test_hierarchy_target_resolutions_are_bounded_per_view() -> None:
    root = {
        "type": "Squad",
        "path": "0",
        "groups": [
            {"index": 0, "of": "infantry", "kind": "agent", "min": 0, "pref": 2, "max": 4,
             "members": ["a", "b"]},
        ],
    }  # fmt: skip
    view = HierarchyView(root)
    for k in range(2000):
        resolve_all(view, 0, f"0[{k}]")
    assert len(view._all_cache) <= 256 and len(view._sel_cache) <= 256
    assert resolve_all(view, 0, "0[*]")["a"] == ("b",)


def _hfa(name: str, t: float = 0.0) -> HFA:
    h = HFA(name, states=(StateSpec("start"), StateSpec("go", "Wander")),
            features=(FeatureSpec("t", "@time"),))  # fmt: skip
    return fit_hfa(h.with_samples([Sample(0, 1, (t,)), Sample(1, 1, (t,), True)]))


def test_library_names_and_versions_a_robot_keeps_are_bounded() -> None:
    p, _ = _proc(1)
    doc = _hfa("B0").to_dict()
    for i in range(MAX_LIBRARY_NAMES + 100):
        name = f"B{i}"
        p.add_library_entry(LibraryEntry.create(name, 1, "hfa", {**doc, "name": name}))
    assert len(p.library.names()) == MAX_LIBRARY_NAMES
    assert p.counter.counts()[("library", "full")] == 100
    for v in range(2, 30):
        p.add_library_entry(LibraryEntry.create("B0", v, "hfa", _hfa("B0", float(v)).to_dict()))
    kept = p.library.versions("B0")
    assert len(kept) == LIBRARY_KEEP and kept[-1].version == 29
