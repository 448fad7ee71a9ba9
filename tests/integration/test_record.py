"""``swarm record`` / ``swarm replay`` / ``swarm sim render run.mcap`` against a real fleet.

One small fleet (deploy/fleets/small.toml through ``swarm up``, with world snapshots on) runs
for the module; the tests record it, read the files back with the mcap reader, validate every
message against its JSON Schema, SIGKILL a recorder mid-run, and replay into another fleet.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import jsonschema
import msgpack
import pytest
import zenoh

from swarm_agent.wire import AgentState
from swarm_agent.wire.codec import packb
from swarm_agent.wire.session import ZenohOptions, free_tcp_port, open_session
from swarm_record.mcap_io import read_recording
from swarm_record.recorder import decode_payload
from swarm_record.schemas import from_json_value
from swarm_record.world_view import recording_from_mcap
from tests.integration.harness import REPO, SWARM, Procs, wait_until

pytestmark = pytest.mark.integration


class Fleet:
    def __init__(self, endpoint: str, procs: Procs, tmp: Path) -> None:
        self.endpoint, self.procs, self.tmp = endpoint, procs, tmp

    def zenoh_args(self) -> list[str]:
        return ["--mode", "client", "--connect", self.endpoint]

    def options(self) -> ZenohOptions:
        return ZenohOptions(mode="client", connect=(self.endpoint,), scouting_multicast=False)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    tmp = tmp_path_factory.mktemp("recfleet")
    text = (REPO / "deploy/fleets/small.toml").read_text()
    text = text.replace('"runs/lib-small"', f'"{tmp / "lib"}"')
    text = text.replace("seed = 1\n", 'seed = 1\nargs = ["--snapshot-every", "5"]\n', 1)
    spec = tmp / "small.toml"
    spec.write_text(text)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = Procs(log_dir=tmp / "logs")
    try:
        up = procs.spawn(
            # plain TCP: the test's own recorder and replayer join as unauthenticated clients
            [*SWARM, "up", str(spec), "--endpoint", endpoint, "--run-dir", str(tmp / "run"),
             "--insecure"], "up",
        )  # fmt: skip
        up.wait_for_line("robots live", timeout=120)
        assert "all robots live" in up.log(), up.log()[-3000:]
        yield Fleet(endpoint, procs, tmp)
    finally:
        procs.stop_all(timeout=15)


def _record(fleet: Fleet, out: Path, *extra: str, name: str = "rec") -> subprocess.Popen[bytes]:
    proc = fleet.procs.spawn(
        [*SWARM, "record", "--fleet", "small", "--world", "small", "-o", str(out),
         "--progress", "0.5", *extra, *fleet.zenoh_args()],
        name,
    )  # fmt: skip
    proc.wait_for_line("RECORD_READY", timeout=30)
    return proc.popen


@pytest.fixture(scope="module")
def recording(fleet: Fleet) -> Path:
    out = fleet.tmp / "run.mcap"
    popen = _record(fleet, out, "--duration", "4")
    assert popen.wait(60) == 0
    return out


def _validators(f: object) -> dict[str, jsonschema.protocols.Validator]:
    return {
        name: jsonschema.Draft202012Validator(json.loads(data))
        for name, data in f.schemas.items()  # type: ignore[attr-defined]
    }


def test_recording_holds_every_kind_of_message_and_each_fits_its_schema(recording: Path) -> None:
    f = read_recording(recording)
    assert f.complete, f.problem
    assert f.fleet == "small" and f.world == "small"
    kinds = {m.schema for m in f.messages}
    # agents' state and actuation, sim sensors / clock / snapshots, host roles and controller
    # states, catch-up replies (hierarchy, library, sim info), liveliness
    assert {"state", "actuate", "sensors", "clock", "snapshot", "controller_state", "hierarchy",
            "library", "sim_info", "host_stats", "liveliness"} <= kinds, kinds  # fmt: skip
    assert "reject" not in kinds  # a healthy fleet sends nothing the decoders refuse
    validators = _validators(f)
    for m in f.messages:
        value = json.loads(m.data)
        errors = list(validators[m.schema].iter_errors(value))
        assert not errors, (m.topic, errors[0].message)
        if m.schema not in ("liveliness", "reject"):  # stored JSON is the same wire message
            assert decode_payload(m.topic, packb(from_json_value(value)))[0] == m.schema
    live = {json.loads(m.data)["id"] for m in f.messages if m.schema == "liveliness"}
    assert live == {"excavator-0", "infantry-0", "infantry-1", "spotter-0"}
    state_topics = {m.topic for m in f.messages if m.schema == "state"}
    assert state_topics == {f"swarm/small/agent/{i}/state" for i in live}
    times = sorted(m.log_time for m in f.messages)
    assert (times[-1] - times[0]) / 1e9 > 2.0  # receive times span the run


def test_sigkilled_recorder_leaves_a_file_readable_up_to_its_last_chunk(fleet: Fleet) -> None:
    out = fleet.tmp / "killed.mcap"
    popen = _record(fleet, out, "--flush", "0.3", name="rec-killed")
    log = fleet.procs.procs[-1]
    # a few flushed chunks on disk (the progress line counts what was written)
    assert wait_until(lambda: re.search(r": ([3-9]\d\d|\d{4,}) messages", log.log()), 30)
    popen.send_signal(signal.SIGKILL)
    assert popen.wait(10) == -signal.SIGKILL
    f = read_recording(out)
    assert not f.complete and f.problem  # no summary: the file was cut off
    assert len(f.messages) >= 100
    validators = _validators(f)
    for m in f.messages:
        assert validators[m.schema].is_valid(json.loads(m.data)), m.topic
    assert {"state", "sensors"} <= {m.schema for m in f.messages}
    # what it holds replays (with a warning that the file was cut off)
    rp = subprocess.run(
        [*SWARM, "replay", str(out), "--fleet", "killed-replay", "--rate", "20",
         *fleet.zenoh_args()], cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert rp.returncode == 0 and "was cut off" in rp.stderr, rp.stderr
    done = json.loads(rp.stdout.split("REPLAY_DONE ", 1)[1])
    assert done["messages"] + done["skipped"] == len(f.messages)


def test_replay_into_another_fleet_delivers_the_same_states_in_order(
    fleet: Fleet, recording: Path
) -> None:
    f = read_recording(recording)
    want: dict[str, list[int]] = {}
    for m in f.messages:
        if m.schema == "state":
            st = json.loads(m.data)
            want.setdefault(st["id"], []).append(st["tick"])
    got: dict[str, list[int]] = {}
    tokens: set[str] = set()

    def on_state(sample: zenoh.Sample) -> None:
        st = AgentState.from_wire(sample.payload.to_bytes())
        got.setdefault(st.id, []).append(st.tick)

    with open_session(fleet.options()) as s:
        sub = s.declare_subscriber("swarm/small-replay/agent/*/state", on_state)
        tok = s.liveliness().declare_subscriber(
            "swarm/small-replay/alive/**", lambda x: tokens.add(str(x.key_expr))
        )
        proc = fleet.procs.spawn(
            [*SWARM, "replay", str(recording), "--fleet", "small-replay", "--world", "w-replay",
             "--rate", "2", "--linger", "30", *fleet.zenoh_args()], "replay",
        )  # fmt: skip
        assert wait_until(lambda: {k: len(v) for k, v in got.items()} ==
                          {k: len(v) for k, v in want.items()}, 60)  # fmt: skip
        proc.wait_for_line("REPLAY_DONE", timeout=30)
        # a console arriving late catches up from the replay's queryables, as from a live host
        served = {str(r.ok.key_expr): r.ok.payload.to_bytes()
                  for sel in ("swarm/small-replay/hierarchy", "swarm/small-replay/host/stats",
                              "sim/w-replay/info")
                  for r in s.get(sel, timeout=5.0) if r.ok is not None}  # fmt: skip
        assert set(served) == {"swarm/small-replay/hierarchy", "swarm/small-replay/host/stats",
                               "sim/w-replay/info"}  # fmt: skip
        assert msgpack.unpackb(served["sim/w-replay/info"])["world"] == "w-replay"
        for x in (sub, tok):
            x.undeclare()
        fleet.procs.stop(proc)
    assert got == want  # every agent's states, in the recorded order
    assert tokens == {f"swarm/small-replay/alive/{t}" for t in (
        "excavator/excavator-0", "infantry/infantry-0", "infantry/infantry-1",
        "spotter/spotter-0")}  # fmt: skip
    done = next(x for x in proc.log().splitlines() if x.startswith("REPLAY_DONE "))
    report = json.loads(done[len("REPLAY_DONE ") :])
    assert report["messages"] == len(f.messages) and report["world"] == "w-replay"
    assert report["timing_error_ms"]["median"] >= 0.0


def test_record_can_skip_key_kinds(fleet: Fleet) -> None:
    out = fleet.tmp / "light.mcap"
    popen = _record(fleet, out, "--duration", "2", "--skip", "sensors,actuate", name="rec-skip")
    assert popen.wait(60) == 0
    kinds = {m.schema for m in read_recording(out).messages}
    assert "state" in kinds and not kinds & {"sensors", "actuate"}
    done = next(x for x in fleet.procs.procs[-1].log().splitlines() if "RECORD_DONE" in x)
    assert json.loads(done.split("RECORD_DONE ", 1)[1])["skipped"] > 0
    bad = subprocess.run([*SWARM, "record", "--fleet", "small", "-o", str(out), "--skip", "nope",
                          *fleet.zenoh_args()], cwd=REPO, capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "nope" in bad.stderr


def test_replay_refuses_the_recorded_fleet_unless_told(fleet: Fleet, recording: Path) -> None:
    out = subprocess.run(
        [*SWARM, "replay", str(recording), "--fleet", "small", *fleet.zenoh_args()],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2
    assert "--same-fleet" in out.stderr and "small" in out.stderr


def test_sim_render_draws_a_recorded_world(recording: Path, tmp_path: Path) -> None:
    png = tmp_path / "frame.png"
    out = subprocess.run(
        [*SWARM, "sim", "render", str(recording), "--out", str(png)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rec = recording_from_mcap(recording)
    assert rec.n_frames >= 3 and len(rec.type) == 181  # 21 robots and 160 archers
    assert set(rec.team.tolist()) == {-1, 0} and len(rec.dep_pos[0]) > 0
    assert (rec.ticks[1:] > rec.ticks[:-1]).all()
