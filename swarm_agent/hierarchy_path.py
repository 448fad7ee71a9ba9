"""Deprecated: moved to :mod:`swarm_agent.targets.hierarchy`.

Importing this module still works: it warns and re-exports that module's public names.
"""

import warnings

from swarm_agent.targets.hierarchy import *  # noqa: F403
from swarm_agent.targets.hierarchy import __all__  # noqa: F401

warnings.warn(
    "swarm_agent.hierarchy_path moved to swarm_agent.targets.hierarchy; import from there",
    DeprecationWarning,
    stacklevel=2,
)
