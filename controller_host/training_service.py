"""Training over the network: the host's queryable on ``swarm/<fleet>/train/*/op``.

A trainer sends ``get(train/<sid>/op, payload=TrainRequest)`` and gets one ``TrainReply``.
Ops (``args`` -> reply ``data``; docs/protocol.md, "Training"):

* ``start`` ``{"controller": id | "agent": id, "behavior": HFA doc | "library": name,
  "bindings": {param: target-ref}}`` -> ``{sid, target, target_kind, behavior, states,
  features, samples}``. Everything is checked before anything changes: the target exists and
  no other session owns it, every parameter slot is bound (and nothing else), the draft's
  behaviors, features and ground targets exist in the target's domain. A library name starts
  corrective training from that behavior's samples. A ``start`` with neither ``behavior`` nor
  ``library`` resumes the session's journal (after a host crash). At most
  ``HostConfig.max_training_sessions`` sessions are open at once.
* ``switch`` ``{"state": name}``, ``keep``, ``undo`` -> ``{state, samples, features}``
  (``features``: the values recorded, by label; ``undo`` puts the target back in the state it
  was in before the undone group);
* ``fit`` -> ``{samples, states_fitted}``; ``save`` -> ``{name, version, sha256}`` (a new library
  version, published to every agent);
* ``release`` / ``take_over`` -> ``{state, samples, released}``: the draft runs on its own (fitted
  first) / the trainer drives again from the state it is in;
* ``status`` -> the session with every sample's feature values by label;
* ``stop`` -> ``{target, handed_to}``: the target goes back to its controller.

A session owns its target: while it is open the controller's commands to that robot are held
(the last one is sent again on ``stop``), and a controller under training runs the draft, not
its own HFA, with its parent's commands held the same way.

Controller sessions run :class:`~swarm_agent.training.TrainingSession` on the controller's row
of the host's controller runner, so group features are measured where the controller lives
(on the host, from the agents' latest states). Robot sessions drive the robot with Commands
(``issued_by = "trainer:<sid>"``) and read the draft's features from the robot's published
state (``features[feature_key(spec)]``); a robot that does not publish them gets an error
naming the missing keys. Released, a robot session steps the draft's learned transitions here
on each new state of the robot. Every change is journaled atomically under
``<library>/.training``, so a host crash loses nothing demonstrated. Events go out on
``train/<sid>/event``.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from swarm_agent.context import BatchContext
from swarm_agent.engine import Runner
from swarm_agent.episodes import EpisodeError, EpisodeRecorder
from swarm_agent.errors import EngineError
from swarm_agent.exports import feature_key
from swarm_agent.hfa import HFA, Sample
from swarm_agent.learning.model import Model, model_from_arrays, next_states
from swarm_agent.library import atomic_write
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetRef
from swarm_agent.training import TrainingSession, fit_hfa
from swarm_agent.wire import (
    AgentState,
    Command,
    TrainEvent,
    TrainReply,
    TrainRequest,
    decode_or_count,
)
from swarm_agent.wire.keys import ID_RE, KeyFormatError, parse_train_key, train_event_key
from swarm_agent.wire.session import QOS_BULK

if TYPE_CHECKING:
    from controller_host.host import HostProcess

__all__ = ["AgentSession", "TrainOpError", "TrainingService", "check_draft"]

log = logging.getLogger(__name__)


class TrainOpError(ValueError):
    """A training op that cannot be done; the message goes back in ``TrainReply.error``."""


class _DraftSource:
    """The host library with one draft shadowing its name (for checking a draft compiles)."""

    def __init__(self, draft: HFA, base: Any) -> None:
        self.draft, self.base = draft, base

    def get_hfa(self, name: str) -> HFA | None:
        return self.draft if name == self.draft.name else self.base.get_hfa(name)


def check_draft(
    hfa: HFA, bindings: Mapping[str, TargetRef], registry: Registry, library: Any
) -> None:
    """Raise :class:`TrainOpError` naming the problem unless ``hfa`` with ``bindings`` compiles
    in ``registry`` (every slot bound and nothing else; behaviors, features, targets known)."""
    unknown = sorted(set(bindings) - set(hfa.params))
    if unknown:
        raise TrainOpError(
            f"bindings {unknown} are not parameters of {hfa.name} (its params: {list(hfa.params)})"
        )
    missing = [p for p in hfa.params if p not in bindings]
    if missing:
        raise TrainOpError(f"{hfa.name}: parameter(s) {missing} are not bound (args.bindings)")
    for k, ref in bindings.items():
        if ref.kind == "ground":
            try:
                registry.get_target(ref.name)
            except EngineError as exc:
                raise TrainOpError(f"bindings.{k}: {exc}") from None
    try:
        Runner(BatchContext(1, seed=0), registry, _DraftSource(hfa, library)).compile(
            hfa, dict(bindings), path="check"
        )
    except EngineError as exc:
        raise TrainOpError(str(exc)) from None


def _bound(f: Any, bindings: Mapping[str, TargetRef]) -> Any:
    """A draft feature with its parameter slots replaced by the session's bindings."""
    return replace(
        f,
        label="_sub",
        bind=tuple((k, bindings.get(t.name, t) if t.kind == "param" else t) for k, t in f.bind),
    )


