"""Scripted placeholder policies and the lockstep batch runner.

A policy maps the SensorFrame of the robots it drives to their ActuatorFrame in one call for
all robots (the scripted ones are compiled loops in policies_kernels.py). The learned HFA behaviors
plug in later through the same :class:`Policy` protocol and :func:`resolve_policy`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.draws import WanderDraws
from sim_bridge.mining.world import MiningWorld, slice_actuators, slice_frame
from swarm_agent import accel, libm
from swarm_agent.domains.mining_types import ObjType
from swarm_agent.hardware import ActuatorFrame, SensorFrame

PK = accel.KernelSet("sim_bridge.mining.perception_kernels", prefer_compiled=True)
PoK = accel.KernelSet("sim_bridge.mining.policies_kernels", prefer_compiled=True)

__all__ = [
    "ARCHER_POLICIES",
    "POLICIES",
    "AttackMined",
    "BatchRunner",
    "Policy",
    "PolicyFactory",
    "RandomPolicy",
    "UnknownPolicyError",
    "nearest_percept",
    "resolve_policy",
]

_T_ARCHER = int(ObjType.ARCHER)
_T_INFANTRY = int(ObjType.INFANTRY)
_NO_F = np.zeros(0)
_SPAN = np.pi - -np.pi  # uniform(-pi, pi) = -pi + _SPAN * unit draw, as numpy computes it
_NO_I = np.zeros(0, dtype=np.int64)


class Policy(Protocol):
    """Fills ``out`` (same rows as ``frame``) with one tick of commands."""

    def act(self, frame: SensorFrame, out: ActuatorFrame) -> None:
        """Decide this tick's commands."""
        ...


PolicyFactory = Callable[[MiningConfig, int], Policy]
"""Builds a policy for a scenario and a seed."""


class UnknownPolicyError(ValueError):
    """A behavior name that no registry knows."""


def nearest_percept(frame: SensorFrame, mask: np.ndarray) -> np.ndarray:
    """(n,) index into the percept arrays of each robot's closest observation where ``mask``
    holds, -1 where it has none."""
    out = np.full(frame.n, -1, dtype=np.int64)
    sel = np.flatnonzero(mask)
    if len(sel) == 0:
        return out
    owners = frame.p_owner.take(sel)
    order = np.lexsort((frame.p_dist.take(sel), owners))
    sel, owners = sel.take(order), owners.take(order)
    first = np.ones(len(sel), dtype=bool)
    first[1:] = owners[1:] != owners[:-1]
    out[owners[first]] = sel[first]
    return out


class _Wander:
    """Random headings that change every 30-70 ticks; near a wall, head back inwards."""

    def __init__(self, config: MiningConfig, seed: int) -> None:
        self.draws = WanderDraws(seed)
        self.size = config.map_size
        self.heading = np.zeros(0)
        self.next_change = np.zeros(0, dtype=np.int64)
        self.dir_x, self.dir_y = np.zeros(0), np.zeros(0)

    def directions(self, frame: SensorFrame) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) unit-vector components of each robot's wander heading this tick."""
        n, draws = frame.n, self.draws
        if len(self.heading) != n:
            self.heading = draws.uniform(-np.pi, np.pi, n)
            self.next_change = frame.tick + draws.integers(30, 71, n)
            self.dir_x, self.dir_y = np.cos(self.heading), np.sin(self.heading)
            # Kernel outputs go to buffers made once (see sim_bridge.mining).
            self._due, self._near = np.empty(n, np.int64), np.empty(n, np.int64)
            self._inward = np.empty((n, 2))
            self._rows, self._h = np.empty(2 * n, np.int64), np.empty(2 * n)
        # Index work in kernels; the draws (numpy's streams) and cos / sin stay numpy and
        # arctan2 is libm's (swarm_agent.libm), in the same order as the plain numpy rule.
        margin = 20.0
        kd, kn = PoK.wander_plan(
            self.next_change,
            frame.tick,
            frame.pos,
            margin,
            self.size - margin,
            self.size / 2,
            self._due,
            self._near,
            self._inward,
        )
        if kd:  # uniform(-pi, pi), its affine step done in the kernel
            unit, wait = draws.random_then_integers(kd, 30, 71)
        else:
            unit, wait = _NO_F, _NO_I
        if kd or kn:
            if kn:  # arctan2 over the same (k, 2) layout as ever: strided columns
                inward = self._inward[:kn]
                ang = libm.arctan2(inward[:, 1], inward[:, 0])
            else:
                ang = _NO_F
            k = PoK.wander_turn(
                self.heading,
                self.next_change,
                frame.tick,
                self._due,
                kd,
                unit,
                -np.pi,
                _SPAN,
                wait,
                self._near,
                kn,
                ang,
                self._rows,
                self._h,
            )
            # Only the turned rows: most headings hold for tens of ticks.
            h = self._h[:k]
            PK.scatter_dirs(self.dir_x, self.dir_y, self._rows, np.cos(h), np.sin(h))
        return self.dir_x, self.dir_y


