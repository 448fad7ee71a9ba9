"""Fixtures of the fault suite (the integration harness's)."""

from tests.integration.harness import procs  # noqa: F401 - a fixture, used by name
