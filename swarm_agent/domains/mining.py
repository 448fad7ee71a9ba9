"""The mining agents' vocabulary: atomic behaviors, features and ground targets (paper §6-7).

Everything here is an atomic primitive over a :class:`~swarm_agent.domains.robot.RobotContext`;
sequences such as "wander until within 150 of mined ore, then go there and attack" are what a
trainer teaches as HFAs from these parts (see docs/mining.md for the vocabulary table).

Conventions:

* Motion behaviors write ``ctx.act.vel`` rows of ``idx`` only, never longer than ``ctx.speed``
  (units per tick); goal-seeking ones ask for exactly the remaining displacement when it is shorter,
  so they stop on the goal instead of oscillating. A behavior whose target is missing stands still.
* Headings are world angles in radians; ``face`` NaN means "face along the velocity".
* Features return float64 and are always finite, so trees can split on them: a distance to a
  missing target is :data:`NO_TARGET_DISTANCE` (1e6), a bearing to one is :data:`NO_TARGET_BEARING`
  (-pi, straight behind).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from swarm_agent import accel
from swarm_agent.domains.mining_types import ObjType
from swarm_agent.domains.robot import (
    RobotContext,
    closest_percept,
)
from swarm_agent.errors import TargetError
from swarm_agent.hardware import Action, PerceptFlag
from swarm_agent.registry import Registry
from swarm_agent.rng import stream_id
from swarm_agent.targets import Scalar, TargetValues

__all__ = ["MINING", "NO_TARGET_BEARING", "NO_TARGET_DISTANCE", "WANDER_STREAM", "Seen"]

MINING = Registry("mining")
_K = accel.KernelSet("swarm_agent.domains.mining_kernels")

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
    return _K.finite_diff(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))


def _angle(v: np.ndarray) -> np.ndarray:
    return _wrap(np.arctan2(v[:, 1], v[:, 0]))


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
    return (flags & int(bit)) != 0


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
    return _K.count_seen(ctx.percept_offsets, idx, *args)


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


# -- ground targets -----------------------------------------------------------------------------
@MINING.target("ClosestOre", args=("mined", "attached"))
def closest_ore(
    ctx: RobotContext, idx: np.ndarray, mined: Scalar | None = None, attached: Scalar | None = None
) -> TargetValues:
    """Closest perceived ore deposit; optional mined= / attached= booleans filter on its flags."""
    # (the types in the key: 1 == 1.0 == True, but only the first two are booleans)
    key = (type(mined), mined, type(attached), attached)
    try:
        seen = _ORE_SEEN.get(key)
    except TypeError:  # an unhashable argument: _opt_bool's error
        seen = _ore_seen(mined, attached)
    if seen is None:
        seen = _ore_seen(mined, attached)
        if len(_ORE_SEEN) < 64:
            _ORE_SEEN[key] = seen
    return _closest(ctx, idx, seen)


#: closest_ore's filters by argument values: parsing them costs four Python-level calls, and
#: every tick asks again with the same few values
_ORE_SEEN: dict[tuple[type, Scalar | None, type, Scalar | None], Seen] = {}


def _ore_seen(mined: Scalar | None, attached: Scalar | None) -> Seen:
    m, a = _opt_bool(mined, "mined"), _opt_bool(attached, "attached")
    ms, mc = _flag_bits(m, PerceptFlag.MINED)
    as_, ac = _flag_bits(a, PerceptFlag.ATTACHED)
    return _seen((True, (_ORE,)), None, ms | as_, mc | ac)


@MINING.target("ClosestMinedOre")
def closest_mined_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived deposit that is being mined now."""
    return closest_ore(ctx, idx, mined=True)


@MINING.target("ClosestUnattachedOre")
def closest_unattached_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived deposit with no agent attached."""
    return closest_ore(ctx, idx, attached=False)


@MINING.target("ClosestAttachedOre")
def closest_attached_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived deposit with at least one agent attached."""
    return closest_ore(ctx, idx, attached=True)


@MINING.target("ClosestVisible", args=("type", "friend"))
def closest_visible(
    ctx: RobotContext, idx: np.ndarray, type: Scalar = "object", friend: Scalar | None = None
) -> TargetValues:
    """Closest perceived object of a type (name, 'any' agent or 'object'); friend= filters side."""
    ms, mc = _flag_bits(_opt_bool(friend, "friend"), PerceptFlag.FRIEND)
    return _closest(ctx, idx, _seen(_type_rule(ctx, type), None, ms, mc))


