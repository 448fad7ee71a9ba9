"""Test your own robots, domains and lessons against a real simulated fleet.

:func:`start_fleet` runs a fleet spec's processes (router, host, sim bridge, agents) on a free
loopback port with the code ``swarm up`` uses and hands back a :class:`Fleet` to command, train
and observe it. The pytest plugin (:mod:`swarm_cli.testing.pytest_plugin`, registered as the
``pytest11`` entry point ``hitab_swarm``) wraps it in the ``swarm_fleet`` fixture and attaches
the fleet's logs to a failing test's report. See docs/testing.md.

The names are loaded on first use, so that pytest loading the plugin in any project costs no
import of zenoh, the host or the simulator.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from swarm_cli.testing.fleet import (
        Fleet,
        FleetError,
        FleetFactory,
        load_spec,
        prepare_fleet,
        start_fleet,
    )

__all__ = ["Fleet", "FleetError", "FleetFactory", "load_spec", "prepare_fleet", "start_fleet"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("swarm_cli.testing.fleet"), name)
    raise AttributeError(f"module 'swarm_cli.testing' has no attribute {name!r}")
