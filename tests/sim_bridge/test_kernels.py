"""The world's kernels against plain per-agent Python references, on random situations and
on edge cases (exactly at vision range, on the edge of the field of view, disabled agents,
no agents at all). Floats must agree bit for bit: the references do the same IEEE operations.

Every test here runs twice, on the compiled path and on the Python path (the kernels' own
code run by the interpreter), switched explicitly by the ``kernel_path`` fixture (conftest).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.mining import codes
from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.perception import HeadingTrig, PairRoom, cos_half_fov, perceive
from sim_bridge.mining.policies import AttackMined, RandomPolicy
from sim_bridge.mining.rules import STATE_ARRAYS, WorldState, resolve_actions
from sim_bridge.mining.world import MiningWorld, slice_frame
from swarm_agent import accel, libm
from swarm_agent.domains.mining_types import Action, ObjType, PerceptFlag
from swarm_agent.hardware import ActuatorFrame

F = PerceptFlag
SEEDS = st.integers(0, 2**32 - 1)
pytestmark = pytest.mark.usefixtures("kernel_path")  # every test on both paths (conftest)
WK = accel.KernelSet("sim_bridge.mining.world_kernels", prefer_compiled=True)


def test_the_path_is_the_one_asked_for(kernel_path):
    from sim_bridge.mining.perception import PK

    assert PK.is_compiled is kernel_path
    assert hasattr(PK.perceive, "py_func") is kernel_path
    fn = WK.move_post.py_func if kernel_path else WK.move_post.__wrapped__
    sq = fn.__globals__["_sq"]  # imported from rules_kernels: on the same path
    assert hasattr(sq, "py_func") is kernel_path


def test_kernel_codes_mirror_the_enums():
    assert [codes.T_INFANTRY, codes.T_SHIELD, codes.T_EXCAVATOR, codes.T_SPOTTER] == [
        ObjType.INFANTRY,
        ObjType.SHIELD,
        ObjType.EXCAVATOR,
        ObjType.SPOTTER,
    ]
    assert [codes.T_SEEKER, codes.T_ARCHER, codes.T_ORE] == [
        ObjType.SEEKER,
        ObjType.ARCHER,
        ObjType.ORE,
    ]
    assert [codes.A_NONE, codes.A_ATTACK, codes.A_SHIELD, codes.A_ATTACH] == [
        Action.NONE,
        Action.ATTACK,
        Action.SHIELD,
        Action.ATTACH,
    ]
    assert [codes.A_MINE, codes.A_DETACH] == [Action.MINE, Action.DETACH]
    assert [codes.F_MINED, codes.F_ATTACHED, codes.F_DISABLED] == [
        F.MINED,
        F.ATTACHED,
        F.DISABLED,
    ]
    assert [codes.F_SPOTTED, codes.F_FRIEND] == [F.SPOTTED, F.FRIEND]


# ---- perception ----------------------------------------------------------------------------
@dataclasses.dataclass
class Scene:
    pos: np.ndarray
    dep_pos: np.ndarray
    heading: np.ndarray
    vrange: np.ndarray
    fov: np.ndarray
    n_mining: int
    type: np.ndarray
    team: np.ndarray
    n_teams: int
    disabled: np.ndarray
    attached: np.ndarray
    dep_mined: np.ndarray

    def perceive(self):
        return perceive(
            pos=self.pos,
            dep_pos=self.dep_pos,
            heading_cos=np.cos(self.heading),
            heading_sin=np.sin(self.heading),
            vrange=self.vrange,
            cos_half_fov=cos_half_fov(self.fov),
            n_mining=self.n_mining,
            type=self.type,
            team=self.team,
            n_teams=self.n_teams,
            disabled=self.disabled,
            attached=self.attached,
            dep_mined=self.dep_mined,
        )


def random_scene(seed: int) -> Scene:
    """Up to 40 agents and 4 deposits in a small box, some on cell borders or stacked."""
    rng = np.random.default_rng(seed)
    n_mining, n_arch, n_dep = rng.integers(0, 25), rng.integers(0, 20), rng.integers(0, 5)
    n = n_mining + n_arch
    n_teams = int(rng.integers(1, 4))
    size = rng.choice([60.0, 200.0, 500.0])
    pts = rng.uniform(-5.0, size, (n + n_dep, 2))
    snap = rng.random(n + n_dep) < 0.2  # on a 40-unit cell border
    pts[snap] = np.round(pts[snap] / 40.0) * 40.0
    if n + n_dep > 1:
        pts[rng.integers(0, n + n_dep)] = pts[0]  # two objects at one point
    mining_types = rng.integers(0, int(ObjType.ARCHER), n_mining)
    kinds = np.concatenate([mining_types, np.full(n_arch, int(ObjType.ARCHER))])
    fov = rng.choice([90.0, 180.0, 360.0], n)
    return Scene(
        pos=pts[:n].copy(),
        dep_pos=pts[n:].copy(),
        heading=rng.uniform(-np.pi, np.pi, n),
        vrange=rng.choice([0.0, 40.0, 150.0, 250.0], n),
        fov=fov,
        n_mining=int(n_mining),
        type=kinds.astype(np.int64),
        team=np.concatenate([rng.integers(0, n_teams, n_mining), np.full(n_arch, -1)]),
        n_teams=n_teams,
        disabled=rng.random(n) < 0.3,
        attached=np.where(rng.random(n) < 0.3, n + rng.integers(0, max(n_dep, 1), n), -1)
        if n_dep
        else np.full(n, -1),
        dep_mined=rng.random(n_dep) < 0.5,
    )


def reference_percepts(sc: Scene) -> dict[tuple[int, int], tuple[float, float, float, int, int]]:
    """(owner, obj) -> (dx, dy, dist, flags, type), by looping over every pair."""
    n, nm = len(sc.pos), sc.n_mining
    objs = np.concatenate([sc.pos, sc.dep_pos])
    hx, hy = np.cos(sc.heading), np.sin(sc.heading)
    ch = cos_half_fov(sc.fov)
    pairs = {}
    for i in range(n):
        for j in range(len(objs)):
            if j == i or (i >= nm and nm <= j < n):
                continue
            dx = float(objs[j, 0] - objs[i, 0])
            dy = float(objs[j, 1] - objs[i, 1])
            d2 = dx * dx + dy * dy
            if d2 > sc.vrange[i] * sc.vrange[i]:
                continue
            dist = math.sqrt(d2)
            if sc.fov[i] < 360.0 and not dx * hx[i] + dy * hy[i] >= ch[i] * dist:
                continue
            pairs[i, j] = (dx, dy, dist)
    spotted = set()
    for i, j in pairs:
        if sc.type[i] == ObjType.SPOTTER and not sc.disabled[i] and nm <= j < n:
            spotted.add((int(sc.team[i]), j))
    out = {}
    for (i, j), geom in pairs.items():
        f = 0
        if j < n:
            f |= F.DISABLED if sc.disabled[j] else 0
            f |= F.FRIEND if i < nm and j < nm else 0
            f |= F.SPOTTED if i < nm and (int(sc.team[i]), j) in spotted else 0
            kind = int(sc.type[j])
        else:
            f |= F.MINED if sc.dep_mined[j - n] else 0
            f |= F.ATTACHED if np.any(sc.attached == j) else 0
            kind = int(ObjType.ORE)
        out[i, j] = (*geom, int(f), kind)
    return out


def assert_matches_reference(sc: Scene) -> None:
    p = sc.perceive()
    got = {
        (int(o), int(j)): (float(r[0]), float(r[1]), float(d), int(f), int(t))
        for o, j, r, d, f, t in zip(p.owner, p.obj, p.rel, p.dist, p.flags, p.type)
    }
    assert len(got) == len(p.owner)  # no pair twice
    assert got == reference_percepts(sc)
    assert np.all(np.diff(p.owner) >= 0)
    # Within an owner: archers in ascending id, mining agents in (40-unit column, y) order.
    nm = sc.n_mining
    objs = np.concatenate([sc.pos, sc.dep_pos])
    key = np.floor(objs[:, 0] / 40.0) * 1e5 + objs[:, 1]
    for o in np.unique(p.owner):
        seen = p.obj[p.owner == o]
        if o >= nm:
            assert np.all(np.diff(seen) > 0)
        else:
            assert np.all(np.diff(key[seen]) >= 0)
    spotted = {(int(t), nm + int(a)) for t, a in zip(*np.nonzero(p.spotted))}
    want = {
        (int(sc.team[i]), j)
        for (i, j) in got
        if sc.type[i] == ObjType.SPOTTER and not sc.disabled[i] and nm <= j < len(sc.pos)
    }
    assert spotted == want


@settings(max_examples=150, deadline=None)
@given(SEEDS)
def test_perception_matches_all_pairs_reference(seed):
    assert_matches_reference(random_scene(seed))


@settings(max_examples=30, deadline=None)
@given(SEEDS)
def test_pair_room_too_small_runs_again_with_room(seed):
    """Pairs outgrowing the room are found again into bigger arrays: same observations, and
    the room grows to hold them next time."""
    sc = random_scene(seed)
    want = sc.perceive()
    room = PairRoom(0)
    args = (
        sc.pos,
        sc.dep_pos,
        np.cos(sc.heading),
        np.sin(sc.heading),
        sc.vrange,
        cos_half_fov(sc.fov),
        sc.n_mining,
        sc.team,
        sc.n_teams,
        sc.type,
        sc.disabled,
        sc.dep_mined,
        sc.attached,
    )
    for _ in range(2):  # the second call fits at once
        spotted = np.zeros_like(want.spotted)
        got = room.perceive(args, spotted)
        for g, w in zip(got, (want.owner, want.obj, want.rel, want.dist, want.flags, want.type)):
            assert np.array_equal(g, w) and g.dtype == w.dtype
        assert np.array_equal(spotted, want.spotted)
        assert room.room >= len(want.owner)


def edge_scene(**changes) -> Scene:
    """Observer 0 (infantry, 150 vision, 180° facing +x) and a few objects; archer last."""
    pos = np.array([[300.0, 300.0], [390.0, 420.0], [300.0, 450.0], [300.0, 300.0 - 150.0]])
    base = dict(
        pos=pos,
        dep_pos=np.array([[450.0, 300.0], [450.0 + 1e-9, 300.0]]),
        heading=np.zeros(4),
        vrange=np.full(4, 150.0),
        fov=np.full(4, 180.0),
        n_mining=3,
        type=np.array([0, 3, 1, int(ObjType.ARCHER)]),
        team=np.array([0, 0, 0, -1]),
        n_teams=1,
        disabled=np.zeros(4, dtype=bool),
        attached=np.full(4, -1),
        dep_mined=np.zeros(2, dtype=bool),
    )
    return Scene(**(base | changes))


def test_edge_cases_exact_range_fov_edge_and_disabled():
    sc = edge_scene()
    assert_matches_reference(sc)
    seen = set(zip(*(a.tolist() for a in (sc.perceive().owner, sc.perceive().obj))))
    assert (0, 1) in seen  # (90, 120) away: exactly 150
    assert (0, 4) in seen and (0, 5) not in seen  # deposit at exactly 150 vs 1e-9 beyond
    assert (0, 2) not in seen  # straight up: on the FOV edge, cos(90°) > 0 by rounding
    sc = edge_scene(heading=np.array([np.pi / 2, 0.0, 0.0, 0.0]), fov=np.full(4, 360.0))
    assert_matches_reference(sc)
    sc = edge_scene(
        disabled=np.array([False, True, True, False]), attached=np.array([4, -1, -1, 4])
    )
    assert_matches_reference(sc)
    p = sc.perceive()
    assert not p.spotted.any()  # the only spotter is disabled


def test_no_agents_or_no_archers_or_only_archers():
    sc = edge_scene()
    empty = dataclasses.replace(
        sc,
        pos=np.zeros((0, 2)),
        heading=np.zeros(0),
        vrange=np.zeros(0),
        fov=np.zeros(0),
        n_mining=0,
        type=np.zeros(0, dtype=np.int64),
        team=np.zeros(0, dtype=np.int64),
        disabled=np.zeros(0, dtype=bool),
        attached=np.zeros(0, dtype=np.int64),
    )
    p = empty.perceive()
    assert len(p.owner) == 0 and p.rel.shape == (0, 2) and p.spotted.shape == (1, 0)
    nothing = dataclasses.replace(empty, dep_pos=np.zeros((0, 2)), dep_mined=np.zeros(0, bool))
    assert_matches_reference(nothing)
    assert len(nothing.perceive().owner) == 0
    archers = dataclasses.replace(sc, n_mining=0, type=np.full(4, int(ObjType.ARCHER)))
    archers.team = np.full(4, -1)
    assert_matches_reference(archers)
    assert len(archers.perceive().owner) and np.all(archers.perceive().obj >= 4)  # deposits
    miners = dataclasses.replace(sc, n_mining=4, type=np.array([0, 3, 1, 2]))
    miners.team = np.zeros(4, dtype=np.int64)
    assert_matches_reference(miners)


def test_heading_trig_recomputes_changed_rows_only():
    rng = np.random.default_rng(1)
    h = rng.uniform(-np.pi, np.pi, 50)
    trig = HeadingTrig(h)
    for _ in range(5):
        h[rng.integers(0, 50, 5)] = rng.uniform(-np.pi, np.pi, 5)
        h[3] = np.nan
        c, s = trig.update(h)
        assert np.array_equal(c, np.cos(h), equal_nan=True)
        assert np.array_equal(s, np.sin(h), equal_nan=True)


# ---- rules ---------------------------------------------------------------------------------
TEAM = {"infantry": 3, "shield": 2, "excavator": 2, "spotter": 2, "seeker": 1}


def random_state(seed: int) -> tuple[WorldState, np.ndarray, np.ndarray]:
    """A crowded corner around deposit 0: attacks, shields, splash, mining and depletion."""
    rng = np.random.default_rng(seed)
    cfg = dataclasses.replace(MiningConfig.small(), n_archers=int(rng.integers(0, 10)))
    w = MiningWorld(cfg, [TEAM, TEAM], seed % 1000)
    s = w.state
    n, n_dep = s.n, len(s.dep_pos)
    s.tick = int(rng.integers(0, 50))
    s.pos[:] = s.dep_pos[0] + rng.uniform(-40.0, 40.0, (n, 2))
    s.health[:] = np.where(rng.random(n) < 0.2, rng.uniform(-5.0, 12.0, n), s.health)
    s.disabled[: s.n_mining] = rng.random(s.n_mining) < 0.2
    s.disabled_until[:] = s.tick + rng.integers(-3, 3, n)
    s.next_attack[:] = s.tick + rng.integers(-3, 3, n)
    s.attached[: s.n_mining] = np.where(rng.random(s.n_mining) < 0.5, n, -1)
    s.dep_ore[0] = rng.choice([0.5, 1.0, 3.0, 500.0])
    action = rng.integers(0, len(Action), n)
    near = rng.integers(0, n, n)
    target = np.where(rng.random(n) < 0.8, near, rng.integers(-1, n + n_dep, n))
    target = np.where(action == Action.ATTACH, n + rng.integers(0, 2, n), target)
    return s, action, target


def reference_rules(s: WorldState, action: np.ndarray, target: np.ndarray) -> None:
    """The rules of one tick, one agent at a time (docs/mining.md, "Rules")."""
    tb, cfg, n, nm, n_dep = s.table, s.config, s.n, s.n_mining, len(s.dep_pos)

    def d2(a, b):
        dx, dy = float(a[0] - b[0]), float(a[1] - b[1])
        return dx * dx + dy * dy

    for i in range(n):
        if s.disabled[i] and s.disabled_until[i] <= s.tick:
            s.disabled[i], s.health[i] = False, tb.max_health[i]
    alive = ~s.disabled
    s.mining[:], s.dep_mined[:] = False, False
    shielded = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(alive):
        a, t = action[i], target[i]
        if a == Action.DETACH:
            s.attached[i] = -1
        if a == Action.ATTACH and tb.can_attach[i] and n <= t < n + n_dep:
            if math.sqrt(d2(s.pos[i], s.dep_pos[t - n])) <= cfg.attach_reach:
                s.attached[i] = t
        if a == Action.SHIELD and tb.can_shield[i] and 0 <= t < nm and t != i:
            if math.sqrt(d2(s.pos[i], s.pos[t])) <= cfg.shield_radius:
                shielded[t] = True
    attacks = []
    for i in np.flatnonzero(alive):
        t = target[i]
        if action[i] != Action.ATTACK or tb.attack_damage[i] <= 0 or not 0 <= t < n:
            continue
        if s.next_attack[i] > s.tick or not tb.attackable[t] or s.disabled[t]:
            continue
        if (i >= nm) == (t >= nm) or math.sqrt(d2(s.pos[i], s.pos[t])) > tb.attack_range[i]:
            continue
        s.next_attack[i] = s.tick + tb.attack_cooldown[i]
        p = tb.attack_accuracy[i]
        for sp in range(nm):
            if s.type[i] != ObjType.INFANTRY or s.type[sp] != ObjType.SPOTTER:
                continue
            if s.disabled[sp] or s.team[sp] != s.team[i]:
                continue
            if d2(s.pos[i], s.pos[sp]) <= cfg.spotter_assoc_radius**2:
                if d2(s.pos[t], s.pos[sp]) <= tb.vision_range[sp] ** 2:
                    p = cfg.spotted_accuracy
        attacks.append((i, t, p))
    if attacks:
        u = s.rng.random(len(attacks))
        hits = [(i, t) for (i, t, p), x in zip(attacks, u) if x < p]
        damage = np.zeros(n)
        for i, t in hits:
            damage[t] += 0.0 if shielded[t] else tb.attack_damage[i]
        for sp in np.flatnonzero(alive):
            if s.type[sp] in (ObjType.SHIELD, ObjType.SPOTTER):
                r2 = cfg.splash_radius**2
                near = [tb.attack_damage[i] for i, t in hits if d2(s.pos[t], s.pos[sp]) <= r2]
                damage[sp] += cfg.splash_fraction * sum(near, 0.0)
        s.health -= damage
    respawn = []
    for i in range(n):
        if s.health[i] <= 0.0 and not s.disabled[i]:
            s.losses[s.type[i]] += 1
            if i < nm:
                s.health[i], s.disabled[i] = 0.0, True
                s.disabled_until[i] = s.tick + tb.disable_ticks[i]
                s.frozen_pos[i], s.vel[i] = s.pos[i], 0.0
            else:
                respawn.append(i)
    if respawn:
        pick = s.rng.integers(0, len(s.spawn_cell), size=len(respawn))
        for i, k in zip(respawn, pick):
            s.pos[i], s.vel[i] = s.grid[s.spawn_cell[k]], 0.0
            s.health[i], s.attached[i] = tb.max_health[i], -1
    rows = [
        i
        for i in range(n)
        if action[i] == Action.MINE and not s.disabled[i] and tb.can_mine[i] and s.attached[i] >= 0
    ]
    rows = [i for i in rows if s.dep_ore[s.attached[i] - n] > 0]
    if not rows:
        return
    demand = np.zeros(n_dep)
    for i in rows:
        demand[s.attached[i] - n] += 1
    demand *= cfg.mine_rate
    for i in rows:
        d = s.attached[i] - n
        left = s.dep_ore[d]
        got = cfg.mine_rate * (left / demand[d] if demand[d] > left else 1.0)
        s.ore[i] += got
        s.ore_team[s.team[i]] += got
        s.mining[i], s.dep_mined[d] = True, True
    for d in range(n_dep):
        left = s.dep_ore[d]
        s.dep_ore[d] = 0.0 if demand[d] >= left else left - demand[d]
    for d in range(n_dep):
        if s.dep_ore[d] <= 0.0:
            free = np.setdiff1d(np.arange(len(s.grid)), np.concatenate([s.dep_cell, s.spawn_cell]))
            s.dep_cell[d] = int(s.rng.choice(free))
            s.dep_pos[d], s.dep_ore[d] = s.grid[s.dep_cell[d]], cfg.deposit_ore
            s.attached[s.attached == d + n] = -1


@settings(max_examples=120, deadline=None)
@given(SEEDS)
def test_rules_match_per_agent_reference(seed):
    s, action, target = random_state(seed)
    ref = copy.deepcopy(s)
    resolve_actions(s, action, target)
    reference_rules(ref, action, target)
    for name in STATE_ARRAYS:
        assert np.array_equal(getattr(s, name), getattr(ref, name)), name
    assert s.rng.bit_generator.state == ref.rng.bit_generator.state


def test_rules_random_situations_exercise_every_rule():
    """The random situations above really cover combat, splash, disabling and depletion."""
    seen = {"hit": 0, "splash": 0, "disabled": 0, "respawn": 0, "mined": 0, "moved": 0}
    for seed in range(60):
        s, action, target = random_state(seed)
        before = copy.deepcopy(s)
        resolve_actions(s, action, target)
        hurt = (s.health < before.health) & ~before.disabled
        kinds = s.type
        seen["hit"] += int(np.any(hurt & (kinds != ObjType.SHIELD) & (kinds != ObjType.SPOTTER)))
        seen["splash"] += int(
            np.any(hurt & ((kinds == ObjType.SHIELD) | (kinds == ObjType.SPOTTER)))
        )
        seen["disabled"] += int(np.any(s.disabled & ~before.disabled))
        seen["respawn"] += int(s.losses[ObjType.ARCHER] > before.losses[ObjType.ARCHER])
        seen["mined"] += int(s.mining.any())
        seen["moved"] += int(np.any(s.dep_cell != before.dep_cell))
    assert all(v > 0 for v in seen.values()), seen


# ---- movement and policies -----------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(SEEDS)
def test_move_kernels_match_numpy(seed):
    """Clamping, speeds and headings over a few ticks: rows that keep their request keep their
    speed and heading from the last tick, and still equal numpy's values computed afresh."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 30))
    vmax = rng.choice([0.75, 1.0], n)
    asked, out = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
    speed, along = np.zeros(n), np.zeros(n)
    rows, turned = np.empty(n, np.int64), np.empty((n, 2))
    vel = rng.normal(0.0, 2.0, (n, 2))
    disabled = rng.random(n) < 0.3
    heading = rng.uniform(-np.pi, np.pi, n)
    for _ in range(4):
        new = rng.random(n) < 0.4  # the other rows ask for what they asked for last tick
        vel[new] = rng.choice([0.0, -0.0, 0.5, 3.0], (int(new.sum()), 2)) * rng.normal(
            0.0, 1.0, (int(new.sum()), 2)
        )
        vel[rng.random((n, 2)) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
        disabled ^= rng.random(n) < 0.1
        clean = np.nan_to_num(vel, nan=0.0, posinf=0.0, neginf=0.0)
        assert np.array_equal(WK.sanitize(vel), clean)
        before = out.copy()
        k = WK.move_pre(clean, vmax, disabled, asked, out, speed, rows, turned)
        want_speed = np.hypot(clean[:, 0], clean[:, 1])
        scale = np.where(want_speed > vmax, vmax / np.maximum(want_speed, 1e-300), 1.0)
        want = clean * scale[:, None]
        want[disabled] = 0.0
        assert np.array_equal(speed, want_speed) and np.array_equal(out, want)
        assert np.array_equal(np.signbit(out), np.signbit(want))
        changed = np.flatnonzero(
            (out.view(np.int64) != before.view(np.int64)).any(axis=1)  # bitwise
        )
        assert np.array_equal(rows[:k], changed) and np.array_equal(turned[:k], out[changed])
        WK.set_along(along, rows, libm.arctan2(turned[:k, 1], turned[:k, 0]))
        face = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(-9.0, 9.0, n))
        turn_to = np.where(np.isfinite(face), face, libm.arctan2(out[:, 1], out[:, 0]))
        turn = ~disabled & (np.isfinite(face) | (want_speed > 1e-9))
        want_heading = np.where(turn, (turn_to + np.pi) % (2 * np.pi) - np.pi, heading)
        pos, frozen = rng.uniform(0.0, 50.0, (n, 2)), rng.uniform(0.0, 50.0, (n, 2))
        attached = np.where(rng.random(n) < 0.5, n, -1)
        dep = np.array([[25.0, 25.0]])
        want_pos = np.where(disabled[:, None], frozen, pos)
        far = np.sum((want_pos - dep) ** 2, axis=1) > 144.0
        want_attached = np.where(far, -1, attached)
        p2, v2 = pos.copy(), out.copy()
        WK.move_post(p2, v2, heading, face, along, speed, disabled, frozen, attached, dep, 144.0)
        assert np.array_equal(heading, want_heading) and np.array_equal(p2, want_pos)
        assert np.array_equal(attached, want_attached)
        assert not v2[disabled].any()


