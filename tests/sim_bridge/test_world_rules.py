"""Each rule of the mining world on a constructed situation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.world import MiningWorld, SimHardware, slice_frame, subset_frame
from swarm_agent.domains.mining_types import Action, ObjType, PerceptFlag
from swarm_agent.hardware import ActuatorFrame, Hardware


def make_world(teams, n_archers=1, seed=0, **spec_changes) -> MiningWorld:
    """A small-map world; spec_changes maps a type name to AgentSpec field overrides."""
    cfg = dataclasses.replace(MiningConfig.small(), n_archers=n_archers)
    specs = list(cfg.specs)
    for name, changes in spec_changes.items():
        code = ObjType[name.upper()]
        specs[code] = dataclasses.replace(specs[code], **changes)
    return MiningWorld(dataclasses.replace(cfg, specs=tuple(specs)), teams, seed)


def place(world: MiningWorld, where: dict[int, tuple[float, float]]) -> None:
    """Move some rows; every other agent goes far away into a corner row of its own."""
    s = world.state
    for i in range(world.n):
        s.pos[i] = where.get(i, (10.0 + 4.5 * (i % 100), 570.0 - 4.5 * (i // 100)))
    s.vel[:] = 0.0


def command(world: MiningWorld, **rows) -> ActuatorFrame:
    """Actuators: rows given as row=(action, target) or row=(action, target, vel)."""
    act = ActuatorFrame.zeros(world.n)
    for key, spec in rows.items():
        r = int(key[1:])
        act.action[r], act.target[r] = spec[0], spec[1]
        if len(spec) > 2:
            act.vel[r] = spec[2]
    return act


def test_shield_absorbs_attack_but_takes_splash():
    def attack(shield_on: bool) -> tuple[float, float]:
        w = make_world([{"shield": 1, "excavator": 1}], archer={"attack_accuracy": 1.0})
        sh, ex = w.rows_of_type("shield")[0], w.rows_of_type("excavator")[0]
        ar = w.rows_of_type("archer")[0]
        place(w, {ex: (300.0, 300.0), sh: (306.0, 300.0), ar: (330.0, 300.0)})
        rows = {f"r{ar}": (Action.ATTACK, ex)}
        if shield_on:
            rows[f"r{sh}"] = (Action.SHIELD, ex)
        for _ in range(25):  # three attacks (cooldown 10)
            w.step(command(w, **rows))
        return w.state.health[ex], w.state.health[sh]

    ex_hp, sh_hp = attack(shield_on=True)
    assert ex_hp == 300.0  # every hit absorbed
    assert sh_hp == pytest.approx(100.0 - 3 * 0.2 * 10.0)  # splash on the nearby shield
    ex_hp, _ = attack(shield_on=False)
    assert ex_hp == pytest.approx(300.0 - 3 * 10.0)


def test_shield_out_of_radius_does_not_absorb():
    w = make_world([{"shield": 1, "excavator": 1}], archer={"attack_accuracy": 1.0})
    sh, ex = w.rows_of_type("shield")[0], w.rows_of_type("excavator")[0]
    ar = w.rows_of_type("archer")[0]
    place(w, {ex: (300.0, 300.0), sh: (300.0, 330.0), ar: (330.0, 300.0)})
    w.step(command(w, **{f"r{ar}": (Action.ATTACK, ex), f"r{sh}": (Action.SHIELD, ex)}))
    assert w.state.health[ex] == pytest.approx(290.0)
    assert w.state.health[sh] == 100.0  # too far for splash too


def hits_on_archer(with_spotter: bool, ticks: int = 40) -> int:
    team = {"infantry": 1, "spotter": 1 if with_spotter else 0}
    w = make_world([team], infantry={"attack_cooldown": 1}, seed=3)
    inf, ar = w.rows_of_type("infantry")[0], w.rows_of_type("archer")[0]
    where = {inf: (300.0, 300.0), ar: (330.0, 300.0)}
    if with_spotter:
        where[w.rows_of_type("spotter")[0]] = (280.0, 300.0)
    place(w, where)
    hits = 0
    for _ in range(ticks):
        w.state.health[ar] = 100.0
        w.step(command(w, **{f"r{inf}": (Action.ATTACK, ar)}))
        hits += w.state.health[ar] < 100.0
    return hits


def test_spotted_target_is_hit_every_time_by_associated_infantry():
    assert hits_on_archer(with_spotter=True) == 40
    alone = hits_on_archer(with_spotter=False)
    assert 5 < alone < 35  # accuracy 0.5 without a spotter


def test_spotted_flag_in_perception():
    w = make_world([{"infantry": 1, "spotter": 1}])
    inf, sp = w.rows_of_type("infantry")[0], w.rows_of_type("spotter")[0]
    ar = w.rows_of_type("archer")[0]
    place(w, {inf: (300.0, 300.0), sp: (280.0, 300.0), ar: (400.0, 300.0)})
    w.state.heading[inf] = 0.0  # archer straight ahead
    f = w.sense()
    mine = (f.p_owner == inf) & (f.p_id == ar)
    assert mine.sum() == 1
    assert f.p_flags[mine][0] & PerceptFlag.SPOTTED
    w.state.disabled[sp] = True  # a disabled spotter spots nothing
    w._frame = None
    f = w.sense()
    mine = (f.p_owner == inf) & (f.p_id == ar)
    assert not f.p_flags[mine][0] & PerceptFlag.SPOTTED


def test_excavator_stops_mining_for_1000_ticks_at_zero_health():
    w = make_world([{"excavator": 1}])
    ex = w.rows_of_type("excavator")[0]
    dep = int(w.deposit_ids()[0])
    place(w, {ex: tuple(w.state.dep_pos[0])})
    w.step(command(w, **{f"r{ex}": (Action.ATTACH, dep)}))
    assert w.state.attached[ex] == dep
    mine = command(w, **{f"r{ex}": (Action.MINE, dep)})
    w.step(mine)
    assert w.state.mining[ex] and w.state.ore[ex] == 1.0
    w.state.health[ex] = 0.0
    mined = []
    for _ in range(1001):
        w.step(mine)
        mined.append(bool(w.state.mining[ex]))
    assert not any(mined[:1000])
    assert mined[1000]
    assert w.state.health[ex] == 300.0
    assert w.score()["losses"]["excavator"] == 1
    assert w.score()["ore"] == 2.0


def test_disabled_agent_stays_300_ticks_even_when_pushed():
    w = make_world([{"infantry": 2}])
    a, b = w.rows_of_type("infantry")
    place(w, {a: (300.0, 300.0), b: (290.0, 300.0)})
    w.state.health[a] = 0.0
    go = command(w, **{f"r{a}": (Action.NONE, -1, (1.0, 0.0)), f"r{b}": (0, -1, (1.0, 0.0))})
    for _ in range(300):
        w.step(go)
        assert w.state.disabled[a]
        assert tuple(w.state.pos[a]) == (300.0, 300.0)
    # b ran into a and could not push it (velocity control presses ~1 unit into contacts).
    assert 296.0 < w.state.pos[b, 0] < 298.0
    w.step(go)
    assert not w.state.disabled[a]
    assert w.state.pos[a, 0] > 300.0
    assert w.score()["losses"]["infantry"] == 1


def test_depleted_deposit_reappears_on_free_grid_location():
    w = make_world([{"excavator": 1}])
    s = w.state
    ex = w.rows_of_type("excavator")[0]
    dep = int(w.deposit_ids()[0])
    old_cell = int(s.dep_cell[0])
    place(w, {ex: tuple(s.dep_pos[0])})
    w.step(command(w, **{f"r{ex}": (Action.ATTACH, dep)}))
    s.dep_ore[0] = 0.5
    w.step(command(w, **{f"r{ex}": (Action.MINE, dep)}))
    assert s.ore[ex] == 0.5
    assert s.dep_ore[0] == w.config.deposit_ore
    assert s.dep_cell[0] != old_cell
    assert np.any(np.all(s.grid == s.dep_pos[0], axis=1))
    others = np.concatenate([s.dep_cell[1:], s.spawn_cell])
    assert s.dep_cell[0] not in others
    assert s.attached[ex] == -1


def test_archer_respawns_at_a_spawn_point():
    w = make_world([{"infantry": 1}], infantry={"attack_accuracy": 1.0})
    inf, ar = w.rows_of_type("infantry")[0], w.rows_of_type("archer")[0]
    place(w, {inf: (300.0, 300.0), ar: (320.0, 300.0)})
    w.state.health[ar] = 10.0
    w.step(command(w, **{f"r{inf}": (Action.ATTACK, ar)}))
    spawn = w.state.spawn
    assert np.any(np.all(spawn == w.state.pos[ar], axis=1))
    assert w.state.health[ar] == 100.0 and not w.state.disabled[ar]
    assert w.score()["archer_deaths"] == 1


def test_spotter_splash_and_unattackable_types():
    w = make_world([{"infantry": 1, "spotter": 1}], archer={"attack_accuracy": 1.0})
    inf, sp = w.rows_of_type("infantry")[0], w.rows_of_type("spotter")[0]
    ar = w.rows_of_type("archer")[0]
    place(w, {inf: (300.0, 300.0), sp: (305.0, 300.0), ar: (330.0, 300.0)})
    w.step(command(w, **{f"r{ar}": (Action.ATTACK, sp)}))  # not attackable: nothing happens
    assert w.state.health[sp] == 100.0 and w.state.next_attack[ar] == 0
    w.step(command(w, **{f"r{ar}": (Action.ATTACK, inf)}))
    assert w.state.health[inf] == 90.0
    assert w.state.health[sp] == 98.0


def test_velocity_is_clamped_and_heading_follows():
    w = make_world([{"excavator": 1}])
    ex = w.rows_of_type("excavator")[0]
    place(w, {ex: (300.0, 300.0)})
    w.step(command(w, **{f"r{ex}": (Action.NONE, -1, (0.0, 50.0))}))
    assert w.state.pos[ex] == pytest.approx((300.0, 300.75))
    assert w.state.heading[ex] == pytest.approx(np.pi / 2)


def test_perception_matches_brute_force():
    w = make_world([{"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}] * 2, 160, 5)
    rng = np.random.default_rng(0)
    act = ActuatorFrame.zeros(w.n)
    for _ in range(20):
        act.vel[:] = rng.normal(0, 1, (w.n, 2))
        w.step(act)
    f, s = w.sense(), w.state
    pos = np.concatenate([s.pos, s.dep_pos])
    got = set(zip(f.p_owner.tolist(), f.p_id.tolist()))
    want = set()
    for i in range(w.n):
        rel = pos - s.pos[i]
        d = np.hypot(rel[:, 0], rel[:, 1])
        ok = d <= s.table.vision_range[i]
        if s.table.fov_deg[i] < 360:
            h = np.array([np.cos(s.heading[i]), np.sin(s.heading[i])])
            ok &= rel @ h >= np.cos(np.radians(s.table.fov_deg[i]) / 2) * d
        ok[i] = False
        if i >= w.n_mining:
            ok[w.n_mining : w.n] = False  # archers observe no archers
        want |= {(i, j) for j in np.flatnonzero(ok)}
    assert got == want
    assert np.all(np.diff(f.p_owner) >= 0)
    assert np.allclose(np.hypot(f.p_rel[:, 0], f.p_rel[:, 1]), f.p_dist)
    friend = (f.p_flags & PerceptFlag.FRIEND) != 0
    same_side = (f.p_owner < w.n_mining) == (f.p_id < w.n_mining)
    assert np.array_equal(friend, same_side & (f.p_id < w.n))
    assert np.all(f.p_type[f.p_id >= w.n] == ObjType.ORE)


def test_sim_hardware_reads_and_writes_its_rows():
    w = make_world([{"infantry": 2, "spotter": 1}], n_archers=3)
    rows = w.team_rows(0)[::2]
    hw = SimHardware(w, rows)
    assert isinstance(hw, Hardware)
    assert hw.robot_ids() == [int(r) for r in rows]
    frame = hw.read(0.0)
    full = w.sense()
    assert frame.n == len(rows)
    assert np.array_equal(frame.pos, full.pos[rows])
    for k, r in enumerate(rows):
        assert np.array_equal(frame.p_id[frame.p_owner == k], full.p_id[full.p_owner == r])
    act = ActuatorFrame.zeros(len(rows))
    act.vel[:] = (0.5, 0.0)
    hw.write(w.tick + 7, act)  # stale tick: dropped
    assert hw.dropped == 1 and not w.pending.vel.any()
    before = w.state.pos[rows].copy()
    hw.write(w.tick, act)
    w.step_pending()
    assert np.allclose(w.state.pos[rows, 0], before[:, 0] + 0.5)
    assert not w.pending.vel.any()


def test_slice_frame_equals_subset_frame_field_by_field():
    """The views of a contiguous block are the readings and observations that the copying
    subset gives, in every SensorFrame field."""
    w = make_world([{"infantry": 3, "spotter": 2, "excavator": 1}] * 2, n_archers=12)
    for _ in range(5):
        w.step(ActuatorFrame.zeros(w.n))
    frame = w.sense()
    for a, b in ((0, w.n_mining), (w.n_mining, w.n), (2, 9), (0, w.n)):
        got, want = slice_frame(frame, a, b), subset_frame(frame, np.arange(a, b))
        for name in type(frame).__dataclass_fields__:
            if name == "extra":  # the domain's columns: mining's three, each a view alike
                assert list(got.extra) == list(want.extra) == ["attached", "mining", "ore"]
                for col, x in got.extra.items():
                    y = want.extra[col]
                    assert np.array_equal(x, y) and x.dtype == y.dtype, col
                continue
            x, y = getattr(got, name), getattr(want, name)
            assert np.array_equal(x, y) and np.asarray(x).dtype == np.asarray(y).dtype, name
        assert len(got.p_owner) > 0


def test_bad_team_spec_is_rejected():
    with pytest.raises(ValueError, match="archer"):
        make_world([{"archer": 3}])
