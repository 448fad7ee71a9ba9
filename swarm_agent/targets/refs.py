"""Targets: what behaviors and features are about (HiTAB's parameters and ground targets).

A :class:`TargetRef` is data. Four kinds:

* ``ground``: a named resolver from the domain registry (``ClosestOre``, ``Home``, ...), with
  scalar arguments (``ClosestAgent(type="excavator")``);
* ``param``: a parameter slot (``A``, ``B``, ...) of the HFA that contains it; a saved HFA with
  slots is a parameterized behavior that the parent binds per state;
* ``hier``: a target with hierarchy context (the paper's ``level`` + ``subpath``), resolving to the
  agents it names relative to the asking agent; ``select`` picks one of them or keeps them all;
* ``self``: the agent itself.

Resolution is batched: a resolver returns :class:`TargetValues` for a whole index array.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_agent.errors import TargetError

__all__ = [
    "SELECT_MODES",
    "Scalar",
    "TargetRef",
    "TargetValues",
    "ground",
    "hier",
    "param",
    "self_target",
]

Scalar = str | int | float | bool
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
_KINDS = ("ground", "param", "hier", "self")
SELECT_MODES = ("closest", "farthest", "first", "centroid")
_MAX_ARGS = 16


def _check_scalar(where: str, v: Any) -> Scalar:
    if isinstance(v, bool | int | str):
        if isinstance(v, str) and len(v) > 256:
            raise TargetError(f"{where}: string longer than 256 characters")
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 2**53:
            raise TargetError(f"{where}: integer out of range")
        return v
    if isinstance(v, float):
        if not math.isfinite(v):
            raise TargetError(f"{where}: not a finite number")
        return v
    raise TargetError(f"{where}: expected a string, number or boolean, got {type(v).__name__}")


@dataclass(frozen=True, slots=True)
class TargetRef:
    """A reference to a target, resolved per agent at run time.

    Attributes:
        kind: one of ``ground``, ``param``, ``hier``, ``self``.
        name: resolver name (ground) or slot name (param); empty otherwise.
        args: sorted ``(key, value)`` pairs of scalar arguments (ground resolvers).
        level: hierarchy level for ``hier`` (0 = the immediate parent controller).
        subpath: hierarchy subpath for ``hier`` (the paper's grammar, e.g. ``0[*:1[*]]``).
        select: for ``hier``: which of the named agents is the target.
    """

    kind: str
    name: str = ""
    args: tuple[tuple[str, Scalar], ...] = ()
    level: int = 0
    subpath: str = ""
    select: str = "closest"
    #: the hash, computed on first use (refs key the engine's per-tick target cache)
    _hash: int | None = field(default=None, init=False, repr=False, compare=False)

    def __hash__(self) -> int:
        h = self._hash
        if h is None:  # the value the generated __hash__ gave
            h = hash((self.kind, self.name, self.args, self.level, self.subpath, self.select))
            object.__setattr__(self, "_hash", h)
        return h

    def __reduce__(self) -> tuple[Any, ...]:
        # rebuilt from the fields: a string's hash differs from process to process
        fields = (self.kind, self.name, self.args, self.level, self.subpath, self.select)
        return (type(self), fields)

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise TargetError(f"target kind {self.kind!r} is not one of {', '.join(_KINDS)}")
        if self.kind in ("ground", "param") and not _NAME.match(self.name):
            raise TargetError(f"{self.kind} target name {self.name!r} is not a valid name")
        if self.kind == "hier":
            if (
                not isinstance(self.level, int)
                or isinstance(self.level, bool)
                or not (0 <= self.level <= 32)
            ):
                raise TargetError(f"hier target level {self.level!r} must be an int in [0, 32]")
            if not self.subpath or len(self.subpath) > 256:
                raise TargetError("hier target needs a subpath of 1..256 characters")
            if self.select not in SELECT_MODES:
                raise TargetError(f"hier target select {self.select!r} not in {SELECT_MODES}")

    def arg(self, key: str, default: Scalar | None = None) -> Scalar | None:
        """The value of argument ``key`` (or ``default``)."""
        for k, v in self.args:
            if k == key:
                return v
        return default

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (msgpack/JSON), the inverse of :meth:`from_dict`."""
        if self.kind == "param":
            return {"kind": "param", "name": self.name}
        if self.kind == "self":
            return {"kind": "self"}
        if self.kind == "hier":
            return {
                "kind": "hier",
                "level": self.level,
                "subpath": self.subpath,
                "select": self.select,
            }
        d: dict[str, Any] = {"kind": "ground", "name": self.name}
        if self.args:
            d["args"] = dict(self.args)
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str = "target") -> TargetRef:
        """Validate and build a reference from plain data; errors name ``where``."""
        if isinstance(d, str):
            return cls.parse(d, where)
        if not isinstance(d, Mapping):
            raise TargetError(f"{where}: expected a map, got {type(d).__name__}")
        kind = d.get("kind")
        allowed = (
            {
                "ground": {"kind", "name", "args"},
                "param": {"kind", "name"},
                "self": {"kind"},
                "hier": {"kind", "level", "subpath", "select"},
            }.get(kind)
            if isinstance(kind, str)
            else None
        )
        if allowed is None or not isinstance(kind, str):
            raise TargetError(f"{where}.kind: {kind!r} is not one of {', '.join(_KINDS)}")
        extra = set(d) - allowed
        if extra:
            raise TargetError(f"{where}: unknown field(s) {sorted(map(str, extra))}")
        try:
            if kind == "hier":
                level = d.get("level", 0)
                sub = d.get("subpath", "")
                sel = d.get("select", "closest")
                if not isinstance(sub, str) or not isinstance(sel, str):
                    raise TargetError(f"{where}: subpath and select must be strings")
                if not isinstance(level, int) or isinstance(level, bool):
                    raise TargetError(f"{where}.level: must be an integer")
                return cls("hier", level=level, subpath=sub, select=sel)
            if kind == "self":
                return cls("self")
            name = d.get("name")
            if not isinstance(name, str):
                raise TargetError(f"{where}.name: must be a string")
            args_in = d.get("args", {})
            if not isinstance(args_in, Mapping) or len(args_in) > _MAX_ARGS:
                raise TargetError(f"{where}.args: must be a map of at most {_MAX_ARGS} entries")
            args = []
            for k, v in args_in.items():
                if not isinstance(k, str) or not _NAME.match(k):
                    raise TargetError(f"{where}.args: bad key {k!r}")
                args.append((k, _check_scalar(f"{where}.args.{k}", v)))
            return cls(kind, name=name, args=tuple(sorted(args)))
        except TargetError as e:
            if str(e).startswith(where):
                raise
            raise TargetError(f"{where}: {e}") from None

    @classmethod
    def parse(cls, text: str, where: str = "target") -> TargetRef:
        """Parse the short form: ``A`` (slot), ``self``, ``Home``, ``ClosestAgent(type=x)``."""
        if not isinstance(text, str) or not text or len(text) > 300:
            raise TargetError(f"{where}: expected a short target string")
        if text == "self":
            return cls("self")
        if re.fullmatch(r"[A-Z]", text):
            return cls("param", name=text)
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:\((.*)\))?", text)
        if not m:
            raise TargetError(f"{where}: cannot parse target {text!r}")
        args: list[tuple[str, Scalar]] = []
        if m.group(2):
            for part in m.group(2).split(","):
                if "=" not in part:
                    raise TargetError(f"{where}: argument {part.strip()!r} is not key=value")
                k, v = (s.strip() for s in part.split("=", 1))
                if not _NAME.match(k) or any(k == a for a, _ in args):
                    raise TargetError(f"{where}: bad or repeated argument key {k!r}")
                val: Scalar
                if re.fullmatch(r"-?\d+", v):
                    val = int(v)
                elif re.fullmatch(r"-?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", v):
                    val = float(v)
                elif v in ("true", "false"):
                    val = v == "true"
                else:
                    val = v.strip("'\"")
                args.append((k, _check_scalar(f"{where}.{k}", val)))
        return cls("ground", name=m.group(1), args=tuple(sorted(args)))

    def __str__(self) -> str:
        if self.kind == "param":
            return self.name
        if self.kind == "self":
            return "self"
        if self.kind == "hier":
            return f"Hier(level={self.level}, subpath={self.subpath}, select={self.select})"
        if not self.args:
            return self.name

        def fmt(v: Scalar) -> str:  # what parse reads back
            return ("true" if v else "false") if isinstance(v, bool) else str(v)

        return f"{self.name}({', '.join(f'{k}={fmt(v)}' for k, v in self.args)})"


