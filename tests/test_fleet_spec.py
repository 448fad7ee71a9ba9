"""Fleet specs: the shipped files load, unknown keys are named, bad values are refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_cli.fleet import FleetSpecError, load_fleet, parse_fleet
from swarm_cli.up import plan

REPO = Path(__file__).resolve().parents[1]

MINI = """
fleet = "t"
[host]
hierarchy = "deploy/hierarchies/mining.toml"
[sim]
[[agents]]
type = "infantry"
count = 2
"""


def test_mining_one_team_is_table_1_one_process_per_robot(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    spec = load_fleet("deploy/fleets/mining-1team.toml")
    assert {g.type: g.count for g in spec.agents} == {
        "infantry": 8, "shield": 5, "excavator": 1, "spotter": 7,
    }  # fmt: skip
    assert spec.router.endpoint == "tcp/127.0.0.1:7447"
    # the trained library of the repository, with the paper's top-level behavior
    assert spec.host.library == "deploy/library/mining" and spec.host.seed_library == "none"
    assert spec.host.root_behavior == "MultiMine"
    procs = plan(spec, "tcp/127.0.0.1:9999", REPO / "runs" / "unused")
    assert [p.role for p in procs[:3]] == ["router", "host", "sim"]
    agents = [p for p in procs if p.role == "agent"]
    assert len(agents) == 21
    for p in procs[1:]:  # everyone is a client of the router, on the chosen endpoint
        i = p.cmd.index("--connect")
        assert p.cmd[i + 1] == "tcp/127.0.0.1:9999" and "client" in p.cmd
    assert "sim:w1" in agents[0].cmd and "infantry-0" in agents[0].cmd


def test_small_fleet_inline_hierarchy_is_written_for_the_host(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(REPO)
    spec = load_fleet("deploy/fleets/small.toml")
    assert spec.hierarchy_spec().root == "Squad"
    host = plan(spec, "tcp/127.0.0.1:1", tmp_path)[1]
    path = host.cmd[host.cmd.index("--hierarchy") + 1]
    assert Path(path).exists() and "Squad" in Path(path).read_text()
    # the host keeps the world's snapshots in its training episodes, and the sim publishes them
    assert host.cmd[host.cmd.index("--world") + 1] == spec.world
    sim = next(p for p in plan(spec, "tcp/127.0.0.1:1", tmp_path) if p.role == "sim")
    assert int(sim.cmd[sim.cmd.index("--snapshot-every") + 1]) >= 1


def test_a_lockstep_host_waits_for_the_whole_fleet(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Lockstep: the host holds its first tick until every robot of the spec is in its roster
    (a roster that settled on the first agent processes would start a different run)."""
    monkeypatch.chdir(REPO)
    text = MINI.replace("[host]", "[host]\nclock = 'lockstep'")
    text += "[[agents]]\ntype = 'spotter'\ncount = 3\n"
    host = plan(parse_fleet(text), "tcp/127.0.0.1:1", tmp_path)[1]
    assert host.cmd[host.cmd.index("--wait-agents") + 1] == "5"
    realtime = plan(parse_fleet(MINI), "tcp/127.0.0.1:1", tmp_path)[1]
    assert "--wait-agents" not in realtime.cmd


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        ('fleet = "t"\nextra = 1', "'extra'"),
        ("[host]\nhierarchy = 'deploy/hierarchies/mining.toml'\nlibary = 'x'", "'libary'"),
        ("[[agents]]\ntype = 'infantry'\ncount = 2\ncolour = 'red'", "'colour'"),
        ("[[agents]]\ntype = 'infantry'\ncount = 'two'", "count"),
        ("[[agents]]\ntype = 'infantry'\ncount = 2", "twice"),
        ("[sim]\nmap = 'huge'", "sim.map"),
        ("[host]\nclock = 'sometimes'", "clock"),
    ],
)
def test_bad_specs_are_named(edit: str, needle: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    text = MINI
    head, _, _rest = edit.partition("\n")
    if head.startswith("fleet"):
        text = MINI.replace('fleet = "t"', edit)
    elif head == "[host]":
        text = MINI.replace('[host]\nhierarchy = "deploy/hierarchies/mining.toml"', edit)
    elif head == "[sim]":
        text = MINI.replace("[sim]", edit)
    else:
        text = MINI + edit
    with pytest.raises(FleetSpecError, match=needle):
        parse_fleet(text, source="x.toml")


def test_hierarchy_must_be_given_exactly_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    with pytest.raises(FleetSpecError, match="hierarchy once"):
        parse_fleet('fleet = "t"\n')
    with pytest.raises(FleetSpecError, match="hierarchy"):
        parse_fleet('fleet = "t"\n[host]\nhierarchy = "nope.toml"\n')
    with pytest.raises(FleetSpecError, match="sim hardware"):
        parse_fleet('fleet = "t"\n[host]\nhierarchy = "deploy/hierarchies/mining.toml"\n'
                    '[[agents]]\ntype = "infantry"\ncount = 1\n')  # fmt: skip
    with pytest.raises(FleetSpecError, match="not valid TOML"):
        parse_fleet("fleet = ")
    with pytest.raises(FleetSpecError, match="fleet name"):
        parse_fleet('fleet = "a/b"\n')