def nearest(frame, i, ok) -> int:
    """Index of robot i's closest observation with ok(index), first on ties, -1 if none."""
    best, bd = -1, np.inf
    for e in np.flatnonzero(frame.p_owner == i):
        if ok(e) and frame.p_dist[e] < bd:
            best, bd = e, frame.p_dist[e]
    return best


def towards(frame, e, vmax) -> np.ndarray:
    rel = frame.p_rel[e]
    return rel / max(math.sqrt(rel[0] * rel[0] + rel[1] * rel[1]), 1e-9) * vmax


def reference_random_policy(cfg, frame, dx, dy) -> ActuatorFrame:
    out = ActuatorFrame.zeros(frame.n)
    vmax = np.array([s.max_speed for s in cfg.specs])[frame.type]
    T, fl = ObjType, frame.p_flags
    for i in range(frame.n):
        ti = frame.type[i]
        out.vel[i] = (dx[i] * vmax[i], dy[i] * vmax[i])
        ore = frame.p_type == T.ORE
        if ti in (T.EXCAVATOR, T.SEEKER):
            free = ore & ((fl & F.ATTACHED) == 0) if ti == T.SEEKER else ore
            g = nearest(frame, i, lambda e, free=free: free[e])
            if g >= 0:
                out.vel[i] = towards(frame, g, vmax[i])
                if frame.p_dist[g] <= 0.5 * cfg.attach_reach:
                    dep = frame.p_id[g]
                    out.vel[i] = 0.0
                    mine = frame.extra["attached"][i] == dep
                    out.action[i] = Action.MINE if mine else Action.ATTACH
                    out.target[i] = dep
                    if ti == T.SEEKER and frame.extra["attached"][i] >= 0:
                        out.action[i] = Action.NONE
        if ti == T.EXCAVATOR and frame.extra["attached"][i] >= 0:
            out.vel[i], out.action[i], out.target[i] = 0.0, Action.MINE, frame.extra["attached"][i]
        if ti == T.INFANTRY:
            foe = (frame.p_type == T.ARCHER) & ((fl & F.DISABLED) == 0)
            foe &= frame.p_dist <= cfg.specs[T.INFANTRY].attack_range
            g = nearest(frame, i, lambda e, foe=foe: foe[e])
            if g >= 0:
                out.action[i], out.target[i] = Action.ATTACK, frame.p_id[g]
        if ti == T.SHIELD:
            ward = (frame.p_type == T.INFANTRY) | (frame.p_type == T.EXCAVATOR)
            ward &= ((fl & F.FRIEND) != 0) & (frame.p_dist <= cfg.shield_radius)
            g = nearest(frame, i, lambda e, ward=ward: ward[e])
            if g >= 0:
                out.action[i], out.target[i] = Action.SHIELD, frame.p_id[g]
    return out


