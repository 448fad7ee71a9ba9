"""The mining world: pymunk bodies under velocity control plus the vectorized rules.

Rows are fixed for the life of a world: mining agents team by team (within a team in ObjType
order), then archers. World ids: agent row i has id i; deposit k has id ``n + k``.

Determinism: a fresh pymunk space is bit-reproducible, but a space rebuilt from positions and
velocities is not bit-identical to one that kept stepping (contact caches warm-start the
solver). So the world rebuilds its space from the plain state every ``rebuild_every`` ticks,
keeps that state (the *base*) and the actuator frames applied since, and a snapshot is the base
plus that log: :meth:`MiningWorld.restore` rebuilds at the base and replays the log.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pymunk
import pymunk.batch as pb

from sim_bridge.mining.codes import T_ARCHER
from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.perception import HeadingTrig, PairRoom, cos_half_fov, expand_runs
from sim_bridge.mining.rules import STATE_ARRAYS, WorldState, resolve_actions
from swarm_agent import accel, libm
from swarm_agent.domains.mining_types import ObjType, type_code, type_name
from swarm_agent.hardware import ActuatorFrame, Robot, SensorFrame

WK = accel.KernelSet("sim_bridge.mining.world_kernels", prefer_compiled=True)

__all__ = [
    "SNAPSHOT_FORMAT",
    "TEAM_TYPES",
    "MiningWorld",
    "SimHardware",
    "slice_actuators",
    "slice_frame",
    "subset_frame",
]


SNAPSHOT_FORMAT = "hitab-swarm/mining-world/1"
# Types a mining team may contain (archers come from the config).
TEAM_TYPES = ("infantry", "shield", "excavator", "spotter", "seeker")
_FIELDS = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_VFIELDS = pb.BodyFields.VELOCITY


class _Physics:
    """A pymunk space of n circles in row order, read and written in bulk with pymunk.batch."""

    def __init__(
        self, config: MiningConfig, pos: np.ndarray, vel: np.ndarray, frozen: np.ndarray
    ) -> None:
        self.n = len(pos)
        self.config = config
        layout = pb.get_body_layout(_FIELDS)
        self._p = layout[pb.BodyFields.POSITION][0]
        self._v = layout[pb.BodyFields.VELOCITY][0]
        self._stride = layout.float_stride
        # Batch records follow native order: dynamic bodies in insertion order, then the static
        # body (the walls'); that last record is written back unchanged.
        self._io = np.zeros((self.n + 1, self._stride))
        self._set = pb.Buffer()
        self._set.set_float_buf(self._io)
        # Velocity-only records, for ticks where the space already holds every position.
        vlayout = pb.get_body_layout(_VFIELDS)
        self._vv = vlayout[pb.BodyFields.VELOCITY][0]
        self._vio = np.zeros((self.n + 1, vlayout.float_stride))
        self._vset = pb.Buffer()
        self._vset.set_float_buf(self._vio)
        self._known: np.ndarray | None = None  # positions the space holds, row order
        self._rows = np.empty(self.n, np.int64)  # kernel output buffers (rows that changed)
        self._moved = np.empty(self.n, np.int64)
        self._known_buf = np.zeros((self.n, 2))
        # Records read back land in this array. pymunk appends into it and reallocates when
        # fewer than three floats are left, so one spare record keeps it from ever growing
        # (_check_order checks that a read stays in place).
        self._out = np.zeros((self.n + 2, self._stride))
        self._get = pb.Buffer()
        self._get.set_float_buf(self._out)
        self.rebuild(pos, vel, frozen)
        self._check_order()

    def _check_order(self) -> None:
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = list(memoryview(buf.int_buf()).cast("P"))
        if ids[: self.n] != [b.id for b in self.bodies] or len(ids) != self.n + 1:
            raise RuntimeError("pymunk batch body order is not insertion order")
        self._get.clear()
        pb.get_space_bodies(self.space, _FIELDS, self._get)
        arr = self._get._float_arr
        if int(pb.ffi.cast("uintptr_t", arr.arr)) != self._out.ctypes.data:
            raise RuntimeError("pymunk batch read did not stay in the preset buffer")
        if arr.num != (self.n + 1) * self._stride:
            raise RuntimeError("pymunk batch read an unexpected number of records")

    def _new_space(self) -> pymunk.Space:
        space = pymunk.Space()
        size = self.config.map_size
        corners = [(0.0, 0.0), (size, 0.0), (size, size), (0.0, size)]
        for a, b in zip(corners, corners[1:] + corners[:1]):
            wall = pymunk.Segment(space.static_body, a, b, 1.0)
            wall.friction = 0.0
            space.add(wall)
        space.add(*self.bodies, *self.shapes)
        return space

    def rebuild(self, pos: np.ndarray, vel: np.ndarray, frozen: np.ndarray) -> None:
        """A fresh space with fresh bodies, then the given state.

        Bodies are not reused: besides the space's contact cache, a body carries hidden solver
        state (its bias velocity, opaque in pymunk) that positions and velocities miss.
        """
        self._known = None  # fresh bodies: every position must be written
        self.bodies = [pymunk.Body(1.0, float("inf")) for _ in range(self.n)]
        self.shapes = []
        for b in self.bodies:
            c = pymunk.Circle(b, self.config.body_radius)
            c.elasticity = 0.0
            c.friction = 0.0  # agents slide past each other instead of sticking
            self.shapes.append(c)
        self.frozen = np.zeros(self.n, dtype=bool)
        self.space = self._new_space()
        self.freeze(frozen)
        self._write(pos, vel)

    def freeze(self, frozen: np.ndarray) -> None:
        """Make exactly the ``frozen`` rows kinematic: immovable when others push them.

        Loops only over rows whose state changes (agents getting disabled or recovering).
        """
        k = WK.changed_rows(frozen, self.frozen, self._rows)  # also copies them over
        for i in self._rows[:k].tolist() if k else ():
            b = self.bodies[i]
            if frozen[i]:
                b.body_type = pymunk.Body.KINEMATIC
            else:
                b.body_type = pymunk.Body.DYNAMIC
                b.mass = 1.0  # switching to dynamic recomputes mass from (massless) shapes
                b.moment = float("inf")

    def _write(self, pos: np.ndarray, vel: np.ndarray) -> None:
        self.last_input = (pos, vel)  # what the next step starts from (benchmarks mirror it)
        known = self._known
        if known is not None:
            # Positions mostly come straight back from the last step: write velocities in
            # bulk and only the positions the rules moved (respawns, pinned agents) one by
            # one. Setting a body's position to the value it holds would change nothing.
            k = WK.stage_velocities(pos, vel, known, self._vio, self._vv, self._moved)
            if k <= self.n // 16:
                pb.set_space_bodies(self.space, _VFIELDS, self._vset)
                for i in self._moved[:k].tolist() if k else ():
                    self.bodies[i].position = (float(pos[i, 0]), float(pos[i, 1]))
                return
        self._io[: self.n, self._p : self._p + 2] = pos
        self._io[: self.n, self._v : self._v + 2] = vel
        pb.set_space_bodies(self.space, _FIELDS, self._set)
        self._known_buf[:] = pos
        self._known = self._known_buf

    def step(self, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Write state, advance one tick, read state back."""
        self._write(pos, vel)
        self.space.step(1.0)
        self._get.clear()
        pb.get_space_bodies(self.space, _FIELDS, self._get)
        n = self.n
        pos, vel = np.empty((n, 2)), np.empty((n, 2))  # the world's new state arrays
        WK.unpack_bodies(self._out, self._known_buf, self._p, self._v, pos, vel)
        self._known = self._known_buf
        return pos, vel


