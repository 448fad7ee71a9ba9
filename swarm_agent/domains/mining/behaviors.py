"""The mining vocabulary's atomic behaviors."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from swarm_agent.domains.mining.common import (
    _K,
    _TWO_PI,
    MINING,
    WANDER_STREAM,
    _angle,
    _claim,
    _face,
    _finite_diff,
    _move,
    _rel,
    _tv,
    _unit,
    _wrap,
)
from swarm_agent.domains.mining_types import Action
from swarm_agent.domains.robot_context import RobotContext
from swarm_agent.targets import Scalar, TargetValues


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
    w, ht = ctx.world_size if ctx.world_size is not None else (0.0, 0.0)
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
        ctx.attributes["attack_range"],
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
    return np.asarray(v + (-_unit(v, d)) * radius)  # target + r * unit(self - target) - self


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
    _claim(ctx, idx, tv, d, ctx.attributes["shield_radius"], Action.SHIELD)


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
    near = _claim(ctx, idx, tv, d, ctx.attributes["reach"], Action.ATTACH)
    _move(ctx, idx, v * (~near)[:, None])


@MINING.behavior("Mine")
def mine(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Stand and mine the attached deposit."""
    _stand(ctx, idx)
    ctx.act.action[idx] = Action.MINE
    ctx.act.target[idx] = ctx.frame.extra["attached"][idx]


@MINING.behavior("Detach")
def detach(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Let go of the attached deposit."""
    _stand(ctx, idx)
    ctx.act.action[idx] = Action.DETACH
    ctx.act.target[idx] = ctx.frame.extra["attached"][idx]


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
