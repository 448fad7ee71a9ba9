"""A recorded world as a batch :class:`~sim_bridge.mining.record.Recording`, for the renderer.

``swarm sim render run.mcap`` draws the world from the recording's ``sim/<world>/snapshot``
messages (positions, headings, health, types, ore deposits). Teams, knocked-out bodies, ore
per team and the map size come from the snapshot where it carries them (``team``,
``disabled``, ``ore``, ``map_size``), else from the recorded ``sim/<world>/info`` reply (teams
of the robots, map size; health <= 0 as knocked out, ore mined as what the deposits lost).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.record import RECORD_FORMAT, Recording, RecordingError
from swarm_agent.domains.mining_types import ObjType
from swarm_record.mcap_io import read_recording

__all__ = ["recording_from_mcap"]


def _config(map_size: float | None) -> MiningConfig:
    if map_size is None:
        return MiningConfig.small()
    for cfg in (MiningConfig.small(), MiningConfig.large()):
        if cfg.map_size == map_size:
            return cfg
    return dataclasses.replace(MiningConfig.small(), map_size=float(map_size))


def recording_from_mcap(path: str | Path, world: str | None = None) -> Recording:
    """Every snapshot of ``world`` (default: the recorded world) as a Recording.

    Raises RecordingError for a file without snapshots, or whose snapshots change bodies.
    """
    try:
        f = read_recording(path)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{path}: {exc}") from None
    w = world or f.world
    if not w:
        raise RecordingError(f"{path}: no world was recorded (swarm record --world W)")
    snaps = [
        json.loads(m.data)
        for m in f.messages
        if m.topic == f"sim/{w}/snapshot" and m.schema == "snapshot"
    ]
    if not snaps:
        raise RecordingError(
            f"{path}: no sim/{w}/snapshot messages (serve the world with --snapshot-every K)"
        )
    info: dict[str, Any] = next(
        (
            json.loads(m.data)
            for m in reversed(f.messages)
            if m.topic == f"sim/{w}/info" and m.schema == "sim_info"
        ),
        {},
    )
    first = snaps[0]
    cfg = _config(first.get("map_size") or info.get("map_size"))
    ids, n = first["ids"], len(first["ids"])
    snaps = [s for s in snaps if s["ids"] == ids]  # a restarted world with other bodies: skip
    try:
        kind = np.array([int(ObjType[t.upper()]) for t in first["types"]], dtype=np.int64)
    except KeyError as exc:
        raise RecordingError(f"{path}: snapshot type {exc} is not a mining type") from None
    if len(first.get("team", ())) == n:
        team = np.array(first["team"], dtype=np.int64)
    else:
        by_id = {r.get("id"): r.get("team", 0) for r in info.get("robots", [])}
        team = np.array([int(by_id.get(i, -1)) for i in ids], dtype=np.int64)
    t = len(snaps)
    health = np.array([s["health"] for s in snaps], dtype=np.float32).reshape(t, n)
    if all(len(s.get("disabled", ())) == n for s in snaps):
        disabled = np.array([s["disabled"] for s in snaps], dtype=bool).reshape(t, n)
    else:
        disabled = health <= 0.0
    deps = [s["deposits"] for s in snaps]
    k = min(len(d) for d in deps)
    dep_pos = np.array([[d[1:3] for d in ds[:k]] for ds in deps], dtype=np.float32).reshape(t, k, 2)
    dep_ore = np.array([[d[3] for d in ds[:k]] for ds in deps], dtype=np.float32).reshape(t, k)
    ore_team = []
    for s, ore in zip(snaps, dep_ore):
        x = s.get("ore")
        ore_team.append(x if isinstance(x, list) and x else [float(np.sum(cfg.deposit_ore - ore))])
    width = max(len(x) for x in ore_team)
    header: dict[str, Any] = {
        "format": RECORD_FORMAT,
        "config": cfg.to_dict(),
        "teams": [],
        "seed": None,
        "every": 0,
        "n_mining": int(np.sum(kind != ObjType.ARCHER)),
        "source": str(path),
    }
    return Recording(
        header=header,
        type=kind,
        team=team,
        spawn=np.zeros((0, 2), dtype=np.float32),
        ticks=np.array([s["tick"] for s in snaps], dtype=np.int64),
        pos=np.stack([np.array([s["x"], s["y"]], dtype=np.float32).T for s in snaps]),
        heading=np.array([s["theta"] for s in snaps], dtype=np.float32).reshape(t, n),
        health=health,
        disabled=disabled,
        mining=np.zeros((t, n), dtype=bool),
        dep_pos=dep_pos,
        dep_ore=dep_ore,
        dep_mined=dep_ore < cfg.deposit_ore,
        ore_team=np.array([x + [0.0] * (width - len(x)) for x in ore_team], dtype=np.float64),
    )
