"""``swarm up`` starts a whole small fleet as separate processes and summarizes it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from tests.integration.harness import REPO, SWARM, free_tcp_port


def test_up_small_fleet_runs_headless_and_prints_the_roster(tmp_path: Path) -> None:
    port = free_tcp_port()
    spec = tmp_path / "small.toml"
    # the shipped spec, with its library in the test's tmp dir
    text = (REPO / "deploy/fleets/small.toml").read_text()
    spec.write_text(text.replace('"runs/lib-small"', f'"{tmp_path / "lib"}"'))
    out = subprocess.run(
        [*SWARM, "up", str(spec), "--duration", "8", "--endpoint", f"tcp/127.0.0.1:{port}",
         "--run-dir", str(tmp_path / "run")],
        cwd=REPO, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-4000:]
    assert "swarm up summary: fleet small" in log
    assert re.search(r"roster: 4 live agents", log), log[-3000:]
    assert "root Squad@0" in log and "SquadControl/" in log
    assert re.search(r"host: rejects 0 ", log)
    # the one-line status while it runs (every 5 s by default)
    status = r"\[up\] status: 4/4 agents live, \d allocated, ore [\d.]+, host rejects 0"
    assert re.search(status, log), log[-3000:]
    for name in ("router", "host", "sim", "agent spotter-0", "agent infantry-1"):
        assert f"[{name}] " in log  # every process's output is prefixed
    assert f"127.0.0.1:{port}" in log and ":7447" not in log
    # secure by default: a TLS router, a certificate per process under the run directory
    assert "[up] secure: TLS + per-identity access control" in log, log[:2000]
    assert f"tls/127.0.0.1:{port}" in log
    pki = tmp_path / "run" / "pki"
    made = {p.stem for p in pki.glob("*.pem")}
    assert {"ca", "router", "host", "sim", "up", "robot-excavator-0", "robot-spotter-0"} <= made
    assert all(oct(p.stat().st_mode & 0o777) == "0o600" for p in pki.glob("*.key"))
    assert any(p.name.startswith("SquadControl.v1") for p in (tmp_path / "lib").iterdir())
