"""A domain's own per-robot frame columns (``FrameColumn``, ``SensorFrame.extra``): declared by
the domain, carried by the generic frame, round-tripped over the wire, refused when hostile;
and the generic packages name no domain."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.mining.world import slice_frame, subset_frame
from sim_bridge.net_hardware import decode_sensors, frame_from_sensors
from sim_bridge.serve import sensors_payloads
from swarm_agent.agent_process import AgentProcess
from swarm_agent.domains.robot_context import make_frame
from swarm_agent.drivers import DriverOptions, LoopbackDriver
from swarm_agent.hardware import FrameColumn, FrameError, SensorFrame
from swarm_agent.hardware_conformance import DriverConformanceError, check_driver
from swarm_agent.plugins import Domain, PluginError, load_domain
from swarm_agent.registry import Registry
from swarm_agent.wire.codec import PROTOCOL_VERSION, RejectCounter, packb

REPO = Path(__file__).resolve().parents[2]

LOAD = FrameColumn("load", "float", 0.0, lo=0.0, hi=100.0)
GRIP = FrameColumn("gripping", "bool", False)
DOCK = FrameColumn("dock", "int", -1, lo=-1, hi=1000)
COLUMNS = (LOAD, GRIP, DOCK)


def _registry() -> Registry:
    reg = Registry("cart")

    @reg.behavior("Stop")
    def stop(ctx, idx, targets) -> None:  # type: ignore[no-untyped-def]
        ctx.act.vel[idx] = 0.0

    return reg


CART = Domain("cart", _registry(), percepts=("cart", "shelf"), agent_types=("cart",),
              columns=COLUMNS, attributes={"speed": 0.5, "lift": 3.0})  # fmt: skip
BARE = Domain("bare", _registry(), percepts=("bot",), agent_types=("bot",))


# -- the generic frame ------------------------------------------------------------------------
def test_a_domain_without_columns_builds_and_slices_frames() -> None:
    f = make_frame([(0, 0), (1, 0), (2, 0)], ids=[4, 5, 6],
                   percepts=[(0, 0, 5, (1, 0), 0), (2, 0, 5, (-1, 0), 0)])  # fmt: skip
    assert f.extra == {}
    f.check_columns(BARE.columns)
    part = slice_frame(f, 1, 3)
    assert part.extra == {} and part.ids.tolist() == [5, 6] and part.p_owner.tolist() == [1]
    sub = subset_frame(f, np.array([2, 0]))
    assert sub.extra == {} and sub.ids.tolist() == [6, 4] and sub.p_owner.tolist() == [0, 1]
    hw = LoopbackDriver(DriverOptions(count=2, domain=BARE))
    frame = hw.read(0.0)
    assert frame is not None and frame.extra == {}
    assert check_driver(lambda: LoopbackDriver(DriverOptions(count=2, domain=BARE)),
                        domain=BARE, kinematic=True).writes == 4  # fmt: skip


def test_declared_columns_fill_slice_and_keep_their_dtypes() -> None:
    f = SensorFrame.empty(4, COLUMNS)
    assert [c for c in f.extra] == ["load", "gripping", "dock"]
    assert f.extra["dock"].tolist() == [-1] * 4 and f.extra["dock"].dtype == np.int64
    assert f.extra["gripping"].dtype == np.bool_ and f.extra["load"].dtype == np.float64
    f.extra["load"][:] = [1.0, 2.0, 3.0, 4.0]
    part = slice_frame(f, 1, 3)
    assert part.extra["load"].tolist() == [2.0, 3.0]
    assert np.shares_memory(part.extra["load"], f.extra["load"])  # views, like the fixed fields
    assert subset_frame(f, np.array([3, 0])).extra["load"].tolist() == [4.0, 1.0]
    loop = LoopbackDriver(DriverOptions(count=3, domain=CART)).read(0.0)
    assert loop is not None and loop.extra["dock"].tolist() == [-1, -1, -1]
    with pytest.raises(AttributeError):
        make_frame([(0, 0)], load=[1.0])  # a column the frame was not built with


def test_column_declarations_are_checked() -> None:
    with pytest.raises(ValueError, match="fixed SensorFrame field"):
        FrameColumn("team", "int", -1)
    with pytest.raises(ValueError, match="kind 'str'"):
        FrameColumn("name", "str")
    with pytest.raises(ValueError, match="default"):
        FrameColumn("level", "int", 0.5)
    with pytest.raises(PluginError, match="unique"):
        Domain("dup", _registry(), percepts=("a",), columns=(LOAD, LOAD))


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda f: f.extra.pop("dock"), "lacks the domain's column 'dock'"),
        (lambda f: f.extra.__setitem__("hue", np.zeros(2)), r"undeclared column\(s\) \['hue'\]"),
        (lambda f: f.extra.__setitem__("load", np.zeros(3)), r"'load' has shape \(3,\)"),
        (lambda f: f.extra.__setitem__("dock", np.zeros(2)), "'dock' is float64, expected int64"),
    ],
)
def test_a_frame_off_its_domains_columns_is_refused(mutate, match) -> None:  # type: ignore[no-untyped-def]
    f = SensorFrame.empty(2, COLUMNS)
    mutate(f)
    with pytest.raises(FrameError, match=match):
        f.check_columns(COLUMNS)


class _WrongColumns(LoopbackDriver):
    """A driver whose frames lack its domain's columns."""

    def __init__(self, options: DriverOptions) -> None:
        super().__init__(options)
        self.frame.extra = {}
        self.reads = 0
        self.stop = threading.Event()

    def read(self, timeout: float) -> SensorFrame | None:
        self.reads += 1
        if self.reads >= 5:
            self.stop.set()
        return self.frame


