"""Trajectory recording: every k-th tick of a world into a compact .npz.

The file holds numpy arrays only (loadable with ``allow_pickle=False``) plus a JSON header
stored as a uint8 array under ``header``. Positions and health are float32: enough to draw.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_bridge.mining.world import MiningWorld

__all__ = ["RECORD_FORMAT", "Recorder", "Recording", "RecordingError", "load_recording"]

RECORD_FORMAT = "hitab-swarm/mining-record/1"
# Per-frame arrays and their dtypes (first axis = frame).
_FRAME_ARRAYS = {
    "ticks": np.int64,
    "pos": np.float32,
    "heading": np.float32,
    "health": np.float32,
    "disabled": np.bool_,
    "mining": np.bool_,
    "dep_pos": np.float32,
    "dep_ore": np.float32,
    "dep_mined": np.bool_,
    "ore_team": np.float64,
}
_STATIC_ARRAYS = {"type": np.int64, "team": np.int64, "spawn": np.float32}


class RecordingError(ValueError):
    """A recording file that is missing parts or has inconsistent shapes."""


@dataclass(frozen=True, slots=True)
class Recording:
    """A loaded recording: header (config, teams, seed, every), static and per-frame arrays."""

    header: dict[str, Any]
    type: np.ndarray
    team: np.ndarray
    spawn: np.ndarray
    ticks: np.ndarray
    pos: np.ndarray
    heading: np.ndarray
    health: np.ndarray
    disabled: np.ndarray
    mining: np.ndarray
    dep_pos: np.ndarray
    dep_ore: np.ndarray
    dep_mined: np.ndarray
    ore_team: np.ndarray

    @property
    def n_frames(self) -> int:
        """Number of recorded frames."""
        return len(self.ticks)

    def frame_at(self, tick: int | None) -> int:
        """Index of the last frame at or before ``tick`` (None = the last frame)."""
        if self.n_frames == 0:
            raise RecordingError("recording has no frames")
        if tick is None:
            return self.n_frames - 1
        return max(int(np.searchsorted(self.ticks, tick, side="right")) - 1, 0)


class Recorder:
    """Collects every ``every``-th tick of a world; call :meth:`capture` after each step."""

    def __init__(self, world: MiningWorld, every: int = 10) -> None:
        if every < 1:
            raise ValueError(f"record interval must be >= 1, got {every}")
        self.every = int(every)
        s = world.state
        self.header = {
            "format": RECORD_FORMAT,
            "config": world.config.to_dict(),
            "teams": world.teams,
            "seed": world.seed,
            "every": self.every,
            "n_mining": world.n_mining,
        }
        self.static = {"type": s.type.copy(), "team": s.team.copy(), "spawn": s.spawn.copy()}
        self.frames: dict[str, list[np.ndarray]] = {k: [] for k in _FRAME_ARRAYS}
        self.capture(world)

    def capture(self, world: MiningWorld) -> None:
        """Record the world's current tick if it is on the interval."""
        s = world.state
        if s.tick % self.every:
            return
        if self.frames["ticks"] and self.frames["ticks"][-1] == s.tick:
            return
        values = {
            "ticks": np.int64(s.tick),
            "pos": s.pos,
            "heading": s.heading,
            "health": s.health,
            "disabled": s.disabled,
            "mining": s.mining,
            "dep_pos": s.dep_pos,
            "dep_ore": s.dep_ore,
            "dep_mined": s.dep_mined,
            "ore_team": s.ore_team,
        }
        for k, dtype in _FRAME_ARRAYS.items():
            self.frames[k].append(np.asarray(values[k], dtype=dtype).copy())

    def save(self, path: str | Path) -> None:
        """Write the .npz (compressed)."""
        header = np.frombuffer(json.dumps(self.header).encode(), dtype=np.uint8)
        arrays = {k: np.stack(v) for k, v in self.frames.items()}
        payload: dict[str, Any] = {"header": header, **self.static, **arrays}
        np.savez_compressed(Path(path), **payload)


def load_recording(path: str | Path) -> Recording:
    """Load and validate a recording written by :class:`Recorder`."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise RecordingError(f"{path}: not a readable .npz recording ({e})") from None
    missing = sorted(({"header"} | set(_FRAME_ARRAYS) | set(_STATIC_ARRAYS)) - set(data))
    if missing:
        raise RecordingError(f"{path}: missing arrays {', '.join(missing)}")
    try:
        header = json.loads(data.pop("header").astype(np.uint8).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordingError(f"{path}: bad JSON header ({e})") from None
    if not isinstance(header, dict) or header.get("format") != RECORD_FORMAT:
        raise RecordingError(f"{path}: not a mining recording (format {header!r:.60})")
    n, t = len(data["type"]), len(data["ticks"])
    for k in ("pos", "heading", "health", "disabled", "mining"):
        if data[k].shape[:2] != (t, n):
            raise RecordingError(f"{path}: array {k!r} has shape {data[k].shape}, want ({t}, {n})")
    for k in ("dep_pos", "dep_ore", "dep_mined", "ore_team"):
        if len(data[k]) != t:
            raise RecordingError(f"{path}: array {k!r} has {len(data[k])} frames, want {t}")
    kw = {k: data[k].astype(d, copy=False) for k, d in {**_FRAME_ARRAYS, **_STATIC_ARRAYS}.items()}
    return Recording(header=header, **kw)
