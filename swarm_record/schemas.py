"""JSON Schemas of the wire messages as they are stored in a recording.

A recording stores each message as the JSON form of its msgpack map (``v``, ``t``, every field,
``x_*`` extension fields kept). Each message type has one JSON Schema here, written from the
strict decoders in :mod:`swarm_agent.wire.messages` (the decoders stay the authority: a message
is recorded under its schema only after its decoder accepted it). Foxglove reads these schemas
to name and plot fields. Bytes inside free-form values become ``{"$bytes": "<base64>"}``.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

from swarm_agent.wire.messages import (
    ACTION_NAME_RE,
    MESSAGE_TYPES,
    STATUS_BASES,
    TRAIN_OPS,
    Message,
)

__all__ = [
    "LIVELINESS_SCHEMA",
    "REJECT_SCHEMA",
    "SCHEMAS",
    "SCHEMA_ENCODING",
    "annotation_schema",
    "from_json_value",
    "message_schema",
    "schema_bytes",
    "to_json_value",
]

SCHEMA_ENCODING = "jsonschema"
"""MCAP schema encoding (well-known name Foxglove understands)."""

_ID = {"type": "string", "pattern": "^[A-Za-z0-9_.-]{1,64}$"}
_TYPE = {"type": "string", "pattern": "^[a-z][a-z0-9_]{0,31}$"}
_CTRL = {"type": "string", "pattern": "^[A-Za-z][A-Za-z0-9_@/-]{0,127}$"}
_NODE_TYPE = {"type": "string", "pattern": "^[A-Za-z][A-Za-z0-9_]{0,63}$"}
_ACTION = {"type": "string", "pattern": f"^{ACTION_NAME_RE.pattern}$"}
"""A domain's action name: the wire checks its shape, the domain (the driver) its meaning."""
_INT = {"type": "integer"}
_NAT = {"type": "integer", "minimum": 0}
_NUM = {"type": "number"}
_BOOL = {"type": "boolean"}
_FREE = {"type": "object"}  # free-form map; the decoder checks depth and value types
_STACK = {
    "type": "array",
    "maxItems": 16,
    "items": {"type": "string", "minLength": 1, "maxLength": 128},
}
_FLAGS = {"type": "object", "maxProperties": 64, "additionalProperties": _BOOL}
_FEATURES = {"type": "object", "maxProperties": 256, "additionalProperties": _NUM}
_POSE = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_VEL = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
_COLUMN = {"type": "array", "items": _NUM, "maxItems": 1 << 16}