class AgentSession:
    """Training one robot over the network: Commands out, features from its state."""

    kind = "agent"

    def __init__(
        self,
        service: TrainingService,
        sid: str,
        aid: str,
        hfa: HFA,
        bindings: dict[str, TargetRef],
        journal: Path | None,
    ) -> None:
        self.service, self.sid, self.aid = service, sid, aid
        self.target = aid
        self.hfa = hfa
        self.bindings = bindings
        self.journal = journal
        self.samples: list[Sample] = list(hfa.samples)
        self.groups: list[tuple[int, int]] = []  # (samples in the group, state before it)
        self.state = 0
        self.released = False
        self.models: list[Model | None] = []
        seed = (service.host.cfg.seed << 32) ^ zlib.crc32(sid.encode())
        self._rng = np.random.default_rng(seed)  # released draws: seeded by run seed and sid
        self._last_tick = -1
        self.keys = [feature_key(_bound(f, bindings)) for f in hfa.features]

    def features(self) -> tuple[float, ...]:
        st: AgentState | None = self.service.host.states.get(self.aid)
        if st is None:
            raise TrainOpError(f"no state received from agent {self.aid} yet")
        missing = [k for k in self.keys if k not in st.features]
        if missing:
            raise TrainOpError(f"agent {self.aid} does not publish feature(s) {missing} (yet)")
        return tuple(float(st.features[k]) for k in self.keys)

    def values(self) -> dict[str, float]:
        """The draft's features by label from the robot's latest state ({} before it has them)."""
        try:
            f = self.features()
        except TrainOpError:
            return {}
        return {x.label: v for x, v in zip(self.hfa.features, f)}

    def begin(self) -> None:
        """Hold the robot at Start (standing still) and have it report the draft's features."""
        self._drive(0)

    def _drive(self, j: int) -> None:
        s = self.hfa.states[j]
        if s.is_flag:
            return
        behavior = s.behavior or "Stop"  # an idle Start: the robot stands still
        binds = {}
        for k, t in s.bind:
            t = self.bindings.get(t.name, t) if t.kind == "param" else t
            binds[k] = t.to_dict()
        report = tuple(_bound(f, self.bindings).to_dict() for f in self.hfa.features)
        self.service.host.hs.send_command(self.aid, behavior, binds, f"trainer:{self.sid}", report)
        self.service.host.flush_commands()

    def switch(self, state: str) -> None:
        j = self.hfa.state_index(state)
        if j == 0:
            raise TrainOpError("cannot switch into Start")
        f = self.features()
        added = 0
        if j != self.state and not self.hfa.states[self.state].is_flag:
            self.samples.append(Sample(self.state, j, f, False))
            added += 1
        if not self.hfa.states[j].is_flag:
            flags = [i for i, x in enumerate(self.hfa.features) if x.name in ("@done", "@failed")]
            fd = tuple(0.0 if i in flags else v for i, v in enumerate(f))
            self.samples.append(Sample(j, j, fd, True))
            added += 1
        if added:
            self.groups.append((added, self.state))
        if j != self.state:
            self.state = j
            self._drive(j)
        self.save_journal()

    def keep_going(self) -> None:
        if not self.hfa.states[self.state].is_flag:
            self.samples.append(Sample(self.state, self.state, self.features(), True))
            self.groups.append((1, self.state))
            self.save_journal()

    def undo(self) -> int:
        if not self.groups:
            return 0
        k, before = self.groups.pop()
        del self.samples[-k:]
        if before != self.state:  # back where the undone group started: a redo records it again
            self.state = before
            self._drive(before)
        self.save_journal()
        return k

    def fit(self) -> HFA:
        self.hfa = fit_hfa(replace(self.hfa, samples=tuple(self.samples), models=()))
        self.models = [None if m is None else model_from_arrays(m) for m in self.hfa.models]
        self.save_journal()
        return self.hfa

    def release(self) -> None:
        if self.samples:
            self.fit()
        self.released = True

    def take_over(self) -> None:
        self.released = False

    def on_state(self, st: AgentState) -> None:
        """Released: one learned transition on the robot's newest features (once per tick)."""
        if not self.released or st.tick == self._last_tick or self.hfa.states[self.state].is_flag:
            return
        self._last_tick = st.tick
        m = self.models[self.state] if self.state < len(self.models) else None
        if m is None:
            return
        try:
            x = np.array([self.features()], dtype=np.float64)
        except TrainOpError:
            return
        j = int(next_states(m, x, self._rng.random(1))[0])
        if j != self.state:
            self.state = j
            self._drive(j)
            self.service._event(self.sid, "transition", {"state": self.state_name})

    def save_journal(self) -> None:
        if self.journal is not None:
            draft = replace(self.hfa, samples=tuple(self.samples), models=())
            atomic_write(self.journal, draft.to_json(indent=1).encode("utf-8"))

    @property
    def state_name(self) -> str:
        return self.hfa.states[self.state].name

    def close(self) -> None:
        """Nothing held here: the service hands the robot back to its controller."""


