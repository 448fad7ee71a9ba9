"""Modules renamed for what they hold stay importable under their old names, with a warning."""

from __future__ import annotations

import importlib
import sys

import pytest

MOVED = [
    ("swarm_agent.hierarchy_path", "swarm_agent.targets.hierarchy"),
    ("swarm_agent.hier_targets", "swarm_agent.targets.hierarchy_ids"),
    ("swarm_agent.agent_io", "swarm_agent.agent_link"),
    ("swarm_agent.domains.robot", "swarm_agent.domains.robot_context"),
    ("controller_host.runtime", "controller_host.hierarchy_runtime"),
    ("sim_bridge.sim_cli", "sim_bridge.simulate"),
]


@pytest.mark.parametrize(("old", "new"), MOVED, ids=[m[0] for m in MOVED])
def test_old_name_warns_and_reexports(old: str, new: str) -> None:
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=new.replace(".", r"\.")):
        shim = importlib.import_module(old)
    target = importlib.import_module(new)
    assert shim.__all__ == target.__all__
    assert target.__all__
    for name in target.__all__:
        assert getattr(shim, name) is getattr(target, name), name
    sys.modules.pop(old, None)


def test_targets_package_keeps_its_public_names() -> None:
    import swarm_agent.targets as targets
    from swarm_agent.targets import refs

    assert targets.__all__ == refs.__all__
    for name in refs.__all__:
        assert getattr(targets, name) is getattr(refs, name), name
