"""pytest plugin of hitab-swarm: fleet fixtures for simulated-hardware integration tests.

Installed with the package as the ``pytest11`` entry point ``hitab_swarm``, so any project's
tests get it without configuration (``pytest -p no:hitab_swarm`` turns it off). The stable API:

``swarm_fleet`` (fixture, function scope): a factory ``swarm_fleet(spec, **options) -> Fleet``.
    ``spec`` is a FleetSpec, a fleet-spec file or TOML text. Options (all keyword): ``world``,
    ``seed`` (the sim's), ``secure`` (default False, or True for every fleet with
    ``--swarm-secure``), ``library``, ``host_args``, ``env``, ``cwd``, ``ready_timeout``,
    ``formed`` (default True: return only once :meth:`Fleet.wait_formed` succeeded) and
    ``form_timeout`` (60 s). Each fleet runs on its own free loopback port, its files under the
    test's ``tmp_path``; it is stopped after the test, and the test errors at teardown if a
    process of the fleet did not exit cleanly (``check_exit=False`` to allow it).

The :class:`~swarm_cli.testing.Fleet` handle: ``.client`` (TrainerClient: command, train,
observe), ``.session``, ``.wait_formed(timeout)``, ``.states()``, ``.roles()``,
``.controller_states()``, ``.events()``, ``.hierarchy()``, ``.host_stats()``, ``.sim_info()``,
``.live()``, ``.wait_until(pred, timeout, what)``, ``.switch_when_ready(lesson, state)``,
``.logs``, ``.log(name)``, ``.options(id)``, ``.stop()``. Fleets for a whole module come from
:func:`swarm_cli.testing.start_fleet` in a module-scoped fixture that yields the Fleet.

When a test fails (setup, call or teardown), the logs of every fleet it used -- made by
``swarm_fleet`` or handed to it by any fixture that returns a Fleet -- are attached to its report
as a section ``fleet <name> log`` (the last ``--swarm-log-lines`` lines, 400 by default; the
whole log is in the file named at the top of the section).

Example::

    def test_robots_join(swarm_fleet):
        fleet = swarm_fleet("deploy/fleets/small.toml", seed=3)
        snap = fleet.hierarchy()
        assert snap.root["type"] == "Squad"
        fleet.wait_until(lambda: fleet.roles().get("infantry-0"), 10, "infantry-0's role")
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:  # the fleet code (zenoh, the host, the sim) loads when a test asks for a fleet
    from swarm_cli.fleet import FleetSpec
    from swarm_cli.testing.fleet import Fleet, FleetFactory

__all__ = ["pytest_addoption", "pytest_configure", "pytest_runtest_makereport", "swarm_fleet"]

_FLEETS = pytest.StashKey[list["Fleet"]]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hitab-swarm", "hitab-swarm fleet fixtures")
    group.addoption(
        "--swarm-secure",
        action="store_true",
        default=False,
        help="run every swarm_fleet fleet with the secure profile (TLS + ACL)",
    )
    group.addoption(
        "--swarm-log-lines",
        type=int,
        default=400,
        metavar="N",
        help="lines of each fleet's log attached to a failing test (default 400)",
    )


def _terminated(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"pytest got signal {signum} (SIGTERM): stopping, fleets torn down")


def pytest_configure(config: pytest.Config) -> None:
    """A pytest stopped by SIGTERM (``timeout``, a CI runner's cancel, ``kill``) tears its
    fleets down as Ctrl-C does, instead of dying with their processes still running: the
    fleets' processes are in sessions of their own, so nothing else would stop them. Only when
    nobody else handles SIGTERM (``-p no:hitab_swarm`` turns it off with the plugin)."""
    in_main = threading.current_thread() is threading.main_thread()
    if in_main and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _terminated)


@pytest.fixture
def swarm_fleet(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[FleetFactory]:
    """Start fleets for this test: ``swarm_fleet(spec, **options) -> Fleet`` (module docstring)."""
    from swarm_cli.testing.fleet import FleetError, prepare_fleet

    fleets = request.node.stash.setdefault(_FLEETS, [])
    checks: list[tuple[Fleet, bool]] = []
    default_secure = bool(request.config.getoption("swarm_secure", False))

    def start(
        spec: FleetSpec | str | os.PathLike[str],
        *,
        formed: bool = True,
        form_timeout: float = 60.0,
        check_exit: bool = True,
        **options: Any,
    ) -> Fleet:
        options.setdefault("secure", default_secure)
        run_dir = tmp_path / f"fleet{len(fleets)}"
        fleet = prepare_fleet(spec, run_dir=run_dir, **options)
        fleets.append(fleet)  # before it starts: a fleet that fails to start has logs too
        fleet.start()  # stops the fleet again if it raises
        checks.append((fleet, check_exit))
        if formed:
            fleet.wait_formed(form_timeout)
        return fleet

    try:
        yield start
    finally:
        for fleet in reversed(fleets):  # also one interrupted while it started
            fleet.stop()
        bad = [f"fleet {f.name}: {f.unclean_exits()}" for f, check in checks
               if check and f.unclean_exits()]  # fmt: skip
    if bad:
        raise FleetError("processes did not exit cleanly: " + "; ".join(bad))


def _fleets_of(item: pytest.Item) -> list[Fleet]:
    out = list(item.stash.get(_FLEETS, []))
    mod = sys.modules.get("swarm_cli.testing.fleet")  # not imported: no fleet was made
    if mod is not None:
        for value in getattr(item, "funcargs", {}).values():
            if isinstance(value, mod.Fleet) and value not in out:
                out.append(value)
    return out


def _section(fleet: Fleet, lines: int) -> str:
    text = fleet.logs.splitlines()
    head = f"{fleet.log_path} ({len(text)} lines"
    head += f", the last {lines} below)" if len(text) > lines else ")"
    return "\n".join([head, *text[-lines:]])


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    """Attach the logs of the fleets a failing test used to its report."""
    report = yield
    if report.failed:
        lines = max(1, int(item.config.getoption("swarm_log_lines", 400)))
        for fleet in _fleets_of(item):
            report.sections.append((f"fleet {fleet.name} log", _section(fleet, lines)))
    return report
