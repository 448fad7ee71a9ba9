"""Deprecated: moved to :mod:`sim_bridge.simulate`.

Importing this module still works: it warns and re-exports that module's public names.
"""

import warnings

from sim_bridge.simulate import *  # noqa: F403
from sim_bridge.simulate import __all__  # noqa: F401

warnings.warn(
    "sim_bridge.sim_cli moved to sim_bridge.simulate; import from there",
    DeprecationWarning,
    stacklevel=2,
)
