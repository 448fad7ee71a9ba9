"""``swarm up SPEC --record DIR`` records the whole fleet while it runs."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from swarm_record.mcap_io import read_recording
from tests.integration.harness import REPO, SWARM, free_tcp_port

pytestmark = pytest.mark.integration


def test_up_with_record_writes_the_fleet_and_its_world(tmp_path: Path) -> None:
    port = free_tcp_port()
    spec = tmp_path / "small.toml"
    text = (REPO / "deploy/fleets/small.toml").read_text()
    spec.write_text(text.replace('"runs/lib-small"', f'"{tmp_path / "lib"}"'))
    out = subprocess.run(
        [*SWARM, "up", str(spec), "--duration", "6", "--endpoint", f"tcp/127.0.0.1:{port}",
         "--run-dir", str(tmp_path / "run"), "--record", str(tmp_path / "rec")],
        cwd=REPO, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-4000:]
    assert "[record] RECORD_READY fleet=small world=small" in log
    done = next(x for x in log.splitlines() if "RECORD_DONE" in x)
    assert json.loads(done.split("RECORD_DONE ", 1)[1])["rejects"] == 0
    f = read_recording(tmp_path / "rec/small.mcap")
    assert f.complete  # stopped by SIGTERM after the host and sim: a finished file
    kinds = {m.schema for m in f.messages}
    assert {"state", "sensors", "snapshot", "liveliness", "hierarchy"} <= kinds
    joined = {json.loads(m.data)["id"] for m in f.messages if m.schema == "liveliness"}
    assert joined == {"excavator-0", "infantry-0", "infantry-1", "spotter-0"}
