"""Teach a live fleet from Python over Zenoh: :class:`TrainerClient` and :class:`Lesson`.

No console is needed: the client sends ``TrainRequest`` s on ``swarm/<fleet>/train/<sid>/op``
and ``HostRequest`` s on ``swarm/<fleet>/host/op``, and reads the host's catalogue queryables
(``host/vocabulary``, ``host/library_index``). Every answer is a ``TrainReply``; a refused op
raises :class:`TrainerError` with the host's reason. Example (the ``small`` fleet)::

    import zenoh
    from controller_host.trainer_client import TrainerClient
    from swarm_agent.wire.session import ZenohOptions, open_session

    with open_session(ZenohOptions(mode="client", connect=("tcp/127.0.0.1:7447",))) as s:
        tc = TrainerClient(s, "small")
        lesson = tc.start(agent="infantry-0", behavior=draft)   # draft: an HFA or its dict
        lesson.switch("go")       # the robot runs the state's behavior; a sample pair recorded
        ...
        lesson.switch("wait")
        print(lesson.save())      # {"name", "version", "sha256"}: every robot gets it
        lesson.stop()             # the robot goes back to its controller

The contract (names, shapes) is docs/protocol.md ("The training exchange", "Host catalogue and
library operations").
"""

from __future__ import annotations

import secrets
from collections.abc import Mapping
from typing import Any

import zenoh

from swarm_agent.hfa import HFA
from swarm_agent.wire import DecodeError, EncodeError, HostRequest, TrainReply, TrainRequest
from swarm_agent.wire.keys import host_key, train_op_key, validate_id

__all__ = ["Lesson", "TrainerClient", "TrainerError", "new_sid"]


class TrainerError(RuntimeError):
    """The host refused an op (str(exc) is the host's reason) or did not answer in time."""


def new_sid() -> str:
    """A fresh session id (``t`` + 10 hex digits)."""
    return "t" + secrets.token_hex(5)


