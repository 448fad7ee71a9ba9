"""Domains and drivers as entry-point plugins: the shipped ones are found like a third party's,
unknown or broken ones are named with the installed ones listed, and every command line and
fleet spec that names them refuses a bad name before doing anything else."""

from __future__ import annotations

import argparse
import importlib.metadata as md
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_agent import plugins
from swarm_agent.drivers import DriverError, DriverOptions, load_driver
from swarm_agent.plugins import (
    DOMAIN_GROUP,
    DRIVER_GROUP,
    Domain,
    PluginError,
    installed,
    load_domain,
    load_driver_factory,
)
from swarm_agent.registry import Registry
from swarm_agent.robot_runtime import RobotRuntime
from swarm_agent.wire.codec import EncodeError
from swarm_agent.wire.messages import AgentState
from swarm_cli.fleet import FleetSpecError, parse_fleet
from swarm_cli.main import main as swarm
from swarm_cli.up import plan

REPO = Path(__file__).resolve().parents[2]


def test_the_shipped_plugins_are_entry_points_of_the_distribution() -> None:
    doms, drvs = installed(DOMAIN_GROUP), installed(DRIVER_GROUP)
    assert {"mining", "forage"} <= set(doms) and {"sim", "loopback"} <= set(drvs)
    assert doms["mining"].dist == "hitab-swarm"
    assert doms["mining"].value == "swarm_agent.domains.mining.plugin:DOMAIN"
    mining = load_domain("mining")
    assert load_domain() is mining  # the default domain
    assert mining.actions[0] == "none" and "attack" in mining.actions
    assert mining.percepts.index("ore") == mining.type_code("ore")
    assert "GoTo" in mining.behaviors and "DistanceTo" in mining.features
    assert load_domain("forage").context == "world"
    assert load_driver_factory("loopback").__name__ == "LoopbackDriver"


def test_unknown_plugins_are_named_with_the_installed_ones() -> None:
    with pytest.raises(PluginError, match=r"unknown domain 'nope' \(installed domains: .*mining"):
        load_domain("nope")
    with pytest.raises(PluginError, match=r"unknown driver 'nope' \(installed drivers: .*sim"):
        load_driver_factory("nope")
    with pytest.raises(DriverError, match=r"unknown driver 'nope'.*loopback"):
        load_driver("nope", DriverOptions())


def _fake_entry_points(monkeypatch: pytest.MonkeyPatch, group: str, name: str, value: str) -> None:
    real = md.entry_points

    def fake(**kw: str) -> object:
        eps = list(real(**kw))
        if kw.get("group") == group:
            eps.append(md.EntryPoint(name, value, group))
        return eps

    monkeypatch.setattr(plugins.md, "entry_points", fake)


def test_a_broken_or_wrong_plugin_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_entry_points(monkeypatch, DOMAIN_GROUP, "broken", "no_such_pkg_xyz.mod:DOMAIN")
    with pytest.raises(PluginError, match=r"domain 'broken' \(no_such_pkg_xyz.mod:DOMAIN\) cannot"):
        load_domain("broken")
    _fake_entry_points(monkeypatch, DOMAIN_GROUP, "notone", "swarm_agent.registry:Registry")
    with pytest.raises(PluginError, match=r"not a swarm_agent\.plugins\.Domain"):
        load_domain("notone")
    rc = swarm(["plugins", "--json"])
    assert rc == 1  # swarm plugins lists the broken one with its error, and says so


def test_a_domain_checks_what_it_declares() -> None:
    reg = Registry("t")
    with pytest.raises(PluginError, match="no safe behavior 'Stop'"):
        Domain("t", reg, percepts=("bot",))

    @reg.behavior("Stop")
    def _stop(ctx: object, idx: np.ndarray, targets: object) -> None:
        pass

    with pytest.raises(PluginError, match=r"agent types \['car'\] are not percept types"):
        Domain("t", reg, percepts=("bot",), agent_types=("car",))
    with pytest.raises(PluginError, match="percept names must be unique"):
        Domain("t", reg, percepts=("bot", "bot"))
    with pytest.raises(PluginError, match="context"):
        Domain("t", reg, percepts=("bot",), context="cloud")
    with pytest.raises(PluginError, match="actions must start with 'none'"):
        Domain("t", reg, percepts=("bot",), actions=("kick", "none"))
    with pytest.raises(PluginError, match=r"action names \['Kick!'\] are not wire action names"):
        Domain("t", reg, percepts=("bot",), actions=("none", "Kick!"))
    d = Domain("t", reg, percepts=("bot", "rock"), actions=("none", "kick"), agent_types=("bot",))
    assert d.type_code("rock") == 1 and d.action_code("kick") == 1
    with pytest.raises(ValueError, match=r"unknown t object type 'tree' \(known: bot, rock\)"):
        d.type_code("tree")
    assert json.loads(json.dumps(d.describe()))["behaviors"] == ["Stop"]


def test_a_batch_world_domain_does_not_run_on_robots() -> None:
    with pytest.raises(ValueError, match=r"forage.*own batch world"):
        RobotRuntime(np.arange(2), seed=0, library=None, domain=load_domain("forage"))