def _message(tag: str, title: str, props: Mapping[str, Any]) -> dict[str, Any]:
    """A message object: ``v`` = 1, ``t`` = tag, every field required, ``x_*`` allowed."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {"v": {"const": 1}, "t": {"const": tag}, **props},
        "required": ["v", "t", *props],
        "patternProperties": {"^x_": {}},
        "additionalProperties": False,
    }


_TARGET_REF = {
    "type": "object",
    "maxProperties": 32,
    "additionalProperties": {"type": ["string", "number", "boolean", "object"]},
}
_GROUP_OR_NODE: dict[str, Any] = {"type": "object"}  # recursive NODE: checked by the decoder

#: hand-refined field schemas (patterns, ranges) per message tag; other fields are derived
#: from the dataclass annotations, so a field added to a message gets a schema too
_REFINED: dict[str, dict[str, Any]] = {
    "state": {
        "id": _ID,
        "type": _TYPE,
        "tick": _NAT,
        "ts": _NUM,
        "stack": _STACK,
        "flags": _FLAGS,
        "features": _FEATURES,
        "pose": _POSE,
        "cmd_seq": {"type": "integer", "minimum": -1},
        "status": {
            "type": "string",
            "pattern": f"^({'|'.join(STATUS_BASES)})(:[A-Za-z0-9_.-]{{1,64}})?$",
        },
    },
    "cmd": {
        "seq": _NAT,
        "behavior": _ID,
        "bindings": {
            "type": "object",
            "maxProperties": 16,
            "additionalProperties": _TARGET_REF,
        },
        "issued_by": {"type": "string", "pattern": "^[A-Za-z0-9_@/:.-]{1,128}$"},
        "ts": _NUM,
        "ttl": {"type": ["number", "null"], "exclusiveMinimum": 0},
        "report": {"type": "array", "maxItems": 32, "items": _FREE},
    },
    "role": {
        "id": _ID,
        "type": _TYPE,
        "hierarchy_version": _NAT,
        "path": {"type": "string", "maxLength": 256},
        "group": {"type": "integer", "minimum": -1},
        "index": {"type": "integer", "minimum": -1},
        "controller": {"anyOf": [{"const": ""}, _CTRL]},
    },
    "hierarchy": {
        "version": _NAT,
        "root": {"anyOf": [{"type": "null"}, _GROUP_OR_NODE]},
        "allocated": {"type": "object", "additionalProperties": _NAT},
        "unallocated": {"type": "object", "additionalProperties": _NAT},
    },
    "library": {
        "name": _ID,
        "version": {"type": "integer", "minimum": 1},
        "kind": {"enum": ["hfa", "joint"]},
        "doc": _FREE,
        "sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
    },
    "controller_state": {
        "id": _CTRL,
        "type": _NODE_TYPE,
        "tick": _NAT,
        "ts": _NUM,
        "stack": _STACK,
        "features": _FEATURES,
        "flags": _FLAGS,
    },
    "sensors": {
        "id": _ID,
        "type": _TYPE,
        "tick": _NAT,
        "pose": _POSE,
        "vel": _VEL,
        "health": _NUM,
        "max_health": {"type": "number", "minimum": 0},
        "disabled": _BOOL,
        "perception": {
            "type": "array",
            "maxItems": 512,
            "items": {
                "type": "array",
                "prefixItems": [_TYPE, _ID, _NUM, _NUM, {"type": "number", "minimum": 0}],
                "minItems": 5,
                "maxItems": 5,
            },
        },
        "extra": {"type": "object", "maxProperties": 64, "additionalProperties": _NUM},
    },
    "actuate": {
        "id": _ID,
        "tick": _NAT,
        "vel": _VEL,
        "action": {
            "type": "object",
            "properties": {
                "kind": _ACTION,
                "target": _ID,
            },
            "required": ["kind"],
        },
    },
    "clock": {
        "tick": _NAT,
        "ts": {"type": "number", "minimum": 0},
        "mode": {"enum": ["realtime", "lockstep"]},
        "dt": {"type": "number", "exclusiveMinimum": 0},
    },
    "host_tick": {
        "tick": _NAT,
        "ts": _NUM,
        "seqs": {"type": "object", "additionalProperties": _NAT},
    },
    "snapshot": {
        "tick": _NAT,
        "ts": {"type": "number", "minimum": 0},
        "ids": {"type": "array", "items": _ID, "maxItems": 1 << 16},
        "types": {"type": "array", "items": _TYPE, "maxItems": 1 << 16},
        "x": _COLUMN,
        "y": _COLUMN,
        "theta": _COLUMN,
        "health": _COLUMN,
        "deposits": {
            "type": "array",
            "items": {
                "type": "array",
                "prefixItems": [_ID, _NUM, _NUM, {"type": "number", "minimum": 0}],
                "minItems": 4,
                "maxItems": 4,
            },
        },
    },
    "train_req": {
        "sid": _ID,
        "op": {"enum": list(TRAIN_OPS)},
        "args": _FREE,
    },
    "train_rep": {"ok": _BOOL, "error": {"type": "string", "maxLength": 4096}, "data": _FREE},
    "train_event": {"sid": _ID, "seq": _NAT, "kind": _ID, "ts": _NUM, "data": _FREE},
}

_SIM_INFO: dict[str, Any] = {
    # sim/<world>/info: a plain map (docs/protocol.md §8), validated by sim_bridge's decode_info
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "SimInfo",
    "type": "object",
    "properties": {
        "v": {"const": 1},
        "world": _ID,
        "tick": _NAT,
        "map_size": {"type": "number", "minimum": 0},
        "robots": {"type": "array", "items": {"type": "object"}},
        "actions": {"type": "array", "items": _ACTION, "maxItems": 256},
        "rejects": _NAT,
        "ore": _NUM,
        "ore_per_team": {"type": "array", "items": _NUM},
    },
    "required": ["v", "tick", "map_size", "robots"],
}


_HOST_STATS: dict[str, Any] = {
    # swarm/<fleet>/host/stats: the host's diagnostic map (docs/protocol.md §7), fields may grow
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "HostStats",
    "type": "object",
    "properties": {
        "v": {"const": 1},
        "t": {"const": "host_stats"},
        "fleet": _ID,
        "tick": _NAT,
        "rejects_total": _NAT,
        "roster": {},
    },
    "required": ["v", "t"],
}


def annotation_schema(tp: Any) -> dict[str, Any]:
    """A JSON Schema for a message field's type annotation (str, int, tuples, maps, ...)."""
    if tp is Any:
        return {}
    if tp is type(None):
        return {"type": "null"}
    simple = {str: "string", bool: "boolean", int: "integer", float: "number"}
    if tp in simple:
        return {"type": simple[tp]}
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        return {"anyOf": [annotation_schema(a) for a in args]}
    if origin in (tuple, list):
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": annotation_schema(args[0])}
        if origin is list:
            return {"type": "array", "items": annotation_schema(args[0]) if args else {}}
        return {
            "type": "array",
            "prefixItems": [annotation_schema(a) for a in args],
            "minItems": len(args),
            "maxItems": len(args),
        }
    if origin is dict:
        return {"type": "object", "additionalProperties": annotation_schema(args[1])}
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return {
            "type": "object",
            "properties": {
                f.name: annotation_schema(hints[f.name]) for f in dataclasses.fields(tp)
            },
        }
    return {}


