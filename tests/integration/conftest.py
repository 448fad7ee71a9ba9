"""Fixtures shared by the integration tests (see harness.py)."""

from .harness import procs  # noqa: F401 - a fixture, used by name