def _standard(act: ActuatorFrame) -> bool:
    """An actuator frame of the dtypes the world's kernels are compiled for."""
    return (
        act.vel.dtype == np.float64
        and act.vel.ndim == 2
        and act.face.dtype == np.float64
        and act.action.dtype == np.int64
        and act.target.dtype == np.int64
    )


def _validate_teams(teams: Sequence[Mapping[str, int]]) -> list[dict[str, int]]:
    out = []
    for i, t in enumerate(teams):
        bad = sorted(set(t) - set(TEAM_TYPES))
        if bad:
            raise ValueError(
                f"team {i}: unknown agent type(s) {', '.join(bad)} (known: {', '.join(TEAM_TYPES)})"
            )
        counts = {k: int(t.get(k, 0)) for k in TEAM_TYPES}
        if any(c < 0 for c in counts.values()):
            raise ValueError(f"team {i}: negative agent count in {dict(t)}")
        out.append(counts)
    return out


def _initial_state(config: MiningConfig, teams: list[dict[str, int]], seed: int) -> WorldState:
    rng = np.random.default_rng(seed)
    size = config.map_size
    k = int(size // config.grid_spacing)
    centres = config.grid_spacing * (np.arange(k) + 0.5)
    gx, gy = np.meshgrid(centres, centres, indexing="xy")
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    if config.n_deposits + config.n_spawn_points >= len(grid):
        raise ValueError("map too small for the deposits and spawn points on its grid")
    cells = rng.choice(len(grid), size=config.n_deposits + config.n_spawn_points, replace=False)
    dep_cell = cells[: config.n_deposits].astype(np.int64)
    spawn_cell = cells[config.n_deposits :].astype(np.int64)

    types, team_ids, pos = [], [], []
    margin = config.body_radius + 2.0
    sq = config.team_square
    for t, counts in enumerate(teams):
        codes = [type_code(name) for name in TEAM_TYPES for _ in range(counts[name])]
        codes.sort()  # ObjType order within a team
        m = len(codes)
        if m == 0:
            continue
        origin = rng.uniform(margin, size - margin - sq, size=2)
        side = int(np.ceil(np.sqrt(m)))
        step = sq / side
        lattice = (np.stack(np.divmod(np.arange(side * side), side), axis=1) + 0.5) * step
        pick = rng.permutation(side * side)[:m]
        pos.append(origin + lattice[pick])
        types.extend(codes)
        team_ids.extend([t] * m)
    n_mining = len(types)
    pos.append(rng.uniform(margin, size - margin, size=(config.n_archers, 2)))
    types.extend([T_ARCHER] * config.n_archers)
    team_ids.extend([-1] * config.n_archers)
    n = len(types)
    type_arr = np.array(types, dtype=np.int64)
    state = WorldState(
        config=config,
        type=type_arr,
        team=np.array(team_ids, dtype=np.int64),
        n_mining=n_mining,
        n_teams=len(teams),
        grid=grid,
        tick=0,
        pos=np.concatenate(pos) if pos else np.zeros((0, 2)),
        vel=np.zeros((n, 2)),
        heading=rng.uniform(-np.pi, np.pi, size=n),
        health=np.zeros(n),
        disabled=np.zeros(n, dtype=bool),
        disabled_until=np.zeros(n, dtype=np.int64),
        frozen_pos=np.zeros((n, 2)),
        attached=np.full(n, -1, dtype=np.int64),
        mining=np.zeros(n, dtype=bool),
        ore=np.zeros(n),
        next_attack=np.zeros(n, dtype=np.int64),
        dep_pos=grid[dep_cell].copy(),
        dep_ore=np.full(config.n_deposits, config.deposit_ore),
        dep_cell=dep_cell,
        dep_mined=np.zeros(config.n_deposits, dtype=bool),
        spawn_cell=spawn_cell,
        losses=np.zeros(len(ObjType) - 1, dtype=np.int64),
        ore_team=np.zeros(len(teams)),
        rng=rng,
    )
    state.health[:] = state.table.max_health
    return state


class MiningWorld:
    """The paper's adversarial mining world (§5, §7), seeded and bit-deterministic.

    Args:
        config: scenario constants (``MiningConfig.small()`` / ``.large()``).
        teams: per team, agent counts by type name, e.g. Table 1's
            ``{"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}``.
        seed: seeds every random draw (layout, hit rolls, respawns, relocations).
    """

    def __init__(self, config: MiningConfig, teams: Sequence[Mapping[str, int]], seed: int) -> None:
        self.config = config
        self.teams = _validate_teams(teams)
        self.seed = int(seed)
        self._init_from(_initial_state(config, self.teams, self.seed))

    def _init_from(self, state: WorldState) -> None:
        self.state = state
        self._physics = _Physics(self.config, state.pos, state.vel, state.disabled)
        self._built_tick = state.tick
        self._base = self._state_dict()
        self._log: list[tuple[np.ndarray, ...]] = []
        self._frame: SensorFrame | None = None
        # Rows that never change (ids, type, team, max health): one read-only copy shared by
        # every frame instead of four copies per tick.
        self._static = {
            "ids": np.arange(state.n, dtype=np.int64),
            "type": state.type.copy(),
            "team": state.team.copy(),
            "max_health": state.table.max_health.copy(),
        }
        for a in self._static.values():
            a.flags.writeable = False
        self._cos_half_fov = cos_half_fov(state.table.fov_deg)
        self._trig = HeadingTrig(state.heading)
        self._pairs = PairRoom(16 * state.n)
        self._spotted = np.empty((state.n_teams, state.n - state.n_mining), dtype=bool)
        # Movement carried between ticks (WK.move_pre): last requests, clamped velocities, their
        # speeds and wrapped headings; NaN so that the first tick computes every row.
        self._action = np.empty(state.n, np.int64)  # this tick's actions, staged
        self._asked = np.full((state.n, 2), np.nan)
        self._clamped = np.full((state.n, 2), np.nan)
        self._speed = np.zeros(state.n)
        self._along = np.zeros(state.n)
        self._turn_rows = np.empty(state.n, np.int64)
        self._turned = np.empty((state.n, 2))
        self.pending = ActuatorFrame.zeros(state.n)
        """Staging frame that :class:`SimHardware` writes into; see :meth:`step_pending`."""

    # ---- layout ---------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of agent rows (mining agents and archers)."""
        return self.state.n

    @property
    def n_mining(self) -> int:
        """Rows ``0 .. n_mining - 1`` are mining agents; the rest are archers."""
        return self.state.n_mining

    @property
    def tick(self) -> int:
        """Ticks stepped so far."""
        return self.state.tick

    def rows_of_type(self, kind: int | str) -> np.ndarray:
        """Rows of agents of one type (code or lower-case name)."""
        code = type_code(kind) if isinstance(kind, str) else int(kind)
        return np.nonzero(self.state.type == code)[0]

    def team_rows(self, t: int) -> np.ndarray:
        """Rows of mining team t."""
        return np.nonzero(self.state.team == t)[0]

    def deposit_ids(self) -> np.ndarray:
        """World ids of the deposits."""
        return self.n + np.arange(len(self.state.dep_pos))

    # ---- hardware ---------------------------------------------------------------------------
    def sense(self) -> SensorFrame:
        """Readings and perception of every agent at the current tick (cached per tick)."""
        if self._frame is not None and self._frame.tick == self.tick:
            return self._frame
        s, st = self.state, self._static
        hx, hy = self._trig.update(s.heading)
        owner, obj, rel, dist, flags, ptype = self._pairs.perceive(
            (
                s.pos,
                s.dep_pos,
                hx,
                hy,
                s.table.vision_range,
                self._cos_half_fov,
                s.n_mining,
                s.team,
                s.n_teams,
                s.type,
                s.disabled,
                s.dep_mined,
                s.attached,
            ),
            self._spotted,  # unused here: the frame carries SPOTTED flags
        )
        self._frame = SensorFrame(  # positional, in field order (see slice_frame)
            s.tick,
            st["ids"],
            st["type"],
            st["team"],
            s.pos.copy(),
            s.heading.copy(),
            s.vel.copy(),
            s.health.copy(),
            st["max_health"],
            s.disabled.copy(),
            owner,
            ptype,
            obj,
            rel,
            dist,
            flags,
            {"attached": s.attached.copy(), "mining": s.mining.copy(), "ore": s.ore.copy()},
        )
        return self._frame

    def step(self, act: ActuatorFrame) -> None:
        """Apply one tick of commands for every row, step physics and rules; tick += 1."""
        s = self.state
        n = s.n
        if act.vel.shape != (n, 2) or len(act.action) != n or len(act.target) != n:
            raise ValueError(f"actuator frame must have {n} rows, got vel {act.vel.shape}")
        if s.tick % self.config.rebuild_every == 0 and self._built_tick != s.tick:
            self._physics.rebuild(s.pos, s.vel, s.disabled)
            self._built_tick = s.tick
            self._base = self._state_dict()
            self._log = []
        if _standard(act):
            # Fresh arrays for the replay log; the int64 actions only serve this tick's rules.
            vel, face = np.empty((n, 2)), np.empty(n)
            action8, target = np.empty(n, np.int8), np.empty(n, np.int64)
            action = self._action
            WK.stage_actuation(
                act.vel, act.face, act.action, act.target, vel, face, action, action8, target
            )
        else:  # other dtypes or layouts (a user's frame): convert, then the same
            vel = WK.sanitize(np.asarray(act.vel, dtype=np.float64))  # a copy
            face = np.array(act.face, dtype=np.float64)
            action = np.array(act.action, dtype=np.int64)
            target = np.array(act.target, dtype=np.int64)
            action8 = action.astype(np.int8)
        self._log.append((vel, face, action8, target))

        resolve_actions(s, action, target)
        self._move(vel, face)
        s.tick += 1
        self._frame = None

    def step_pending(self) -> None:
        """Step with :attr:`pending` (filled by SimHardware.write) and clear it."""
        self.step(self.pending)
        self.pending.clear()

    def _move(self, vel: np.ndarray, face: np.ndarray) -> None:
        s = self.state
        k = WK.move_pre(
            vel,
            s.table.max_speed,
            s.disabled,
            self._asked,
            self._clamped,
            self._speed,
            self._turn_rows,
            self._turned,
        )
        vel = self._clamped  # a buffer, rewritten next tick
        if k:
            # Headings along the clamped velocities that changed: numpy's arctan2 (libm's differs
            # in the last bit), on strided columns of a (k, 2) array as it always ran on (n, 2).
            t = self._turned[:k]
            WK.set_along(self._along, self._turn_rows, libm.arctan2(t[:, 1], t[:, 0]))
        self._physics.freeze(s.disabled)
        pos, vel = self._physics.step(s.pos, vel)
        # Disabled agents stay in place (paper §5) even when pushed by others.
        WK.move_post(
            pos,
            vel,
            s.heading,
            face,
            self._along,
            self._speed,
            s.disabled,
            s.frozen_pos,
            s.attached,
            s.dep_pos,
            s.config.attach_reach**2,
        )
        s.pos, s.vel = pos, vel

    # ---- score ----------------------------------------------------------------------------
    def score(self) -> dict[str, Any]:
        """Ore per team and total, losses per mining type, archer deaths."""
        s = self.state
        return {
            "ore": float(s.ore_team.sum()),
            "ore_per_team": [float(x) for x in s.ore_team],
            "losses": {type_name(c): int(s.losses[c]) for c in range(T_ARCHER)},
            "archer_deaths": int(s.losses[T_ARCHER]),
        }

    # ---- snapshot / restore ---------------------------------------------------------------
    def _state_dict(self) -> dict[str, Any]:
        s = self.state
        d: dict[str, Any] = {"tick": int(s.tick), "rng": s.rng.bit_generator.state}
        for name in STATE_ARRAYS:
            d[name] = np.array(getattr(s, name), copy=True)
        return d

    def snapshot(self) -> dict[str, Any]:
        """Plain data (numbers, lists, dicts, numpy arrays) from which :meth:`restore`
        continues bit-identically."""
        n = self.n
        log = self._log
        base = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._base.items()}
        return {
            "format": SNAPSHOT_FORMAT,
            "config": self.config.to_dict(),
            "teams": [dict(t) for t in self.teams],
            "seed": self.seed,
            "base": base,
            "log": {
                "vel": np.array([e[0] for e in log]).reshape(len(log), n, 2),
                "face": np.array([e[1] for e in log]).reshape(len(log), n),
                "action": np.array([e[2] for e in log], dtype=np.int8).reshape(len(log), n),
                "target": np.array([e[3] for e in log], dtype=np.int64).reshape(len(log), n),
            },
        }

    @classmethod
    def restore(cls, snapshot: Mapping[str, Any]) -> MiningWorld:
        """A world that continues exactly where the snapshotted one was."""
        if snapshot.get("format") != SNAPSHOT_FORMAT:
            raise ValueError(f"not a mining world snapshot (format {snapshot.get('format')!r})")
        config = MiningConfig.from_dict(snapshot["config"])
        teams = _validate_teams(snapshot["teams"])
        seed = int(snapshot["seed"])
        state = _initial_state(config, teams, seed)  # static layout (types, teams, grid)
        base = snapshot["base"]
        for name in STATE_ARRAYS:
            cur = getattr(state, name)
            val = np.array(base[name], dtype=cur.dtype, copy=True)
            if val.shape != cur.shape:
                raise ValueError(f"snapshot array {name!r} has shape {val.shape}, want {cur.shape}")
            setattr(state, name, val)
        state.tick = int(base["tick"])
        state.rng.bit_generator.state = dict(base["rng"])
        world = cls.__new__(cls)
        world.config, world.teams, world.seed = config, teams, seed
        world._init_from(state)
        log = snapshot["log"]
        for i in range(len(log["vel"])):
            world.step(
                ActuatorFrame(
                    vel=np.array(log["vel"][i], dtype=np.float64),
                    face=np.array(log["face"][i], dtype=np.float64),
                    action=np.array(log["action"][i], dtype=np.int64),
                    target=np.array(log["target"][i], dtype=np.int64),
                )
            )
        return world


