"""Child processes for the benchmarks that start real fleets (``swarm ...`` on loopback)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def spawn(cmd: list[str]) -> subprocess.Popen[str]:
    """Start ``cmd`` from the repository with this checkout first on the path."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO
    )


def wait_line(p: subprocess.Popen[str], word: str, timeout: float = 60.0) -> None:
    """Wait until ``p`` prints a line containing ``word``, then drain its output."""
    deadline = time.monotonic() + timeout
    assert p.stdout is not None
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if word in line:
            threading.Thread(target=lambda: p.stdout.read(), daemon=True).start()  # drain
            return
        if not line and p.poll() is not None:
            break
    raise RuntimeError(f"process did not print {word}")


def stop(ps: list[subprocess.Popen[str]]) -> None:
    """SIGTERM every process, then SIGKILL what has not exited within 10 s."""
    for p in ps:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in ps:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