@MINING.target("ClosestAgent", args=("type", "friend", "enabled"))
def closest_agent(
    ctx: RobotContext,
    idx: np.ndarray,
    type: Scalar = "any",
    friend: Scalar | None = None,
    enabled: Scalar | None = None,
) -> TargetValues:
    """Closest perceived agent of a type; enabled=true skips disabled ones."""
    fr, en = _opt_bool(friend, "friend"), _opt_bool(enabled, "enabled")
    ms, mc = _flag_bits(fr, PerceptFlag.FRIEND)
    if en:  # enabled=true means "DISABLED bit not set"
        mc |= int(PerceptFlag.DISABLED)
    return _closest(ctx, idx, _seen(_agents_only(_type_rule(ctx, type)), None, ms, mc))


_DISABLED = int(PerceptFlag.DISABLED)
#: an archer's threat is the infantry; everyone else's is the archers
_THREAT = Seen((True, (_ARCHER,)), (True, (_INFANTRY,)), must_clear=_DISABLED)
_ATTACKABLE = Seen((True, (_ARCHER,)), (True, (_INFANTRY, _EXCAVATOR)), must_clear=_DISABLED)
_SPOTTED = Seen((True, (_ARCHER,)), must_set=int(PerceptFlag.SPOTTED), must_clear=_DISABLED)