def _agent_args(*argv: str) -> argparse.Namespace:
    from swarm_cli.agent_cmd import register

    p = argparse.ArgumentParser()
    register(p.add_subparsers(dest="command"))
    return p.parse_args(["agent", *argv])


def test_swarm_agent_refuses_an_unknown_or_batch_domain_before_connecting(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from swarm_cli.agent_cmd import run

    assert run(_agent_args("--domain", "nope", "--driver", "loopback")) == 2
    err = capsys.readouterr().err
    assert "unknown domain 'nope'" in err and "mining" in err
    assert run(_agent_args("--domain", "forage", "--driver", "loopback")) == 2
    assert "batch world" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # --driver and --hardware exclude each other
        _agent_args("--driver", "loopback", "--hardware", "sim:w1")
    cfg = __import__("swarm_cli.agent_cmd", fromlist=["x"]).config_from_args(
        _agent_args("--driver", "loopback", "--driver-arg", "speed=2", "--id", "b1")
    )
    assert (cfg.driver, cfg.domain, dict(cfg.driver_args), cfg.robot_ids) == (
        "loopback", "mining", {"speed": "2"}, ("b1",)
    )  # fmt: skip


def test_a_loopback_robot_of_the_wrong_domain_type_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown mining object type 'rover'"):
        load_driver("loopback", DriverOptions(agent_type="rover", domain=load_domain("mining")))
    with pytest.raises(DriverError, match=r"robot type\(s\) \['ore'\] are not robot types"):
        load_driver("loopback", DriverOptions(agent_type="ore", domain=load_domain("mining")))


def test_the_host_refuses_an_unknown_domain() -> None:
    from controller_host.host import HostConfig, HostProcess
    from controller_host.spec import load_spec

    cfg = HostConfig("f", load_spec(REPO / "deploy/hierarchies/forage.toml"), None, domain="no")
    with pytest.raises(PluginError, match="unknown domain 'no'"):
        HostProcess(cfg, session=None)  # type: ignore[arg-type]


LOOP = """
fleet = "t"
domain = "mining"
[host]
hierarchy = "deploy/hierarchies/mining.toml"
[[agents]]
type = "infantry"
count = 2
driver = "loopback"
driver_args = ["speed=2"]
"""


def test_fleet_specs_name_domains_and_drivers(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(REPO)
    spec = parse_fleet(LOOP)
    assert spec.domain == "mining" and spec.agents[0].hardware == "loopback"
    agents = [p for p in plan(spec, "tcp/127.0.0.1:1", tmp_path) if p.role == "agent"]
    cmd = list(agents[0].cmd)
    assert cmd[cmd.index("--driver") + 1] == "loopback" and "--hardware" not in cmd
    assert cmd[cmd.index("--driver-arg") + 1] == "speed=2"
    assert cmd[cmd.index("--domain") + 1] == "mining"
    host = plan(spec, "tcp/127.0.0.1:1", tmp_path)[1]
    assert host.cmd[host.cmd.index("--domain") + 1] == "mining"
    for edit, needle in [
        ('domain = "nope"', r"domain: unknown domain 'nope' \(installed domains: .*mining"),
        ('domain = "forage"', "batch world"),
        ('driver = "nope"', r"driver: unknown driver 'nope' \(installed drivers: .*loopback"),
        ('driver = "loopback"\nhardware = "sim"', "not both"),
    ]:
        key = edit.split(" ")[0]
        text = "\n".join(x for x in LOOP.splitlines() if not x.startswith(key))
        text = text.replace('fleet = "t"', f'fleet = "t"\n{edit}') if key == "domain" else \
            text.replace("count = 2", f"count = 2\n{edit}")  # fmt: skip
        with pytest.raises(FleetSpecError, match=needle):
            parse_fleet(text)


def test_swarm_plugins_lists_domains_and_drivers(capsys: pytest.CaptureFixture[str]) -> None:
    assert swarm(["plugins"]) == 0
    out = capsys.readouterr().out
    assert "mining" in out and "forage" in out and "loopback" in out and "sim " in out
    assert "behaviors (" in out and "runs on: world" in out


def test_state_extension_fields_must_be_x_names() -> None:
    st = AgentState("a1", "infantry", 3, 0.5)
    assert b"x_rejects" in st.to_wire(extra={"x_rejects": 2})
    with pytest.raises(EncodeError, match="must start with 'x_'"):
        st.to_wire(extra={"rejects": 2})


def test_no_library_module_parses_the_command_line() -> None:
    """argparse lives in swarm_cli (and the example scripts), not in the library packages."""
    offenders = [
        str(p.relative_to(REPO))
        for pkg in ("swarm_agent", "controller_host", "sim_bridge", "swarm_record")
        for p in sorted((REPO / pkg).rglob("*.py"))
        if "import argparse" in p.read_text("utf-8")
    ]
    assert offenders == []


def test_the_agent_imports_no_simulator() -> None:
    """The robot side reaches the simulator's driver only through its plugin name: building
    an agent on the loopback driver loads nothing of sim_bridge."""
    code = (
        "import sys\n"
        "from swarm_agent.agent_process import AgentProcess\n"
        "from swarm_agent.drivers import DriverOptions, load_driver\n"
        "AgentProcess(load_driver('loopback', DriverOptions(count=2)))\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('sim_bridge', 'swarm_cli'))\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
