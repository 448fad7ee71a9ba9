"""The wire contract: Zenoh keys, msgpack messages, strict decoders and session helpers.

Import what you need from here; docs/protocol.md is the human-readable version.
"""

from __future__ import annotations

from swarm_agent.wire.codec import (
    PROTOCOL_VERSION,
    DecodeError,
    EncodeError,
    RejectCounter,
    WireError,
    canonical_hash,
)
from swarm_agent.wire.keys import KeyFormatError
from swarm_agent.wire.messages import (
    Action,
    Actuate,
    AgentState,
    Clock,
    Command,
    ControllerState,
    HierarchySnapshot,
    HostRequest,
    LibraryEntry,
    Message,
    Role,
    Sensors,
    Snapshot,
    TrainEvent,
    TrainReply,
    TrainRequest,
    decode_or_count,
)

__all__ = [
    "PROTOCOL_VERSION",
    "Action",
    "Actuate",
    "AgentState",
    "Clock",
    "Command",
    "ControllerState",
    "DecodeError",
    "EncodeError",
    "HierarchySnapshot",
    "HostRequest",
    "KeyFormatError",
    "LibraryEntry",
    "Message",
    "RejectCounter",
    "Role",
    "Sensors",
    "Snapshot",
    "TrainEvent",
    "TrainReply",
    "TrainRequest",
    "WireError",
    "canonical_hash",
    "decode_or_count",
]
