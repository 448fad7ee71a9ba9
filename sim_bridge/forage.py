"""A small numpy forage world: foragers carry food from the field to home.

It is the smallest world that exercises everything HiTAB needs: a parameterized behavior
(``GoTo(A)`` trained once, used with ``A = ClosestFood`` and ``A = Home``), atomic actions
(``PickUp``, ``Drop``), flags and a two-level HFA. The world also has *scouts*, a second agent
type that can see food far away and mark it, used by the controller demo (two types under one
controller).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from swarm_agent.context import BatchContext
from swarm_agent.domains.robot_context import select_among
from swarm_agent.learning.model import FeatureKind
from swarm_agent.plugins import Domain
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetValues
from swarm_agent.targets.hierarchy_ids import IdHierResolver

__all__ = ["DOMAIN", "FORAGE", "ForageConfig", "ForageWorld"]

FORAGE = Registry("forage")

FORAGER, SCOUT = 0, 1


@dataclass(frozen=True, slots=True)
class ForageConfig:
    """Constants of the forage world."""

    size: float = 40.0  # side of the square field, units
    n_food: int = 6  # food items on the field at any time (a picked item reappears elsewhere)
    speed: float = 1.0  # max speed, units per tick
    reach: float = 1.5  # pick-up distance
    home_radius: float = 2.0  # drop succeeds inside this radius around home
    scout_vision: float = 60.0  # scouts see food this far (the whole field)
    forager_vision: float = 60.0  # foragers see food this far (the controller demo shortens it)


class ForageWorld(BatchContext):
    """The world and the batch context of its agents at once (agents are rows)."""

    def __init__(
        self,
        n_foragers: int,
        *,
        seed: int,
        n_scouts: int = 0,
        config: ForageConfig | None = None,
    ) -> None:
        n = n_foragers + n_scouts
        super().__init__(n, seed=seed)
        self.cfg = config or ForageConfig()
        self.rng = np.random.default_rng(seed)
        half = self.cfg.size / 2
        self.kind = np.array([FORAGER] * n_foragers + [SCOUT] * n_scouts)
        self.pos = self.rng.uniform(-half * 0.8, half * 0.8, size=(n, 2))
        self.home = np.zeros(2)
        self.food = self.rng.uniform(-half, half, size=(self.cfg.n_food, 2))
        self.marked = np.zeros(self.cfg.n_food, dtype=bool)  # food a scout has marked
        self.carrying = np.zeros(n, dtype=bool)
        self.vel = np.zeros((n, 2))
        self.want_pick = np.zeros(n, dtype=bool)
        self.want_drop = np.zeros(n, dtype=bool)
        self.want_mark = np.zeros(n, dtype=bool)
        self.delivered = 0
        self.delivered_by = np.zeros(n, dtype=np.int64)
        self.wander_dir = np.zeros(n)
        #: hierarchy-context targets, installed when the world runs under controllers
        self.hier: IdHierResolver | None = None

    def resolve_hier(self, idx: np.ndarray, level: int, subpath: str, select: str) -> TargetValues:
        if self.hier is None:
            return TargetValues.empty(len(idx))
        lists = self.hier(self, idx, level, subpath)  # rows of the named agents, per asker
        lens = np.array([len(x) for x in lists], dtype=np.int64)
        rows = np.concatenate(lists) if lens.sum() else np.zeros(0, dtype=np.int64)
        seg = np.repeat(np.arange(len(idx)), lens)
        keep = rows != idx[seg]  # an agent is never its own target
        rows, seg = rows[keep], seg[keep]
        return select_among(rows, seg, self.pos[rows], self.pos[idx], select)

    # -- world dynamics -----------------------------------------------------------------------
    def positions(self, idx: np.ndarray) -> np.ndarray:
        return self.pos[idx]

    def step_world(self) -> None:
        """Apply this tick's commands, then clear them."""
        c = self.cfg
        sp = np.linalg.norm(self.vel, axis=1, keepdims=True)
        scale = np.where(sp > c.speed, c.speed / np.maximum(sp, 1e-12), 1.0)
        self.pos = np.clip(self.pos + self.vel * scale, -c.size / 2, c.size / 2)
        # pick-ups in agent order (deterministic): each item goes to the first asker in reach
        for i in np.flatnonzero(self.want_pick & ~self.carrying):
            d = np.linalg.norm(self.food - self.pos[i], axis=1)
            j = int(np.argmin(d))
            if d[j] <= c.reach:
                self.carrying[i] = True
                self.food[j] = self.rng.uniform(-c.size / 2, c.size / 2, size=2)
                self.marked[j] = False
        home_d = np.linalg.norm(self.pos - self.home, axis=1)
        ok = self.want_drop & self.carrying & (home_d <= c.home_radius)
        self.carrying[ok] = False
        self.delivered += int(ok.sum())
        self.delivered_by[ok] += 1
        for i in np.flatnonzero(self.want_mark):
            d = np.linalg.norm(self.food - self.pos[i], axis=1)
            self.marked[np.argmin(d)] = True
        self.vel[:] = 0.0
        self.want_pick[:] = False
        self.want_drop[:] = False
        self.want_mark[:] = False
        self.tick += 1

    def closest_food(
        self, idx: np.ndarray, *, marked_only: bool = False, unmarked_only: bool = False
    ) -> TargetValues:
        """The closest visible food item of each agent (marked food is known to everyone)."""
        d = np.linalg.norm(self.pos[idx, None, :] - self.food[None, :, :], axis=2)
        vision = np.where(self.kind[idx] == SCOUT, self.cfg.scout_vision, self.cfg.forager_vision)
        visible = d <= vision[:, None]
        if marked_only:
            visible = np.broadcast_to(self.marked[None, :], d.shape)
        elif unmarked_only:
            visible = visible & ~self.marked[None, :]
        d = np.where(visible, d, np.inf)
        j = np.argmin(d, axis=1)
        valid = np.isfinite(d[np.arange(len(idx)), j])
        pos = np.where(valid[:, None], self.food[j], np.nan)
        return TargetValues(pos, np.where(valid, j, -1).astype(np.int64), valid)