def ground(name: str, **args: Scalar) -> TargetRef:
    """A ground target reference."""
    return TargetRef("ground", name=name, args=tuple(sorted(args.items())))


def param(name: str) -> TargetRef:
    """A parameter-slot reference."""
    return TargetRef("param", name=name)


def hier(level: int, subpath: str, select: str = "closest") -> TargetRef:
    """A target with hierarchy context."""
    return TargetRef("hier", level=level, subpath=subpath, select=select)


def self_target() -> TargetRef:
    """The agent itself."""
    return TargetRef("self")


@dataclass(frozen=True, slots=True)
class TargetValues:
    """A resolved target for a batch of k agents.

    Attributes:
        pos: (k, 2) world position of each agent's target (NaN where invalid).
        ident: (k,) integer id of the target object (-1 where none).
        valid: (k,) whether the agent has such a target now.
    """

    pos: np.ndarray
    ident: np.ndarray
    valid: np.ndarray

    @classmethod
    def empty(cls, k: int) -> TargetValues:
        """k agents with no target."""
        return cls(np.full((k, 2), np.nan), np.full(k, -1, dtype=np.int64), np.zeros(k, dtype=bool))

    def take(self, sel: np.ndarray) -> TargetValues:
        """The rows ``sel`` (an index or boolean array)."""
        return TargetValues(self.pos[sel], self.ident[sel], self.valid[sel])