def reference_attack_mined(cfg, frame, dx, dy) -> ActuatorFrame:
    out = ActuatorFrame.zeros(frame.n)
    vmax = np.array([s.max_speed for s in cfg.specs])[frame.type]
    fl = frame.p_flags
    mined = (frame.p_type == ObjType.ORE) & ((fl & F.MINED) != 0) & (frame.p_dist <= 150.0)
    prey = (frame.p_type == ObjType.INFANTRY) | (frame.p_type == ObjType.EXCAVATOR)
    prey &= ((fl & F.DISABLED) == 0) & (frame.p_dist <= cfg.specs[ObjType.ARCHER].attack_range)
    for i in range(frame.n):
        out.vel[i] = (dx[i] * vmax[i], dy[i] * vmax[i])
        g = nearest(frame, i, lambda e: mined[e])
        if g >= 0:
            out.vel[i] = towards(frame, g, vmax[i])
        g = nearest(frame, i, lambda e: prey[e])
        if g >= 0:
            out.action[i], out.target[i] = Action.ATTACK, frame.p_id[g]
    return out


@settings(max_examples=25, deadline=None)
@given(SEEDS)
def test_policy_kernels_match_per_robot_reference(seed):
    rng = np.random.default_rng(seed)
    cfg = dataclasses.replace(MiningConfig.small(), n_archers=40)
    w = MiningWorld(cfg, [TEAM] * 3, seed % 1000)
    s = w.state
    s.pos[:] = s.dep_pos[0] + rng.uniform(-60.0, 60.0, (w.n, 2))
    s.pos[w.n_mining + 1 :: 2] = s.pos[w.n_mining : -1 : 2]  # archers in pairs: equal distances
    s.attached[: w.n_mining] = np.where(rng.random(w.n_mining) < 0.3, w.n, -1)
    s.disabled[:] = rng.random(w.n) < 0.2
    s.dep_mined[:] = rng.random(len(s.dep_mined)) < 0.5
    frame = w.sense()
    m = w.n_mining
    for policy, ref, a, b in (
        (RandomPolicy(cfg, seed), reference_random_policy, 0, m),
        (AttackMined(cfg, seed), reference_attack_mined, m, w.n),
    ):
        part = slice_frame(frame, a, b)
        out = ActuatorFrame.zeros(part.n)
        policy.act(part, out)
        dx, dy = np.cos(policy.wander.heading), np.sin(policy.wander.heading)
        want = ref(cfg, part, dx, dy)
        for field in ("vel", "face", "action", "target"):
            assert np.array_equal(getattr(out, field), getattr(want, field), equal_nan=True)