def subset_frame(frame: SensorFrame, rows: np.ndarray) -> SensorFrame:
    """The readings of some rows (new row order = ``rows``), with their perception only."""
    rows = np.asarray(rows, dtype=np.int64)
    off = frame.percept_slices()
    run, elem = expand_runs(off[rows], off[rows + 1])
    return SensorFrame(
        tick=frame.tick,
        ids=frame.ids[rows],
        type=frame.type[rows],
        team=frame.team[rows],
        pos=frame.pos[rows],
        heading=frame.heading[rows],
        vel=frame.vel[rows],
        health=frame.health[rows],
        max_health=frame.max_health[rows],
        disabled=frame.disabled[rows],
        p_owner=run.astype(np.int64),
        p_type=frame.p_type[elem],
        p_id=frame.p_id[elem],
        p_rel=frame.p_rel[elem],
        p_dist=frame.p_dist[elem],
        p_flags=frame.p_flags[elem],
        extra={name: col[rows] for name, col in frame.extra.items()},
    )


def slice_frame(frame: SensorFrame, a: int, b: int) -> SensorFrame:
    """Rows ``a .. b-1`` as views (cheap; for contiguous row blocks such as 'all archers')."""
    po = frame.p_owner
    lo = po.searchsorted(a) if a > 0 else 0
    hi = po.searchsorted(b) if b < len(frame.ids) else len(po)
    # Positional, in SensorFrame's field order: batch runners slice every frame a few times a
    # tick, and matching keywords was most of the constructor's work (tests compare the
    # fields with subset_frame).
    return SensorFrame(
        frame.tick,
        frame.ids[a:b],
        frame.type[a:b],
        frame.team[a:b],
        frame.pos[a:b],
        frame.heading[a:b],
        frame.vel[a:b],
        frame.health[a:b],
        frame.max_health[a:b],
        frame.disabled[a:b],
        po[lo:hi] - a if a else po[lo:hi],
        frame.p_type[lo:hi],
        frame.p_id[lo:hi],
        frame.p_rel[lo:hi],
        frame.p_dist[lo:hi],
        frame.p_flags[lo:hi],
        {name: col[a:b] for name, col in frame.extra.items()},
    )


