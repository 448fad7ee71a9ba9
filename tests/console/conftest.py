"""A real fleet on loopback with the console, shared by the console tests.

``swarm up`` of the shipped ``small`` spec (router, host, sim with snapshots, 4 agents, the
console with a token on a free port), its library copied to the test's tmp dir. The API tests run
first (bad input changes nothing), then the browser tests teach, save and roll back.
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.integration.harness import REPO, SWARM, free_tcp_port, wait_until

TOKEN = "test-token-0123456789"


@dataclass
class ConsoleFleet:
    """The running fleet: console URL, token, an authorised HTTP client, the up process."""

    url: str
    token: str
    http: httpx.Client
    proc: subprocess.Popen[bytes]
    log: Path
    library: Path

    def get(self, path: str, **kw: Any) -> Any:
        r = self.http.get(path, **kw)
        assert r.status_code == 200, f"GET {path}: {r.status_code} {r.text}"
        return r.json()

    def robots(self) -> dict[str, Any]:
        return {r["id"]: r for r in self.get("/api/robots")}

    def output(self) -> str:
        return self.log.read_text(errors="replace")


@pytest.fixture(scope="session")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ConsoleFleet]:
    tmp = tmp_path_factory.mktemp("console-fleet")
    spec = tmp / "small.toml"
    lib = tmp / "lib"
    text = (REPO / "deploy/fleets/small.toml").read_text()
    spec.write_text(text.replace('"runs/lib-small"', f'"{lib}"'))
    log = tmp / "up.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [*SWARM, "up", str(spec), "--endpoint", f"tcp/127.0.0.1:{free_tcp_port()}",
             "--run-dir", str(tmp / "run"), "--console", "--http", "127.0.0.1:0",
             "--console-token", TOKEN, "--status-every", "3"],
            cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True,
        )  # fmt: skip
    url = ""

    def ready() -> bool:
        nonlocal url
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("[up] console: "):
                url = line.split(": ", 1)[1].strip()
                return True
        return proc.poll() is not None

    try:
        assert wait_until(ready, 120, 0.2) and url, log.read_text(errors="replace")[-4000:]
        base = url.split("?", 1)[0].rstrip("/")
        http = httpx.Client(
            base_url=base, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=20.0
        )
        f = ConsoleFleet(url, TOKEN, http, proc, log, lib)

        def live() -> bool:
            rs = f.robots()
            return (
                len([r for r in rs.values() if r["alive"] and r["controller"] and r["stack"]]) == 4
            )

        assert wait_until(live, 90, 0.3), f.output()[-4000:]
        assert wait_until(lambda: f.http.get("/api/world").status_code == 200, 30, 0.3)
        yield f
        http.close()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(40)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)


def wait_for(pred: Any, timeout: float = 20.0, what: str = "condition") -> Any:
    """Poll ``pred`` until it returns a truthy value; returns it or fails naming ``what``."""
    box: list[Any] = []

    def check() -> bool:
        v = pred()
        if v:
            box.append(v)
        return bool(v)

    assert wait_until(check, timeout, 0.2), f"timed out waiting for {what}"
    return box[0]
