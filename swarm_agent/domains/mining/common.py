"""The mining vocabulary's registry and shared helpers: target vectors, motion, facing, claims,
percept filters (the per-agent loops are in :mod:`.kernels`)."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from swarm_agent import accel, libm
from swarm_agent.domains.mining_types import Action, ObjType, PerceptFlag
from swarm_agent.domains.robot_context import (
    RobotContext,
)
from swarm_agent.errors import TargetError
from swarm_agent.registry import Registry
from swarm_agent.rng import stream_id
from swarm_agent.targets import Scalar, TargetValues

__all__ = [
    "MINING",
    "NO_TARGET_BEARING",
    "NO_TARGET_DISTANCE",
    "WANDER_STREAM",
    "Seen",
    "count_seen",
]

MINING = Registry("mining")
_K = accel.KernelSet("swarm_agent.domains.mining.kernels")

#: DistanceTo / RadiusError / ThreatDistance of a missing target: far beyond any world size.
NO_TARGET_DISTANCE = 1e6
#: BearingTo / OrientationError of a missing target: straight behind.
NO_TARGET_BEARING = -math.pi
#: Random stream of Wander's heading draws.
WANDER_STREAM = stream_id("mining.Wander")

_ORE = int(ObjType.ORE)
_ARCHER = int(ObjType.ARCHER)
_INFANTRY = int(ObjType.INFANTRY)
_EXCAVATOR = int(ObjType.EXCAVATOR)
_TWO_PI = 2.0 * math.pi


# -- helpers ------------------------------------------------------------------------------------
def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return np.mod(np.asarray(a, dtype=np.float64) + math.pi, _TWO_PI) - math.pi


def _tv(targets: Mapping[str, TargetValues], name: str, k: int) -> TargetValues:
    tv = targets.get(name)
    if tv is None:
        raise TargetError(f"target parameter {name!r} is not bound")
    if len(tv.valid) != k:
        raise TargetError(f"target {name!r} has {len(tv.valid)} rows for {k} agents")
    return tv


def _rel(ctx: RobotContext, idx: np.ndarray, tv: TargetValues) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2) vector from each agent to its target (zeros where invalid or non-finite) and (k,)
    distance."""
    k = len(idx)
    v, d = np.empty((k, 2)), np.empty(k)
    _K.rel(tv.pos, tv.valid, ctx.frame.pos, np.asarray(idx, dtype=np.int64), v, d)
    return v, d