class TrainerClient:
    """A trainer's handle on fleet ``fleet`` through an open zenoh session.

    Args:
        session: an open zenoh session that can reach the fleet's host.
        fleet: the fleet name (the ``swarm/<fleet>/`` namespace).
        timeout: seconds to wait for each answer.
    """

    def __init__(self, session: zenoh.Session, fleet: str, *, timeout: float = 5.0) -> None:
        self.session = session
        self.fleet = fleet
        self.timeout = float(timeout)
        host_key(fleet, "op")  # a bad fleet name fails here, not at the first call

    # -- transport -----------------------------------------------------------------------------
    def _get(self, key: str, payload: bytes | None) -> dict[str, Any]:
        kw: dict[str, Any] = {"timeout": self.timeout}
        if payload is not None:
            kw["payload"] = payload
        try:
            replies = list(self.session.get(key, **kw))
        except zenoh.ZError as exc:
            raise TrainerError(f"{key}: zenoh: {exc}") from None
        for r in replies:
            if r.ok is None:
                continue
            try:
                rep = TrainReply.from_wire(r.ok.payload.to_bytes())
            except DecodeError as exc:
                raise TrainerError(f"{key}: unreadable reply: {exc}") from None
            if not rep.ok:
                raise TrainerError(rep.error)
            return dict(rep.data)
        raise TrainerError(
            f"{key}: no answer from the host within {self.timeout:g} s "
            f"(is `swarm host` running for fleet {self.fleet!r}?)"
        )

    def train_op(self, sid: str, op: str, **args: Any) -> dict[str, Any]:
        """One raw training op on session ``sid`` (what :class:`Lesson` calls)."""
        try:
            payload = TrainRequest(sid, op, args).to_wire()
        except EncodeError as exc:
            raise TrainerError(f"{op}: {exc}") from None
        return self._get(train_op_key(self.fleet, sid), payload)

    def host_op(self, op: str, **args: Any) -> dict[str, Any]:
        """One raw library / session op on ``host/op``."""
        try:
            payload = HostRequest(op, args).to_wire()
        except EncodeError as exc:
            raise TrainerError(f"{op}: {exc}") from None
        return self._get(host_key(self.fleet, "op"), payload)

    # -- catalogue -----------------------------------------------------------------------------
    def vocabulary(self) -> dict[str, Any]:
        """What drafts are built from: behaviors, features, targets, HFAs, joint behaviors,
        controller types with their groups, aggregators and agent types."""
        return self._get(host_key(self.fleet, "vocabulary"), None)

    def library(self) -> list[dict[str, Any]]:
        """Every library behavior with its versions (newest last)."""
        return list(self._get(host_key(self.fleet, "library_index"), None)["behaviors"])

    def behavior(self, name: str, version: int | None = None) -> dict[str, Any]:
        """One library document: ``{name, kind, version, sha256, doc}``."""
        args: dict[str, Any] = {"name": name}
        if version is not None:
            args["version"] = version
        return self.host_op("behavior", **args)

    def rollback(self, name: str, version: int) -> dict[str, Any]:
        """Make ``version`` of ``name`` the newest again -> ``{name, version (new), from}``."""
        return self.host_op("rollback", name=name, version=version)

    def set_behavior(
        self, controller: str, behavior: str, bindings: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        """Make ``controller`` run ``behavior`` -> ``{controller, behavior, pinned}`` (pinned:
        the top controller keeps it across rescales)."""
        args: dict[str, Any] = {"controller": controller, "behavior": behavior}
        if bindings is not None:
            args["bindings"] = dict(bindings)
        return self.host_op("set_behavior", **args)

    def put_joint(self, doc: dict[str, Any]) -> dict[str, Any]:
        """Create (a new version of) a joint behavior -> ``{name, version, sha256}``."""
        return self.host_op("put_joint", doc=dict(doc))

    def sessions(self) -> list[dict[str, Any]]:
        """Open sessions: ``[{sid, target, target_kind, behavior, state, samples, released}]``."""
        return list(self.host_op("sessions")["sessions"])

    # -- sessions ------------------------------------------------------------------------------
    def start(
        self,
        *,
        agent: str | None = None,
        controller: str | None = None,
        behavior: HFA | dict[str, Any] | None = None,
        library: str | None = None,
        bindings: dict[str, Any] | None = None,
        sid: str | None = None,
    ) -> Lesson:
        """Open a session on robot ``agent`` or ``controller``, training the draft ``behavior``
        (an HFA or its document) or correcting library behavior ``library``.

        ``bindings`` map the behavior's parameter slots to target-ref dicts
        (``TargetRef.to_dict()``). Raises :class:`TrainerError` (nothing changed) on any
        problem: unknown target, a target another session owns, unbound slots, unknown names.
        """
        sid = validate_id(sid or new_sid(), "session id")
        args: dict[str, Any] = {}
        if agent is not None:
            args["agent"] = agent
        if controller is not None:
            args["controller"] = controller
        if behavior is not None:
            args["behavior"] = behavior.to_dict() if isinstance(behavior, HFA) else dict(behavior)
        if library is not None:
            args["library"] = library
        if bindings:
            args["bindings"] = {k: _ref(v) for k, v in bindings.items()}
        data = self.train_op(sid, "start", **args)
        return Lesson(self, sid, data)

    def lesson(self, sid: str) -> Lesson:
        """Re-attach to open session ``sid``."""
        st = self.train_op(sid, "status")
        return Lesson(self, sid, st)


def _ref(v: Any) -> Any:
    to_dict = getattr(v, "to_dict", None)
    return to_dict() if callable(to_dict) else v


class Lesson:
    """One open training session (see :meth:`TrainerClient.start`).

    Attributes:
        sid: session id.
        target: the robot or controller id being trained.
        target_kind: ``agent`` or ``controller``.
        behavior: the trained behavior's name.
        states: its state names (state 0 is Start).
        features: its feature labels.
    """

    def __init__(self, client: TrainerClient, sid: str, data: Mapping[str, Any]) -> None:
        self.client = client
        self.sid = sid
        self.target: str = str(data.get("target", ""))
        self.target_kind: str = str(data.get("target_kind", ""))
        self.behavior: str = str(data.get("behavior", ""))
        self.states: list[str] = list(data.get("states", ()))
        self.features: list[str] = list(data.get("features", ()))

    def _op(self, op: str, **args: Any) -> dict[str, Any]:
        return self.client.train_op(self.sid, op, **args)

    def switch(self, state: str) -> dict[str, Any]:
        """Switch the target to ``state`` (records HiTAB's sample pair) ->
        ``{state, samples, features: {label: value}}``."""
        return self._op("switch", state=state)

    def keep(self) -> dict[str, Any]:
        """ "Keep doing this": a default sample in the current state."""
        return self._op("keep")

    def undo(self) -> dict[str, Any]:
        """Remove the last recorded group; the target goes back to the state before it."""
        return self._op("undo")

    def fit(self) -> dict[str, Any]:
        """Learn the transitions -> ``{samples, states_fitted}``."""
        return self._op("fit")

    def save(self) -> dict[str, Any]:
        """Fit and save a new library version (published to every agent) ->
        ``{name, version, sha256}``."""
        return self._op("save")

    def release(self) -> dict[str, Any]:
        """The draft runs on its own (fitted first) -> ``{state, samples, released}``."""
        return self._op("release")

    def take_over(self) -> dict[str, Any]:
        """The trainer drives again, from the state the target is in."""
        return self._op("take_over")

    def status(self) -> dict[str, Any]:
        """The session: states, state, features, values now, released, every sample by label."""
        return self._op("status")

    def stop(self) -> dict[str, Any]:
        """Close the session: the target goes back to its controller ->
        ``{target, handed_to}``."""
        return self._op("stop")