def test_conformance_and_the_agent_refuse_frames_without_the_domains_columns() -> None:
    with pytest.raises(DriverConformanceError, match="lacks the domain's column 'load'"):
        check_driver(lambda: _WrongColumns(DriverOptions(count=2, domain=CART)), domain=CART)
    hw = _WrongColumns(DriverOptions(count=2, domain=CART))
    proc = AgentProcess(hw, domain=CART)
    proc.run(hw.stop, rate=1000.0)  # every tick refused, counted; the loop goes on
    assert hw.reads >= 4 and proc.stats["ticks"] == 0 and proc.stats["tick_errors"] >= 3
    assert "lacks the domain's column 'load'" in proc.counter.last_error


def test_the_runtime_takes_the_domains_columns_and_attributes() -> None:
    hw = LoopbackDriver(DriverOptions(count=2, domain=CART))
    proc = AgentProcess(hw, domain=CART)
    ctx = proc.runtime.ctx
    assert ctx.columns == COLUMNS and ctx.frame.extra["gripping"].tolist() == [False, False]
    assert ctx.speed.tolist() == [0.5, 0.5] and ctx.attributes["lift"].tolist() == [3.0, 3.0]
    frame = hw.read(0.0)
    assert frame is not None
    proc.step(frame, threading.Event())
    assert proc.stats["ticks"] == 1


# -- over the wire ----------------------------------------------------------------------------
def _frame_with_columns() -> SensorFrame:
    f = make_frame([(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)], ids=[10, 11, 12], tick=7,
                   columns=COLUMNS, load=[0.0, 12.5, 100.0], gripping=[False, True, True],
                   dock=[-1, 0, 1000], percepts=[(1, 0, 10, (-2.0, -2.0), 0)])  # fmt: skip
    f.team[:] = [0, 1, -1]
    return f