class _CtrlSession:
    """A controller session: TrainingSession on the host's controller runner (survives rescale)."""

    kind = "controller"

    def __init__(
        self, cid: str, hfa: HFA, bindings: dict[str, TargetRef], journal: Path | None, runtime: Any
    ) -> None:
        self.cid, self.bindings, self.journal = cid, bindings, journal
        self.target = cid
        self.inner: TrainingSession | None = None
        self._runtime: Any = None
        self._released = False
        self.attach(runtime, hfa)

    def attach(self, runtime: Any, hfa: HFA) -> None:
        if runtime is None or self.cid not in runtime.row_of:
            self.inner = None
            raise TrainOpError(f"controller {self.cid} is not in the current hierarchy")
        ctype, row = runtime.row_of[self.cid]
        if hfa.agent_type not in ("*", ctype):
            raise TrainOpError(f"{hfa.name} is for {hfa.agent_type}, {self.cid} is a {ctype}")
        runner = runtime.controller_runners[ctype]
        check_draft(hfa, self.bindings, runner.registry, runner.library)
        self.inner = TrainingSession(runner, row, hfa, bindings=self.bindings, journal=self.journal)
        self._runtime = runtime
        runtime.held[(ctype, row)] = None  # the parent's commands to it wait for the stop
        if self._released:
            self.inner.fit()
            self.inner.release()

    def _s(self) -> TrainingSession:
        if self.inner is None:
            raise TrainOpError(f"controller {self.cid} left the hierarchy; start again")
        return self.inner

    @property
    def hfa(self) -> HFA:
        s = self._s()
        return replace(s.hfa, samples=tuple(s.samples))

    @property
    def samples(self) -> list[Sample]:
        return self._s().samples

    @property
    def state_name(self) -> str:
        return self._s().state

    @property
    def released(self) -> bool:
        return self._released

    def values(self) -> dict[str, float]:
        return self._s().values()

    def switch(self, state: str) -> None:
        self._s().switch(state)

    def keep_going(self) -> None:
        self._s().keep_going()

    def undo(self) -> int:
        return self._s().undo()

    def fit(self) -> HFA:
        return self._s().fit()

    def release(self) -> None:
        s = self._s()
        if s.samples:
            s.fit()
        s.release()
        self._released = True

    def take_over(self) -> None:
        self._s().take_over()
        self._released = False

    def close(self) -> str:
        """Hand the controller back: its parent's held command, else what it ran before."""
        if self.inner is None:
            return ""
        rt, inner = self._runtime, self.inner
        ctype, row = rt.row_of[self.cid]
        held = rt.held.pop((ctype, row), None)
        inner.close(hand_back=held is None)
        self.inner = None
        if held is not None:
            behavior, binds = held
            inner.runner.command([row], behavior, binds)
            return behavior
        return "" if inner.previous is None else inner.previous[0]


