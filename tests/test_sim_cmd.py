"""``swarm sim run`` with learned behaviors from the repository's trained library."""

from __future__ import annotations

import json

import pytest

from swarm_cli.main import main


@pytest.mark.parametrize("behavior", ["hierarchy", "baseline"])
def test_sim_run_learned_behavior_prints_ore(
    behavior: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(["sim", "run", "--behavior", behavior, "--steps", "60", "--seed", "2", "--json"]) == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert res["behavior"] == behavior and res["steps"] == 60 and res["ore"] >= 0.0
    assert res["allocation"] == behavior  # Table 1's h / b allocation follows the behavior
    assert res["agents"] == 21  # both allocations have 21 mining agents per team


def test_sim_run_is_deterministic_for_a_seed(capsys: pytest.CaptureFixture[str]) -> None:
    outs = []
    for _ in range(2):
        assert main(["sim", "run", "--behavior", "hierarchy", "--steps", "150", "--json"]) == 0
        res = json.loads(capsys.readouterr().out)
        outs.append((res["ore"], res["losses"], res["archer_deaths"]))
    assert outs[0] == outs[1]


def test_unknown_behavior_names_the_learned_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "run", "--behavior", "Nope", "--steps", "5"]) == 2
    err = capsys.readouterr().err
    assert "Nope" in err and "hierarchy" in err and "random" in err
