"""Features of the mining agents (the vocabulary's third part; see :mod:`.mining`).

Registered into :data:`swarm_agent.domains.mining.MINING` when the package is imported.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from swarm_agent import accel, libm
from swarm_agent.domains.mining.common import (
    _ORE,
    _TWO_PI,
    MINING,
    NO_TARGET_BEARING,
    NO_TARGET_DISTANCE,
    _angle,
    _flag_bits,
    _has,
    _opt_bool,
    _rel,
    _seen,
    _tv,
    _type_rule,
    _wrap,
    count_seen,
)
from swarm_agent.domains.mining.targets import attached_ore, closest_threat
from swarm_agent.domains.mining_types import PerceptFlag
from swarm_agent.domains.robot_context import (
    RobotContext,
    closest_percept,
    seg_argmin,
)
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import Scalar, TargetValues

__all__: list[str] = []

_K = accel.KernelSet("swarm_agent.domains.mining.kernels")

_MINED_ORE = _seen((True, (_ORE,)), None, int(PerceptFlag.MINED))


# -- features -----------------------------------------------------------------------------------
def _dist(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], name: str = "target"
) -> tuple[TargetValues, np.ndarray, np.ndarray]:
    tv = _tv(targets, name, len(idx))
    v, d = _rel(ctx, idx, tv)
    return tv, v, np.where(tv.valid, d, NO_TARGET_DISTANCE)


def _percept_of(ctx: RobotContext, idx: np.ndarray, tv: TargetValues) -> np.ndarray:
    """Per agent, the index of its own observation of the target object (-1 if not perceived)."""
    pc = ctx.percepts(idx)
    ident = np.where(tv.valid, tv.ident, -1)[pc.seg]
    keep = (ctx.frame.p_id[pc.flat] == ident) & (ident >= 0)
    return closest_percept(ctx.frame, pc, keep)


def _b(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _target_distance(
    ctx: RobotContext, idx: np.ndarray, tv: TargetValues, radius: float | None
) -> np.ndarray:
    """``where(valid, d, none)`` / ``where(valid, |d - radius|, none)`` of :func:`_dist`'s
    distances."""
    r = 0.0 if radius is None else radius
    idx = np.asarray(idx, dtype=np.int64)
    pos = ctx.frame.pos
    out = np.empty(len(idx))
    _K.target_distance(tv.pos, tv.valid, pos, idx, r, radius is not None, NO_TARGET_DISTANCE, out)
    return out


@MINING.feature("DistanceTo", params=("target",))
def distance_to(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """Distance to the target (1e6 when there is none)."""
    return _target_distance(ctx, idx, _tv(targets, "target", len(idx)), None)


@MINING.feature("BearingTo", kind=FeatureKind.TOROIDAL, params=("target",))
def bearing_to(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """Angle of the target relative to the heading, [-pi, pi), + = left (-pi when none)."""
    tv, v, d = _dist(ctx, idx, targets)
    rel = _wrap(_angle(v) - ctx.frame.heading[idx])
    return np.where(tv.valid, np.where(d > 0, rel, 0.0), NO_TARGET_BEARING)


@MINING.feature("OrientationError", kind=FeatureKind.TOROIDAL, params=("target",))
def orientation_error(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """Angle from the agent's right side to the target, [-pi, pi) (0 = Realign's pose)."""
    tv, v, d = _dist(ctx, idx, targets)
    rel = _wrap(_angle(v) - (ctx.frame.heading[idx] - math.pi / 2))
    return np.where(tv.valid, np.where(d > 0, rel, 0.0), NO_TARGET_BEARING)


@MINING.feature("Visible", kind=FeatureKind.CATEGORICAL, params=("target",))
def visible(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """1 if the target exists for the agent now (a ground target: it is perceived)."""
    return _b(_tv(targets, "target", len(idx)).valid)


@MINING.feature(
    "WithinDistance", kind=FeatureKind.CATEGORICAL, params=("target",), args=("distance",)
)
def within_distance(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], distance: Scalar = 10.0
) -> np.ndarray:
    """1 if the target exists and is within `distance`."""
    tv, _, d = _dist(ctx, idx, targets)
    return _b(tv.valid & (d <= float(distance)))


@MINING.feature("RadiusError", params=("target",), args=("radius",))
def radius_error(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], radius: Scalar = 50.0
) -> np.ndarray:
    """|distance to target - radius| (1e6 when there is no target)."""
    return _target_distance(ctx, idx, _tv(targets, "target", len(idx)), float(radius))


@MINING.feature("BeyondDistance", params=("target",), args=("distance",))
def beyond_distance(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], distance: Scalar = 20.0
) -> np.ndarray:
    """How far the agent is beyond `distance` from the target, 0 within it (1e6 when there is
    no target): the error a trainer judges Follow(target, distance) by, which closes in to
    `distance` and then holds wherever it is inside it."""
    tv = _tv(targets, "target", len(idx))
    d = _target_distance(ctx, idx, tv, None)
    return np.where(tv.valid, np.maximum(d - float(distance), 0.0), NO_TARGET_DISTANCE)


@MINING.feature("FacingAwayError", params=("target",), args=("scale",))
def facing_away_error(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues], scale: Scalar = 1.0
) -> np.ndarray:
    """scale x (pi - |bearing to target|): 0 when facing straight away from it (AlignDefensive's
    pose), pi x scale facing it; 1e6 when there is no target. With ``scale`` = the formation
    radius it is the arc, in world units, by which the heading misses, comparable with
    RadiusError in a Max composite (the paper's AlignedRear). Below 1e-9 it reads 0."""
    tv, v, d = _dist(ctx, idx, targets)
    rel = _wrap(_angle(v) - ctx.frame.heading[idx])
    err = float(scale) * (math.pi - np.abs(np.where(d > 0, rel, math.pi)))
    # the exact pose reads 0, not the 1e-14 that rounding in wrap(angle + pi) leaves: a trainer
    # cannot tell those apart, and a learner would cut between them
    err = np.where(err < 1e-9, 0.0, err)
    return np.where(tv.valid, err, NO_TARGET_DISTANCE)


@MINING.feature("Perceives", kind=FeatureKind.CATEGORICAL, params=("target",))
def perceives(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """1 if the agent's own sensors see the target object (e.g. a hierarchy target)."""
    return _b(_percept_of(ctx, idx, _tv(targets, "target", len(idx))) >= 0)


@MINING.feature("ClosestVisibleIsClosest", kind=FeatureKind.CATEGORICAL, params=("target",))
def closest_visible_is_closest(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """SpreadEvenly's stop rule; bind target = closest peer (Hier select=closest): 1 if seen."""
    # the closest visible peer is the closest peer exactly when the closest peer is visible
    return perceives(ctx, idx, targets)


@MINING.feature("TargetDisabled", kind=FeatureKind.CATEGORICAL, params=("target",))
def target_disabled(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """1 if the agent sees the target and it is disabled."""
    best = _percept_of(ctx, idx, _tv(targets, "target", len(idx)))
    fl = np.where(best >= 0, ctx.frame.p_flags[np.maximum(best, 0)] if len(best) else 0, 0)
    return _b((best >= 0) & _has(np.asarray(fl, dtype=np.int64), PerceptFlag.DISABLED))


@MINING.feature("Health")
def health(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """Health as a fraction of maximum health."""
    f = ctx.frame
    mh = f.max_health[idx]
    return np.where(mh > 0, f.health[idx] / np.where(mh > 0, mh, 1.0), 0.0).astype(np.float64)


@MINING.feature("Disabled", kind=FeatureKind.CATEGORICAL)
def disabled(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """1 while the agent is at zero health."""
    return _b(ctx.frame.disabled[idx])


@MINING.feature("Mining", kind=FeatureKind.CATEGORICAL)
def mining(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """1 if the agent mined ore this tick."""
    return _b(ctx.frame.extra["mining"][idx])


@MINING.feature("Attached", kind=FeatureKind.CATEGORICAL)
def attached(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """1 if the agent is attached to a deposit."""
    return _b(ctx.frame.extra["attached"][idx] >= 0)


@MINING.feature("AttachedOreMined", kind=FeatureKind.CATEGORICAL)
def attached_ore_mined(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """1 if the deposit the agent is attached to is seen being mined (Seeker's 'mining began')."""
    tv = attached_ore(ctx, idx)
    best = _percept_of(ctx, idx, tv)
    fl = ctx.frame.p_flags[np.maximum(best, 0)] if len(ctx.frame.p_flags) else np.zeros(len(idx))
    return _b((best >= 0) & _has(np.asarray(fl, dtype=np.int64), PerceptFlag.MINED))


@MINING.feature("CarryingOre", kind=FeatureKind.CATEGORICAL)
def carrying_ore(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """1 once the agent has mined any ore."""
    return _b(ctx.frame.extra["ore"][idx] > 0)


@MINING.feature("Counter")
def counter(ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """The agent's counter (IncrementCounter / ResetCounter)."""
    return np.asarray(ctx.counter[idx].astype(np.float64))


@MINING.feature("NumVisible", args=("type", "friend"))
def num_visible(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    type: Scalar = "object",
    friend: Scalar | None = None,
) -> np.ndarray:
    """How many objects of a type (name, 'any' agent, 'object') the agent perceives."""
    ms, mc = _flag_bits(_opt_bool(friend, "friend"), PerceptFlag.FRIEND)
    return count_seen(ctx, idx, _seen(_type_rule(ctx, type), None, ms, mc))


@MINING.feature("MinedOreWithin", kind=FeatureKind.CATEGORICAL, args=("distance",))
def mined_ore_within(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    distance: Scalar = 150.0,
) -> np.ndarray:
    """1 if a deposit being mined is perceived within `distance` (the paper's 150-unit rules)."""
    return _b(count_seen(ctx, idx, _MINED_ORE, float(distance)) > 0)


@MINING.feature("ThreatDistance")
def threat_distance(
    ctx: RobotContext, idx: np.ndarray, targets: Mapping[str, TargetValues]
) -> np.ndarray:
    """Distance to the closest enabled threat (see ClosestThreat; 1e6 when none is seen)."""
    return _dist(ctx, idx, {"target": closest_threat(ctx, idx)})[2]


@MINING.feature("PeerDistanceBalance", args=("level", "subpath"))
def peer_distance_balance(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    level: Scalar = 1,
    subpath: Scalar = "0[*:1[*]]",
) -> np.ndarray:
    """|d1 - d2| / (d1 + d2) over the two closest peers named by level/subpath (0 if < 2)."""
    idx = np.asarray(idx, dtype=np.int64)
    k = len(idx)
    out = np.zeros(k)
    ids, seg, pos = ctx.hier_members(idx, int(level), str(subpath))
    if ids.size == 0:
        return out
    d = np.hypot(*(pos - ctx.frame.pos[idx][seg]).T)
    first = seg_argmin(seg, d, ids, k)
    rest = np.ones(len(seg), dtype=bool)
    rest[first[first >= 0]] = False  # drop each agent's closest, the next minimum is the 2nd
    second = seg_argmin(seg[rest], d[rest], ids[rest], k)
    d1, d2 = np.full(k, np.nan), np.full(k, np.nan)
    d1[first >= 0] = d[first[first >= 0]]
    d2[second >= 0] = d[rest][second[second >= 0]]
    ok = np.isfinite(d2) & (d1 + d2 > 0)
    out[ok] = np.abs(d1[ok] - d2[ok]) / (d1[ok] + d2[ok])
    return out


@MINING.feature("AngularGapImbalance", params=("target",), args=("level", "subpath"))
def angular_gap_imbalance(
    ctx: RobotContext,
    idx: np.ndarray,
    targets: Mapping[str, TargetValues],
    level: Scalar = 1,
    subpath: Scalar = "0[*:1[*]]",
) -> np.ndarray:
    """Around the target, |gap ahead - gap behind| / (sum) to the neighbouring peers (0 = even)."""
    idx = np.asarray(idx, dtype=np.int64)
    k = len(idx)
    tv = _tv(targets, "target", k)
    out = np.zeros(k)
    ids, seg, pos = ctx.hier_members(idx, int(level), str(subpath))
    keep = tv.valid[seg]
    ids, seg, pos = ids[keep], seg[keep], pos[keep]
    if ids.size == 0:
        return out
    c = tv.pos[seg]
    d_me, d_them = ctx.frame.pos[idx][seg] - c, pos - c
    me = libm.arctan2(d_me[:, 1], d_me[:, 0])
    them = libm.arctan2(d_them[:, 1], d_them[:, 0])
    ccw = np.mod(them - me, _TWO_PI)  # counter-clockwise angle from me to each peer
    lo, hi = seg_argmin(seg, ccw, ids, k), seg_argmin(seg, -ccw, ids, k)
    has = lo >= 0
    ahead, behind = np.zeros(k), np.zeros(k)
    ahead[has] = ccw[lo[has]]
    behind[has] = _TWO_PI - ccw[hi[has]]
    tot = ahead + behind
    ok = tot > 0
    out[ok] = np.abs(ahead[ok] - behind[ok]) / tot[ok]
    return out
