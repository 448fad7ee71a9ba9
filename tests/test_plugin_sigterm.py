"""The pytest plugin turns SIGTERM into Ctrl-C, so a killed test run tears its fleets down."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

INNER = '''
import time
import pytest

@pytest.fixture
def fleet_like():
    yield
    open({torn!r}, "w").write("torn down")

def test_long(fleet_like):
    open({started!r}, "w").write("started")
    time.sleep(60)
'''


def _run_and_terminate(tmp_path: Path, *plugin_args: str) -> tuple[bool, str]:
    torn, started = tmp_path / "torn", tmp_path / "started"
    test = tmp_path / "test_inner.py"
    test.write_text(INNER.format(torn=str(torn), started=str(started)))
    proc = subprocess.Popen(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *plugin_args, str(test)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not started.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert started.exists(), "the inner test never started"
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    return torn.exists(), out


def test_sigterm_runs_the_fixtures_teardown(tmp_path: Path) -> None:
    torn, out = _run_and_terminate(tmp_path)
    assert torn, out
    assert "SIGTERM" in out


def test_without_the_plugin_sigterm_kills_pytest_mid_test(tmp_path: Path) -> None:
    torn, out = _run_and_terminate(tmp_path, "-p", "no:hitab_swarm")  # what orphaned fleets
    assert not torn, out
