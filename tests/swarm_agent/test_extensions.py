"""A user-written extension of the mining vocabulary: Python behaviors, features and targets in
a registry layered on MINING, and a user kernel module, on both kernel paths.

Parts registered through the Registry API are plain numpy functions, called once per state
group (the extension path); a part may speed itself up with its own ``@kernel`` module read
through ``accel.KernelSet``, which runs as plain Python in a robot process and compiled in a
batch runner. Either way the conformance suite checks the registry, and the engine gives the
same trajectory on both paths.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from test_domain_mining import EXAMPLES, random_mining_context

from swarm_agent import accel
from swarm_agent.domains.conformance import check_domain
from swarm_agent.domains.mining import MINING
from swarm_agent.domains.robot_context import RobotContext
from swarm_agent.engine import Runner
from swarm_agent.hardware import ActuatorFrame
from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.registry import Registry
from swarm_agent.targets import Scalar, TargetValues, ground
from swarm_agent.training import fit_hfa

_USER = accel.KernelSet("ext_kernels")
EXT = Registry("mining-ext", parent=MINING)


@EXT.behavior("Spin", args=("sign",))
def spin(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], sign: Scalar = 1.0
) -> None:
    """Move sideways at full speed (through the user's kernel)."""
    _USER.spin(ctx.act.vel, np.asarray(idx, dtype=np.int64), ctx.speed, float(sign))


@EXT.behavior("Drift", params=("target",))
def drift(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """A tenth of the way to the target per tick (plain numpy: the extension path)."""
    tv = targets["target"]
    step = np.where(tv.valid[:, None], tv.pos - ctx.frame.pos[idx], 0.0) * 0.1
    ctx.act.vel[idx] = np.nan_to_num(step)


@EXT.feature("HomeDistance")
def home_distance(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]):
    """Distance from where the agent started."""
    idx = np.asarray(idx, dtype=np.int64)
    out = np.empty(len(idx))
    _USER.home_distance(ctx.frame.pos, ctx.home, idx, out)
    return out


@EXT.feature("Far", kind=FeatureKind.CATEGORICAL, params=("target",), args=("beyond",))
def far(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    beyond: Scalar = 50.0,
):
    """1 when the target is known and farther than `beyond`."""
    tv = targets["target"]
    d = np.hypot(*(np.nan_to_num(tv.pos) - ctx.frame.pos[idx]).T)
    return (tv.valid & (d > float(beyond))).astype(np.float64)


@EXT.target("Centre")
def centre(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """The middle of the 300 x 300 test world."""
    k = len(idx)
    return TargetValues(np.full((k, 2), 150.0), np.full(k, -1, dtype=np.int64), np.ones(k, bool))


def test_extension_passes_conformance(kernel_path: str) -> None:
    report = check_domain(EXT, random_mining_context, n=8, seeds=(0,), args=EXAMPLES)
    assert report.behaviors == len(MINING.behavior_names()) + 2
    assert report.features == len(MINING.feature_names()) + 2
    assert report.targets == len(MINING.target_names()) + 1


def test_user_kernels_follow_the_chosen_path() -> None:
    accel.force(False)
    assert not _USER.is_compiled and _USER.spin.__wrapped__.__module__ == "ext_kernels"
    accel.force(True)
    assert _USER.is_compiled and type(_USER.spin).__module__.startswith("numba")


def _hfa() -> HFA:
    """Spin until far from the centre, drift back, spin the other way; the switches are
    learned from samples."""
    centre_t = (("target", ground("Centre")),)
    feats = (
        FeatureSpec("far", "Far", FeatureKind.CATEGORICAL, bind=centre_t, args=(("beyond", 60),)),
        FeatureSpec("home", "HomeDistance"),
        FeatureSpec("ore", "DistanceTo", bind=(("target", ground("ClosestOre")),)),
    )
    h = HFA(
        name="SpinDrift",
        states=(
            StateSpec("start", "Spin"),
            StateSpec("back", "Drift", bind=centre_t),
            StateSpec("out", "Spin", args=(("sign", -1.0),)),
        ),
        features=feats,
    )
    samples = [
        Sample(0, 0, (0.0, 10.0, 30.0), True),
        Sample(0, 1, (1.0, 80.0, 30.0), False),
        Sample(1, 1, (1.0, 90.0, 5.0), True),
        Sample(1, 2, (0.0, 20.0, 60.0), False),
        Sample(2, 2, (0.0, 30.0, 60.0), True),
        Sample(2, 1, (1.0, 70.0, 60.0), False),
    ]
    return fit_hfa(h.with_samples(samples))


def _run(compiled: bool) -> list[np.ndarray]:
    accel.force(compiled)
    lib = Library()
    lib.put(_hfa())
    ctx = random_mining_context(10, 3)
    runner = Runner(ctx, EXT, lib)
    runner.command(np.arange(10), "SpinDrift")
    out = []
    for t in range(25):
        ctx.tick = 5 + t
        ctx.act = ActuatorFrame.zeros(10)
        runner.step()
        ctx.frame.pos = ctx.frame.pos + ctx.act.vel  # a trivial world: move as asked
        out += [ctx.act.vel.copy(), runner.roots[0].state.copy()]
    return out


def test_extension_runs_alike_on_both_paths() -> None:
    a, b = _run(False), _run(True)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b))
    states = np.concatenate(a[1::2])
    assert {0, 1, 2} <= set(states.tolist())  # the kernel behavior and the numpy one ran