def message_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON Schema of one message class: refined fields, the rest from annotations."""
    hints = typing.get_type_hints(cls)
    refined = _REFINED.get(cls.TAG, {})
    props = {
        f.name: refined.get(f.name) or annotation_schema(hints[f.name])
        for f in dataclasses.fields(typing.cast(Any, cls))
    }
    return _message(cls.TAG, cls.__name__, props)


SCHEMAS: dict[str, dict[str, Any]] = {
    **{cls.TAG: message_schema(cls) for cls in MESSAGE_TYPES},
    "sim_info": _SIM_INFO,
    "host_stats": _HOST_STATS,
}
"""Schema name (the message tag, or ``sim_info``) -> JSON Schema."""

LIVELINESS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "Liveliness",
    "description": "A liveliness token appeared (alive) or went away on this key.",
    "type": "object",
    "properties": {"alive": _BOOL, "type": _TYPE, "id": _ID},
    "required": ["alive", "type", "id"],
    "additionalProperties": False,
}

REJECT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "Reject",
    "description": "A payload the strict decoder refused, kept raw (base64) with the reason.",
    "type": "object",
    "properties": {
        "key": {"type": "string"},
        "kind": {"type": "string"},
        "reason": {"type": "string"},
        "error": {"type": "string"},
        "payload_b64": {"type": "string"},
        "size": _NAT,
    },
    "required": ["key", "kind", "reason", "error", "payload_b64", "size"],
    "additionalProperties": False,
}


def schema_bytes(schema: Mapping[str, Any]) -> bytes:
    """The schema as stored in an MCAP Schema record (compact, sorted JSON)."""
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


def to_json_value(v: Any) -> Any:
    """A decoded msgpack value as JSON data: tuples become lists, bytes ``{"$bytes": b64}``.

    Raises ValueError for a non-finite float (the decoders reject those before this runs).
    """
    if v is None or type(v) in (bool, int, str):
        return v
    if type(v) is float:
        if not math.isfinite(v):
            raise ValueError("non-finite float")
        return v
    if isinstance(v, bytes | bytearray | memoryview):
        return {"$bytes": base64.b64encode(bytes(v)).decode("ascii")}
    if isinstance(v, list | tuple):
        return [to_json_value(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): to_json_value(x) for k, x in v.items()}
    raise ValueError(f"unsupported value type {type(v).__name__}")


def from_json_value(v: Any) -> Any:
    """Inverse of :func:`to_json_value` (``{"$bytes": b64}`` back to bytes)."""
    if isinstance(v, list):
        return [from_json_value(x) for x in v]
    if isinstance(v, dict):
        if len(v) == 1 and "$bytes" in v and isinstance(v["$bytes"], str):
            return base64.b64decode(v["$bytes"], validate=True)
        return {k: from_json_value(x) for k, x in v.items()}
    return v
