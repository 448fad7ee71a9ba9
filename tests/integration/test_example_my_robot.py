"""The worked example, examples/my_robot: a third party's package (its own pyproject.toml) with
a domain and a driver registered as entry points, installed into this interpreter's
environment, listed by ``swarm plugins``, and its own test suite -- conformance of both plugins
and a fleet trained by a lesson over Zenoh through the ``swarm_fleet`` fixture -- passing.

The install is a session fixture (``pip install --no-deps -e examples/my_robot``, skipped when
that editable install is already there): docs/decisions.md says why not a dev-extra path
dependency.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .harness import REPO, SWARM

pytestmark = pytest.mark.integration

EXAMPLE = REPO / "examples" / "my_robot"


def _installed_here() -> bool:
    """Whether my-robot is installed editable from this checkout's examples/my_robot."""
    try:
        raw = md.distribution("my-robot").read_text("direct_url.json")
    except md.PackageNotFoundError:
        return False
    if not raw:
        return False
    url = json.loads(raw).get("url", "")
    return url.removeprefix("file://").rstrip("/") == str(EXAMPLE)


@pytest.fixture(scope="session")
def my_robot_installed() -> Path:
    """examples/my_robot installed (editable) into the environment running the tests."""
    if not _installed_here():
        cmd = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "-e", str(EXAMPLE)]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
        assert _installed_here(), "pip installed my-robot, but not from examples/my_robot"
        _see_the_install()
    return EXAMPLE


def _see_the_install() -> None:
    """Make this already-running interpreter import what pip just installed, as a new one
    would: its entry points are visible at once (importlib.metadata reads the files), so
    in-process commands such as ``swarm plugins`` load my_robot, which must be importable
    from this checkout, not from a copy an earlier install left on ``sys.path``."""
    for name in [m for m in sys.modules if m == "my_robot" or m.startswith("my_robot.")]:
        del sys.modules[name]
    if str(EXAMPLE) in sys.path:
        sys.path.remove(str(EXAMPLE))
    sys.path.insert(0, str(EXAMPLE))
    importlib.invalidate_caches()


def test_swarm_plugins_lists_the_examples_domain_and_driver(my_robot_installed: Path) -> None:
    r = subprocess.run([*SWARM, "plugins", "--json"], capture_output=True, text=True,
                       timeout=120, check=False)  # fmt: skip
    assert r.returncode == 0, r.stderr
    table = json.loads(r.stdout)
    domains = {d["name"]: d for d in table["domains"]}
    drivers = {d["name"]: d for d in table["drivers"]}
    assert {"mining", "forage", "my_robot"} <= set(domains)
    assert {"sim", "loopback", "point_robot"} <= set(drivers)
    mine = domains["my_robot"]
    assert mine["dist"] == "my-robot" and mine["context"] == "robot"
    assert mine["behaviors"] == ["GoTo", "Stop"] and mine["features"] == ["DistanceTo", "Sees"]
    assert mine["targets"] == ["Beacon", "Home"] and mine["agent_types"] == ["rover"]
    assert drivers["point_robot"]["entry_point"] == "my_robot.driver:PointRobotDriver"


def test_the_examples_own_suite_passes(my_robot_installed: Path) -> None:
    """Run as its authors would: pytest in the example's folder, with hitab-swarm's pytest
    plugin found through its pytest11 entry point."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
        cwd=my_robot_installed, capture_output=True, text=True, timeout=600, env=env,
        check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
    assert "3 passed" in r.stdout, r.stdout[-2000:]
