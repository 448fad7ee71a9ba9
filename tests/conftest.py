"""Which kernel path the tests run, chosen explicitly (never by whether numba got imported while
collecting): the compiled one by default, as batch runners do, and both for tests that take
the ``kernel_path`` fixture (``pytestmark = pytest.mark.usefixtures("kernel_path")``)."""

from __future__ import annotations

from collections.abc import Iterator
from importlib.metadata import entry_points

import pytest

from swarm_agent import accel

# The fleet fixtures (swarm_fleet) come from the package's pytest11 entry point once it is
# installed; from a checkout whose installed metadata predates the entry point, load it here.
if not any(ep.name == "hitab_swarm" for ep in entry_points(group="pytest11")):
    pytest_plugins = ["swarm_cli.testing.pytest_plugin"]


@pytest.fixture(autouse=True)
def _compiled_kernels_by_default() -> Iterator[None]:
    accel.force(True)
    yield
    accel.force(True)


@pytest.fixture(params=["python", "compiled"])
def kernel_path(request: pytest.FixtureRequest) -> Iterator[str]:
    """Run the test on the python path (robot processes) and on the compiled one (batch)."""
    accel.force(request.param == "compiled")
    yield request.param
    accel.force(True)
