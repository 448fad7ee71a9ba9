"""The driver conformance suite on the shipped drivers, and on drivers that break its rules."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.world import MiningWorld, SimHardware
from swarm_agent.drivers import DriverOptions, LoopbackDriver, load_driver
from swarm_agent.hardware import ActuatorFrame, HardwareBase, Robot, SensorFrame
from swarm_agent.hardware_conformance import DriverConformanceError, check_driver
from swarm_agent.plugins import load_domain

MINING = load_domain("mining")


def test_loopback_driver_conforms_and_moves() -> None:
    opts = DriverOptions(count=3, agent_type="shield", domain=MINING)
    rep = check_driver(lambda: LoopbackDriver(opts), domain=MINING, kinematic=True)
    assert (rep.robots, rep.frames, rep.writes) == (3, 5, 4)


def test_loopback_driver_loaded_by_plugin_name_conforms() -> None:
    opts = DriverOptions(count=2, domain=MINING)
    rep = check_driver(lambda: load_driver("loopback", opts), domain=MINING, kinematic=True)
    assert rep.robots == 2


def test_batch_sim_hardware_conforms() -> None:
    world = MiningWorld(MiningConfig.small(), [{"infantry": 2, "excavator": 1, "spotter": 2}], 4)
    rep = check_driver(
        lambda: SimHardware(world, [0, 2, 4]), domain=MINING, step=world.step_pending
    )
    assert rep.robots == 3 and rep.frames == 5
    assert rep.percepts > 0  # the mining world's robots see ore and each other


# -- drivers that break a rule ----------------------------------------------------------------
class _Good(HardwareBase):
    """Two kinematic robots, correct in every respect; subclasses break one rule each."""

    def __init__(self) -> None:
        self.frame = SensorFrame.empty(2, MINING.columns)
        self.frame.ids[:] = [10, 11]
        self.frame.type[:] = MINING.type_code("infantry")

    def robots(self) -> list[Robot]:
        return [Robot("a", "infantry", 10), Robot("b", "infantry", 11)]

    def robot_ids(self) -> list[int]:
        return [10, 11]

    def read(self, timeout: float) -> SensorFrame | None:
        return self.frame

    def write(self, tick: int, act: ActuatorFrame) -> None:
        if tick == self.frame.tick:
            self.frame.pos = self.frame.pos + np.nan_to_num(act.vel)
            self.frame.tick += 1

    def close(self) -> None:
        pass


class _WrongIds(_Good):
    def robot_ids(self) -> list[int]:
        return [11, 10]


class _NoAdvance(_Good):
    def write(self, tick: int, act: ActuatorFrame) -> None:
        pass


class _NaNPose(_Good):
    def write(self, tick: int, act: ActuatorFrame) -> None:
        super().write(tick, act)
        self.frame.pos = self.frame.pos * np.nan


class _BadPercepts(_Good):
    def read(self, timeout: float) -> SensorFrame | None:
        f = self.frame
        f.p_owner = np.array([1, 0], dtype=np.int64)  # not sorted
        f.p_type = np.array([6, 6], dtype=np.int64)
        f.p_id = np.array([1, 2], dtype=np.int64)
        f.p_rel = np.array([[3.0, 4.0], [1.0, 0.0]])
        f.p_dist = np.array([5.0, 1.0])
        f.p_flags = np.zeros(2, dtype=np.int64)
        return f


class _WrongType(_Good):
    def robots(self) -> list[Robot]:
        return [Robot("a", "excavator", 10), Robot("b", "infantry", 11)]


class _BadAttributes(_Good):
    def attributes(self) -> dict[str, np.ndarray]:
        return {"speed": np.array([1.0, -1.0])}


class _Lacking:
    clocked = False

    def read(self, timeout: float) -> None:
        return None


@pytest.mark.parametrize(
    ("cls", "match"),
    [
        (_WrongIds, "robot_ids"),
        (_NoAdvance, "must advance"),
        (_NaNPose, "non-finite"),
        (_BadPercepts, "p_owner must be sorted"),
        (_WrongType, "type codes"),
        (_BadAttributes, "speed must be"),
        (_Lacking, "lacks"),
    ],
)
def test_a_driver_breaking_a_rule_is_named(cls: type, match: str) -> None:
    with pytest.raises(DriverConformanceError, match=match):
        check_driver(cls, domain=MINING, kinematic=True)


def test_the_good_driver_passes() -> None:
    assert check_driver(_Good, domain=MINING, kinematic=True).writes == 4
