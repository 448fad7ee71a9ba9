"""Training over the network: the host's queryable on ``swarm/<fleet>/train/*/op``.

A trainer sends ``get(train/<sid>/op, payload=TrainRequest)`` and gets one ``TrainReply``.
Ops (``args`` -> reply ``data``):

* ``start`` ``{"controller": id | "agent": id, "behavior": HFA doc | "library": name,
  "bindings": {param: target-ref}}`` -> ``{target, behavior, states, features, samples}``.
  A library name starts corrective training from that behavior's samples. A ``start`` with
  neither ``behavior`` nor ``library`` resumes the session's journal (after a host crash).
* ``switch`` ``{"state": name}``, ``keep`` ``{}``, ``undo`` ``{}`` -> ``{state, samples}``;
* ``fit`` -> ``{samples, states_fitted}``; ``save`` -> ``{name, version, sha256}`` (a new library
  version, published to every agent); ``stop`` -> ``{}`` (the target runs on its own).

Controller sessions run :class:`~swarm_agent.training.TrainingSession` on the controller's row
of the host's controller runner, so group features are measured where the controller lives
(on the host, from the agents' latest states). Robot sessions drive the robot with Commands
(``issued_by = "trainer:<sid>"``) and read the draft's features from the robot's published
state (``features[feature_key(spec)]``); a robot that does not publish them gets an error
naming the missing keys. Every change is journaled atomically under ``<library>/.training``,
so a host crash loses nothing demonstrated. Events go out on ``train/<sid>/event``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from swarm_agent.errors import EngineError
from swarm_agent.exports import feature_key
from swarm_agent.hfa import HFA, Sample
from swarm_agent.library import atomic_write
from swarm_agent.targets import TargetRef
from swarm_agent.training import TrainingSession, fit_hfa
from swarm_agent.wire import AgentState, TrainEvent, TrainReply, TrainRequest, decode_or_count
from swarm_agent.wire.keys import KeyFormatError, parse_train_key, train_event_key
from swarm_agent.wire.session import QOS_BULK

if TYPE_CHECKING:
    from controller_host.host import HostProcess

__all__ = ["AgentSession", "TrainOpError", "TrainingService"]

log = logging.getLogger(__name__)


class TrainOpError(ValueError):
    """A training op that cannot be done; the message goes back in ``TrainReply.error``."""


class AgentSession:
    """Training one robot over the network: Commands out, features from its state."""

    def __init__(self, service: TrainingService, sid: str, aid: str, hfa: HFA,
                 bindings: dict[str, TargetRef], journal: Path | None) -> None:  # fmt: skip
        self.service, self.sid, self.aid = service, sid, aid
        self.hfa = hfa
        self.bindings = bindings
        self.journal = journal
        self.samples: list[Sample] = list(hfa.samples)
        self.groups: list[int] = []
        self.state = 0
        self.keys = [
            feature_key(
                replace(
                    f,
                    label="_sub",
                    bind=tuple(
                        (k, bindings.get(t.name, t) if t.kind == "param" else t) for k, t in f.bind
                    ),
                )
            )
            for f in hfa.features
        ]

    def features(self) -> tuple[float, ...]:
        st: AgentState | None = self.service.host.states.get(self.aid)
        if st is None:
            raise TrainOpError(f"no state received from agent {self.aid} yet")
        missing = [k for k in self.keys if k not in st.features]
        if missing:
            raise TrainOpError(f"agent {self.aid} does not publish feature(s) {missing}")
        return tuple(float(st.features[k]) for k in self.keys)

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
        report = tuple(
            replace(
                f,
                label="_sub",
                bind=tuple(
                    (k, self.bindings.get(t.name, t) if t.kind == "param" else t) for k, t in f.bind
                ),
            ).to_dict()
            for f in self.hfa.features
        )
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
            self.groups.append(added)
        self.state = j
        self._drive(j)
        self.save_journal()

    def keep_going(self) -> None:
        if not self.hfa.states[self.state].is_flag:
            self.samples.append(Sample(self.state, self.state, self.features(), True))
            self.groups.append(1)
            self.save_journal()

    def undo(self) -> int:
        if not self.groups:
            return 0
        k = self.groups.pop()
        del self.samples[-k:]
        self.save_journal()
        return k

    def fit(self) -> HFA:
        self.hfa = fit_hfa(replace(self.hfa, samples=tuple(self.samples), models=()))
        self.save_journal()
        return self.hfa

    def save_journal(self) -> None:
        if self.journal is not None:
            draft = replace(self.hfa, samples=tuple(self.samples), models=())
            atomic_write(self.journal, draft.to_json(indent=1).encode("utf-8"))

    @property
    def state_name(self) -> str:
        return self.hfa.states[self.state].name

    def close(self) -> None:
        """Nothing to release: the robot keeps its last command until its controller speaks."""


class _CtrlSession:
    """A controller session: TrainingSession on the host's controller runner (survives rescale)."""

    def __init__(self, cid: str, hfa: HFA, bindings: dict[str, TargetRef], journal: Path | None,
                 runtime: Any) -> None:  # fmt: skip
        self.cid, self.bindings, self.journal = cid, bindings, journal
        self.inner: TrainingSession | None = None
        self.attach(runtime, hfa)

    def attach(self, runtime: Any, hfa: HFA) -> None:
        if runtime is None or self.cid not in runtime.row_of:
            self.inner = None
            raise TrainOpError(f"controller {self.cid} is not in the current hierarchy")
        ctype, row = runtime.row_of[self.cid]
        if hfa.agent_type not in ("*", ctype):
            raise TrainOpError(f"{hfa.name} is for {hfa.agent_type}, {self.cid} is a {ctype}")
        self.inner = TrainingSession(runtime.controller_runners[ctype], row, hfa,
                                     bindings=self.bindings, journal=self.journal)  # fmt: skip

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

    def switch(self, state: str) -> None:
        self._s().switch(state)

    def keep_going(self) -> None:
        self._s().keep_going()

    def undo(self) -> int:
        return self._s().undo()

    def fit(self) -> HFA:
        return self._s().fit()

    def close(self) -> None:
        if self.inner is not None:
            self.inner.close()


