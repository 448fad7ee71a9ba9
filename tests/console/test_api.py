"""The console's HTTP + WebSocket API against a real fleet: watch endpoints, auth, bad input.

Every bad request gets a 4xx with a message naming the problem and changes nothing (the
library versions and the host's training sessions are the same afterwards).
"""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from tests.console.conftest import ConsoleFleet, wait_for

pytestmark = pytest.mark.integration


def _ws_url(f: ConsoleFleet, token: str | None) -> str:
    base = f.url.split("?", 1)[0].rstrip("/").replace("http://", "ws://")
    return f"{base}/ws" + (f"?token={token}" if token else "")


def _unchanged(f: ConsoleFleet) -> dict[str, Any]:
    st = f.get("/api/stats")["host"]
    return {"library": st["library"], "sessions": st["training_sessions"]}


def test_watch_endpoints_show_the_fleet(fleet: ConsoleFleet) -> None:
    state = fleet.get("/api/state")
    assert state["full"] and set(state["robots"]) == {
        "excavator-0", "infantry-0", "infantry-1", "spotter-0"
    }  # fmt: skip
    inf = fleet.get("/api/robots/infantry-0")
    assert inf["type"] == "infantry" and inf["alive"] and inf["controller"] == "Squad@0"
    assert inf["stack"][0] == "Approach" and inf["version"] >= 1
    assert inf["team"] == 0 and 0 <= inf["health"] <= inf["max_health"]
    h = fleet.get("/api/hierarchy")
    assert h["root"]["type"] == "Squad" and h["allocated"] == {
        "excavator": 1, "infantry": 2, "spotter": 1
    }  # fmt: skip
    c = wait_for(lambda: fleet.http.get("/api/controllers/Squad@0").json().get("stack"), 20,
                 "a Squad@0 state")  # fmt: skip
    assert c[0] == "SquadControl"
    assert [x["id"] for x in fleet.get("/api/controllers")] == ["Squad@0"]
    w = fleet.get("/api/world")
    assert w["map_size"] > 0 and len(w["robots"]["ids"]) == 21 and len(w["archers"]["x"]) > 0
    assert len(w["deposits"]) > 0 and len(w["ore"]) == 1 and set(w["robots"]["team"]) == {0}
    st = wait_for(lambda: fleet.get("/api/stats")["host"].get("roster") == 4 and
                  fleet.get("/api/stats"), 20, "host stats")  # fmt: skip
    assert st["host"]["rejects_total"] == 0 and st["summary"]["live"] == 4


def test_unknown_robot_and_controller_are_404_with_a_message(fleet: ConsoleFleet) -> None:
    r = fleet.http.get("/api/robots/nobody-7")
    assert r.status_code == 404 and "unknown robot 'nobody-7'" in r.json()["error"]
    r = fleet.http.get("/api/controllers/Nope@0")
    assert r.status_code == 404 and "unknown controller" in r.json()["error"]
    r = fleet.http.get("/api/no-such-endpoint")
    assert r.status_code == 404 and "error" in r.json()


def test_every_request_needs_the_token(fleet: ConsoleFleet) -> None:
    base = str(fleet.http.base_url)
    for headers in ({}, {"Authorization": "Bearer wrong-token-xxxxxxxx"}):
        for path in ("/", "/api/state", "/static/js/app.js"):
            r = httpx.get(base + path, headers=headers)
            assert r.status_code == 401, (path, r.status_code)
            assert "token" in r.json()["error"]
        r = httpx.post(base + "/api/sessions", json={"agent": "infantry-0"}, headers=headers)
        assert r.status_code == 401
    # the page's way in: ?token= sets a cookie that the page's own requests then carry
    with httpx.Client(base_url=base) as c:
        r = c.get(f"/?token={fleet.token}")
        assert r.status_code == 200 and "<canvas" in r.text
        assert c.get("/static/js/app.js").status_code == 200
    with pytest.raises(InvalidStatus):
        connect(_ws_url(fleet, None)).close()
    with pytest.raises(InvalidStatus):
        connect(_ws_url(fleet, "wrong-token-xxxxxxxx")).close()


def test_cross_origin_and_foreign_host_are_refused(fleet: ConsoleFleet) -> None:
    r = fleet.http.post("/api/sessions", json={"agent": "infantry-0", "library": "Approach"},
                        headers={"Origin": "http://evil.example"})  # fmt: skip
    assert r.status_code == 403 and "cross-origin" in r.json()["error"]
    r = fleet.http.get("/api/state", headers={"Host": "evil.example:80"})
    assert r.status_code == 403 and "Host" in r.json()["error"]


