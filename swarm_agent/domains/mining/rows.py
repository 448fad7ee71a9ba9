"""The mining vocabulary as row ops for the table tick (:mod:`swarm_agent.tables`).

Each entry names a registered behavior or feature and the op code of the branch of
``kernels.step_rows`` / ``kernels.feature_rows`` that does, for one agent, exactly what the
registered function does for a batch (tests/swarm_agent/test_tables.py runs both and compares
the results bit for bit). The ops are keyed by the registered functions themselves, so a layered
registry that replaces one of these names runs its own function through the interpreter.

``Wander`` runs in the row kernel too (``cos`` / ``sin`` are the C library's in numpy and numba
alike; its per-state heading rewrite at walls goes through ``_angle``, as the registry's does).

Not here, so run by the registry (the open path): ``Face``, ``FaceAway``, the circle behaviors,
and features whose values are angles or need a percept lookup (``BearingTo``,
``TargetDisabled``, ...); a root using one of these features runs through the interpreter
entirely.
"""

from __future__ import annotations

import inspect

import numpy as np

from swarm_agent import accel, tables
from swarm_agent.domains.mining import kernels as mk
from swarm_agent.domains.mining.common import MINING, NO_TARGET_DISTANCE, WANDER_STREAM, _angle
from swarm_agent.domains.mining.features import _MINED_ORE
from swarm_agent.domains.robot_context import RobotContext
from swarm_agent.registry import FunctionBehavior
from swarm_agent.rng import draw_base
from swarm_agent.targets import TargetRef

__all__ = ["ROWS"]

_K = accel.KernelSet("swarm_agent.domains.mining.kernels")


def _step(
    ctx: RobotContext,
    agents: tuple[np.ndarray, ...],
    t: tables.Tables,
    tp: np.ndarray,
    ti: np.ndarray,
    tv: np.ndarray,
) -> None:
    f, a = ctx.frame, ctx.act
    k = ctx.n
    face_rows = np.empty(k, dtype=np.int64)
    face_v = np.empty((k, 2))
    face_ok = np.empty(k, dtype=bool)
    w_rows = np.empty(k, dtype=np.int64)
    w_u = np.empty((k, 2))
    w, h = ctx.world_size if ctx.world_size is not None else (0.0, 0.0)
    wander = (ctx.tick, ctx.world_size is not None, w, h, ctx.wander_heading, ctx.wander_next)
    wkey = np.uint64(draw_base(ctx.seed, ctx.tick, WANDER_STREAM))
    nf, nw = _K.step_rows(
        *agents,
        t.st_bop,
        t.st_t,
        t.st_arg,
        tp,
        ti,
        tv,
        f.pos,
        a.vel,
        a.face,
        a.action,
        a.target,
        ctx.speed,
        ctx.attributes["attack_range"],
        ctx.attributes["reach"],
        ctx.attributes["shield_radius"],
        f.extra["attached"],
        ctx.counter,
        face_rows,
        face_v,
        face_ok,
        t.st_arg2,
        wander,
        ctx.uid,
        wkey,
        w_rows,
        w_u,
    )
    if nw:  # behaviors.wander's per-state heading rewrite where one of its agents turned
        ctx.wander_heading[w_rows[:nw]] = _angle(w_u[:nw])
    if nf:  # common._face, for every facing agent at once (libm.arctan2)
        a.face[face_rows[:nf]] = np.where(face_ok[:nf], _angle(face_v[:nf]), np.nan)


def _features(
    ctx: RobotContext,
    agents: tuple[np.ndarray, ...],
    t: tables.Tables,
    tp: np.ndarray,
    ti: np.ndarray,
    tv: np.ndarray,
    X: np.ndarray,
) -> None:
    f = ctx.frame
    _K.feature_rows(
        *agents,
        t.st_model,
        t.f_base,
        t.f_count,
        t.f_op,
        t.f_slot,
        t.f_arg,
        tp,
        tv,
        f.pos,
        f.extra["attached"],
        f.disabled,
        f.extra["mining"],
        f.extra["ore"],
        ctx.percept_offsets,
        f.type,
        f.p_type,
        f.p_flags,
        f.p_dist,
        _MINED_ORE.table,
        _MINED_ORE.must_set,
        _MINED_ORE.must_clear,
        NO_TARGET_DISTANCE,
        X,
    )


_H_WANDER = 0


def _hooks(ctx: RobotContext, agents: np.ndarray, ops: np.ndarray) -> None:
    w = agents[ops == _H_WANDER]
    if len(w):
        ctx.wander_next[w] = ctx.tick  # behaviors._wander_start


ROWS = tables.register(tables.Rows("mining", _step, _features, _hooks))


def _behavior(name: str, op: int, arg: str | None = None, arg2: str | None = None) -> None:
    b = MINING.get_behavior(name)
    assert isinstance(b, FunctionBehavior)
    spec = spec2 = None
    params = inspect.signature(b._step).parameters
    if arg is not None:
        spec = (arg, float(params[arg].default))
    if arg2 is not None:
        spec2 = (arg2, float(params[arg2].default))
    ROWS.behavior(b._step, op, spec, arg2=spec2)


def _feature(name: str, op: int, arg: str | None = None, implicit: str | None = None) -> None:
    fdef = MINING.get_feature(name)
    spec = None
    if arg is not None:
        spec = (arg, float(inspect.signature(fdef.fn).parameters[arg].default))
    imp = None
    if implicit is not None:
        imp = (TargetRef("ground", name=implicit), MINING.get_target(implicit).fn)
    ROWS.feature(fdef.fn, op, spec, imp)


_behavior("Stop", mk.B_STOP)
_behavior("GoTo", mk.B_GOTO)
_behavior("Follow", mk.B_FOLLOW, "distance")
_behavior("Attack", mk.B_ATTACK)
_behavior("Attach", mk.B_ATTACH)
_behavior("Mine", mk.B_MINE)
_behavior("Detach", mk.B_DETACH)
_behavior("Shield", mk.B_SHIELD, "distance")
_behavior("KeepBehind", mk.B_KEEP_BEHIND, "distance")
_behavior("KeepBetween", mk.B_KEEP_BETWEEN, "distance")
_behavior("MoveAway", mk.B_MOVE_AWAY)
_behavior("IncrementCounter", mk.B_INCREMENT)
_behavior("ResetCounter", mk.B_RESET)
_behavior("Wander", mk.B_WANDER, "period", "margin")
_wander = MINING.get_behavior("Wander")
assert isinstance(_wander, FunctionBehavior) and _wander._start is not None
ROWS.hook(_wander._start, _H_WANDER)

_feature("DistanceTo", mk.F_DISTANCE)
_feature("Visible", mk.F_VISIBLE)
_feature("WithinDistance", mk.F_WITHIN, "distance")
_feature("Attached", mk.F_ATTACHED)
_feature("ThreatDistance", mk.F_DISTANCE, implicit="ClosestThreat")
_feature("MinedOreWithin", mk.F_MINED_ORE_WITHIN, "distance")
_feature("Disabled", mk.F_DISABLED)
_feature("Mining", mk.F_MINING)
_feature("CarryingOre", mk.F_CARRYING)