class TrainingService:
    """The host's training sessions by id (driven from the host's main loop)."""

    def __init__(self, host: HostProcess) -> None:
        self.host = host
        lib = host.cfg.library_dir
        jd = host.cfg.journal_dir or (lib / ".training" if lib is not None else None)
        self.journal_dir: Path | None = jd
        self.sessions: dict[str, AgentSession | _CtrlSession] = {}
        self._event_seq: dict[str, int] = {}

    def active(self) -> list[str]:
        """Open session ids."""
        return sorted(self.sessions)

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
            try:
                reply = TrainReply.success(self._op(req))
            except (TrainOpError, EngineError, ValueError, KeyError) as exc:
                reply = TrainReply.failure(f"{req.op}: {exc}")
        query.reply(key, reply.to_wire())

    def _op(self, req: TrainRequest) -> dict[str, Any]:
        sid, a = req.sid, req.args
        if req.op == "start":
            return self._start(sid, a)
        s = self.sessions.get(sid)
        if s is None:
            raise TrainOpError(f"no training session {sid!r} (start one first)")
        if req.op == "switch":
            state = a.get("state")
            if not isinstance(state, str):
                raise TrainOpError("switch needs args.state (a state name)")
            s.switch(state)
        elif req.op == "keep":
            s.keep_going()
        elif req.op == "undo":
            s.undo()
        elif req.op == "fit":
            h = s.fit()
            self._event(sid, "fitted", {"samples": len(h.samples)})
            return {
                "samples": len(h.samples),
                "states_fitted": sum(m is not None for m in h.models),
            }
        elif req.op == "save":
            entry = self.host.library.put(s.fit())
            self._event(sid, "saved", {"name": entry.name, "version": entry.version})
            return {"name": entry.name, "version": entry.version, "sha256": entry.sha256}
        elif req.op == "stop":
            s.close()
            del self.sessions[sid]
            self._event(sid, "stopped", {})
            return {}
        self._event(sid, "sample", {"state": s.state_name, "samples": len(s.samples)})
        return {"state": s.state_name, "samples": len(s.samples)}

    def _start(self, sid: str, a: dict[str, Any]) -> dict[str, Any]:
        if sid in self.sessions:
            raise TrainOpError(f"session {sid!r} is already open (stop it first)")
        journal = None if self.journal_dir is None else self.journal_dir / f"{sid}.json"
        if "behavior" in a:
            hfa = HFA.from_dict(a["behavior"])
        elif "library" in a:
            found = self.host.library.get_hfa(str(a["library"]))
            if found is None:
                raise TrainOpError(f"the library has no HFA {a['library']!r}")
            hfa = found
        elif journal is not None and journal.exists():
            hfa = HFA.from_json(journal.read_text("utf-8"))
        else:
            raise TrainOpError("start needs args.behavior (a draft) or args.library (a name)")
        raw = a.get("bindings", {})
        if not isinstance(raw, dict):
            raise TrainOpError("args.bindings must be a map of param -> target")
        binds = {str(k): TargetRef.from_dict(v, f"bindings.{k}") for k, v in raw.items()}
        s: AgentSession | _CtrlSession
        if "controller" in a:
            s = _CtrlSession(str(a["controller"]), hfa, binds, journal, self.host.hs.runtime)
            target = str(a["controller"])
        elif "agent" in a:
            aid = str(a["agent"])
            if aid not in self.host.roster.live:
                raise TrainOpError(f"agent {aid!r} is not in the roster")
            s = AgentSession(self, sid, aid, hfa, binds, journal)
            s.begin()  # its features arrive with its next states; switch reads them
            target = aid
        else:
            raise TrainOpError("start needs args.controller or args.agent")
        self.sessions[sid] = s
        h = s.hfa
        self._event(sid, "started", {"target": target, "behavior": h.name})
        return {
            "target": target,
            "behavior": h.name,
            "states": [x.name for x in h.states],
            "features": [f.label for f in h.features],
            "samples": len(s.samples),
        }

    def _event(self, sid: str, kind: str, data: dict[str, Any]) -> None:
        seq = self._event_seq.get(sid, 0)
        self._event_seq[sid] = seq + 1
        ev = TrainEvent(sid, seq, kind, time.time(), data)
        self.host.session.put(
            train_event_key(self.host.cfg.fleet, sid), ev.to_wire(), **QOS_BULK.put_kwargs()
        )

    def on_states(self, updated: dict[str, AgentState]) -> None:
        """New agent states arrived (robot sessions read them when the trainer acts)."""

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
        for s in self.sessions.values():
            s.close()
        self.sessions.clear()