def test_a_domains_columns_round_trip_over_the_wire() -> None:
    f = _frame_with_columns()
    rows = np.arange(3)
    ids = ["cart-0", "cart-1", "cart-2"]
    counter = RejectCounter()
    decoded = [decode_sensors(p, counter, f"sim/w/robot/{i}/sensors", i, COLUMNS)
               for i, p in zip(ids, sensors_payloads(f, rows, ids))]  # fmt: skip
    assert counter.total == 0
    assert decoded[1] is not None and decoded[1][0].extra == {
        "team": 1.0, "load": 12.5, "gripping": 1.0, "dock": 0.0}  # fmt: skip
    got = frame_from_sensors(7, f.ids, decoded, COLUMNS, {"infantry": 0})  # type: ignore[arg-type]
    assert list(got.extra) == ["load", "gripping", "dock"]
    for name, col in f.extra.items():
        assert got.extra[name].dtype == col.dtype and np.array_equal(got.extra[name], col), name
    assert got.team.tolist() == [0, 1, -1]
    # a robot that does not report a column gets the column's default
    bare = [decode_sensors(_sensors({"team": 0.0}), counter, "sim/w/robot/a/sensors", "a", COLUMNS)]
    assert counter.total == 0
    empty = frame_from_sensors(1, np.array([3]), bare, COLUMNS)  # type: ignore[arg-type]
    assert empty.extra["dock"].tolist() == [-1] and empty.extra["gripping"].tolist() == [False]


def _sensors(extra: dict[str, float]) -> bytes:
    return packb({"v": PROTOCOL_VERSION, "t": "sensors", "id": "a", "type": "infantry",
                  "tick": 1, "pose": [0.0, 0.0, 0.0], "vel": [0.0, 0.0], "health": 1.0,
                  "max_health": 1.0, "disabled": False, "perception": [],
                  "extra": extra})  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "field", "problem"),
    [
        ({"colour": 1.0}, "sensors.extra.colour", "not a column of the robots' domain"),
        ({"gripping": 0.5}, "sensors.extra.gripping", "not a boolean"),
        ({"dock": 2.5}, "sensors.extra.dock", "not an integer"),
        ({"dock": 1e12}, "sensors.extra.dock", "outside"),
        ({"load": -1.0}, "sensors.extra.load", "outside"),
        ({"team": 1e300}, "sensors.extra['team']", "out of range"),  # the codec's own range
        ({"team": 1e9}, "sensors.extra.team", "not an integer in [-1, 65536]"),
    ],
)
def test_a_hostile_extra_column_is_refused_and_counted(extra, field, problem) -> None:  # type: ignore[no-untyped-def]
    counter = RejectCounter()
    assert decode_sensors(_sensors(extra), counter, "sim/w/robot/a/sensors", "a", COLUMNS) is None
    assert counter.counts() == {("sensors", "invalid"): 1}
    assert field in counter.last_error and problem in counter.last_error


def test_mining_declares_its_columns_and_attributes() -> None:
    mining = load_domain("mining")
    assert [(c.name, c.kind, c.default) for c in mining.columns] == [
        ("attached", "int", -1), ("mining", "bool", False), ("ore", "float", 0.0)]  # fmt: skip
    assert dict(mining.attributes) == {"attack_range": 40.0, "reach": 12.0, "shield_radius": 15.0}


# -- the generic packages name no domain ------------------------------------------------------
def _generic_modules() -> list[str]:
    out = []
    for pkg in ("swarm_agent", "controller_host"):
        for p in sorted((REPO / pkg).rglob("*.py")):
            rel = p.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            name = ".".join(parts)
            if name.startswith("swarm_agent.domains.mining"):  # mining's own (and its types)
                continue
            out.append(name)
    return out


def test_the_generic_packages_import_nothing_of_mining() -> None:
    """Every module of swarm_agent (outside domains/mining*) and controller_host imports, and
    none of them loads the mining domain, its types, the simulator or the CLI."""
    names = _generic_modules()
    assert "swarm_agent.hardware" in names and "swarm_agent.domains.robot_context" in names
    code = (
        "import importlib, sys, warnings\n"
        "warnings.simplefilter('ignore', DeprecationWarning)\n"
        f"for m in {names!r}:\n"
        "    importlib.import_module(m)\n"
        "bad = sorted(m for m in sys.modules if 'mining' in m or m.split('.')[0] in "
        "('sim_bridge', 'swarm_cli'))\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False,
                       cwd=REPO)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]


def test_hardware_no_longer_lends_out_minings_codes() -> None:
    import swarm_agent.hardware as hw

    assert not hasattr(hw, "Action") and not hasattr(hw, "PerceptFlag")
    text = (REPO / "swarm_agent" / "hardware.py").read_text("utf-8")
    assert "mining_types" not in text and "attached" not in text
