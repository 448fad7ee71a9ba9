"""The mining world's kernels, written once and run compiled (numba) or as plain Python.

Each kernel file sits beside the module it serves (``perception_kernels.py`` beside
``perception.py``, ``rules_kernels.py`` beside ``rules.py``, ...) and marks its loops with
:func:`kernel`. Callers read kernels off the kernel module at call time (``PK.perceive(...)``),
so :func:`force` can switch every kernel, and every kernel-to-kernel call inside them, between
the numba dispatcher and the function's own Python code. There is one implementation of each
loop: no numpy twin to keep in step. The simulator runs compiled; tests run both paths
explicitly (``with jit.path(False): ...``) and compare them bit for bit.

Why compiled at all: a tick over ~650 agents is a few thousand small array operations, whose
per-call overhead in numpy, not their arithmetic, was the tick; one loop per phase does the
same work. For the same reason kernels fill buffers the caller passes rather than returning
arrays (each returned array is boxed into a new numpy object).

Bit-identity, compiled or not, and with the numpy code the kernels once replaced: kernels use
only comparisons, integer arithmetic, +, -, *, /, ``math.sqrt``, ``np.hypot`` and float ``%``
(IEEE-exact or libm's in numpy and numba alike; CPython's own ``math.hypot`` differs from libm
in the last bit, so kernels never call it). ``cos`` and ``sin`` stay in numpy in the callers
(numpy's agree with libm); ``arctan2`` is :func:`swarm_agent.libm.arctan2`, the C library's,
since numpy's SVML loop on AVX-512 CPUs differs from it in the last bit. Random numbers
are drawn with numpy between kernel calls, in the same order and counts as ever. Loops visit
rows in ascending order, the order numpy's ``add.at`` accumulated in.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numba
import numpy as np

__all__ = ["compiled", "dispatchers", "force", "kernel", "path"]

F = TypeVar("F", bound=Callable[..., Any])

_jit = numba.njit(cache=True, nogil=True)
_compiled = True
# Every kernel: (python version, numba dispatcher), and the namespaces that hold kernels by
# name (the defining modules and any module importing a kernel from another kernel file).
_BY_ID: dict[int, tuple[Callable[..., Any], Any]] = {}
_SPACES: list[dict[str, Any]] = []


def _python_version(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` as the Python path runs it: quiet about floating-point events, like compiled
    code (numpy scalars warn where numba silently makes inf or NaN)."""

    @functools.wraps(fn)
    def quiet(*args: Any) -> Any:
        with np.errstate(all="ignore"):
            return fn(*args)

    return quiet


def kernel(fn: F) -> F:
    """Mark ``fn`` as a kernel: returns what the current path runs (see :func:`force`)."""
    py, disp = _python_version(fn), _jit(fn)
    _BY_ID[id(py)] = _BY_ID[id(disp)] = (py, disp)
    if not any(ns is fn.__globals__ for ns in _SPACES):
        _SPACES.append(fn.__globals__)
    return disp if _compiled else py  # type: ignore[return-value]


def compiled() -> bool:
    """Whether kernels run compiled (the default)."""
    return _compiled


def force(on: bool) -> None:
    """Run every kernel compiled (True) or as plain Python (False).

    Rebinds each kernel name in every kernel module, so a kernel's calls to other kernels take
    the same path as the kernel itself.
    """
    global _compiled
    _compiled = bool(on)
    for ns in _SPACES:
        for name, val in list(ns.items()):
            pair = _BY_ID.get(id(val))
            if pair is not None and (val is pair[0] or val is pair[1]):
                ns[name] = pair[1] if _compiled else pair[0]


@contextlib.contextmanager
def path(on: bool) -> Iterator[None]:
    """``with path(False):`` runs the block on the Python path, then restores the previous one."""
    before = _compiled
    force(on)
    try:
        yield
    finally:
        force(before)


def dispatchers() -> list[Any]:
    """The numba dispatcher of every kernel (for JIT cache statistics)."""
    seen: dict[int, Any] = {}
    for _, disp in _BY_ID.values():
        seen[id(disp)] = disp
    return list(seen.values())
