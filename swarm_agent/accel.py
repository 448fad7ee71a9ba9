"""Whether the engine's compiled kernels (:mod:`swarm_agent._kernels`) are in use.

The engine's tick is thousands of small numpy calls (a few µs each whatever the size); numba
loops do the same work in one call each. But numba costs a process ~65 MiB, and a robot
process must not pay that (docs/decisions.md), so the kernels are used only where numba is
loaded anyway: in the batch runner, whose world already compiled its own kernels. Elsewhere
the numpy code runs. Both paths give bit-identical results (tests/swarm_agent/test_kernels.py),
so which one runs never changes a trajectory, and a batch run and a distributed one still agree.

:func:`kernels` returns the kernel module or None; :func:`force` overrides the choice (tests).
:data:`loaded` is the module once :func:`kernels` has chosen it (None before, and whenever the
numpy path is to run): hot callers write ``accel.loaded or accel.kernels()``, an attribute read
instead of a Python-level call (about a hundred a tick in a batch run).
"""

from __future__ import annotations

import sys
from types import ModuleType

__all__ = ["force", "kernels", "loaded"]

#: the kernel module when it is in use and loaded, else None (see the module docstring)
loaded: ModuleType | None = None
_forced: bool | None = None


def kernels() -> ModuleType | None:
    """The compiled kernel module when it is to be used, else None (take the numpy path)."""
    if loaded is not None:
        return loaded
    if _forced is False or (_forced is None and "numba" not in sys.modules):
        return None
    return _load()


def _load() -> ModuleType:
    global loaded
    from swarm_agent import _kernels

    loaded = _kernels
    return loaded


def force(on: bool | None) -> None:
    """Use the kernels (True), never (False) or when numba is already loaded (None, default)."""
    global loaded, _forced
    _forced = on
    loaded = None
    if on:
        _load()
