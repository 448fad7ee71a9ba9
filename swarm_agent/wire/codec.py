"""msgpack framing, field validators and reject accounting for the wire contract.

Every payload on the wire is one msgpack map ``{"v": PROTOCOL_VERSION, "t": <tag>, ...}``.
Decoding is strict: the byte size is capped before msgpack sees the payload, msgpack's own
container and string limits are set per message type, and every field is type-, range- and
size-checked by the validators below. A failure is a :class:`DecodeError` naming the field
(``state.pose[2]: not a finite number``); nothing is ever unpickled or evaluated.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import msgpack

from swarm_agent.sha import sha256

__all__ = [
    "INT64_MAX",
    "INT64_MIN",
    "PROTOCOL_VERSION",
    "DecodeError",
    "EncodeError",
    "Limits",
    "Message",
    "RejectCounter",
    "WireError",
    "as_bool",
    "as_float",
    "as_float_seq",
    "as_int",
    "as_list",
    "as_map",
    "as_opt_float",
    "as_str",
    "as_value",
    "as_vec",
    "canonical_hash",
    "canonical_packb",
    "check_fields",
    "packb",
    "unpack_map",
]

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
"""Schema version carried as ``"v"`` in every payload; a decoder rejects any other value."""

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1


class WireError(ValueError):
    """Base class of every wire-contract error (bad key, bad payload)."""


class EncodeError(WireError):
    """A message could not be encoded because one of its fields is out of contract."""


class DecodeError(WireError):
    """A payload does not fit the contract; ``field`` names where, ``reason`` classifies why.

    ``reason`` is one of ``too_large``, ``not_msgpack``, ``not_a_map``, ``version``, ``tag``,
    ``unknown_field``, ``missing_field``, ``invalid`` (type, range, size or shape) or
    ``mismatch`` (the payload contradicts its key or its own hash).
    """

    def __init__(self, field: str, problem: str, reason: str = "invalid") -> None:
        super().__init__(f"{field}: {problem}" if field else problem)
        self.field = field
        self.problem = problem
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Limits:
    """Decoder size caps for one message type (bytes, and msgpack's per-object limits)."""

    max_bytes: int  # whole payload, checked before msgpack runs
    max_str: int = 4096  # longest str object
    max_bin: int = 0  # longest bin object (0: bin not allowed)
    max_array: int = 1024  # longest array
    max_map: int = 512  # largest map
    max_depth: int = 8  # deepest nesting of free-form values (doc, args, data)


# ---------------------------------------------------------------------------------------------
# framing


def packb(obj: Any) -> bytes:
    """Encode a plain value as msgpack (bin type for bytes, float64 for floats)."""
    packed: bytes = msgpack.packb(obj, use_bin_type=True, use_single_float=False)
    return packed


def _sorted(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _sorted(obj[k]) for k in sorted(obj)}
    if isinstance(obj, list | tuple):
        return [_sorted(v) for v in obj]
    return obj


def canonical_packb(obj: Any) -> bytes:
    """msgpack with every map's keys sorted and tuples as arrays: one encoding per value."""
    return packb(_sorted(obj))


def canonical_hash(doc: Mapping[str, Any]) -> str:
    """Hex sha256 of the canonical msgpack encoding of ``doc`` (the library content hash)."""
    return sha256(canonical_packb(doc)).hexdigest()


def _payload_bytes(payload: Any) -> bytes:
    if isinstance(payload, bytes):
        return payload
    if isinstance(payload, bytearray | memoryview):
        return bytes(payload)
    to_bytes = getattr(payload, "to_bytes", None)  # zenoh.ZBytes
    if callable(to_bytes):
        return bytes(to_bytes())
    raise DecodeError("", f"payload of type {type(payload).__name__} is not bytes", "not_msgpack")


def unpack_map(payload: Any, tag: str, limits: Limits) -> dict[str, Any]:
    """Size-check and unpack one payload, check ``v`` and ``t``; returns the map without them."""
    data = _payload_bytes(payload)
    if len(data) > limits.max_bytes:
        raise DecodeError(
            tag, f"payload of {len(data)} bytes exceeds {limits.max_bytes}", "too_large"
        )
    try:
        obj = msgpack.unpackb(
            data,
            raw=False,
            use_list=True,
            strict_map_key=True,
            max_str_len=limits.max_str,
            max_bin_len=limits.max_bin,
            max_array_len=limits.max_array,
            max_map_len=limits.max_map,
            max_ext_len=0,
        )
    except Exception as exc:  # msgpack raises ValueError, TypeError, StackError, ExtraData, ...
        raise DecodeError(tag, f"not a valid msgpack payload ({exc})", "not_msgpack") from None
    if not isinstance(obj, dict):
        raise DecodeError(tag, f"payload is a {type(obj).__name__}, not a map", "not_a_map")
    version = obj.pop("v", None)
    if type(version) is not int or version != PROTOCOL_VERSION:
        raise DecodeError(
            f"{tag}.v", f"protocol version {version!r}, expected {PROTOCOL_VERSION}", "version"
        )
    got = obj.pop("t", None)
    if got != tag:
        raise DecodeError(f"{tag}.t", f"message type {got!r}, expected {tag!r}", "tag")
    return obj


def check_fields(m: Mapping[str, Any], path: str, names: Iterable[str]) -> None:
    """Reject unknown keys (``x_*`` extension keys excepted) and missing ones."""
    known = set(names)
    for k in m:
        if k not in known and not k.startswith("x_"):
            raise DecodeError(f"{path}.{k}", "unknown field", "unknown_field")
    for k in known:
        if k not in m:
            raise DecodeError(f"{path}.{k}", "missing field", "missing_field")


# ---------------------------------------------------------------------------------------------
# validators: (value, path, ...) -> normalized value, or DecodeError naming ``path``


def as_int(v: Any, path: str, lo: int = INT64_MIN, hi: int = INT64_MAX) -> int:
    """An int (not a bool) within ``[lo, hi]``."""
    if type(v) is not int:
        raise DecodeError(path, f"not an integer ({type(v).__name__})")
    if not lo <= v <= hi:
        raise DecodeError(path, f"{v} out of range [{lo}, {hi}]")
    return v


def as_float(v: Any, path: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """A finite number (int or float, not bool) within ``[lo, hi]``, returned as float."""
    if type(v) is float:
        if not math.isfinite(v):
            raise DecodeError(path, "not a finite number")
    elif type(v) is int:
        v = float(v)
    else:
        raise DecodeError(path, f"not a finite number ({type(v).__name__})")
    if not lo <= v <= hi:
        raise DecodeError(path, f"{v} out of range [{lo}, {hi}]")
    return float(v)


def as_opt_float(v: Any, path: str, lo: float = -math.inf, hi: float = math.inf) -> float | None:
    """``None`` or :func:`as_float`."""
    return None if v is None else as_float(v, path, lo, hi)


def as_bool(v: Any, path: str) -> bool:
    """A bool."""
    if type(v) is not bool:
        raise DecodeError(path, f"not a bool ({type(v).__name__})")
    return v


def as_str(
    v: Any,
    path: str,
    max_len: int = 256,
    *,
    pattern: re.Pattern[str] | None = None,
    choices: Iterable[str] | None = None,
    min_len: int = 0,
) -> str:
    """A str of ``min_len..max_len`` chars, optionally matching ``pattern`` / in ``choices``."""
    if type(v) is not str:
        raise DecodeError(path, f"not a string ({type(v).__name__})")
    if not min_len <= len(v) <= max_len:
        raise DecodeError(path, f"length {len(v)} not in [{min_len}, {max_len}]")
    if choices is not None and v not in choices:
        raise DecodeError(path, f"{v!r} is not one of {sorted(choices)}")
    if pattern is not None and not pattern.fullmatch(v):
        raise DecodeError(path, f"{v!r} does not match {pattern.pattern}")
    return v


def as_list(
    v: Any, path: str, max_len: int, item: Callable[[Any, str], Any], *, min_len: int = 0
) -> tuple[Any, ...]:
    """A list (or tuple) of ``min_len..max_len`` items each passed through ``item``."""
    if not isinstance(v, list | tuple):
        raise DecodeError(path, f"not a list ({type(v).__name__})")
    if not min_len <= len(v) <= max_len:
        raise DecodeError(path, f"{len(v)} items, allowed {min_len}..{max_len}")
    return tuple(item(x, f"{path}[{i}]") for i, x in enumerate(v))


def as_vec(v: Any, path: str, n: int) -> tuple[float, ...]:
    """Exactly ``n`` finite numbers, as a tuple of floats."""
    return as_list(v, path, n, as_float, min_len=n)


def as_float_seq(v: Any, path: str, max_len: int) -> tuple[float, ...]:
    """A long list of finite floats; the common all-float case is checked without per-item calls."""
    if not isinstance(v, list | tuple):
        raise DecodeError(path, f"not a list ({type(v).__name__})")
    if len(v) > max_len:
        raise DecodeError(path, f"{len(v)} items, allowed 0..{max_len}")
    # sum() is inf/nan iff some item is (or the sum overflows: then the slow path decides)
    if all(type(x) is float for x in v) and math.isfinite(sum(v) * 0.0):
        return tuple(v)
    return tuple(as_float(x, f"{path}[{i}]") for i, x in enumerate(v))


def as_map(
    v: Any,
    path: str,
    max_len: int,
    value: Callable[[Any, str], Any],
    *,
    key_len: int = 64,
    key_pattern: re.Pattern[str] | None = None,
) -> dict[str, Any]:
    """A map of at most ``max_len`` str keys (``key_len`` chars) to values checked by ``value``."""
    if not isinstance(v, Mapping):
        raise DecodeError(path, f"not a map ({type(v).__name__})")
    if len(v) > max_len:
        raise DecodeError(path, f"{len(v)} entries, allowed at most {max_len}")
    out: dict[str, Any] = {}
    for k, x in v.items():
        if type(k) is not str or not 1 <= len(k) <= key_len:
            raise DecodeError(f"{path}[{k!r}]", f"key must be a 1..{key_len} character string")
        if key_pattern is not None and not key_pattern.fullmatch(k):
            raise DecodeError(f"{path}[{k!r}]", f"key does not match {key_pattern.pattern}")
        out[k] = value(x, f"{path}[{k!r}]")
    return out


def as_value(v: Any, path: str, max_depth: int = 8) -> Any:
    """A free-form msgpack value: None/bool/int/finite float/str/bytes/list/str-keyed map.

    Lists stay lists (tuples become lists), so a decoded value equals its re-decoded copy.
    """
    if v is None or type(v) in (bool, int, str, bytes):
        return v
    if type(v) is float:
        if not math.isfinite(v):
            raise DecodeError(path, "not a finite number")
        return v
    if max_depth <= 0:
        raise DecodeError(path, "nested too deeply")
    if isinstance(v, list | tuple):
        return [as_value(x, f"{path}[{i}]", max_depth - 1) for i, x in enumerate(v)]
    if isinstance(v, Mapping):
        out: dict[str, Any] = {}
        for k, x in v.items():
            if type(k) is not str:
                raise DecodeError(f"{path}[{k!r}]", "map key is not a string")
            out[k] = as_value(x, f"{path}[{k!r}]", max_depth - 1)
        return out
    raise DecodeError(path, f"unsupported value type {type(v).__name__}")


# ---------------------------------------------------------------------------------------------
# message base


def _plain(v: Any) -> Any:
    """Dataclass fields -> msgpack-able plain values (tuples become lists)."""
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return v.to_map()  # type: ignore[attr-defined]
    return v


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _field_names(cls: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    return names


class Message:
    """Base of every wire message: msgpack map ``{"v": 1, "t": TAG, <fields>}``."""

    __slots__ = ()
    TAG: ClassVar[str]
    LIMITS: ClassVar[Limits]

    def to_map(self) -> dict[str, Any]:
        """Fields as plain values (without ``v``/``t``)."""
        return {n: _plain(getattr(self, n)) for n in _field_names(type(self))}

    @classmethod
    def from_map(cls, m: Mapping[str, Any]) -> Self:
        """Validate a decoded map (without ``v``/``t``) into a message; raises DecodeError."""
        if not isinstance(m, Mapping):
            raise DecodeError(cls.TAG, "not a map", "not_a_map")
        check_fields(m, cls.TAG, _field_names(cls))
        return cls(**cls._check(m, cls.TAG))

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        raise NotImplementedError

    def to_wire(self, *, check: bool = True, extra: Mapping[str, Any] | None = None) -> bytes:
        """Encode as msgpack after applying the receiver's checks; raises EncodeError.

        ``check=False`` skips the field checks (not the size cap) for a hot sender whose
        values are valid by construction; receivers still check everything. ``extra``:
        extension fields appended after the message's own (names must start with ``x_``).
        """
        m = self.to_map()
        if check:
            try:
                type(self).from_map(m)
            except DecodeError as exc:
                raise EncodeError(f"cannot send {type(self).__name__}: {exc}") from None
        if extra:
            bad = [k for k in extra if not (isinstance(k, str) and k.startswith("x_"))]
            if bad:
                raise EncodeError(f"extension field names must start with 'x_', got {bad}")
            m.update(extra)
        data = packb({"v": PROTOCOL_VERSION, "t": self.TAG, **m})
        if len(data) > self.LIMITS.max_bytes:
            raise EncodeError(
                f"{type(self).__name__} is {len(data)} bytes, over {self.LIMITS.max_bytes}"
            )
        return data

    @classmethod
    def from_wire(cls, payload: Any) -> Self:
        """Decode bytes (or a ``zenoh.ZBytes``); raises DecodeError and nothing else."""
        m = unpack_map(payload, cls.TAG, cls.LIMITS)
        try:
            return cls.from_map(m)
        except DecodeError:
            raise
        except (TypeError, ValueError, KeyError, AttributeError) as exc:  # belt and braces
            raise DecodeError(cls.TAG, f"malformed ({exc!r})") from None


# ---------------------------------------------------------------------------------------------
# reject accounting


class RejectCounter:
    """Thread-safe counts of rejected payloads per (key kind, reason), plus the last error."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[tuple[str, str], int] = {}
        self._last_error = ""
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def count(self, kind: str, reason: str, error: str) -> None:
        """Record one reject of ``kind`` for ``reason`` with its error text."""
        with self._lock:
            self._counts[(kind, reason)] = self._counts.get((kind, reason), 0) + 1
            self._last_error = error

    def should_log(self, kind: str, interval: float = 1.0) -> tuple[bool, int]:
        """Rate limiter: ``(True, n_suppressed_since)`` at most once per ``interval`` per kind."""
        now = time.monotonic()
        with self._lock:
            last = self._last_log.get(kind)
            if last is not None and now - last < interval:
                self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
                return False, 0
            self._last_log[kind] = now
            return True, self._suppressed.pop(kind, 0)

    @property
    def total(self) -> int:
        """All rejects so far."""
        with self._lock:
            return sum(self._counts.values())

    @property
    def last_error(self) -> str:
        """Text of the most recent reject ('' if none)."""
        with self._lock:
            return self._last_error

    def counts(self) -> dict[tuple[str, str], int]:
        """A copy of the counts keyed by (key kind, reason)."""
        with self._lock:
            return dict(self._counts)

    def by_kind(self) -> dict[str, int]:
        """Totals per key kind."""
        out: dict[str, int] = {}
        for (kind, _), n in self.counts().items():
            out[kind] = out.get(kind, 0) + n
        return out