def _unit(v: np.ndarray, d: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Unit vectors of v (rows with d == 0 get ``fallback``, default +x)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    has = fallback is not None
    u = np.empty((len(d), 2))
    _K.unit(v, np.asarray(d, dtype=np.float64), fallback if has else v, has, u)
    return u


def _move(ctx: RobotContext, idx: np.ndarray, disp: np.ndarray) -> None:
    """Ask for displacement ``disp`` this tick, shortened to the agent's speed."""
    disp = np.asarray(disp, dtype=np.float64)
    _K.move(ctx.act.vel, np.asarray(idx, dtype=np.int64), disp, ctx.speed)


def _finite_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(a - b)`` of (k, 2) arrays."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return np.asarray(_K.finite_diff(a, b))


def _angle(v: np.ndarray) -> np.ndarray:
    return _wrap(libm.arctan2(v[:, 1], v[:, 0]))


def _face(ctx: RobotContext, idx: np.ndarray, ok: np.ndarray, v: np.ndarray) -> None:
    """``ctx.act.face[idx] = np.where(ok, _angle(v), nan)``: face along ``v`` where ``ok``."""
    ctx.act.face[idx] = np.where(ok, _angle(v), np.nan)


def _claim(
    ctx: RobotContext,
    idx: np.ndarray,
    tv: TargetValues,
    d: np.ndarray,
    radius: np.ndarray,
    code: Action,
) -> np.ndarray:
    """Action ``code`` on the target where it is valid and within ``radius`` (distance ``d``),
    else none; returns where."""
    near = np.empty(len(idx), dtype=bool)
    a = ctx.act
    rows = np.asarray(idx, dtype=np.int64)
    d = np.asarray(d, dtype=np.float64)
    _K.claim(tv.valid, d, radius, rows, tv.ident, int(code), a.action, a.target, near)
    return near


def _opt_bool(v: Scalar | None, name: str) -> bool | None:
    if v is None:
        return None
    if isinstance(v, bool):
        return v
    if isinstance(v, int) and v in (0, 1):
        return bool(v)
    if isinstance(v, str) and v.lower() in ("true", "false"):
        return v.lower() == "true"
    raise TargetError(f"argument {name}={v!r} must be a boolean")


def _has(flags: np.ndarray, bit: PerceptFlag) -> np.ndarray:
    return np.asarray((flags & int(bit)) != 0)


def _flag_bits(want: bool | None, bit: PerceptFlag) -> tuple[int, int]:
    """(must-set, must-clear) bits of "the flag is ``want``" (None: either)."""
    if want is None:
        return 0, 0
    return (int(bit), 0) if want else (0, int(bit))


#: A rule on percept types: (inside, codes) keeps types in ``codes`` (inside) or not in them.
TypeRule = tuple[bool, tuple[int, ...]]


@dataclass(frozen=True, slots=True)
class Seen:
    """Which percepts a closest-object target or a counting feature keeps.

    Attributes:
        types: rule on the percept's type.
        archer_types: the rule for an archer observer instead (None: ``types``).
        must_set: flag bits that must all be set.
        must_clear: flag bits that must all be clear.
        table: (2, L + 1) the rules as lookup tables by type code (row 1: archer observers;
            the last column answers for codes >= L), what the compiled kernels read.
    """

    types: TypeRule
    archer_types: TypeRule | None = None
    must_set: int = 0
    must_clear: int = 0
    table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rules = (self.types, self.types if self.archer_types is None else self.archer_types)
        last = 1 + max((c for _, codes in rules for c in codes if c >= 0), default=0)
        tab = np.zeros((2, last + 1), dtype=bool)
        for row, (inside, codes) in enumerate(rules):
            tab[row] = not inside
            tab[row, [c for c in codes if 0 <= c < last]] = inside
        object.__setattr__(self, "table", tab)


@functools.lru_cache(maxsize=256)
def _seen(
    types: TypeRule, archer_types: TypeRule | None = None, must_set: int = 0, must_clear: int = 0
) -> Seen:
    return Seen(types, archer_types, must_set, must_clear)


def _closest(ctx: RobotContext, idx: np.ndarray, seen: Seen) -> TargetValues:
    """Closest perceived object per agent among those ``seen`` keeps (ties: smaller id)."""
    idx = np.asarray(idx, dtype=np.int64)
    f = ctx.frame
    k = len(idx)
    tv = TargetValues(np.empty((k, 2)), np.empty(k, dtype=np.int64), np.empty(k, dtype=bool))
    _K.closest_seen(
        ctx.percept_offsets,
        idx,
        f.type,
        f.p_type,
        f.p_flags,
        f.p_dist,
        f.p_id,
        seen.table,
        seen.must_set,
        seen.must_clear,
        f.pos,
        f.p_rel,
        tv.pos,
        tv.ident,
        tv.valid,
    )
    return tv


def count_seen(
    ctx: RobotContext, idx: np.ndarray, seen: Seen, within: float | None = None
) -> np.ndarray:
    """(k,) how many percepts ``seen`` keeps per agent (within ``within`` if given)."""
    idx = np.asarray(idx, dtype=np.int64)
    f = ctx.frame
    w = math.nan if within is None else float(within)
    args = (f.type, f.p_type, f.p_flags, f.p_dist, seen.table, seen.must_set, seen.must_clear, w)
    return np.asarray(_K.count_seen(ctx.percept_offsets, idx, *args))


def _type_rule(ctx: RobotContext, type_: Scalar | None) -> TypeRule:
    """Percepts of the named type; ``any`` (or none) means any agent, ``object`` anything."""
    if type_ is None or type_ == "any":
        return (False, (_ORE,))
    if type_ == "object":
        return (False, ())
    if isinstance(type_, bool) or not isinstance(type_, str | int):
        raise TargetError(f"type={type_!r} must be a type name")
    return (True, (ctx.type_code(type_),))


def _agents_only(rule: TypeRule) -> TypeRule:
    """``rule`` without ore."""
    inside, codes = rule
    if inside:
        return (True, tuple(c for c in codes if c != _ORE))
    return (False, codes if _ORE in codes else (*codes, _ORE))
