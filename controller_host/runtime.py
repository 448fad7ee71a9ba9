"""Deprecated: moved to :mod:`controller_host.hierarchy_runtime`.

Importing this module still works: it warns and re-exports that module's public names.
"""

import warnings

from controller_host.hierarchy_runtime import *  # noqa: F403
from controller_host.hierarchy_runtime import __all__  # noqa: F401

warnings.warn(
    "controller_host.runtime moved to controller_host.hierarchy_runtime; import from there",
    DeprecationWarning,
    stacklevel=2,
)
