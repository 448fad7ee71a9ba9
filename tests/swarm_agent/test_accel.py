"""The kernel path switch (swarm_agent.accel): what a robot process loads, and errors."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from swarm_agent import accel

ROOT = Path(__file__).resolve().parents[2]

# A robot process's tick: the mining vocabulary on a hand-built frame, default path choice.
ROBOT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from swarm_agent import accel
    from swarm_agent.domains.mining.context import mining_frame as make_frame
    from swarm_agent.robot_runtime import RobotRuntime
    from swarm_agent.targets import ground

    rt = RobotRuntime(np.array([7]), seed=1, library=None, world_size=(100.0, 100.0))
    frame = make_frame([[10.0, 10.0]], percepts=[(0, 6, 50, (30.0, 40.0), 0)], ids=[7], type=[1])
    rt.observe(frame)
    rt.runner.command([0], "Follow", {"target": ground("ClosestOre")})
    act = rt.step()
    k = accel.KernelSet("swarm_agent.domains.mining.kernels")
    print(act.vel[0].tolist(), "numba" in sys.modules, k.is_compiled)
    """
)


def test_a_robot_process_runs_the_python_path_without_loading_numba() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", ROBOT], capture_output=True, text=True, check=True, env=env
    ).stdout.split()
    vel = [float(out[0].strip("[,")), float(out[1].strip("],"))]
    assert out[2:] == ["False", "False"]
    assert vel[0] > 0 and vel[1] > 0  # towards the ore at (+30, +40)


def test_unknown_kernel_is_a_clear_error() -> None:
    k = accel.KernelSet("swarm_agent.engine.grouping_kernels")
    with pytest.raises(AttributeError, match="grouping_kernels has no kernel 'nope'"):
        _ = k.nope


def test_force_switches_every_set(kernel_path: str) -> None:
    k = accel.KernelSet("swarm_agent.engine.grouping_kernels")
    assert k.is_compiled == (kernel_path == "compiled")
    accel.force(kernel_path != "compiled")
    assert k.is_compiled == (kernel_path != "compiled")
