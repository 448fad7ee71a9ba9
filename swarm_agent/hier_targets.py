"""Deprecated: moved to :mod:`swarm_agent.targets.hierarchy_ids`.

Importing this module still works: it warns and re-exports that module's public names.
"""

import warnings

from swarm_agent.targets.hierarchy_ids import *  # noqa: F403
from swarm_agent.targets.hierarchy_ids import __all__  # noqa: F401

warnings.warn(
    "swarm_agent.hier_targets moved to swarm_agent.targets.hierarchy_ids; import from there",
    DeprecationWarning,
    stacklevel=2,
)
