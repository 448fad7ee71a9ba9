"""Scripted placeholder policies and the lockstep batch runner.

A policy maps the SensorFrame of the robots it drives to their ActuatorFrame, vectorized over
robots. The learned HFA behaviors plug in later through the same :class:`Policy` protocol and
:func:`resolve_policy`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.world import MiningWorld, slice_actuators, slice_frame
from swarm_agent.domains.mining_types import ObjType
from swarm_agent.hardware import Action, ActuatorFrame, PerceptFlag, SensorFrame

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

# Plain ints: IntEnum member lookups cost ~1 µs each in the hot path (Python 3.11).
_A_ATTACH = int(Action.ATTACH)
_A_ATTACK = int(Action.ATTACK)
_A_MINE = int(Action.MINE)
_A_NONE = int(Action.NONE)
_A_SHIELD = int(Action.SHIELD)
_T_ARCHER = int(ObjType.ARCHER)
_T_EXCAVATOR = int(ObjType.EXCAVATOR)
_T_INFANTRY = int(ObjType.INFANTRY)
_T_ORE = int(ObjType.ORE)
_T_SEEKER = int(ObjType.SEEKER)
_T_SHIELD = int(ObjType.SHIELD)

_DISABLED = int(PerceptFlag.DISABLED)
_MINED = int(PerceptFlag.MINED)
_ATTACHED = int(PerceptFlag.ATTACHED)
_FRIEND = int(PerceptFlag.FRIEND)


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
        self.rng = np.random.default_rng(seed)
        self.size = config.map_size
        self.heading = np.zeros(0)
        self.next_change = np.zeros(0, dtype=np.int64)

    def directions(self, frame: SensorFrame) -> np.ndarray:
        n = frame.n
        if len(self.heading) != n:
            self.heading = self.rng.uniform(-np.pi, np.pi, size=n)
            self.next_change = frame.tick + self.rng.integers(30, 71, size=n)
        due = np.flatnonzero(self.next_change <= frame.tick)
        if len(due):
            self.heading[due] = self.rng.uniform(-np.pi, np.pi, size=len(due))
            self.next_change[due] = frame.tick + self.rng.integers(30, 71, size=len(due))
        margin = 20.0
        near_wall = np.any((frame.pos < margin) | (frame.pos > self.size - margin), axis=1)
        if near_wall.any():
            inward = self.size / 2.0 - frame.pos[near_wall]
            self.heading[near_wall] = np.arctan2(inward[:, 1], inward[:, 0])
        return np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)


def _towards(frame: SensorFrame, idx: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Unit vectors from robots ``rows`` to their percepts ``idx[rows]``."""
    rel = frame.p_rel[idx[rows]]
    return rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-9)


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
        vmax = self.vmax[frame.type]
        out.vel[:] = self.wander.directions(frame) * vmax[:, None]
        owner_type = frame.type[frame.p_owner]
        live = (frame.p_flags & _DISABLED) == 0
        ore = frame.p_type == _T_ORE

        # Excavators (and seekers for unmarked deposits): go, attach, mine / wait.
        dig = nearest_percept(frame, ore & (owner_type == _T_EXCAVATOR))
        mark = nearest_percept(
            frame, ore & ((frame.p_flags & _ATTACHED) == 0) & (owner_type == _T_SEEKER)
        )
        goal = np.where(dig >= 0, dig, mark)
        rows = np.flatnonzero(goal >= 0)
        if len(rows):
            g = goal[rows]
            out.vel[rows] = _towards(frame, goal, rows) * vmax[rows, None]
            close = frame.p_dist[g] <= 0.5 * cfg.attach_reach
            out.vel[rows[close]] = 0.0
            there = rows[close]
            dep = frame.p_id[g[close]]
            attached = frame.attached[there] == dep
            out.action[there] = np.where(attached, _A_MINE, _A_ATTACH)
            out.target[there] = dep
            seekers = there[frame.type[there] == _T_SEEKER]
            out.action[seekers[frame.attached[seekers] >= 0]] = _A_NONE
        busy = np.flatnonzero((frame.attached >= 0) & (frame.type == _T_EXCAVATOR))
        out.vel[busy] = 0.0
        out.action[busy] = _A_MINE
        out.target[busy] = frame.attached[busy]

        # Infantry attack the closest live archer in range.
        foe = (frame.p_type == _T_ARCHER) & live
        foe &= frame.p_dist <= cfg.specs[_T_INFANTRY].attack_range
        hit = nearest_percept(frame, foe & (owner_type == _T_INFANTRY))
        rows = np.flatnonzero(hit >= 0)
        out.action[rows] = _A_ATTACK
        out.target[rows] = frame.p_id[hit[rows]]

        # Shields cover the closest friendly infantry / excavator within shield reach.
        ward = (frame.p_type == _T_INFANTRY) | (frame.p_type == _T_EXCAVATOR)
        ward &= ((frame.p_flags & _FRIEND) != 0) & (frame.p_dist <= cfg.shield_radius)
        cover = nearest_percept(frame, ward & (owner_type == _T_SHIELD))
        rows = np.flatnonzero(cover >= 0)
        out.action[rows] = _A_SHIELD
        out.target[rows] = frame.p_id[cover[rows]]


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
        vmax = self.vmax[frame.type]
        out.vel[:] = self.wander.directions(frame) * vmax[:, None]
        mined = (frame.p_type == _T_ORE) & ((frame.p_flags & _MINED) != 0)
        goal = nearest_percept(frame, mined & (frame.p_dist <= self.trigger_range))
        rows = np.flatnonzero(goal >= 0)
        if len(rows):
            out.vel[rows] = _towards(frame, goal, rows) * vmax[rows, None]
        prey = (frame.p_type == _T_INFANTRY) | (frame.p_type == _T_EXCAVATOR)
        prey &= (frame.p_flags & _DISABLED) == 0
        prey &= frame.p_dist <= self.config.specs[_T_ARCHER].attack_range
        hit = nearest_percept(frame, prey)
        rows = np.flatnonzero(hit >= 0)
        out.action[rows] = _A_ATTACK
        out.target[rows] = frame.p_id[hit[rows]]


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