@MINING.target("ClosestArcher")
def closest_archer(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest perceived archer (disabled or not)."""
    return _closest(ctx, idx, _seen((True, (_ARCHER,))))


@MINING.target("ClosestThreat")
def closest_threat(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest enabled attacker of the other side (archers; infantry for an archer)."""
    return _closest(ctx, idx, _THREAT)


@MINING.target("ClosestAttackable")
def closest_attackable(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest enabled agent it may attack (archers; infantry or excavators for an archer)."""
    return _closest(ctx, idx, _ATTACKABLE)


@MINING.target("ClosestSpotted")
def closest_spotted(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Closest enabled archer that a spotter of this agent's team spots now."""
    return _closest(ctx, idx, _SPOTTED)


@MINING.target("AttachedOre")
def attached_ore(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """The deposit this agent is attached to, if it perceives it."""
    idx = np.asarray(idx, dtype=np.int64)
    pc = ctx.percepts(idx)
    f = ctx.frame
    keep = f.p_id[pc.flat] == f.attached[idx][pc.seg]
    return ctx.percept_targets(idx, closest_percept(f, pc, keep))


@MINING.target("Self")
def self_(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """The agent itself."""
    idx = np.asarray(idx, dtype=np.int64)
    k = len(idx)
    return TargetValues(ctx.frame.pos[idx].copy(), ctx.frame.ids[idx].copy(), np.ones(k, bool))


@MINING.target("Home")
def home(ctx: RobotContext, idx: np.ndarray) -> TargetValues:
    """Where the agent started (its position in the first frame; the team's start square)."""
    idx = np.asarray(idx, dtype=np.int64)
    pos = ctx.home[idx].copy()
    valid = np.isfinite(pos).all(axis=1)
    return TargetValues(pos, np.full(len(idx), -1, dtype=np.int64), valid)


# -- behaviors ----------------------------------------------------------------------------------
def _stand(ctx: RobotContext, idx: np.ndarray) -> None:
    ctx.act.vel[idx] = 0.0


@MINING.behavior("Stop")
def stop(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Stand still and do nothing."""
    _stand(ctx, idx)
    ctx.act.face[idx] = np.nan
    ctx.act.action[idx] = Action.NONE
    ctx.act.target[idx] = -1


def _wander_start(ctx: RobotContext, idx: np.ndarray, targets: object, **_: Scalar) -> None:
    ctx.wander_next[idx] = ctx.tick  # a fresh heading on entry


@MINING.behavior("Wander", args=("period", "margin"), start=_wander_start)
def wander(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    period: Scalar = 50,
    margin: Scalar = 10.0,
) -> None:
    """Random walk: a new seeded heading every `period` ticks, turning back at the walls."""
    idx = np.asarray(idx, dtype=np.int64)
    per = max(1, int(period))
    d_idx = _K.wander_due(idx, ctx.tick, ctx.wander_next, ctx.wander_heading)
    if len(d_idx):
        ctx.wander_heading[d_idx] = ctx.uniform(d_idx, WANDER_STREAM) * _TWO_PI - math.pi
        ctx.wander_next[d_idx] = ctx.tick + per
    h = ctx.wander_heading[idx]
    walls = ctx.world_size is not None
    w, ht = ctx.world_size if walls else (0.0, 0.0)
    u, flipped = _K.wander_walls(
        np.cos(h),
        np.sin(h),
        ctx.frame.pos,
        idx,
        walls,
        float(margin),
        w,
        ht,
        ctx.speed,
        ctx.act.vel,
    )
    if flipped:
        ctx.wander_heading[idx] = _angle(u)


@MINING.behavior("GoTo", params=("target",))
def go_to(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Move straight to the target's position."""
    v, _ = _rel(ctx, idx, _tv(targets, "target", len(idx)))
    _move(ctx, idx, v)


@MINING.behavior("MoveAway", params=("target",))
def move_away(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Move straight away from the target at full speed."""
    tv = _tv(targets, "target", len(idx))
    v, d = _rel(ctx, idx, tv)
    u = -_unit(v, d) * tv.valid[:, None]
    ctx.act.vel[idx] = u * ctx.speed[idx, None]


def _approach(
    ctx: RobotContext,
    idx: np.ndarray,
    tv: TargetValues,
    distance: float,
    inside: float,
    code: int,
) -> None:
    """Follow (``inside`` < 0) or Attack: the kernel moves, tests the range and sets the action,
    then the agents face their targets where the kernel says so."""
    v, ok = np.empty((len(idx), 2)), np.empty(len(idx), dtype=bool)
    a = ctx.act
    rows = np.asarray(idx, dtype=np.int64)
    _K.approach(
        tv.pos,
        tv.valid,
        tv.ident,
        ctx.frame.pos,
        rows,
        distance,
        ctx.attack_range,
        inside,
        a.vel,
        ctx.speed,
        v,
        ok,
        a.action,
        a.target,
        code,
    )
    _face(ctx, rows, ok, v)


@MINING.behavior("Follow", params=("target",), args=("distance",))
def follow(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], distance: Scalar = 20.0
) -> None:
    """Close in until within `distance` of the target, then hold and face it."""
    _approach(ctx, idx, _tv(targets, "target", len(idx)), float(distance), -1.0, 0)


def _circle_point(v: np.ndarray, d: np.ndarray, radius: float) -> np.ndarray:
    """Displacement from the agent to the nearest point of the circle around its target."""
    return v + (-_unit(v, d)) * radius  # target + r * unit(self - target) - self


@MINING.behavior("Realign", params=("target",), args=("radius",))
def realign(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], radius: Scalar = 50.0
) -> None:
    """Move to `radius` from the target and face so that the target is on the right."""
    tv = _tv(targets, "target", len(idx))
    v, d = _rel(ctx, idx, tv)
    _move(ctx, idx, _circle_point(v, d, float(radius)) * tv.valid[:, None])
    ctx.act.face[idx] = np.where(tv.valid, _wrap(_angle(v) + math.pi / 2), np.nan)


@MINING.behavior("StayOnCircle", params=("target",), args=("radius", "direction"))
def stay_on_circle(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    radius: Scalar = 50.0,
    direction: Scalar = -1,
) -> None:
    """Hold the nearest point at `radius`, facing along the circle (direction -1 = clockwise)."""
    tv = _tv(targets, "target", len(idx))
    v, d = _rel(ctx, idx, tv)
    _move(ctx, idx, _circle_point(v, d, float(radius)) * tv.valid[:, None])
    sgn = 1.0 if float(direction) >= 0 else -1.0
    # radial angle (target -> self) plus a quarter turn in the direction of travel
    ctx.act.face[idx] = np.where(tv.valid, _wrap(_angle(-v) + sgn * math.pi / 2), np.nan)


@MINING.behavior("MoveAlongCircle", params=("target",), args=("radius", "direction"))
def move_along_circle(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    radius: Scalar = 50.0,
    direction: Scalar = -1,
) -> None:
    """Orbit the target at `radius` at full speed (direction -1: clockwise, target on the right)."""
    tv = _tv(targets, "target", len(idx))
    v, _ = _rel(ctx, idx, tv)
    r = max(float(radius), 1e-6)
    sgn = 1.0 if float(direction) >= 0 else -1.0
    theta = _angle(-v) + sgn * ctx.speed[idx] / r
    goal = np.stack([np.cos(theta), np.sin(theta)], axis=1) * r  # relative to the target
    _move(ctx, idx, (v + goal) * tv.valid[:, None])


@MINING.behavior("Face", params=("target",))
def face(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Stand and turn towards the target."""
    tv = _tv(targets, "target", len(idx))
    v, d = _rel(ctx, idx, tv)
    _stand(ctx, idx)
    ctx.act.face[idx] = np.where(tv.valid & (d > 0), _angle(v), np.nan)


@MINING.behavior("FaceAway", params=("target",))
def face_away(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Stand and turn away from the target (e.g. face outwards from the excavator)."""
    tv = _tv(targets, "target", len(idx))
    v, d = _rel(ctx, idx, tv)
    _stand(ctx, idx)
    ctx.act.face[idx] = np.where(tv.valid & (d > 0), _wrap(_angle(v) + math.pi), np.nan)


def _guard(
    ctx: RobotContext, idx: np.ndarray, tv: TargetValues, th: TargetValues, dist: float, sign: float
) -> tuple[np.ndarray, np.ndarray]:
    """Move to the point ``dist`` from the target towards (+1) / away from (-1) the threat (on
    the agent's own side of the target without a threat); returns (self -> target vectors,
    their lengths)."""
    k = len(idx)
    v, d = np.empty((k, 2)), np.empty(k)
    rows = np.asarray(idx, dtype=np.int64)
    _K.guard(
        tv.pos,
        tv.valid,
        th.pos,
        th.valid,
        ctx.frame.pos,
        rows,
        dist,
        sign,
        ctx.act.vel,
        ctx.speed,
        v,
        d,
    )
    return v, d


@MINING.behavior("KeepBetween", params=("target", "threat"), args=("distance",))
def keep_between(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], distance: Scalar = 10.0
) -> None:
    """Stand on the segment target-threat, `distance` from the target, facing the threat."""
    k = len(idx)
    tv, th = _tv(targets, "target", k), _tv(targets, "threat", k)
    _guard(ctx, idx, tv, th, float(distance), 1.0)
    to_threat = _finite_diff(th.pos, ctx.frame.pos[idx])
    _face(ctx, idx, th.valid, to_threat)


@MINING.behavior("KeepBehind", params=("target", "threat"), args=("distance",))
def keep_behind(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], distance: Scalar = 30.0
) -> None:
    """Follow the target, `distance` from it, with the target between the threat and me."""
    k = len(idx)
    tv, th = _tv(targets, "target", k), _tv(targets, "threat", k)
    v, _ = _guard(ctx, idx, tv, th, float(distance), -1.0)
    _face(ctx, idx, tv.valid, v)


@MINING.behavior("Shield", params=("target", "threat"), args=("distance",))
def shield(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], distance: Scalar = 5.0
) -> None:
    """Keep between the target and the threat and shield the target while close enough."""
    k = len(idx)
    tv, th = _tv(targets, "target", k), _tv(targets, "threat", k)
    _, d = _guard(ctx, idx, tv, th, float(distance), 1.0)
    _claim(ctx, idx, tv, d, ctx.shield_radius, Action.SHIELD)


@MINING.behavior("Attack", params=("target",))
def attack(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Attack the target when in range (standing, facing it); otherwise close in."""
    # out of range it closes in to a little inside the range, so small target motion keeps it in
    _approach(ctx, idx, _tv(targets, "target", len(idx)), 0.0, 0.8, int(Action.ATTACK))


@MINING.behavior("Attach", params=("target",))
def attach(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Go to the deposit and attach to it once within reach."""
    tv = _tv(targets, "target", len(idx))
    v, d = _rel(ctx, idx, tv)
    near = _claim(ctx, idx, tv, d, ctx.reach, Action.ATTACH)
    _move(ctx, idx, v * (~near)[:, None])


@MINING.behavior("Mine")
def mine(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Stand and mine the attached deposit."""
    _stand(ctx, idx)
    ctx.act.action[idx] = Action.MINE
    ctx.act.target[idx] = ctx.frame.attached[idx]


@MINING.behavior("Detach")
def detach(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Let go of the attached deposit."""
    _stand(ctx, idx)
    ctx.act.action[idx] = Action.DETACH
    ctx.act.target[idx] = ctx.frame.attached[idx]


@MINING.behavior("IncrementCounter")
def increment_counter(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> None:
    """Add one to the agent's counter (and stand still)."""
    _stand(ctx, idx)
    ctx.counter[idx] += 1.0


@MINING.behavior("ResetCounter")
def reset_counter(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Set the agent's counter to zero (and stand still)."""
    _stand(ctx, idx)
    ctx.counter[idx] = 0.0


# The features live in their own module; importing it registers them into MINING.
from swarm_agent.domains import mining_features as _features  # noqa: E402, F401
