"""The recorder's decoding, reject channel, size limit, rotation and crash-cut files, and the
replay's key renaming, without a network (the writer side is driven directly)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from swarm_agent.wire import (
    Actuate,
    AgentState,
    Clock,
    Command,
    ControllerState,
    HierarchySnapshot,
    LibraryEntry,
    Role,
    Sensors,
    Snapshot,
    TrainEvent,
)
from swarm_agent.wire.codec import DecodeError, packb
from swarm_agent.wire.messages import HostTick
from swarm_record.mcap_io import McapSink, read_recording
from swarm_record.recorder import RecordConfig, Recorder, all_schemas, decode_payload
from swarm_record.replay import ReplayConfig, Replayer, ReplayError, rename_key
from swarm_record.schemas import SCHEMAS, from_json_value, to_json_value

EXAMPLES = {
    "swarm/f/agent/a1/state": AgentState(
        "a1",
        "infantry",
        3,
        0.5,
        ("MineOre", "to_ore"),
        {"done": False},
        {"d": 1.5},
        (1.0, 2.0, 0.1),
        4,
        "ok",
    ),
    "swarm/f/agent/a1/cmd": Command(
        7,
        "MineOre",
        {"A": {"kind": "ground", "name": "ClosestOre", "args": {"k": 1}}},
        "Squad@0",
        1.0,
        2.0,
    ),
    "swarm/f/agent/a1/role": Role("a1", "infantry", 2, "0", 1, 0, "Squad@0"),
    "swarm/f/hierarchy": HierarchySnapshot(
        2,
        {
            "type": "Squad",
            "path": "0",
            "groups": [
                {
                    "index": 0,
                    "of": "infantry",
                    "kind": "agent",
                    "min": 1,
                    "pref": 2,
                    "max": None,
                    "members": ["a1"],
                }
            ],
        },
        {"infantry": 1},
        {},
    ),
    "swarm/f/library/B": LibraryEntry.create("B", 1, "hfa", {"name": "B", "blob": b"\x00\x01"}),
    "swarm/f/controller/Squad~0/state": ControllerState(
        "Squad@0", "Squad", 5, 1.0, ("S",), {"n": 2.0}, {}
    ),
    "swarm/f/tick": HostTick(4, 1.0, {"a1": 7}),
    "swarm/f/train/s1/event": TrainEvent("s1", 0, "sample", 2.0, {"state": "x"}),
    "sim/w/robot/a1/sensors": Sensors(
        "a1",
        "infantry",
        9,
        (1.0, 2.0, 0.0),
        (0.1, 0.0),
        1.0,
        1.0,
        False,
        (("archer", "55", 3.0, 4.0, 5.0),),
        {"team": 0.0},
    ),
    "sim/w/robot/a1/actuate": Actuate("a1", 9, (0.5, 0.5)),
    "sim/w/clock": Clock(9, 0.9, "realtime", 0.1),
    "sim/w/snapshot": Snapshot(
        9,
        0.9,
        ("a1",),
        ("infantry",),
        (1.0,),
        (2.0,),
        (0.0,),
        (1.0,),
        (("200", 5.0, 6.0, 400.0),),
        max_health=(1.0,),
        team=(0,),
        disabled=(False,),
        ore=(12.5,),
        map_size=580.0,
    ),
}


@pytest.mark.parametrize("key", sorted(EXAMPLES))
def test_every_message_type_decodes_into_json_that_fits_its_schema(key: str) -> None:
    data = EXAMPLES[key].to_wire()
    schema, value = decode_payload(key, data)
    assert schema == EXAMPLES[key].TAG
    jsonschema.validate(value, SCHEMAS[schema])
    # the stored JSON is the same message: re-encoded, it decodes to an equal message
    again = type(EXAMPLES[key]).from_wire(packb(from_json_value(json.loads(json.dumps(value)))))
    assert again == EXAMPLES[key]


def test_schemas_refuse_what_the_decoders_refuse() -> None:
    _, value = decode_payload(
        "swarm/f/agent/a1/state", EXAMPLES["swarm/f/agent/a1/state"].to_wire()
    )
    for bad in (
        {**value, "tick": -1},
        {**value, "pose": [1.0, 2.0]},
        {**value, "extra": 1},
        {k: v for k, v in value.items() if k != "status"},
    ):
        assert not jsonschema.Draft202012Validator(SCHEMAS["state"]).is_valid(bad)


def test_the_actuate_schema_takes_any_domains_action_names_and_only_names() -> None:
    v = jsonschema.Draft202012Validator(SCHEMAS["actuate"])
    base = {"v": 1, "t": "actuate", "id": "r", "tick": 0, "vel": [0.0, 0.0]}
    for kind in ("none", "attack", "pick_up", "x" * 32):
        assert v.is_valid({**base, "action": {"kind": kind}}), kind
    for kind in ("Kick!", "pick up", "", "x" * 33, 7):
        assert not v.is_valid({**base, "action": {"kind": kind}}), kind


def test_decode_payload_names_what_is_wrong() -> None:
    good = EXAMPLES["swarm/f/agent/a1/state"].to_wire()
    with pytest.raises(DecodeError) as e:
        decode_payload("swarm/f/agent/OTHER/state", good)
    assert e.value.reason == "mismatch"
    with pytest.raises(DecodeError) as e:
        decode_payload("swarm/f/agent/a1/state", b"\xc1garbage")
    assert e.value.reason == "not_msgpack"
    with pytest.raises(DecodeError) as e:
        decode_payload("swarm/f/whatever", good)
    assert e.value.reason == "unknown_key"


def test_bytes_and_extensions_survive_the_json_form() -> None:
    v = {"a": b"\x00\xff", "x_pflags": [1, 2], "t": (1, 2.5)}
    assert from_json_value(json.loads(json.dumps(to_json_value(v)))) == {**v, "t": [1, 2.5]}
    with pytest.raises(ValueError):
        to_json_value({"x": float("nan")})


def _recorder(tmp_path: Path, **kw: object) -> Recorder:
    cfg = RecordConfig(fleet="f", world="w", out=tmp_path / "r.mcap", catch_up=False, **kw)
    return Recorder(None, cfg)  # type: ignore[arg-type]  (no session: the writer side only)


def _feed(rec: Recorder, items: list[tuple[str, bytes]], t0: int = 10**18) -> None:
    for i, (key, data) in enumerate(items):
        rec.inbox.put((t0 + i * 1000, t0 + i * 1000, "put", key, data))
    while len(rec.inbox) and rec.poll(0.0):
        pass


def test_hostile_payloads_are_recorded_raw_on_the_reject_channel(tmp_path: Path) -> None:
    rec = _recorder(tmp_path)
    good = EXAMPLES["swarm/f/agent/a1/state"].to_wire()
    hostile = [
        b"",
        b"\x92\x01\x02",
        packb({"v": 2, "t": "state"}),
        b"\xff" * 70000,
        packb({"v": 1, "t": "state", "id": "a1"}),
    ]
    _feed(
        rec,
        [("swarm/f/agent/a1/state", x) for x in hostile]
        + [("swarm/f/agent/a1/state", good), ("swarm/f/nonsense/key", good)],
    )
    rec.inbox.put((10**18, 10**18, "alive", "swarm/f/alive/infantry/a1", b""))
    rec.inbox.put((10**18, 10**18, "alive", "swarm/f/alive/NOT A TYPE/a1", b""))
    rec.poll(0.0)
    result = rec.close()
    assert result["messages"] == 1 and result["liveliness"] == 1
    assert result["rejects"] == len(hostile) + 2
    f = read_recording(tmp_path / "r.mcap")
    assert f.complete
    rejects = [json.loads(m.data) for m in f.messages if m.schema == "reject"]
    assert [r["reason"] for r in rejects[: len(hostile)]] == [
        "not_msgpack",
        "not_a_map",
        "version",
        "too_large",
        "missing_field",
    ]
    assert rejects[-2]["reason"] == "unknown_key"
    import base64

    assert base64.b64decode(rejects[1]["payload_b64"]) == hostile[1]  # raw bytes kept
    assert all(m.topic == "swarm/f/_rejects" for m in f.messages if m.schema == "reject")
    v = jsonschema.Draft202012Validator(all_schemas()["reject"])
    assert all(v.is_valid(r) for r in rejects)


def test_size_limit_stops_cleanly_and_the_file_is_complete(tmp_path: Path) -> None:
    rec = _recorder(tmp_path, max_bytes=64 * 1024, flush_s=0.0)
    snap = EXAMPLES["sim/w/snapshot"].to_wire()
    for _ in range(200):
        _feed(rec, [("sim/w/snapshot", snap)] * 50)
        if rec.full:
            break
    assert rec.full
    result = rec.close()
    assert result["size_limit_reached"]
    f = read_recording(tmp_path / "r.mcap")
    assert f.complete and len(f.messages) > 100
    assert (tmp_path / "r.mcap").stat().st_size < 3 * 64 * 1024


def test_rotation_keeps_the_newest_parts_each_replayable_alone(tmp_path: Path) -> None:
    rec = _recorder(tmp_path, max_bytes=32 * 1024, rotate=True, keep=2, flush_s=0.0)
    _feed(rec, [("swarm/f/hierarchy", EXAMPLES["swarm/f/hierarchy"].to_wire())])
    rec.inbox.put((10**18, 10**18, "alive", "swarm/f/alive/infantry/a1", b""))
    snap = EXAMPLES["sim/w/snapshot"].to_wire()
    for _ in range(40):
        _feed(rec, [("sim/w/snapshot", snap)] * 50)
    result = rec.close()
    parts = sorted(tmp_path.glob("r.*.mcap"))
    assert len(parts) == 2 and len(result["files"]) == 2  # older parts were deleted
    assert int(parts[0].name.split(".")[1]) >= 1  # part 000 is gone
    for p in parts:
        f = read_recording(p)
        assert f.complete
        schemas = [m.schema for m in f.messages[:3]]
        assert "hierarchy" in schemas and "liveliness" in schemas  # carried over


def test_a_file_cut_anywhere_reads_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    sink = McapSink(path, schemas=all_schemas(), metadata={"fleet": "f", "world": "w"})
    key = "swarm/f/agent/a1/state"
    state = json.dumps(decode_payload(key, EXAMPLES[key].to_wire())[1]).encode()
    for chunk in range(6):
        for i in range(20):
            sink.write("swarm/f/agent/a1/state", "state", state, 10**18 + chunk * 100 + i)
        sink.flush()
    sink.close()
    data = path.read_bytes()
    assert read_recording(path).complete and len(read_recording(path).messages) == 120
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and len(summary.chunk_indexes) == 6
    ends = [c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes]
    cut = tmp_path / "cut.mcap"
    for n in range(ends[0] // 2, len(data) - 1, 97):
        cut.write_bytes(data[:n])
        f = read_recording(cut)
        assert not f.complete and f.problem
        assert len(f.messages) == 20 * sum(1 for e in ends if e <= n), n  # whole chunks only
    cut.write_bytes(data[:30])
    with pytest.raises(McapError):
        read_recording(cut)


def test_replay_renames_namespaces_and_refuses_the_recorded_fleet(tmp_path: Path) -> None:
    assert rename_key("swarm/f/agent/a/state", "f", "g", "w", "v") == "swarm/g/agent/a/state"
    assert rename_key("sim/w/clock", "f", "g", "w", "v") == "sim/v/clock"
    assert rename_key("swarm/ff/agent/a/state", "f", "g", "w", "v") == "swarm/ff/agent/a/state"
    rec = _recorder(tmp_path)
    _feed(rec, [("sim/w/clock", EXAMPLES["sim/w/clock"].to_wire())])
    rec.close()
    f = read_recording(tmp_path / "r.mcap")
    with pytest.raises(ReplayError, match="--same-fleet"):
        Replayer(None, [f], ReplayConfig(fleet="f"))  # type: ignore[arg-type]
    Replayer(None, [f], ReplayConfig(fleet="f", same_fleet=True))  # type: ignore[arg-type]
    with pytest.raises(ReplayError, match="rate"):
        Replayer(None, [f], ReplayConfig(fleet="g", rate=0.0))  # type: ignore[arg-type]


def test_every_field_of_every_message_type_has_a_schema() -> None:
    # derived from the dataclasses: a field another change adds is covered without edits here
    import dataclasses

    from swarm_agent.wire.messages import MESSAGE_TYPES

    for cls in MESSAGE_TYPES:
        props = SCHEMAS[cls.TAG]["properties"]
        assert set(props) == {"v", "t"} | {f.name for f in dataclasses.fields(cls)}, cls
        assert SCHEMAS[cls.TAG]["title"] == cls.__name__


def test_a_full_disk_at_start_is_a_clear_error() -> None:
    cfg = RecordConfig(fleet="f", out=Path("/dev/full"), catch_up=False)
    with pytest.raises(OSError, match="No space left"):
        Recorder(None, cfg)  # type: ignore[arg-type]


_FILL_UP = """
import resource, signal, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from swarm_record.recorder import RecordConfig, Recorder
from tests.swarm_record.test_recorder_units import EXAMPLES, _feed
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (48 * 1024, 48 * 1024))
rec = Recorder(None, RecordConfig(fleet="f", out=Path(sys.argv[1]), catch_up=False, flush_s=0.0))
for _ in range(400):
    _feed(rec, [("sim/w/robot/a1/sensors", EXAMPLES["sim/w/robot/a1/sensors"].to_wire())] * 50)
    if rec.error:
        break
print("ERROR", rec.error)
print("CLOSE", rec.close()["error"])
"""


def test_a_disk_that_fills_up_mid_run_stops_the_recording_and_keeps_what_was_written(
    tmp_path: Path,
) -> None:
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    out = tmp_path / "f.mcap"
    p = subprocess.run(
        [sys.executable, "-c", _FILL_UP, str(out), str(repo)],
        cwd=repo,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert "ERROR cannot write" in p.stdout and "File too large" in p.stdout
    f = read_recording(out)  # what reached the disk before the failure reads back
    assert len(f.messages) > 50 and {m.schema for m in f.messages} == {"sensors"}
