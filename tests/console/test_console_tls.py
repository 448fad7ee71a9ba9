"""The console under the TLS + ACL profile: it reaches the host with the trainer's certificate.

A secured ``swarm router`` (the fleet's per-identity TLS + ACL profile as ``swarm certs`` renders
it), a ``swarm host`` with the host's certificate, and ``swarm console`` processes given
a client config (``--zenoh-config``) holding the trainer's or a robot's certificate. The trainer's
console reads the host's catalogue and changes the library; a robot's certificate may not query
the host, so the same request fails with the reason and the library is unchanged.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.integration.harness import SWARM, Procs, secure_profile, start_router

pytestmark = pytest.mark.integration

FLEET = "sec"
SQUAD = {
    "root": "Squad",
    "controllers": {
        "Squad": {
            "groups": [
                {"of": "excavator", "min": 1, "pref": 1, "max": 1},
                {"of": "infantry", "min": 1, "pref": 2, "max": 4},
                {"of": "spotter", "min": 1, "pref": 1, "max": 3},
            ]
        }
    },
}


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Procs, dict[str, Path]]]:
    """A secured router and a host on it; yields the processes and a client config per CN."""
    tmp = tmp_path_factory.mktemp("console-tls")
    prof = secure_profile(tmp, fleet=FLEET)
    cfg = prof.client_configs
    hier = tmp / "squad.json"
    hier.write_text(json.dumps(SQUAD))
    procs = Procs(log_dir=tmp / "logs")
    try:
        start_router(procs, config=prof.router_config)
        host = procs.spawn([*SWARM, "host", "--fleet", FLEET, "--hierarchy", str(hier),
                            "--library", str(tmp / "lib"), "--seed-library", "demo",
                            "--zenoh-config", str(cfg["host"])], "host")  # fmt: skip
        host.wait_for_line("HOST_READY", 60)
        yield procs, cfg
    finally:
        procs.stop_all()


def _console(procs: Procs, config: Path, name: str) -> httpx.Client:
    p = procs.spawn([*SWARM, "console", "--fleet", FLEET, "--http", "127.0.0.1:0",
                     "--zenoh-config", str(config), "--trainer-timeout", "2"], name)  # fmt: skip
    line = p.wait_for_line("CONSOLE_READY", 60)
    m = re.search(r"url=(\S+)", line)
    assert m, line
    return httpx.Client(base_url=m.group(1).rstrip("/"), timeout=20.0)


def _latest(http: httpx.Client, name: str) -> int:
    r = http.get("/api/library")
    assert r.status_code == 200, r.text
    return next(e["latest"] for e in r.json() if e["name"] == name)


def test_trainer_certificate_reads_the_catalogue_and_changes_the_library(
    secure: tuple[Procs, dict[str, Path]],
) -> None:
    procs, cfg = secure
    with _console(procs, cfg["trainer"], "console-trainer") as http:
        r = http.get("/api/vocabulary")
        assert r.status_code == 200, r.text
        vocab = r.json()
        assert "Squad" in vocab["controllers"]
        assert "Approach" in {h["name"] for h in vocab["hfas"]}
        r = http.get("/api/library/SquadSearch")
        assert r.status_code == 200, r.text
        doc = {**r.json()["doc"], "name": "SecureSearch"}  # a new joint behavior from a copy
        r = http.post("/api/joint", json=doc)
        assert r.status_code == 200, r.text
        assert r.json()["version"] == 1
        assert _latest(http, "SecureSearch") == 1


def test_robot_certificate_cannot_reach_the_host(secure: tuple[Procs, dict[str, Path]]) -> None:
    procs, cfg = secure
    with (
        _console(procs, cfg["robot-archer-0"], "console-robot") as rogue,
        _console(procs, cfg["trainer"], "console-trainer-2") as http,
    ):
        before = _latest(http, "Approach")
        r = rogue.get("/api/vocabulary")
        assert r.status_code == 504, r.text  # the router drops a robot's query to the host
        assert "vocabulary" in r.json()["error"]
        r = rogue.post(
            "/api/joint",
            json={**http.get("/api/library/SquadSearch").json()["doc"], "name": "RogueSearch"},
        )
        assert r.status_code == 504, r.text
        assert _latest(http, "Approach") == before  # nothing changed
        assert "RogueSearch" not in {e["name"] for e in http.get("/api/library").json()}
