"""Shared fixtures of the simulator tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from swarm_agent import accel


@pytest.fixture(scope="module", params=[True, False], ids=["compiled", "python"])
def kernel_path(request: pytest.FixtureRequest) -> bool:
    """Runs a test module's tests on the world's compiled kernels, then on their Python path
    (opt in with ``pytestmark = pytest.mark.usefixtures("kernel_path")``); the path is set
    with :func:`swarm_agent.accel.force` for each test (``_compiled_kernels_by_default``).

    Module scope: hypothesis reruns one test body for many examples, and pytest refuses a
    function-scoped fixture there; a module-scoped one also keeps each path's tests together.
    """
    return bool(request.param)


@pytest.fixture(autouse=True)
def _compiled_kernels_by_default(request: pytest.FixtureRequest) -> Iterator[None]:
    """Every test here on the compiled path, or on the one ``kernel_path`` names."""
    on = True
    if "kernel_path" in request.fixturenames:
        on = request.getfixturevalue("kernel_path")
    accel.force(on)
    yield
    accel.force(True)