Session = AgentSession | _CtrlSession


#: seconds between the world snapshots a live session's episode keeps, and how many at most
EPISODE_SNAPSHOT_EVERY = 2.0
EPISODE_MAX_SNAPSHOTS = 600


class TrainingService:
    """The host's training sessions by id (driven from the host's main loop)."""

    def __init__(self, host: HostProcess) -> None:
        self.host = host
        lib = host.cfg.library_dir
        jd = host.cfg.journal_dir or (lib / ".training" if lib is not None else None)
        self.journal_dir: Path | None = jd
        self.sessions: dict[str, Session] = {}
        self._event_seq: dict[str, int] = {}
        #: robot id -> the controller's newest command held while a session owns the robot
        self.held: dict[str, Command] = {}
        self.cap = host.cfg.max_training_sessions
        self.idle_timeout = host.cfg.training_idle_timeout
        self.clock = time.monotonic
        #: sid -> monotonic time of its last op (idle sessions are stopped: expire_idle)
        self._last_op: dict[str, float] = {}
        self.expired = 0  # sessions stopped for being idle
        #: sid -> what the session demonstrated (ops, the robot's features), kept on each save
        #: beside the library (swarm_agent/episodes.py; swarm demos check replays them)
        self.episodes: dict[str, EpisodeRecorder] = {}

    def active(self) -> list[str]:
        """Open session ids."""
        return sorted(self.sessions)

    def owner(self, target: str) -> str | None:
        """The session id that owns robot or controller ``target``, if any."""
        for sid, s in self.sessions.items():
            if s.target == target:
                return sid
        return None

    def owns_agent(self, aid: str) -> bool:
        """Whether a robot session holds robot ``aid`` (its controller's commands are held)."""
        return any(isinstance(s, AgentSession) and s.aid == aid for s in self.sessions.values())

    def hold(self, aid: str, cmd: Command) -> None:
        """Keep the controller's command for a robot under training, to send it on stop."""
        self.held[aid] = cmd

    def summary(self) -> list[dict[str, Any]]:
        """Open sessions: ``[{sid, target, target_kind, behavior, state, samples, released}]``."""
        out = []
        for sid in sorted(self.sessions):
            s = self.sessions[sid]
            try:
                h, state = s.hfa, s.state_name
            except TrainOpError:
                continue  # a controller that left the hierarchy
            out.append(
                {
                    "sid": sid,
                    "target": s.target,
                    "target_kind": s.kind,
                    "behavior": h.name,
                    "state": state,
                    "samples": len(s.samples),
                    "released": s.released,
                }
            )
        return out

    def handle(self, query: zenoh.Query) -> None:
        """Answer one ``train/<sid>/op`` query with exactly one TrainReply."""
        key = str(query.key_expr)
        try:
            _, sid, _ = parse_train_key(key)
        except KeyFormatError as exc:
            self.host.rejects.count("train_op", "invalid", f"{key}: {exc}")
            return  # a wildcard or foreign selector: no concrete key to reply on
        payload = b"" if query.payload is None else query.payload.to_bytes()
        req = decode_or_count(TrainRequest, payload, self.host.rejects, key, expect={"sid": sid})
        if req is None:
            reply = TrainReply.failure(f"bad request: {self.host.rejects.last_error}")
        else:
            reply = self.op(req)
        query.reply(key, reply.to_wire())

    def op(self, req: TrainRequest) -> TrainReply:
        """Run one request; a refused op is counted (``train_op``, ``refused``) and explained."""
        before = self._episode_before(req)
        if req.sid in self.sessions or req.op == "start":
            self._last_op[req.sid] = self.clock()
        try:
            reply = TrainReply.success(self._op(req))
        except (TrainOpError, EngineError, ValueError, KeyError) as exc:
            error = f"{req.op}: {exc}"
            self.host.rejects.count("train_op", "refused", f"train/{req.sid}: {error}")
            reply = TrainReply.failure(error)
        except OSError as exc:  # a full disk or an unwritable journal / library folder
            error = f"{req.op}: {self._storage_problem(exc)}"
            self.host.rejects.count("train_op", "storage", f"train/{req.sid}: {error}")
            log.error("training session %s: %s", req.sid, error)
            s = self.sessions.get(req.sid)
            if s is not None:
                try:
                    error += f"; session {req.sid} ({s.hfa.name}, {len(s.samples)} samples) is kept"
                    error += " in memory: retry when there is room"
                except TrainOpError:
                    pass
            reply = TrainReply.failure(error)
        self._episode_after(req, before, reply)
        return reply

    def _storage_problem(self, exc: OSError) -> str:
        """What could not be written, where, and why (the OSError's file and reason)."""
        where = str(exc.filename) if exc.filename is not None else "?"
        why = exc.strerror or str(exc)
        jd, lib = self.journal_dir, self.host.library.root
        if jd is not None and where.startswith(str(jd)):
            what = "the training journal"
        elif lib is not None and where.startswith(str(lib)):
            what = "the library (nothing was saved)"
        else:
            what = "a file"
        return f"cannot write {what} at {where}: {why}"

    # -- episodes: never in the way of training (a failure to keep one is logged) ------------
    @staticmethod
    def _episode_x(s: Session) -> list[float] | None:
        """The draft's features in label order, or None while the target lacks one."""
        vals = s.values()
        labels = [f.label for f in s.hfa.features]
        return [vals[k] for k in labels] if all(k in vals for k in labels) else None

    def _episode_before(self, req: TrainRequest) -> tuple[str, list[float] | None, int] | None:
        s = self.sessions.get(req.sid)
        if s is None or req.sid not in self.episodes:
            return None
        try:
            x = self._episode_x(s) if req.op in ("switch", "keep") else None
            return s.state_name, x, len(s.samples)
        except TrainOpError:
            return None

    def _episode_after(
        self,
        req: TrainRequest,
        before: tuple[str, list[float] | None, int] | None,
        reply: TrainReply,
    ) -> None:
        sid, s = req.sid, self.sessions.get(req.sid)
        try:
            if req.op == "start" and reply.ok and s is not None:
                h = s.hfa
                self.episodes[sid] = EpisodeRecorder(
                    behavior=h.name,
                    session=sid,
                    target=s.target,
                    target_type=self.host.roster.live.get(s.target, s.kind),
                    states=[x.name for x in h.states],
                    features=[f.label for f in h.features],
                    fleet=self.host.cfg.fleet,
                    world=self.host.cfg.world,
                    # a mining-1team snapshot is ~50 KB as JSON: at most ~30 MB an episode
                    snapshot_every=EPISODE_SNAPSHOT_EVERY,
                    max_snapshots=EPISODE_MAX_SNAPSHOTS,
                )
                return
            rec = self.episodes.get(sid)
            if rec is None:
                return
            if req.op in ("switch", "keep") and before is not None:
                after = s.state_name if s is not None and reply.ok else None
                rec.op(
                    req.op, state=before[0], next=after, x=before[1], ok=reply.ok, error=reply.error
                )
            elif req.op == "undo" and before is not None and s is not None:
                rec.op("undo", ok=reply.ok, removed=before[2] - len(s.samples))
            elif req.op == "save" and reply.ok:
                rec.op("save", version=int(reply.data["version"]))
                if self.host.cfg.library_dir is not None:
                    rec.save(
                        self.host.cfg.library_dir,
                        int(reply.data["version"]),
                        str(reply.data["sha256"]),
                    )
            elif req.op != "status":
                rec.op(req.op, ok=reply.ok)
            if req.op == "stop" and reply.ok:
                del self.episodes[sid]
        except (EpisodeError, OSError, ValueError, KeyError) as exc:
            log.warning("training session %s: episode not kept: %s", sid, exc)

    def _op(self, req: TrainRequest) -> dict[str, Any]:
        sid, a = req.sid, req.args
        if req.op == "start":
            return self._start(sid, a)
        s = self.sessions.get(sid)
        if s is None:
            raise TrainOpError(f"no training session {sid!r} (start one first)")
        extra = sorted(set(a) - ({"state"} if req.op == "switch" else set()))
        if extra:
            raise TrainOpError(f"unknown argument(s) {extra} for {req.op}")
        if req.op == "switch":
            state = a.get("state")
            if not isinstance(state, str):
                raise TrainOpError("switch needs args.state (a state name)")
            names = [x.name for x in s.hfa.states]
            if state not in names:
                raise TrainOpError(f"{s.hfa.name} has no state {state!r} (states: {names})")
            s.switch(state)
        elif req.op == "keep":
            s.keep_going()
        elif req.op == "undo":
            s.undo()
            return self._progress(sid, s, "undo")
        elif req.op == "fit":
            h = s.fit()
            self._event(sid, "fitted", {"samples": len(h.samples)})
            return {
                "samples": len(h.samples),
                "states_fitted": sum(m is not None for m in h.models),
            }
        elif req.op == "save":
            h = s.fit()
            if isinstance(s, AgentSession):  # every robot of the fleet must be able to run it
                check_draft(
                    h,
                    {p: TargetRef("param", name=p) for p in h.params},
                    self.host.agent_registry,
                    self.host.library,
                )
            entry = self.host.library.put(h)
            self._event(sid, "saved", {"name": entry.name, "version": entry.version})
            return {"name": entry.name, "version": entry.version, "sha256": entry.sha256}
        elif req.op in ("release", "take_over"):
            if req.op == "release":
                s.release()
            else:
                s.take_over()
            out = self._progress(sid, s, "released" if req.op == "release" else "taken_over")
            return {**out, "released": s.released}
        elif req.op == "status":
            return self.status(sid, s)
        elif req.op == "stop":
            return self._stop(sid, s)
        return self._progress(sid, s, "sample")

    def _progress(self, sid: str, s: Session, event: str) -> dict[str, Any]:
        vals = s.values()
        self._event(sid, event, {"state": s.state_name, "samples": len(s.samples)})
        return {"state": s.state_name, "samples": len(s.samples), "features": vals}

    def status(self, sid: str, s: Session) -> dict[str, Any]:
        """The session as ``Lesson.status()`` documents it (samples with values by label)."""
        h = s.hfa
        names = [x.name for x in h.states]
        labels = [f.label for f in h.features]
        return {
            "sid": sid,
            "target": s.target,
            "target_kind": s.kind,
            "behavior": h.name,
            "states": names,
            "state": s.state_name,
            "features": labels,
            "values": s.values(),
            "released": s.released,
            "samples": [
                {
                    "state": names[x.state],
                    "next": names[x.next],
                    "default": x.default,
                    "x": dict(zip(labels, x.x)),
                }
                for x in s.samples
            ],
        }

    def _start(self, sid: str, a: dict[str, Any]) -> dict[str, Any]:
        if sid in self.sessions:
            raise TrainOpError(f"session {sid!r} is already open (stop it first)")
        if len(self.sessions) >= self.cap:
            raise TrainOpError(
                f"{len(self.sessions)} training sessions are open, the most this host allows "
                f"(stop one first: {', '.join(self.active())})"
            )
        extra = sorted(set(a) - {"controller", "agent", "behavior", "library", "bindings"})
        if extra:
            raise TrainOpError(f"unknown argument(s) {extra} for start")
        if ("controller" in a) == ("agent" in a):
            raise TrainOpError("start needs exactly one of args.controller or args.agent")
        target = a.get("controller", a.get("agent"))
        if not isinstance(target, str) or not target:
            raise TrainOpError("args.controller / args.agent must be a non-empty id string")
        held_by = self.owner(target)
        if held_by is not None:
            raise TrainOpError(
                f"{target} is already being trained by session {held_by!r} (stop it first)"
            )
        journal = None if self.journal_dir is None else self.journal_dir / f"{sid}.json"
        if "behavior" in a and "library" in a:
            raise TrainOpError("start takes args.behavior (a draft) or args.library, not both")
        if "behavior" in a:
            if not isinstance(a["behavior"], Mapping):
                raise TrainOpError("args.behavior must be an HFA document (a map)")
            hfa = HFA.from_dict(a["behavior"])
        elif "library" in a:
            name = a["library"]
            found = self.host.library.get_hfa(name) if isinstance(name, str) else None
            if found is None:
                raise TrainOpError(f"the library has no HFA {name!r}")
            hfa = found
        elif journal is not None and journal.exists():
            hfa = HFA.from_json(journal.read_text("utf-8"))
        else:
            raise TrainOpError("start needs args.behavior (a draft) or args.library (a name)")
        raw = a.get("bindings", {})
        if not isinstance(raw, Mapping) or len(raw) > 16:
            raise TrainOpError("args.bindings must be a map of at most 16 param -> target")
        binds = {}
        for k, v in raw.items():
            if not isinstance(k, str) or not ID_RE.fullmatch(k):
                raise TrainOpError(f"bindings: {k!r} is not a parameter name")
            binds[k] = TargetRef.from_dict(v, f"bindings.{k}")
        s: Session
        if "controller" in a:
            s = _CtrlSession(target, hfa, binds, journal, self.host.hs.runtime)
        else:
            if target not in self.host.roster.live:
                live = sorted(self.host.roster.live)[:8]
                raise TrainOpError(f"agent {target!r} is not in the roster (live: {live})")
            if hfa.agent_type not in ("*", self.host.roster.live[target]):
                raise TrainOpError(
                    f"{hfa.name} is for {hfa.agent_type}, {target} is a "
                    f"{self.host.roster.live[target]}"
                )
            check_draft(hfa, binds, self.host.agent_registry, self.host.library)
            s = AgentSession(self, sid, target, hfa, binds, journal)
            self.sessions[sid] = s  # owned before the first command, so the controller is held
            s.begin()  # its features arrive with its next states; switch reads them
        self.sessions[sid] = s
        h = s.hfa
        self._event(
            sid,
            "started",
            {
                "target": target,
                "behavior": h.name,
                "state": s.state_name,
                "samples": len(s.samples),
            },
        )
        return {
            "sid": sid,
            "target": target,
            "target_kind": s.kind,
            "behavior": h.name,
            "states": [x.name for x in h.states],
            "features": [f.label for f in h.features],
            "samples": len(s.samples),
            "state": s.state_name,
        }

    def expire_idle(self) -> list[str]:
        """Stop every session without an op for ``idle_timeout`` seconds: its robot goes back to
        its controller (or stands still), so a trainer that went away leaves nothing frozen in
        the draft's last command. Returns the expired session ids."""
        now = self.clock()
        gone = [
            sid for sid in self.sessions if now - self._last_op.get(sid, now) > self.idle_timeout
        ]
        for sid in gone:
            log.warning("training session %s: no op for %.0f s, stopped", sid, self.idle_timeout)
            try:
                self._stop(sid, self.sessions[sid])
            except (TrainOpError, EngineError, ValueError) as exc:
                self.sessions.pop(sid, None)
                log.warning("training session %s: stop failed: %s", sid, exc)
            self.episodes.pop(sid, None)
            self.expired += 1
        return gone

    def _stop(self, sid: str, s: Session) -> dict[str, Any]:
        del self.sessions[sid]
        self._last_op.pop(sid, None)
        if isinstance(s, AgentSession):
            handed = self._hand_back(s.aid)
        else:
            handed = s.close()
        self.host.flush_commands()
        self._event(sid, "stopped", {"target": s.target, "handed_to": handed})
        self._event_seq.pop(sid, None)  # per-session state goes with the session
        return {"target": s.target, "handed_to": handed}

    def _hand_back(self, aid: str) -> str:
        """Send the robot its controller's current command again (new seq); returns who."""
        cmd = self.held.pop(aid, None) or self.host.last_commands.get(aid)
        if cmd is None:  # never commanded by a controller: stand still rather than run the draft
            self.host.hs.send_command(aid, "Stop", {}, "host")
            return "host"
        self.host.hs.send_command(aid, cmd.behavior, cmd.bindings, cmd.issued_by, cmd.report)
        return cmd.issued_by

    def _event(self, sid: str, kind: str, data: dict[str, Any]) -> None:
        seq = self._event_seq.get(sid, 0)
        self._event_seq[sid] = seq + 1
        ev = TrainEvent(sid, seq, kind, time.time(), data)
        self.host.session.put(
            train_event_key(self.host.cfg.fleet, sid), ev.to_wire(), **QOS_BULK.put_kwargs()
        )

    def on_states(self, updated: dict[str, AgentState]) -> None:
        """New agent states arrived: released robot sessions step their draft; held ones add
        a row to their episode's feature stream."""
        for s in list(self.sessions.values()):
            if isinstance(s, AgentSession) and s.released:
                st = updated.get(s.aid)
                if st is not None:
                    s.on_state(st)
        snap = self.host.world_snapshot
        due = [r for r in self.episodes.values() if r.snapshot_due()]
        if snap is not None and due:  # converted once, when an episode keeps it (not each poll)
            world = snap.to_map()
            for rec in due:
                rec.snapshot(world)
        for sid, rec in self.episodes.items():
            held = self.sessions.get(sid)
            if isinstance(held, AgentSession) and not held.released and held.aid in updated:
                x = self._episode_x(held)
                if x is not None:
                    try:
                        rec.features(held.state_name, x, tick=updated[held.aid].tick)
                    except EpisodeError as exc:
                        log.warning("training session %s: episode row dropped: %s", sid, exc)

    def on_rescale(self) -> None:
        """Re-attach controller sessions to the rebuilt runtime, keeping their samples."""
        for sid, s in list(self.sessions.items()):
            if isinstance(s, _CtrlSession) and s.inner is not None:
                draft = s.hfa
                try:
                    s.attach(self.host.hs.runtime, draft)
                except TrainOpError as exc:
                    log.warning("training session %s: %s", sid, exc)
        self.host.flush_commands()

    def close(self) -> None:
        """Release every target (journals stay on disk)."""
        for sid, s in list(self.sessions.items()):
            try:
                self._stop(sid, s)
            except (EngineError, ValueError, zenoh.ZError) as exc:
                log.warning("closing training session %s: %s", sid, exc)
        self.sessions.clear()
