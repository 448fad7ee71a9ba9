"""Algorithm 1 (Scale Hierarchy by Least Constrained Agent), node dicts and sticky assignment."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller_host.scaler import (
    ControllerNode,
    InsufficientAgents,
    ScaledHierarchy,
    UnknownAgentType,
    assign,
    compute_requirements,
    scale,
)
from controller_host.spec import HierarchySpec, Mode, load_spec, parse_spec, spec_from_mapping
from swarm_agent.targets.hierarchy import HierarchyError

MINING = Path(__file__).resolve().parents[2] / "deploy" / "hierarchies" / "mining.toml"
TEAM = {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7}  # Table 1, one team


@pytest.fixture(scope="module")
def mining() -> HierarchySpec:
    return load_spec(MINING)


def teams(n: int) -> dict[str, int]:
    return {t: n * c for t, c in TEAM.items()}


def ids_for(counts: dict[str, int]) -> dict[str, list[str]]:
    return {t: [f"{t}-{i}" for i in range(n)] for t, n in counts.items()}


def check_bounds(h: ScaledHierarchy) -> None:
    for node in h.controllers():
        for g in node.groups:
            assert g.min <= g.size <= g.max, (node.id, g.index, g.size)
            assert len(g.members) in ((0, g.size) if g.kind == "agent" else (g.size,))


def totals(h: ScaledHierarchy) -> dict[str, int]:
    out: dict[str, int] = {}
    for node in h.controllers():
        for g in node.groups:
            if g.kind == "agent":
                out[g.of] = out.get(g.of, 0) + g.size
    return out


# ----------------------------------------------------------------------------- requirements


def test_requirements_multiply_up(mining: HierarchySpec) -> None:
    req = compute_requirements(mining)
    assert req["Support"][Mode.MIN] == {"infantry": 1, "shield": 1, "spotter": 1, "excavator": 0}
    assert req["Defense"][Mode.MAX] == {"infantry": 3, "shield": 2, "spotter": 2, "excavator": 0}
    assert req["Mining"][Mode.MIN] == {"infantry": 8, "shield": 4, "spotter": 4, "excavator": 1}
    assert req["Mining"][Mode.PREF] == {"infantry": 10, "shield": 5, "spotter": 5, "excavator": 1}
    assert req["Locating"][Mode.PREF] == {"infantry": 10, "shield": 5, "spotter": 8, "excavator": 1}
    assert req["Locating"][Mode.MAX] == {
        "infantry": 18,
        "shield": 12,
        "spotter": 16,
        "excavator": 2,
    }


# ----------------------------------------------------------------------------- Table 1


@pytest.mark.parametrize("n", [1, 2, 4, 8, 16])
def test_table1_allocations_scale_to_n_mining_teams(mining: HierarchySpec, n: int) -> None:
    h = scale(mining, teams(n))
    counts = h.controller_counts()
    assert counts == {
        "MultiMine": 1,
        "Locating": n,
        "Mining": n,
        "Defense": 4 * n,
        "Support": 4 * n,
    }
    assert h.allocated == teams(n)
    assert h.unallocated == {t: 0 for t in TEAM}
    check_bounds(h)
    for loc in h.root.groups[0].members:  # every team gets the same core: the PREF pass is even
        assert loc.groups[1].size == 3  # Locating spotters
        (mine,) = loc.groups[0].members
        assert mine.groups[1].size == 1  # one excavator per Mining
        assert [d.groups[1].size for d in mine.groups[0].members] == [1, 1, 1, 1]  # leaders


def test_spare_shield_per_team_goes_to_max_pass(mining: HierarchySpec) -> None:
    # 4 Support x 1 shield per team at PREF; the fifth is placed in the MAX pass (max 2).
    h = scale(mining, teams(2))
    shields = [
        d.groups[0].members[0].groups[1].size
        for loc in h.root.groups[0].members
        for d in loc.groups[0].members[0].groups[0].members
    ]
    assert sorted(shields) == [1] * 6 + [2] * 2


def test_more_infantry_adds_a_fifth_defense_team(mining: HierarchySpec) -> None:
    counts = {"infantry": 10, "shield": 5, "excavator": 1, "spotter": 8}  # Locating PREF exactly
    h = scale(mining, counts)
    assert h.controller_counts()["Defense"] == 5
    assert h.unallocated == {t: 0 for t in TEAM}


# ----------------------------------------------------------------------------- errors


def test_no_excavator_names_the_group(mining: HierarchySpec) -> None:
    with pytest.raises(InsufficientAgents) as exc:
        scale(mining, {**teams(1), "excavator": 0})
    msg = str(exc.value)
    assert msg.startswith("Mining.groups[1] (excavator) needs 1 excavator, 0 available")
    assert "\n" not in msg


def test_short_infantry_names_the_starved_group(mining: HierarchySpec) -> None:
    with pytest.raises(InsufficientAgents, match=r"Defense\.groups\[1\] \(infantry\) needs 1"):
        scale(mining, {**teams(1), "infantry": 7})


def test_unknown_type_and_bad_count(mining: HierarchySpec) -> None:
    with pytest.raises(UnknownAgentType, match="'archer'"):
        scale(mining, {**teams(1), "archer": 3})
    with pytest.raises(ValueError, match="non-negative"):
        scale(mining, {**teams(1), "shield": -1})


# ----------------------------------------------------------------------------- paths and dicts


def test_paths_and_ids(mining: HierarchySpec) -> None:
    h = assign(scale(mining, teams(2)), ids_for(teams(2)))
    assert h.root.path == "0" and h.root.id == "MultiMine@0"
    for node in h.controllers():
        for g in node.groups:
            if g.kind == "controller":
                for k, kid in enumerate(g.members):
                    assert kid.path == f"{node.path}/{g.index}/{k}"
                    assert kid.id == f"{kid.type}@{kid.path}"


def test_dict_round_trip(mining: HierarchySpec) -> None:
    h = assign(scale(mining, teams(2)), ids_for(teams(2)))
    d = h.to_dict()
    assert set(d) == {"root", "allocated", "unallocated"}
    g0 = d["root"]["groups"][0]
    assert set(g0) == {"index", "of", "kind", "min", "pref", "max", "members"}
    assert g0["kind"] == "controller" and g0["members"][0]["path"] == "0/0/0"
    back = ScaledHierarchy.from_dict(copy.deepcopy(d))
    assert back.to_dict() == d
    assert ControllerNode.from_dict(d["root"]) == h.root


def test_to_dict_needs_ids(mining: HierarchySpec) -> None:
    with pytest.raises(ValueError, match="assign"):
        scale(mining, teams(1)).to_dict()


def _mutations() -> list[tuple[str, Any]]:
    def support(d: dict[str, Any]) -> dict[str, Any]:
        loc = d["root"]["groups"][0]["members"][0]
        return loc["groups"][0]["members"][0]["groups"][0]["members"][0]["groups"][0]["members"][0]

    def wrong_path(d: dict[str, Any]) -> None:
        d["root"]["groups"][0]["members"][0]["path"] = "0/0/7"

    def dup_id(d: dict[str, Any]) -> None:
        support(d)["groups"][1]["members"][0] = "infantry-0"

    def too_many(d: dict[str, Any]) -> None:
        support(d)["groups"][1]["members"] += ["x1", "x2"]

    def bool_index(d: dict[str, Any]) -> None:
        d["root"]["groups"][0]["index"] = False

    def extra_key(d: dict[str, Any]) -> None:
        d["root"]["extra"] = 1

    def wrong_child_type(d: dict[str, Any]) -> None:
        d["root"]["groups"][0]["members"][0]["type"] = "Mining"

    def miscount(d: dict[str, Any]) -> None:
        d["allocated"]["shield"] += 1

    return [
        ("says path", wrong_path),
        ("duplicate id", dup_id),
        ("outside", too_many),
        ("out of order", bool_index),
        ("node keys", extra_key),
        ("in a group of", wrong_child_type),
        ("does not match", miscount),
    ]


@pytest.mark.parametrize(("message", "mutate"), _mutations())
def test_from_dict_rejects(mining: HierarchySpec, message: str, mutate: Any) -> None:
    d = assign(scale(mining, teams(1)), ids_for(teams(1))).to_dict()
    mutate(d)
    with pytest.raises(HierarchyError, match=message):
        ScaledHierarchy.from_dict(d)


# ----------------------------------------------------------------------------- assignment


def test_assign_fills_every_slot_once(mining: HierarchySpec) -> None:
    counts = {**teams(2), "shield": 30}  # more shields than the hierarchy can hold
    h = assign(scale(mining, counts), ids_for(counts))
    check_bounds(h)
    placed = h.placement()
    assert len(placed) == sum(h.allocated.values())
    assert h.unallocated["shield"] == 30 - h.allocated["shield"] > 0


def test_assign_errors(mining: HierarchySpec) -> None:
    h = scale(mining, teams(1))
    with pytest.raises(ValueError, match="only 7 ids"):
        assign(h, {**ids_for(teams(1)), "infantry": [f"i{i}" for i in range(7)]})
    dup = ids_for(teams(1))
    dup["shield"][1] = "shield-0"
    with pytest.raises(ValueError, match="given twice"):
        assign(h, dup)
    with pytest.raises(UnknownAgentType):
        assign(h, {**ids_for(teams(1)), "archer": ["a0"]})


def moved(before: ScaledHierarchy, after: ScaledHierarchy) -> int:
    a, b = before.placement(), after.placement()
    return sum(1 for aid, slot in b.items() if aid in a and a[aid] != slot)


@pytest.mark.parametrize("leaver", ["shield-0", "shield-9", "spotter-0", "spotter-13"])
def test_one_leave_moves_a_handful(mining: HierarchySpec, leaver: str) -> None:
    ids = ids_for(teams(2))
    before = assign(scale(mining, teams(2)), ids)
    kind = leaver.split("-")[0]
    ids_after = {t: [a for a in v if a != leaver] for t, v in ids.items()}
    counts_after = {t: len(v) for t, v in ids_after.items()}
    after = assign(scale(mining, counts_after), ids_after, previous=before)
    check_bounds(after)
    assert after.controller_counts()["Mining"] == 2
    assert leaver not in after.placement()
    assert after.allocated[kind] == before.allocated[kind] - 1
    assert moved(before, after) <= 3
    # without `previous` the same rescale is free to reshuffle; with it most stay put
    assert moved(before, after) <= moved(before, assign(scale(mining, counts_after), ids_after))


def test_a_join_keeps_everyone_in_place(mining: HierarchySpec) -> None:
    ids = ids_for(teams(2))
    before = assign(scale(mining, teams(2)), ids)
    ids_after = {**ids, "spotter": [*ids["spotter"], "spotter-new"]}
    counts_after = {t: len(v) for t, v in ids_after.items()}
    after = assign(scale(mining, counts_after), ids_after, previous=before)
    assert moved(before, after) == 0
    assert "spotter-new" in after.placement()


def test_a_new_team_keeps_old_paths(mining: HierarchySpec) -> None:
    ids2 = ids_for(teams(2))
    before = assign(scale(mining, teams(2)), ids2)
    ids3 = ids_for(teams(3))  # same ids plus one team's worth more
    after = assign(scale(mining, teams(3)), ids3, previous=before)
    assert after.controller_counts()["Mining"] == 3
    assert moved(before, after) <= 2  # the spare shields may move to the MAX-pass slots


# ----------------------------------------------------------------------------- property tests


def ref_scale(spec: HierarchySpec, counts: dict[str, int]) -> Any:
    """Plain per-controller reading of Algorithm 1 (same decisions, no runs or interning)."""
    req = compute_requirements(spec)
    types = spec.agent_types

    def held(node: dict[str, Any]) -> dict[str, int]:
        out = dict.fromkeys(types, 0)
        for g, gs in zip(spec.controllers[node["type"]].groups, node["groups"]):
            if g.kind == "agent":
                out[g.of] += gs
            else:
                for kid in gs:
                    for t, n in held(kid).items():
                        out[t] += n
        return out

    def fresh(ctype: str) -> dict[str, Any]:
        groups: list[Any] = []
        for g in spec.controllers[ctype].groups:
            groups.append(g.min if g.kind == "agent" else [fresh(g.of) for _ in range(g.min)])
        return {"type": ctype, "groups": groups}

    def deficit(node: dict[str, Any], mode: Mode) -> dict[str, int]:
        h = held(node)
        return {t: max(0, req[node["type"]][mode][t] - h[t]) for t in types}

    def topup(node: dict[str, Any], offer: dict[str, int], mode: Mode) -> dict[str, int]:
        budget = dict(offer)
        for gi, g in enumerate(spec.controllers[node["type"]].groups):
            if g.kind == "agent":
                take = max(0, min(g.count(mode) - node["groups"][gi], budget[g.of]))
                node["groups"][gi] += take
                budget[g.of] -= take
                continue
            kids = node["groups"][gi]
            hg = dict.fromkeys(types, 0)
            for kid in kids:
                for t, n in held(kid).items():
                    hg[t] += n
            rq, rmin = req[g.of][mode], req[g.of][Mode.MIN]
            gb = {t: max(0, min(g.count(mode) * rq[t] - hg[t], budget[t])) for t in types}
            offered = dict(gb)
            k = max(0, g.count(mode) - len(kids))
            if any(rq.values()):
                k = min(k, max(gb[t] // rq[t] for t in types if rq[t]))
            if any(rmin.values()):
                k = min(k, min(gb[t] // rmin[t] for t in types if rmin[t]))
            new = [fresh(g.of) for _ in range(k)]
            for t in types:
                gb[t] -= k * rmin[t]
            for kid in new + kids:
                d = deficit(kid, mode)
                u = topup(kid, {t: min(d[t], gb[t]) for t in types}, mode)
                for t in types:
                    gb[t] -= u[t]
            node["groups"][gi] = kids + new
            for t in types:
                budget[t] -= offered[t] - gb[t]
        return {t: offer[t] - budget[t] for t in types}

    root = fresh(spec.root)
    left = {t: counts.get(t, 0) - req[spec.root][Mode.MIN][t] for t in types}
    for mode in (Mode.PREF, Mode.MAX):
        d = deficit(root, mode)
        u = topup(root, {t: min(d[t], left[t]) for t in types}, mode)
        left = {t: left[t] - u[t] for t in types}

    def shape(node: dict[str, Any]) -> Any:
        return (node["type"], tuple(gs if isinstance(gs, int) else tuple(map(shape, gs))
                                    for gs in node["groups"]))  # fmt: skip

    return shape(root), left


def shape_of(node: ControllerNode) -> Any:
    return (
        node.type,
        tuple(
            g.size if g.kind == "agent" else tuple(map(shape_of, g.members)) for g in node.groups
        ),
    )


@st.composite
def specs(draw: st.DrawFn) -> HierarchySpec:
    n = draw(st.integers(1, 4))
    controllers: dict[str, Any] = {}
    for i in range(n):
        groups = []
        for _ in range(draw(st.integers(1, 3))):
            options = ["a", "b", "c"] + [f"C{j}" for j in range(i + 1, n)]  # acyclic by order
            lo = draw(st.integers(0, 2))
            pref = draw(st.integers(lo, lo + 2))
            hi = draw(st.integers(max(pref, 1), pref + 2))
            groups.append({"of": draw(st.sampled_from(options)), "min": lo, "pref": pref,
                           "max": hi})  # fmt: skip
        controllers[f"C{i}"] = {"groups": groups}
    reach, stack = set(), ["C0"]
    while stack:
        c = stack.pop()
        if c not in reach:
            reach.add(c)
            stack.extend(g["of"] for g in controllers[c]["groups"] if g["of"] in controllers)
    return spec_from_mapping(
        {"root": "C0", "controllers": {c: v for c, v in controllers.items() if c in reach}}
    )


@settings(max_examples=150, deadline=None)
@given(spec=specs(), data=st.data())
def test_scale_invariants_and_reference(spec: HierarchySpec, data: st.DataObject) -> None:
    counts = {t: data.draw(st.integers(0, 60), label=t) for t in spec.agent_types}
    need = compute_requirements(spec)[spec.root][Mode.MIN]
    if any(counts[t] < need[t] for t in spec.agent_types):
        with pytest.raises(InsufficientAgents, match=r"\.groups\[\d+\] \(\w+\) needs \d+"):
            scale(spec, counts)
        return
    h = scale(spec, counts)
    check_bounds(h)
    assert totals(h) == {t: n for t, n in h.allocated.items() if t in totals(h)}
    assert all(h.allocated[t] + h.unallocated[t] == counts[t] for t in counts)
    assert all(v >= 0 for v in h.unallocated.values())
    ref_shape, ref_left = ref_scale(spec, counts)
    assert shape_of(h.root) == ref_shape
    assert dict(h.unallocated) == ref_left
    a = assign(h, ids_for(counts))
    assert ScaledHierarchy.from_dict(a.to_dict()).to_dict() == a.to_dict()


def test_single_controller_spec() -> None:
    spec = parse_spec(
        'root = "F"\n[controllers.F]\ngroups = [ { of = "forager", min = 1, pref = 2, max = 4 },'
        ' { of = "scout", min = 1, pref = 1, max = 2 } ]\n'
    )
    h = scale(spec, {"forager": 3, "scout": 5})
    assert [g.size for g in h.root.groups] == [3, 2]
    assert h.unallocated == {"forager": 0, "scout": 3}
