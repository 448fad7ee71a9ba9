"""Shared fixtures of the simulator tests."""

from __future__ import annotations

import pytest

from sim_bridge.mining import jit


@pytest.fixture(scope="module", params=[True, False], ids=["compiled", "python"])
def kernel_path(request):
    """Runs a test module's tests on the world's compiled kernels, then on their Python path
    (opt in with ``pytestmark = pytest.mark.usefixtures("kernel_path")``).

    Module scope: hypothesis reruns one test body for many examples, and pytest refuses a
    function-scoped fixture there; a module-scoped one also keeps each path's tests together.
    """
    with jit.path(request.param):
        yield request.param
