"""``swarm sim run`` / ``swarm sim render``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_bridge.mining.policies import UnknownPolicyError, resolve_policy
from sim_bridge.mining.record import RecordingError, load_recording
from swarm_cli.main import main


def test_run_json_has_ore_and_identity(capsys):
    argv = ["sim", "run", "--map", "small", "--teams", "2", "--steps", "40", "--seed", "3"]
    assert main([*argv, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert isinstance(res["ore"], float)
    assert len(res["ore_per_team"]) == 2 and res["ore"] == sum(res["ore_per_team"])
    assert set(res["losses"]) >= {"infantry", "shield", "excavator", "spotter"}
    assert (res["steps"], res["seed"], res["map"], res["teams"]) == (40, 3, "small", 2)
    assert res["agents"] == 42 and res["archers"] == 160
    assert main([*argv, "--json"]) == 0  # same seed, same result
    again = json.loads(capsys.readouterr().out)
    assert {k: v for k, v in again.items() if k != "steps_per_s"} == {
        k: v for k, v in res.items() if k != "steps_per_s"
    }


def test_run_baseline_allocation_text_output(capsys):
    argv = ["sim", "run", "--allocation", "baseline", "--steps", "5", "--seed", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "ore total" in out and "steps/s" in out and "seeker" in out


def test_unknown_behavior_exits_2_listing_known(capsys):
    assert main(["sim", "run", "--behavior", "no_such_thing", "--steps", "5"]) == 2
    err = capsys.readouterr().err
    assert "no_such_thing" in err and "random" in err
    with pytest.raises(UnknownPolicyError, match="known: random"):
        resolve_policy("no_such_thing")


def test_record_then_render_png_and_gif(tmp_path, capsys):
    rec_path = tmp_path / "run.npz"
    argv = ["sim", "run", "--steps", "30", "--record", str(rec_path), "--record-every", "10"]
    assert main(argv) == 0
    with np.load(rec_path, allow_pickle=False) as z:
        assert "header" in z.files and z["pos"].dtype == np.float32
    rec = load_recording(rec_path)
    assert list(rec.ticks) == [0, 10, 20, 30]
    assert rec.header["config"]["map_size"] == 580.0
    png, gif = tmp_path / "f.png", tmp_path / "a.gif"
    args = ["sim", "render", str(rec_path), "--out", str(png), "--step", "15", "--vision"]
    assert main([*args, "--gif", str(gif)]) == 0
    assert "tick 10" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert gif.read_bytes()[:6] == b"GIF89a"


def test_render_rejects_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    np.savez(bad, pos=np.zeros((1, 2, 2)))
    with pytest.raises(RecordingError, match="missing arrays"):
        load_recording(bad)
    assert main(["sim", "render", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    assert "missing arrays" in capsys.readouterr().err
    assert main(["sim", "render", str(bad)]) == 2  # neither --out nor --gif
