"""Episodes: a training session kept beside the behavior it trained.

An episode is what the trainer did and what the target saw: the trainer's ops with their times
(``switch`` with the state before and after and the feature vector the sample used, ``keep``,
``undo``...), the feature stream the target published while the trainer held it (with the state
the trainer had it in), and, where a world runs, the world's snapshots. ``swarm demos check``
replays the stream through the learned behavior and counts the trainer decisions it reproduces.

On disk, next to the library's ``<name>.v<version>.json`` files::

    <library>/episodes/<behavior>/history.json          # the behavior's version history
    <library>/episodes/<behavior>/<version>/<session>.json

``history.json`` lists, per saved version, its sha256 and the episodes that trained it. Every
file is written atomically (write, fsync, rename), like the library. Episodes are plain JSON
(``allow_nan=False``); nothing read back is evaluated.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_agent.hfa import HFA
from swarm_agent.library import atomic_write
from swarm_agent.wire.keys import validate_id, validate_name

__all__ = [
    "EPISODE_FORMAT",
    "Episode",
    "EpisodeError",
    "EpisodeRecorder",
    "episode_dir",
    "history",
    "load_episode",
    "load_episodes",
]

EPISODE_FORMAT = "hitab-swarm/episode/1"
MAX_EPISODE_BYTES = 256 << 20
DECISION_OPS = ("switch", "keep")


def _engine_finite(v: float) -> float:
    """What a model sees for a feature value (the engine's ``finite_features``)."""
    if math.isnan(v):
        return 0.0
    return max(-1e6, min(1e6, v)) if math.isinf(v) else v


class EpisodeError(ValueError):
    """An episode file or an episode being recorded is invalid."""


def episode_dir(library_root: str | Path, behavior: str) -> Path:
    """``<library>/episodes/<behavior>``."""
    return Path(library_root) / "episodes" / validate_name(behavior, "behavior name")


def _finite_vec(x: Sequence[float] | None, n: int, what: str) -> list[float] | None:
    if x is None:
        return None
    out = [float(v) for v in x]
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise EpisodeError(f"{what}: expected {n} finite feature values, got {list(x)[:8]}")
    return out


@dataclass
class Episode:
    """One training session's demonstration (see the module docstring for the fields)."""

    behavior: str
    session: str
    target: str  # agent or controller id
    target_type: str
    states: list[str]
    features: list[str]  # feature labels, the order of every ``x``
    source: str = "network"  # "network" (host training service) or "scripted" (swarm train)
    fleet: str | None = None
    world: str | None = None
    started: float = 0.0
    ended: float = 0.0
    version: int | None = None  # the library version this session saved (None: not saved)
    sha256: str | None = None
    ops: list[dict[str, Any]] = field(default_factory=list)
    stream: list[dict[str, Any]] = field(default_factory=list)
    snapshots: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (what the file holds)."""
        return {
            "format": EPISODE_FORMAT,
            **{
                k: getattr(self, k)
                for k in (
                    "behavior",
                    "session",
                    "target",
                    "target_type",
                    "states",
                    "features",
                    "source",
                    "fleet",
                    "world",
                    "started",
                    "ended",
                    "version",
                    "sha256",
                    "ops",
                    "stream",
                    "snapshots",
                )
            },
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "episode") -> Episode:
        """Validate a decoded episode file."""
        if not isinstance(d, dict) or d.get("format") != EPISODE_FORMAT:
            raise EpisodeError(f"{where}: not an episode (format {str(d)[:60]!r})")
        try:
            ep = cls(
                behavior=validate_name(d["behavior"], "behavior name"),
                session=str(d["session"]),
                target=str(d["target"]),
                target_type=str(d["target_type"]),
                states=[str(s) for s in d["states"]],
                features=[str(f) for f in d["features"]],
                source=str(d.get("source", "network")),
                fleet=d.get("fleet"),
                world=d.get("world"),
                started=float(d.get("started", 0.0)),
                ended=float(d.get("ended", 0.0)),
                version=None if d.get("version") is None else int(d["version"]),
                sha256=d.get("sha256"),
                ops=list(d.get("ops", [])),
                stream=list(d.get("stream", [])),
                snapshots=list(d.get("snapshots", [])),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise EpisodeError(f"{where}: {exc!r}") from None
        n = len(ep.features)
        for i, op in enumerate(ep.ops):
            if not isinstance(op, dict) or not isinstance(op.get("op"), str):
                raise EpisodeError(f"{where}.ops[{i}]: not an op map")
            _finite_vec(op.get("x"), n, f"{where}.ops[{i}].x")
            for k in ("state", "next"):
                if op.get(k) is not None and op[k] not in ep.states:
                    raise EpisodeError(f"{where}.ops[{i}].{k}: {op[k]!r} is not a state")
        for i, row in enumerate(ep.stream):
            if not isinstance(row, dict) or row.get("state") not in ep.states:
                raise EpisodeError(f"{where}.stream[{i}]: needs a state of {ep.behavior}")
            _finite_vec(row.get("x"), n, f"{where}.stream[{i}].x")
        return ep

    def decisions(self) -> list[dict[str, Any]]:
        """The switch and keep ops the trainer did not undo, in order."""
        kept: list[dict[str, Any]] = []
        for op in self.ops:
            if op["op"] in DECISION_OPS and op.get("x") is not None and op.get("ok", True):
                kept.append(op)
            elif op["op"] == "undo" and op.get("ok", True) and op.get("removed", 1) and kept:
                kept.pop()  # undo drops the last recorded sample group: the last decision
        return kept


class EpisodeRecorder:
    """Collects one session's episode while it runs; :meth:`save` writes it.

    Args:
        behavior, session, target, target_type: what is trained, by which session, on whom.
        states, features: the draft's state names and feature labels.
        max_stream: feature-stream rows kept (past it every other row is dropped, so a long
            session keeps its whole span at a coarser step).
        snapshot_every: seconds between kept world snapshots.
        clock: time source (seconds), for tests and batch trainers with simulated time.
    """

    def __init__(
        self,
        *,
        behavior: str,
        session: str,
        target: str,
        target_type: str,
        states: Sequence[str],
        features: Sequence[str],
        source: str = "network",
        fleet: str | None = None,
        world: str | None = None,
        max_stream: int = 50_000,
        max_snapshots: int = 2_000,
        snapshot_every: float = 1.0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        validate_id(session, "session id")
        self.clock = clock
        self.episode = Episode(
            behavior=validate_name(behavior, "behavior name"),
            session=session,
            target=target,
            target_type=target_type,
            states=list(states),
            features=list(features),
            source=source,
            fleet=fleet,
            world=world,
            started=clock(),
        )
        self.max_stream, self.max_snapshots = max_stream, max_snapshots
        self.snapshot_every = snapshot_every
        self._stream_step = 1
        self._stream_seen = 0
        self._last_snapshot = -math.inf

    @classmethod
    def scripted(cls, hfa: HFA, *, session: str, **kw: Any) -> EpisodeRecorder:
        """A recorder for a scripted demonstrator: time is its tick count (deterministic)."""
        ticks = itertools.count()
        rec = cls(
            behavior=hfa.name,
            session=session,
            target="scripted",
            target_type=hfa.agent_type,
            states=[s.name for s in hfa.states],
            features=[f.label for f in hfa.features],
            source="scripted",
            clock=lambda: float(next(ticks)),
            **kw,
        )
        return rec

    def restart(self) -> None:
        """The trainer starts a new scene (the trainee is back at Start)."""
        self.op("restart", state=0)

    def trainer_tick(self, state: str, x: Iterable[float], choice: str | None) -> None:
        """One tick of a scripted trainer: the feature row, and the op its choice makes
        (``keep``, or a switch when ``choice`` names another state)."""
        vec = [_engine_finite(float(v)) for v in x]
        self.features(state, vec)
        if choice == "keep":
            self.op("keep", state=state, next=state, x=vec)
        elif choice is not None and choice != state:
            self.op("switch", state=state, next=choice, x=vec)

    def _state(self, s: str | int) -> str:
        states = self.episode.states
        if isinstance(s, int):
            if not 0 <= s < len(states):
                raise EpisodeError(f"state index {s} not in [0, {len(states)})")
            return states[s]
        if s not in states:
            raise EpisodeError(f"{s!r} is not a state of {self.episode.behavior}")
        return s

    def op(
        self,
        op: str,
        *,
        state: str | int | None = None,
        next: str | int | None = None,
        x: Sequence[float] | None = None,
        ok: bool = True,
        error: str = "",
        ts: float | None = None,
        **extra: Any,
    ) -> None:
        """One trainer op: ``state`` before, ``next`` after, ``x`` the features it used."""
        entry: dict[str, Any] = {
            "ts": self.clock() if ts is None else float(ts),
            "op": str(op),
            "state": None if state is None else self._state(state),
            "next": None if next is None else self._state(next),
            "x": _finite_vec(x, len(self.episode.features), f"op {op}"),
            "ok": bool(ok),
        }
        if error:
            entry["error"] = error[:1000]
        entry.update({k: v for k, v in extra.items() if isinstance(v, int | float | str | bool)})
        self.episode.ops.append(entry)

    def features(
        self,
        state: str | int,
        x: Sequence[float],
        *,
        tick: int | None = None,
        ts: float | None = None,
    ) -> None:
        """One row of the target's feature stream while the trainer holds it in ``state``."""
        self._stream_seen += 1
        if self._stream_seen % self._stream_step:
            return
        vec = _finite_vec(x, len(self.episode.features), "stream row")
        row = {
            "ts": self.clock() if ts is None else float(ts),
            "tick": tick,
            "state": self._state(state),
            "x": vec,
        }
        st = self.episode.stream
        st.append(row)
        if len(st) >= self.max_stream:
            del st[::2]
            self._stream_step *= 2

    def snapshot_due(self, ts: float | None = None) -> bool:
        """Whether :meth:`snapshot` would keep a snapshot now (or at ``ts``)."""
        t = self.clock() if ts is None else float(ts)
        return t - self._last_snapshot >= self.snapshot_every

    def snapshot(self, snap: Mapping[str, Any], *, ts: float | None = None) -> None:
        """A world snapshot (the Snapshot message's map), kept at most every snapshot_every s.

        The kept entry's ``ts`` is this recorder's clock, as for ops and stream rows; the
        snapshot's own (simulated) ``ts`` is kept as ``sim_ts``.
        """
        t = self.clock() if ts is None else float(ts)
        if not self.snapshot_due(t):
            return
        self._last_snapshot = t
        entry = dict(snap)
        if "ts" in entry:  # the Snapshot's own ts is simulated time; "ts" here is the clock's
            entry["sim_ts"] = entry.pop("ts")
        self.episode.snapshots.append({"ts": t, **entry})
        if len(self.episode.snapshots) > self.max_snapshots:
            del self.episode.snapshots[::2]
            self.snapshot_every *= 2

    def save(self, library_root: str | Path, version: int, sha256: str) -> Path:
        """Write the episode under ``<library>/episodes/<behavior>/<version>/`` and list it in
        the behavior's version history; returns the episode's path."""
        ep = self.episode
        ep.version, ep.sha256, ep.ended = int(version), str(sha256), self.clock()
        d = episode_dir(library_root, ep.behavior)
        rel = f"{ep.version}/{ep.session}.json"
        path = d / rel
        text = json.dumps(ep.to_dict(), allow_nan=False, separators=(",", ":"))
        atomic_write(path, text.encode("utf-8"))
        hist = history(library_root, ep.behavior)
        entry = next((v for v in hist["versions"] if v["version"] == ep.version), None)
        if entry is None:
            entry = {"version": ep.version, "sha256": ep.sha256, "episodes": []}
            hist["versions"].append(entry)
            hist["versions"].sort(key=lambda v: v["version"])
        if rel not in entry["episodes"]:
            entry["episodes"].append(rel)
        entry["saved"] = ep.ended
        atomic_write(d / "history.json", json.dumps(hist, indent=1).encode("utf-8"))
        return path


def history(library_root: str | Path, behavior: str) -> dict[str, Any]:
    """The behavior's version history (``{"behavior", "versions": [...]}``), empty if none."""
    p = episode_dir(library_root, behavior) / "history.json"
    if not p.exists():
        return {"behavior": behavior, "versions": []}
    try:
        d = json.loads(p.read_text("utf-8"))
        if not isinstance(d, dict) or not isinstance(d.get("versions"), list):
            raise ValueError("no versions list")
    except (OSError, ValueError) as exc:
        raise EpisodeError(f"{p}: unreadable version history ({exc})") from None
    return d


def load_episode(path: str | Path) -> Episode:
    """Read and validate one episode file."""
    p = Path(path)
    try:
        if p.stat().st_size > MAX_EPISODE_BYTES:
            raise EpisodeError(f"{p}: larger than {MAX_EPISODE_BYTES >> 20} MiB")
        return Episode.from_dict(json.loads(p.read_text("utf-8")), str(p))
    except (OSError, json.JSONDecodeError) as exc:
        raise EpisodeError(f"{p}: {exc}") from None


def load_episodes(library_root: str | Path, behavior: str) -> list[Episode]:
    """Every episode the behavior's version history lists, oldest version first."""
    d = episode_dir(library_root, behavior)
    out = []
    for v in history(library_root, behavior)["versions"]:
        for rel in v.get("episodes", []):
            p = (d / str(rel)).resolve()
            if d.resolve() not in p.parents:  # a history naming files elsewhere: refuse
                raise EpisodeError(f"{d}/history.json: episode path {rel!r} leaves the folder")
            out.append(load_episode(p))
    return out
