"""``swarm scale`` through the real entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from controller_host.scaler import ScaledHierarchy
from swarm_cli.main import main

REPO = Path(__file__).resolve().parents[2]
MINING = str(REPO / "deploy" / "hierarchies" / "mining.toml")
FORAGE = str(REPO / "deploy" / "hierarchies" / "forage.toml")


def test_json_two_teams(capsys: pytest.CaptureFixture[str]) -> None:
    agents = ["infantry=16", "shield=10", "excavator=2", "spotter=14"]
    assert main(["scale", MINING, "--agents", *agents, "--json"]) == 0
    out = capsys.readouterr()
    assert out.err == ""
    d = json.loads(out.out)
    assert d["allocated"] == {"infantry": 16, "shield": 10, "spotter": 14, "excavator": 2}
    assert d["unallocated"] == {"infantry": 0, "shield": 0, "spotter": 0, "excavator": 0}
    h = ScaledHierarchy.from_dict(d)  # the output is a valid, decodable hierarchy
    assert h.controller_counts()["Mining"] == 2
    ids = set(h.placement())
    assert ids == {f"{t}-{i}" for t, n in d["allocated"].items() for i in range(n)}
    assert d["root"]["type"] == "MultiMine" and d["root"]["path"] == "0"


def test_tree_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scale", FORAGE, "--agents", "forager=5", "scout=1"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "Forage@0"
    assert "[0] forager x4 (1/2/4): forager-0 forager-1 forager-2 forager-3" in out
    assert "[1] scout x1 (1/1/2): scout-0" in out
    assert "unallocated: forager 1, scout 0" in out


def test_unmet_minimum_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    agents = ["infantry=8", "shield=5", "spotter=7"]  # no excavator
    assert main(["scale", MINING, "--agents", *agents]) == 2
    out = capsys.readouterr()
    assert out.out == ""
    lines = out.err.splitlines()
    assert len(lines) == 1
    assert "Mining.groups[1] (excavator) needs 1 excavator, 0 available" in lines[0]


def test_bad_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'root = "A"\n[controllers.A]\ngroups = [ { of = "x", min = 5, pref = 3, max = 6 } ]\n'
    )
    assert main(["scale", str(bad), "--agents", "x=9"]) == 2
    err = capsys.readouterr().err
    assert "controllers.A.groups[0]: min 5 > pref 3" in err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize(
    ("agents", "message"),
    [
        (["forager=2", "archer=1"], "unknown agent type 'archer'"),
        (["forager=two"], "expected TYPE=N"),
        (["forager=-1"], "expected TYPE=N"),
        (["forager"], "expected TYPE=N"),
        (["forager=1", "forager=2"], "given twice"),
    ],
)
def test_bad_agents(agents: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scale", FORAGE, "--agents", *agents]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1


def test_installed_console_script() -> None:
    swarm = Path(sys.executable).parent / "swarm"
    agents = ["infantry=32", "shield=20", "excavator=4", "spotter=28"]
    proc = subprocess.run(
        [str(swarm), "scale", MINING, "--agents", *agents, "--json"],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    h = ScaledHierarchy.from_dict(json.loads(proc.stdout))
    assert h.controller_counts() == {
        "MultiMine": 1, "Locating": 4, "Mining": 4, "Defense": 16, "Support": 16,
    }  # fmt: skip
    short = subprocess.run(
        [str(swarm), "scale", MINING, "--agents", "infantry=7", "shield=5", "excavator=1",
         "spotter=7"],
        capture_output=True, text=True, check=False, timeout=60,
    )  # fmt: skip
    assert short.returncode == 2
    assert short.stdout == ""
    assert len(short.stderr.splitlines()) == 1 and "needs 1 infantry" in short.stderr