def test_websocket_pushes_deltas_at_the_push_rate(fleet: ConsoleFleet) -> None:
    with connect(_ws_url(fleet, fleet.token)) as ws:
        first = json.loads(ws.recv(timeout=10))
        assert first["full"] and len(first["robots"]) == 4 and "hierarchy" in first
        t0, frames, robot_updates = time.monotonic(), 0, 0
        while time.monotonic() - t0 < 2.0:
            frame = json.loads(ws.recv(timeout=5))
            assert not frame["full"] and frame["seq"] >= first["seq"]
            frames += 1
            robot_updates += len(frame.get("robots", {}))
        # 10 frames/s pushed; agents publish at 10 Hz: every frame carries fresh robots
        assert frames >= 10, frames
        assert robot_updates >= 4 * 10, robot_updates


def test_bad_input_gets_a_clear_4xx_and_changes_nothing(fleet: ConsoleFleet) -> None:
    before = _unchanged(fleet)
    ok_draft = {
        "schema": "hitab-swarm/hfa", "v": 1, "name": "Probe", "agent_type": "*", "params": [],
        "states": [{"name": "start", "behavior": ""}, {"name": "a", "behavior": "Stop"}],
        "features": [], "samples": [], "models": [], "learner": "tree", "doc": "",
    }  # fmt: skip
    cases: list[tuple[str, str, Any, int, str]] = [
        ("POST", "/api/sessions", {"agent": "nobody-7", "library": "Approach"}, 404,
         "unknown robot 'nobody-7'"),
        ("POST", "/api/sessions", {"controller": "Nope@0", "library": "SquadControl"}, 404,
         "unknown controller"),
        ("POST", "/api/sessions", {"agent": "infantry-0", "controller": "Squad@0",
                                   "library": "Approach"}, 400, "exactly one of"),
        ("POST", "/api/sessions", {"agent": "infantry-0"}, 400, "exactly one of \"behavior\""),
        ("POST", "/api/sessions", {"agent": "infantry-0", "behavior": {"states": []}}, 400,
         "malformed draft"),
        ("POST", "/api/sessions", {"agent": "infantry-0",
                                   "behavior": {**ok_draft, "states": ok_draft["states"][1:]}},
         400, "malformed draft"),
        ("POST", "/api/sessions", {"agent": "infantry-0", "behavior": "Approach"}, 400,
         "must be an HFA document"),
        ("POST", "/api/sessions", {"agent": "infantry-0", "library": "no/such"}, 400,
         "library behavior"),
        ("POST", "/api/sessions", {"agent": "infantry-0", "library": "Approach", "x": 1}, 400,
         "unknown field(s) ['x']"),
        ("POST", "/api/sessions", {"agent": "infantry-0", "library": "Approach",
                                   "bindings": [1]}, 400, "bindings"),
        ("POST", "/api/sessions", "[1, 2]", 400, "must be a JSON object"),
        ("POST", "/api/sessions", "{not json", 400, "not JSON"),
        ("POST", "/api/sessions/bad$sid/keep", {}, 400, "session id"),
        ("POST", "/api/sessions/s1/teleport", {}, 404, "unknown session op 'teleport'"),
        ("POST", "/api/library/Approach/rollback", {"version": 0}, 400, "integer >= 1"),
        ("POST", "/api/library/Approach/rollback", {"version": "1"}, 400, "integer >= 1"),
        ("POST", "/api/library/bad$name/rollback", {"version": 1}, 400, "behavior name"),
        ("GET", "/api/library/Approach?version=x", None, 400, "version must be an integer"),
        ("POST", "/api/controllers/Nope@0/behavior", {"behavior": "SquadControl"}, 404,
         "unknown controller"),
        ("POST", "/api/controllers/Squad@0/behavior", {"behavior": ""}, 400, "behavior"),
        ("POST", "/api/joint", {"groups": []}, 400, "joint behavior name"),
    ]  # fmt: skip
    for method, path, body, status, text in cases:
        if isinstance(body, str):
            r = fleet.http.request(method, path, content=body,
                                   headers={"Content-Type": "application/json"})  # fmt: skip
        else:
            r = fleet.http.request(method, path, json=body)
        assert r.status_code == status, (method, path, body, r.status_code, r.text)
        assert text in r.json()["error"], (path, r.json())
    assert _unchanged(fleet) == before
