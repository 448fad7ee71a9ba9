"""Type, action and flag codes as plain ints, for the kernels (numba freezes module globals at
compile time, and an IntEnum member is no constant to it). They mirror ObjType, Action and
PerceptFlag; tests/sim_bridge/test_kernels.py checks that.
"""

from __future__ import annotations

__all__ = [
    "A_ATTACH",
    "A_ATTACK",
    "A_DETACH",
    "A_MINE",
    "A_NONE",
    "A_SHIELD",
    "F_ATTACHED",
    "F_DISABLED",
    "F_FRIEND",
    "F_MINED",
    "F_SPOTTED",
    "T_ARCHER",
    "T_EXCAVATOR",
    "T_INFANTRY",
    "T_ORE",
    "T_SEEKER",
    "T_SHIELD",
    "T_SPOTTER",
]

T_INFANTRY, T_SHIELD, T_EXCAVATOR, T_SPOTTER, T_SEEKER, T_ARCHER, T_ORE = range(7)
A_NONE, A_ATTACK, A_SHIELD, A_ATTACH, A_MINE, A_DETACH = range(6)
F_MINED, F_ATTACHED, F_DISABLED, F_SPOTTED, F_FRIEND = 1, 2, 4, 8, 16
