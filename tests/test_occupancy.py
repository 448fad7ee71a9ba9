"""Occupancy: the share of ticks each role spends in each behavior path."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from swarm_cli import experiment as ex
from swarm_cli.main import main
from swarm_cli.mining_batch import build, load_library
from swarm_cli.occupancy import IDLE, LEADER_ROLE, Occupancy, aggregate, share_of


def test_hierarchy_run_counts_every_role_and_path() -> None:
    batch = build(map_name="small", teams=1, behavior="hierarchy", seed=1, library=load_library())
    occ = Occupancy(batch)
    for _ in range(40):
        batch.step()
        occ.tick()
    shares = occ.shares()
    # Table 1's team: 4 formation leaders apart from the other 4 infantry; every controller type
    assert occ.agents[LEADER_ROLE] == 4 and occ.agents["infantry"] == 4
    assert {"Mining", "Defense", "Support", "Locating", "MultiMine"} <= set(shares)
    for role, paths in shares.items():
        assert sum(paths.values()) == pytest.approx(1.0, abs=1e-5), role  # every agent-tick once
        assert list(paths.values()) == sorted(paths.values(), reverse=True)
    # paths go down to the atomic behavior, through the child HFAs
    assert all(p.startswith("MineOre/") for p in shares["Mining"])
    assert any(p.endswith("/M_Travel") for p in shares["Mining"])
    assert all(p.startswith("Prospect/") for p in shares["excavator"])


def test_idle_agents_and_share_of() -> None:
    batch = build(map_name="small", teams=1, behavior="baseline", seed=2, library=load_library())
    batch.robots.runner.stop([0])  # one robot runs nothing
    occ = Occupancy(batch)
    batch.step()
    occ.tick()
    shares = occ.shares()
    assert LEADER_ROLE not in shares and "Mining" not in shares  # no hierarchy, no leaders
    role = next(r for r, ps in shares.items() if IDLE in ps)
    assert shares[role][IDLE] == pytest.approx(1 / occ.agents[role])
    occ_doc = {"infantry": {"A/x/Wander": 0.25, "A/y/Attack": 0.75}}
    assert share_of(occ_doc, "infantry", "Wander") == 0.25
    assert share_of(occ_doc, "infantry", "Wand") == 0.0  # whole path segments only
    assert share_of(occ_doc, "shield", "Wander") == 0.0
    mean = aggregate([occ_doc, {"infantry": {"A/x/Wander": 0.75, "A/z/Stop": 0.25}}])
    assert mean == {"infantry": {"A/x/Wander": 0.5, "A/y/Attack": 0.375, "A/z/Stop": 0.125}}


def test_sim_run_json_has_occupancy(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["sim", "run", "--behavior", "hierarchy", "--steps", "30", "--seed", "4", "--json"]
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res["occupancy"]) >= {LEADER_ROLE, "Mining", "excavator"}


def _runner_with_occupancy(**kw):
    steps, every = kw["steps"], kw["sample_every"]
    wander = 0.9 if kw["behavior"] == "baseline" else 0.1
    return {
        "ore": float(steps),
        "ore_per_team": [float(steps)],
        "losses": {},
        "series": {
            "tick": list(range(0, steps + 1, every)),
            "ore": list(range(0, steps + 1, every)),
        },
        "seconds": 0.01,
        "occupancy": {
            "infantry": {"BaselineInfantry/wander/Wander": wander, "X/attack/Attack": 1 - wander}
        },
    }


def test_fig5_aggregates_occupancy_per_configuration(tmp_path: Path) -> None:
    protocol = ex.build_protocol("smoke", maps=["small"], teams=[1])
    ex.execute(protocol, tmp_path, jobs=1, runner=_runner_with_occupancy, progress=None)
    written = ex.write_outputs(protocol, ex.collect(protocol, tmp_path), tmp_path)
    assert {"occupancy.json", "occupancy.md"} <= {p.name for p in written}
    doc = json.loads((tmp_path / "occupancy.json").read_text())
    assert doc["runs"] == {"small-1-hierarchy": 2, "small-1-baseline": 2}
    assert doc["small-1-baseline"]["infantry"]["BaselineInfantry/wander/Wander"] == 0.9
    md = (tmp_path / "occupancy.md").read_text()
    assert "| small-1-baseline | 2 |" in md and "90.0%" in md
