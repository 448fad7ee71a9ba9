"""Targets: what behaviors and features are about.

* :mod:`swarm_agent.targets.refs`: :class:`TargetRef` (ground, param, hier, self) and
  :class:`TargetValues`, re-exported here, so ``from swarm_agent.targets import TargetRef``;
* :mod:`swarm_agent.targets.hierarchy`: the paper's ``level`` + ``subpath`` grammar and its
  resolution over a :class:`~swarm_agent.targets.hierarchy.HierarchyView`;
* :mod:`swarm_agent.targets.hierarchy_ids`: hierarchy targets to world ids per context row
  (:class:`~swarm_agent.targets.hierarchy_ids.IdHierResolver`).
"""

from swarm_agent.targets.refs import *  # noqa: F403
from swarm_agent.targets.refs import __all__  # noqa: F401
