"""The ``swarm`` command: every (sub)command has --help with an example; the forage demo runs."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from collections.abc import Iterator

import pytest

from swarm_cli.main import build_parser, main


def _commands(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[str, ...]]:
    yield path
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, (*path, name))


COMMANDS = list(_commands(build_parser()))


def test_there_are_subcommands() -> None:
    assert ("demo",) in COMMANDS and ("demo", "forage") in COMMANDS


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(("swarm", *p)))
def test_every_command_has_help_with_an_example(
    path: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as ei:
        main([*path, "--help"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    m = re.search(r"^examples?:\n", out, re.MULTILINE)
    assert m, f"no 'example:' section in the help of swarm {' '.join(path)}"
    # The examples include a copy-paste command line for this very command.
    cmd = " ".join(("swarm", *path))
    lines = [ln.strip() for ln in out[m.end() :].splitlines()]
    assert any(ln == cmd or ln.startswith(cmd + " ") for ln in lines), out[m.start() :]


def test_swarm_help_as_a_process() -> None:
    p = subprocess.run(
        [sys.executable, "-m", "swarm_cli.main", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0
    assert "example:" in p.stdout and "demo" in p.stdout


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_demo_forage_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "forage", "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2
    assert 0 <= result["learned_successes"] <= 2
    assert 0 <= result["demonstrator_successes"] <= 2
    assert set(result["samples"]) == {"GoTo", "Forage"}


def test_demo_forage_rejects_zero_episodes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "forage", "--episodes", "0"]) == 2
    assert "episodes" in capsys.readouterr().out