class _NumpyWander:
    """The wander rule in plain numpy (as it was before its index work moved to kernels)."""

    def __init__(self, size: float, seed: int, n: int, tick: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.size = size
        self.heading = self.rng.uniform(-np.pi, np.pi, size=n)
        self.next_change = tick + self.rng.integers(30, 71, size=n)
        self.dir_x, self.dir_y = np.cos(self.heading), np.sin(self.heading)

    def directions(self, pos: np.ndarray, tick: int) -> None:
        due = np.flatnonzero(self.next_change <= tick)
        if len(due):
            self.heading[due] = self.rng.uniform(-np.pi, np.pi, size=len(due))
            self.next_change[due] = tick + self.rng.integers(30, 71, size=len(due))
            self._turned(due)
        near = np.flatnonzero(((pos < 20.0) | (pos > self.size - 20.0)).any(axis=1))
        if len(near):
            inward = self.size / 2.0 - pos[near]
            self.heading[near] = libm.arctan2(inward[:, 1], inward[:, 0])
            self._turned(near)

    def _turned(self, rows: np.ndarray) -> None:
        h = self.heading[rows]
        self.dir_x[rows] = np.cos(h)
        self.dir_y[rows] = np.sin(h)


@settings(max_examples=10, deadline=None)
@given(SEEDS)
def test_wander_kernels_match_numpy(seed):
    cfg = MiningConfig.small()
    rng = np.random.default_rng(seed)
    n = 200
    frame = MiningWorld(cfg, [{"infantry": 1}], 1).sense()
    frame = dataclasses.replace(
        frame, ids=np.arange(n), pos=rng.uniform(0.0, cfg.map_size, (n, 2)), tick=10
    )
    fast = AttackMined(cfg, seed).wander
    fast.directions(frame)
    ref = _NumpyWander(cfg.map_size, seed, n, 10)
    ref.directions(frame.pos, 10)
    for tick in range(11, 200):
        pos = np.clip(frame.pos + rng.normal(0.0, 8.0, (n, 2)), 0.0, cfg.map_size)
        frame = dataclasses.replace(frame, pos=pos, tick=tick)
        fx, fy = fast.directions(frame)
        ref.directions(pos, tick)
        assert np.array_equal(fast.heading, ref.heading)
        assert np.array_equal(fast.next_change, ref.next_change)
        assert np.array_equal(fx, ref.dir_x) and np.array_equal(fy, ref.dir_y)


def test_staging_kernel_matches_the_numpy_conversion():
    """Standard frames are staged by a kernel, other dtypes by numpy: same log, same world."""
    rng = np.random.default_rng(3)
    cfg = MiningConfig.small()
    a = MiningWorld(cfg, [{"infantry": 3, "shield": 2, "excavator": 1}], 4)
    b = MiningWorld(cfg, [{"infantry": 3, "shield": 2, "excavator": 1}], 4)
    n = a.n
    for _ in range(40):
        act = ActuatorFrame.zeros(n)
        act.vel[:] = rng.normal(0.0, 2.0, (n, 2))
        act.vel[rng.random((n, 2)) < 0.05] = np.nan
        act.vel[rng.random((n, 2)) < 0.05] = np.inf
        act.face[:] = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(-4, 4, n))
        act.action[:] = rng.integers(-3, 300, n)  # out of int8 range on purpose
        act.target[:] = rng.integers(-1, n + 12, n)
        act.vel[:] = act.vel.astype(np.float32)  # values that survive the float32 frame
        other = ActuatorFrame(  # float32 / int32: the numpy path
            vel=act.vel.astype(np.float32),
            face=act.face.copy(),
            action=act.action.astype(np.int32),
            target=act.target.astype(np.int32),
        )
        a.step(act)
        b.step(other)
        assert np.array_equal(a.state.pos, b.state.pos)
    for ea, eb in zip(a._log, b._log):
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(ea, eb))
        assert [x.dtype for x in ea] == [x.dtype for x in eb]
