"""Kernels written once, run either as plain Python or compiled with numba.

A *kernel module* (``swarm_agent/engine/grouping_kernels.py``,
``swarm_agent/domains/robot_context_kernels.py``, ``swarm_agent/domains/mining/kernels.py``...)
holds scalar loops over arrays, each marked :func:`kernel`, and never imports numba. Its users
never call it directly; they read the functions off a :class:`KernelSet`::

    K = accel.KernelSet("swarm_agent.domains.mining.kernels")
    ...
    K.approach(tpos, valid, ...)

A set's attributes are the module's own functions on the *python* path, and numba-compiled
copies of the same code on the *compiled* path, so there is one implementation of every kernel
and no numpy twin kept in step by hand. Which path runs:

* compiled in a process that has loaded numba anyway (a batch runner, whose world's kernel
  sets, made with ``prefer_compiled=True``, load it and run compiled), python elsewhere: a
  robot process does not pay numba's ~65 MiB (docs/decisions.md). That is the default, decided
  on first use;
* :func:`force` picks one explicitly (tests run both; a runner may pin one).

Both paths give bit-identical results: the kernels use comparisons, integer arithmetic, + - * /,
``np.hypot`` and ``np.fmod`` (libm's, in numpy and in numba alike; CPython's ``math.hypot`` is
its own algorithm and differs in the last bit, so kernels never call it). Transcendental
functions numpy may run as SVML (``arctan2``, ``log2``) come from :mod:`swarm_agent.libm`, the
C library's on both paths. tests run every kernel
on both paths and compare bytes (tests/swarm_agent/test_engine_kernels.py).
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

__all__ = ["KernelSet", "compiled", "dispatchers", "force", "kernel"]

F = TypeVar("F", bound=Callable[..., Any])

_forced: bool | None = None
_chosen: bool | None = None
_SETS: list[KernelSet] = []
_COMPILED: dict[str, dict[str, Any]] = {}


def kernel(fn: F) -> F:
    """Mark ``fn`` as a kernel of its module (compiled with the module on the compiled path)."""
    fn.__kernel__ = True  # type: ignore[attr-defined]
    return fn


def compiled() -> bool:
    """Whether kernel sets serve compiled code (choosing now, if nothing chose yet)."""
    global _chosen
    if _forced is not None:
        return _forced
    if _chosen is None:
        _chosen = "numba" in sys.modules
    return _chosen


def force(on: bool | None) -> None:
    """Serve compiled kernels (True), plain Python ones (False), or choose by whether numba is
    loaded at the next use (None, the default)."""
    global _forced, _chosen
    _forced = on
    _chosen = None
    for s in _SETS:
        s._reset()


def dispatchers() -> list[Any]:
    """The numba dispatcher of every kernel compiled so far (for JIT cache statistics)."""
    return [f for fns in _COMPILED.values() for f in fns.values()]


def _python_version(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` as the python path runs it: without floating-point warnings, as compiled code
    runs (numpy scalars warn where numba wraps uint64 hashes or computes inf - inf)."""

    def quiet(*args: Any) -> Any:
        with np.errstate(all="ignore"):
            return fn(*args)

    quiet.__doc__ = fn.__doc__
    quiet.__name__ = fn.__name__
    quiet.__qualname__ = fn.__qualname__
    quiet.__wrapped__ = fn  # type: ignore[attr-defined]
    return quiet


def _is_kernel(x: Any) -> bool:
    return isinstance(x, types.FunctionType) and getattr(x, "__kernel__", False)


def _compile_module(name: str) -> dict[str, Any]:
    """The kernels of module ``name`` compiled: copies of each function whose globals see the
    compiled versions of every kernel they call (their own module's and imported ones)."""
    done = _COMPILED.get(name)
    if done is not None:
        return done
    import numba

    jit = numba.njit(cache=True, nogil=True)
    src = importlib.import_module(name)
    ns: dict[str, Any] = dict(vars(src))
    ns["__name__"] = f"{name}[compiled]"
    own = [k for k, v in ns.items() if _is_kernel(v) and v.__module__ == name]
    for k, v in list(ns.items()):
        if _is_kernel(v) and v.__module__ != name:  # a kernel imported from another module
            ns[k] = _compile_module(v.__module__)[v.__name__]
    for k in own:
        f = ns[k]
        copy = types.FunctionType(f.__code__, ns, f.__name__, f.__defaults__, f.__closure__)
        copy.__qualname__ = f.__qualname__
        copy.__doc__ = f.__doc__
        copy.__module__ = name
        ns[k] = jit(copy)
    out = {k: ns[k] for k in own}
    _COMPILED[name] = out
    return out


class KernelSet:
    """The kernels of one module, on the path :func:`compiled` chooses.

    Attributes are installed on first use (and again after :func:`force`), so reading one is a
    plain attribute read.
    """

    def __init__(self, module: str, *, prefer_compiled: bool = False) -> None:
        self._module = module
        #: compiled unless :func:`force` says otherwise (the simulated world: it runs where
        #: numba is loaded anyway, and loading it here makes the process's other sets choose
        #: compiled too, as they did when the world compiled its kernels at import)
        self._prefer = prefer_compiled
        if prefer_compiled:
            import numba  # noqa: F401
        _SETS.append(self)

    def _reset(self) -> None:
        for k in [k for k in vars(self) if k not in ("_module", "_prefer")]:
            delattr(self, k)

    def _install(self) -> None:
        on = True if self._prefer and _forced is None else compiled()
        if on:
            fns = _compile_module(self._module)
        else:
            src = importlib.import_module(self._module)
            fns = {k: _python_version(v) for k, v in vars(src).items() if _is_kernel(v)}
        for k, v in fns.items():
            if not k.startswith("_"):
                setattr(self, k, v)
        self._installed = on

    @property
    def is_compiled(self) -> bool:
        """Whether the kernels served are the compiled ones."""
        if "_installed" not in vars(self):
            self._install()
        return bool(self._installed)

    def __getattr__(self, name: str) -> Any:
        # only reached for what is not installed yet: install, then look again
        if name.startswith("_") or "_installed" in vars(self):
            raise AttributeError(f"kernel module {self._module} has no kernel {name!r}")
        self._install()
        return getattr(self, name)