def _vec_to(ctx: ForageWorld, idx: np.ndarray, t: TargetValues) -> np.ndarray:
    return np.where(t.valid[:, None], t.pos - ctx.pos[idx], 0.0)


# -- targets ----------------------------------------------------------------------------------
@FORAGE.target("ClosestFood")
def _closest_food(ctx: ForageWorld, idx: np.ndarray) -> TargetValues:
    """The closest food item the agent can see."""
    return ctx.closest_food(idx)


@FORAGE.target("ClosestMarkedFood")
def _closest_marked(ctx: ForageWorld, idx: np.ndarray) -> TargetValues:
    """The closest food item a scout has marked (known to the whole team)."""
    return ctx.closest_food(idx, marked_only=True)


@FORAGE.target("ClosestUnmarkedFood")
def _closest_unmarked(ctx: ForageWorld, idx: np.ndarray) -> TargetValues:
    """The closest visible food item nobody has marked yet."""
    return ctx.closest_food(idx, unmarked_only=True)


@FORAGE.target("Home")
def _home(ctx: ForageWorld, idx: np.ndarray) -> TargetValues:
    """The home base."""
    k = len(idx)
    return TargetValues(np.tile(ctx.home, (k, 1)), np.full(k, -2), np.ones(k, dtype=bool))


# -- behaviors --------------------------------------------------------------------------------
@FORAGE.behavior("MoveToward", params=("target",))
def _move_toward(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Move straight toward the target at full speed (stand still if there is none)."""
    ctx.vel[idx] = _vec_to(ctx, idx, targets["target"])


@FORAGE.behavior("Wander")
def _wander(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Walk in a random direction that changes every 20 ticks."""
    change = (ctx.tick % 20) == 0
    if change:
        ctx.wander_dir[idx] = ctx.uniform(idx, 7) * 2 * np.pi
    a = ctx.wander_dir[idx]
    ctx.vel[idx] = np.column_stack((np.cos(a), np.sin(a))) * ctx.cfg.speed


@FORAGE.behavior("Stop")
def _stop(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Stand still."""
    ctx.vel[idx] = 0.0


@FORAGE.behavior("PickUp")
def _pick(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Try to pick up the closest food item in reach."""
    ctx.want_pick[idx] = True


@FORAGE.behavior("Drop")
def _drop(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Drop what the agent carries (counts as delivered at home)."""
    ctx.want_drop[idx] = True


@FORAGE.behavior("Mark")
def _mark(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> None:
    """Mark the closest food item so the whole team knows where it is (scouts)."""
    ctx.want_mark[idx] = True


# -- features ---------------------------------------------------------------------------------
@FORAGE.feature("DistanceTo", kind=FeatureKind.CONTINUOUS, params=("target",))
def _distance(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """Distance to the target (1000 when there is none)."""
    t = targets["target"]
    d = np.linalg.norm(np.nan_to_num(t.pos - ctx.pos[idx], nan=0.0), axis=1)
    return np.where(t.valid, d, 1000.0)


@FORAGE.feature("Carrying", kind=FeatureKind.CATEGORICAL)
def _carrying(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """1 if the agent carries food."""
    return ctx.carrying[idx].astype(np.float64)


@FORAGE.feature("Sees", kind=FeatureKind.CATEGORICAL, params=("target",))
def _sees(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """1 if the target exists for the agent now."""
    return targets["target"].valid.astype(np.float64)


@FORAGE.feature("MarkedFood", kind=FeatureKind.CONTINUOUS)
def _marked(ctx: ForageWorld, idx: np.ndarray, targets: Mapping[str, TargetValues]) -> np.ndarray:
    """How many food items are marked now (team knowledge)."""
    return np.full(len(idx), float(ctx.marked.sum()))


#: The forage domain as a plugin (entry point ``forage`` of ``hitab_swarm.domains``). Its
#: behaviors run inside :class:`ForageWorld` (a batch world), not on robots' sensor frames.
DOMAIN = Domain(
    name="forage",
    registry=FORAGE,
    percepts=("forager", "scout", "food", "home"),
    actions=("none", "pick_up", "drop", "mark"),
    agent_types=("forager", "scout"),
    context="world",
    doc="the smallest HiTAB world: foragers carry food home, scouts mark it (swarm demo forage)",
)