def slice_actuators(act: ActuatorFrame, a: int, b: int) -> ActuatorFrame:
    """Rows ``a .. b-1`` as views: writes go through to ``act``."""
    return ActuatorFrame(
        vel=act.vel[a:b], face=act.face[a:b], action=act.action[a:b], target=act.target[a:b]
    )


class SimHardware:
    """:class:`swarm_agent.hardware.Hardware` for some rows of a :class:`MiningWorld`.

    ``read`` returns the world's current frame restricted to these rows (it never blocks: the
    simulator always has a frame). ``write`` stages commands into ``world.pending``; whoever
    drives the clock calls ``world.step_pending()``. Commands for a tick other than the
    world's current one are dropped and counted in :attr:`dropped` (latest-wins).
    """

    def __init__(self, world: MiningWorld, rows: Sequence[int] | np.ndarray) -> None:
        r = np.asarray(rows, dtype=np.int64)
        if r.ndim != 1 or (len(r) and (r.min() < 0 or r.max() >= world.n)):
            raise ValueError(f"rows must be agent rows in [0, {world.n})")
        if len(np.unique(r)) != len(r):
            raise ValueError("rows must be distinct")
        self.world = world
        self.rows = r
        self.dropped = 0

    def robot_ids(self) -> list[int]:
        """World ids of the robots, in row order."""
        return [int(i) for i in self.world.sense().ids[self.rows]]

    def read(self, timeout: float) -> SensorFrame | None:
        """The current frame of these robots."""
        return subset_frame(self.world.sense(), self.rows)

    def write(self, tick: int, act: ActuatorFrame) -> None:
        """Stage the commands for ``tick`` (dropped unless it is the world's current tick)."""
        if tick != self.world.tick:
            self.dropped += 1
            return
        p = self.world.pending
        p.vel[self.rows] = act.vel
        p.face[self.rows] = act.face
        p.action[self.rows] = act.action
        p.target[self.rows] = act.target

    clocked = False  # read never waits: whoever drives the world's clock paces the ticks

    def robots(self) -> list[Robot]:
        """The robots of these rows: ``<type>-<k>`` ids as the sim bridge names them."""
        frame = self.world.sense()
        codes = frame.type.tolist()
        seen: dict[int, int] = {}
        names = []
        for c in codes:
            names.append(f"{type_name(c)}-{seen.get(c, 0)}")
            seen[c] = seen.get(c, 0) + 1
        return [Robot(names[r], type_name(codes[r]), int(frame.ids[r])) for r in self.rows]

    def attributes(self) -> dict[str, np.ndarray]:
        """Per-robot RobotContext attributes from the world's configuration."""
        cfg = self.world.config
        codes = self.world.sense().type[self.rows]
        return {
            "speed": np.array([cfg.specs[c].max_speed for c in codes], dtype=np.float64),
            "attack_range": np.array([cfg.specs[c].attack_range for c in codes], dtype=np.float64),
            "reach": np.full(len(codes), float(cfg.attach_reach)),
            "shield_radius": np.full(len(codes), float(cfg.shield_radius)),
        }

    def world_size(self) -> tuple[float, float]:
        """(width, height) of the map."""
        size = float(self.world.config.map_size)
        return (size, size)

    def known_ids(self) -> dict[str, int]:
        """Agent id -> world id of every mining robot of the world."""
        every = SimHardware(self.world, np.arange(self.world.n_mining))
        return {r.id: r.wid for r in every.robots()}

    def close(self) -> None:
        """Stop these robots (zero their staged commands)."""
        p = self.world.pending
        p.vel[self.rows] = 0.0
        p.face[self.rows] = np.nan
        p.action[self.rows] = 0
        p.target[self.rows] = -1
