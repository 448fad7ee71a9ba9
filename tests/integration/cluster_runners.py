"""One-run functions for the cluster tests, importable by ``dask worker`` processes by name
(``tests.integration.cluster_runners:<name>``; the workers run with the repository on their
path). Each is the real ``run_configuration`` with one hook the test steers through the
workers' environment:

- ``HITAB_TEST_MARKERS``: a folder where a run announces that it started;
- ``HITAB_TEST_HOLD``: ``<config>-<seed>`` of the run whose *first* attempt announces itself
  (``<config>-<seed>.pid`` holding its process id) and then waits for the file ``release`` in
  the markers folder, so the test can SIGKILL its worker while it is surely mid-run. Later
  attempts (the rerun on another worker) run straight through.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from swarm_cli.experiment import run_seed
from swarm_cli.mining_batch import run_configuration

HOLD_LIMIT_S = 300.0  # a test that never releases or kills must not hang a worker forever


def _announce(markers: Path, name: str) -> bool:
    """Create ``<name>.pid`` once (atomically: rename); True for the first attempt only."""
    try:
        fd = os.open(markers / f"{name}.claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.close(fd)
    tmp = markers / f".{name}.pid.tmp"
    tmp.write_text(str(os.getpid()))
    os.replace(tmp, markers / f"{name}.pid")
    return True


def held_runner(**kw: Any) -> dict[str, Any]:
    """``run_configuration``; the first attempt of the held run waits to be killed."""
    markers = os.environ.get("HITAB_TEST_MARKERS")
    name = f"{kw['map_name']}-{kw['teams']}-{kw['behavior']}-{kw['seed']}"
    if markers and name == os.environ.get("HITAB_TEST_HOLD") and _announce(Path(markers), name):
        release = Path(markers) / "release"
        deadline = time.monotonic() + HOLD_LIMIT_S
        while not release.exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # waiting on a condition the test controls (kill or release)
    return run_configuration(**kw)


def fake_runner(**kw: Any) -> dict[str, Any]:
    """Ore grows linearly at a rate set by the seed (no world: the bookkeeping tests)."""
    steps, every = kw["steps"], kw["sample_every"]
    rate = (kw["seed"] % 97 + 1) * kw["teams"] * (2.0 if kw["behavior"] == "hierarchy" else 1.0)
    ticks = list(range(0, steps + 1, every))
    return {"ore": rate * steps, "series": {"tick": ticks, "ore": [rate * t for t in ticks]}}


def crashing_runner(**kw: Any) -> dict[str, Any]:
    """``fake_runner``, except that run 1 (base seed 0) of the baseline raises."""
    if kw["behavior"] == "baseline" and kw["seed"] == run_seed(0, 1):
        raise RuntimeError("simulated crash")
    return fake_runner(**kw)
