"""Exceptions of the HiTAB engine; each message names the offending entry."""

from __future__ import annotations

__all__ = ["EngineError", "HFAError", "RegistryError", "TargetError", "TrainingError"]


class EngineError(ValueError):
    """Base class of engine errors (bad documents, unknown names, misuse)."""


class HFAError(EngineError):
    """An HFA document is invalid: the message names the field or state."""


class RegistryError(EngineError):
    """An unknown or duplicate behavior, feature or target name."""


class TargetError(EngineError):
    """A target reference is malformed or cannot be bound."""


class TrainingError(EngineError):
    """A training operation is not possible in the session's current state."""
