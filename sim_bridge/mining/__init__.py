"""The paper's adversarial mining world (§5, §7) as simulated hardware.

Kernels. Each module's per-agent loops sit in a kernel file beside it (``perception_kernels.py``
beside ``perception.py``, ``rules_kernels.py`` beside ``rules.py``, ...), marked
:func:`swarm_agent.accel.kernel` like every kernel of the middleware, and the module reads them
off an :class:`~swarm_agent.accel.KernelSet` made with ``prefer_compiled=True``: the world runs
compiled (numba) unless :func:`swarm_agent.accel.force` says otherwise; tests run both paths
explicitly and compare them bit for bit. There is one implementation of each loop: no numpy
twin to keep in step.

Why compiled at all: a tick over ~650 agents is a few thousand small array operations, whose
per-call overhead in numpy, not their arithmetic, was the tick; one loop per phase does the
same work. For the same reason kernels fill buffers the caller passes rather than returning
arrays (each returned array is boxed into a new numpy object).

Bit-identity, compiled or not, and with the numpy code the kernels once replaced: kernels use
only comparisons, integer arithmetic, +, -, *, /, ``math.sqrt``, ``np.hypot`` and float ``%``
(IEEE-exact or libm's in numpy and numba alike; CPython's own ``math.hypot`` differs from libm
in the last bit, so kernels never call it). ``cos`` and ``sin`` stay in numpy in the callers
(numpy's agree with libm); ``arctan2`` is :func:`swarm_agent.libm.arctan2`, the C library's,
since numpy's SVML loop on AVX-512 CPUs differs from it in the last bit. Random numbers
are drawn with numpy between kernel calls, in the same order and counts as ever. Loops visit
rows in ascending order, the order numpy's ``add.at`` accumulated in.
"""

from __future__ import annotations

from sim_bridge.mining.constants import AgentSpec, MiningConfig
from sim_bridge.mining.world import MiningWorld, SimHardware

__all__ = ["AgentSpec", "MiningConfig", "MiningWorld", "SimHardware"]
