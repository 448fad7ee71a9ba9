"""Deprecated: moved to :mod:`swarm_agent.agent_link`.

Importing this module still works: it warns and re-exports that module's public names.
"""

import warnings

from swarm_agent.agent_link import *  # noqa: F403
from swarm_agent.agent_link import __all__  # noqa: F401

warnings.warn(
    "swarm_agent.agent_io moved to swarm_agent.agent_link; import from there",
    DeprecationWarning,
    stacklevel=2,
)