class RandomPolicy:
    """Mining agents: wander; excavators go to the closest visible deposit, attach and mine;
    seekers mark unattached deposits; infantry attack the closest archer in range; shields
    shield the closest friendly infantry or excavator in reach."""

    name = "random"

    def __init__(self, config: MiningConfig, seed: int) -> None:
        self.config = config
        self.wander = _Wander(config, seed)
        self.vmax = np.array([s.max_speed for s in config.specs])

    def act(self, frame: SensorFrame, out: ActuatorFrame) -> None:
        """Commands for mining agents (rows of other types are left untouched)."""
        cfg = self.config
        dir_x, dir_y = self.wander.directions(frame)
        PoK.random_policy(
            frame.p_owner,
            frame.p_type,
            frame.p_id,
            frame.p_rel,
            frame.p_dist,
            frame.p_flags,
            frame.type,
            frame.extra["attached"],
            dir_x,
            dir_y,
            self.vmax[frame.type],
            0.5 * cfg.attach_reach,
            cfg.specs[_T_INFANTRY].attack_range,
            cfg.shield_radius,
            out.vel,
            out.action,
            out.target,
        )


class AttackMined:
    """The archers' scripted AttackMined (paper §6): wander until within 150 units of a deposit
    being mined, then go to the closest mined deposit and attack the infantry and excavators
    near it (the closest live one in attack range)."""

    name = "attack_mined"
    trigger_range = 150.0  # paper §6

    def __init__(self, config: MiningConfig, seed: int) -> None:
        self.config = config
        self.wander = _Wander(config, seed)
        self.vmax = np.array([s.max_speed for s in config.specs])

    def act(self, frame: SensorFrame, out: ActuatorFrame) -> None:
        """Commands for archer rows."""
        dir_x, dir_y = self.wander.directions(frame)
        PoK.attack_mined(
            frame.p_owner,
            frame.p_type,
            frame.p_id,
            frame.p_rel,
            frame.p_dist,
            frame.p_flags,
            dir_x,
            dir_y,
            self.vmax[frame.type],
            self.trigger_range,
            self.config.specs[_T_ARCHER].attack_range,
            out.vel,
            out.action,
            out.target,
        )


POLICIES: dict[str, PolicyFactory] = {"random": RandomPolicy}
"""Mining-agent policies by behavior name."""

ARCHER_POLICIES: dict[str, PolicyFactory] = {"attack_mined": AttackMined}
"""Adversary policies by name."""


def resolve_policy(name: str) -> PolicyFactory:
    """The factory of a mining-agent behavior name (scripted policies first)."""
    if name in POLICIES:
        return POLICIES[name]
    raise UnknownPolicyError(f"unknown behavior {name!r} (known: {', '.join(sorted(POLICIES))})")


class BatchRunner:
    """Steps a world and its policies in lockstep: sense, decide (mining rows, archer rows),
    actuate, each tick."""

    def __init__(self, world: MiningWorld, policy: Policy, archer_policy: Policy) -> None:
        self.world = world
        self.policy = policy
        self.archer_policy = archer_policy
        self.out = ActuatorFrame.zeros(world.n)
        m, n = world.n_mining, world.n
        self._mining_out = slice_actuators(self.out, 0, m)
        self._archer_out = slice_actuators(self.out, m, n)

    def step(self) -> None:
        """One tick."""
        w = self.world
        frame = w.sense()
        self.out.clear()
        if w.n_mining:
            self.policy.act(slice_frame(frame, 0, w.n_mining), self._mining_out)
        if w.n > w.n_mining:
            self.archer_policy.act(slice_frame(frame, w.n_mining, w.n), self._archer_out)
        w.step(self.out)

    def run(self, steps: int, on_step: Callable[[MiningWorld], None] | None = None) -> None:
        """``steps`` ticks; ``on_step(world)`` after each (e.g. recording)."""
        for _ in range(steps):
            self.step()
            if on_step is not None:
                on_step(self.world)
