"""Deprecated: moved to :mod:`swarm_agent.domains.robot_context`.

Importing this module still works: it warns and re-exports that module's public names.
"""

import warnings

from swarm_agent.domains.robot_context import *  # noqa: F403
from swarm_agent.domains.robot_context import __all__  # noqa: F401

warnings.warn(
    "swarm_agent.domains.robot moved to swarm_agent.domains.robot_context; import from there",
    DeprecationWarning,
    stacklevel=2,
)
