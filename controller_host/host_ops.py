"""The host's catalogue and library operations over the network (docs/protocol.md, "Host ops").

Three queryables, each answered with one ``TrainReply`` (``ok``, ``error``, ``data``):

* ``swarm/<fleet>/host/vocabulary`` -> what a trainer may build a draft from: the robots'
  atomic behaviors, features and ground targets, the controllers' features, the library's HFAs
  and joint behaviors, the controller types with their groups, aggregators and agent types;
* ``swarm/<fleet>/host/library_index`` -> ``{"behaviors": [...]}``: every behavior with every
  version (sha256, samples, states, when it was saved);
* ``swarm/<fleet>/host/op`` with a :class:`~swarm_agent.wire.messages.HostRequest` payload:
  ``behavior`` (one document), ``rollback`` (an earlier version becomes the newest and is
  published to every agent), ``set_behavior`` (what a controller runs), ``put_joint`` (a new
  joint behavior), ``sessions`` (open training sessions).

Everything is built from the host's registry, spec and library, so a console or script never
imports the domain. Every argument is checked; a refused op is counted as a ``host_op``
reject and its reason goes back in ``error``.
"""

from __future__ import annotations

import copy
import logging
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import zenoh

from controller_host.controllers import AGGREGATORS, CONTROLLER_BASE, JointBehavior
from controller_host.training_service import TrainOpError, check_draft
from swarm_agent.errors import EngineError
from swarm_agent.hfa import BUILTIN_FEATURES
from swarm_agent.registry import Registry
from swarm_agent.targets import TargetRef
from swarm_agent.wire import HostRequest, TrainReply, decode_or_count
from swarm_agent.wire.keys import ID_RE, host_key

if TYPE_CHECKING:
    from controller_host.host import HostProcess

log = logging.getLogger(__name__)

__all__ = ["HostOps", "library_index", "vocabulary"]

_ARGS: dict[str, tuple[set[str], set[str]]] = {  # op -> (required, optional) arguments
    "behavior": ({"name"}, {"version"}),
    "rollback": ({"name", "version"}, set()),
    "set_behavior": ({"controller", "behavior"}, {"bindings"}),
    "put_joint": ({"doc"}, set()),
    "sessions": (set(), set()),
}


def _features(reg: Registry, scope: str) -> list[dict[str, Any]]:
    out = []
    for name in sorted(reg.feature_names()):
        f = reg.get_feature(name)
        out.append(
            {
                "name": name,
                "kind": f.kind.name.lower(),
                "kind_code": int(f.kind),  # what an HFA document's feature "kind" holds
                "params": list(f.params),
                "args": list(f.args),
                "doc": f.doc,
                "scope": scope,
            }
        )
    return out


def vocabulary(host: HostProcess) -> dict[str, Any]:
    """The vocabulary document (docs/protocol.md, "Host catalogue and library operations")."""
    reg = host.agent_registry
    behaviors = []
    for name in sorted(reg.behavior_names()):
        b = reg.get_behavior(name)
        behaviors.append(
            {"name": name, "params": list(b.params), "args": list(b.args), "doc": b.doc}
        )
    builtins = [
        {
            "name": n,
            "kind": k.name.lower(),
            "kind_code": int(k),
            "params": [],
            "args": [],
            "doc": "built in",
            "scope": "builtin",
        }
        for n, k in BUILTIN_FEATURES.items()
    ]
    targets = []
    for name in sorted(reg.target_names()):
        t = reg.get_target(name)
        targets.append({"name": name, "params": list(t.args), "doc": t.doc})
    hfas, joint = [], []
    for e in host.library.entries():
        if e.kind == "hfa":
            h = host.library.get_hfa(e.name)
            assert h is not None
            hfas.append(
                {
                    "name": h.name,
                    "params": list(h.params),
                    "agent_type": h.agent_type,
                    "states": [s.name for s in h.states],
                    "version": e.version,
                    "features": [f.label for f in h.features],
                }
            )
        elif e.kind == "joint":
            j = JointBehavior.from_dict(e.doc)
            joint.append(
                {
                    "name": j.name,
                    "controller_type": j.controller_type,
                    "groups": [{"group": g.group, "behavior": g.behavior} for g in j.groups],
                    "version": e.version,
                    "doc": j.doc,
                }
            )
    spec = host.cfg.spec
    controllers = {
        t: {
            "groups": [
                {
                    "index": g.index,
                    "of": g.of,
                    "kind": g.kind,
                    "min": g.min,
                    "pref": g.pref,
                    "max": g.max,
                }
                for g in c.groups
            ]
        }
        for t, c in spec.controllers.items()
    }
    return {
        "behaviors": behaviors,
        "features": [
            *_features(reg, "agent"),
            *_features(CONTROLLER_BASE, "controller"),
            *builtins,
        ],
        "targets": targets,
        "target_kinds": ["param", "ground", "self", "hier"],
        "hfas": hfas,
        "joint": joint,
        "controllers": controllers,
        "root": spec.root,
        "aggregators": list(AGGREGATORS),
        "agent_types": list(spec.agent_types),
    }


def library_index(
    host: HostProcess,
    saved_at: Mapping[tuple[str, int], float],
    notes: Mapping[tuple[str, int], str],
) -> list[dict[str, Any]]:
    """Every behavior with its versions (docs/protocol.md, "Host catalogue and library
    operations": the library index)."""
    out = []
    lib = host.library
    for name in lib.names():
        vs = lib.versions(name)
        rows = []
        for e in vs:
            doc = e.doc
            hfa = e.kind == "hfa"
            row: dict[str, Any] = {
                "version": e.version,
                "sha256": e.sha256,
                "samples": len(doc.get("samples", ())) if hfa else 0,
                "states": [s.get("name") for s in doc.get("states", ())] if hfa else [],
                "saved_at": saved_at.get((name, e.version), 0.0),
            }
            note = notes.get((name, e.version))
            if note:
                row["note"] = note
            rows.append(row)
        out.append({"name": name, "kind": vs[-1].kind, "latest": vs[-1].version, "versions": rows})
    return out


class HostOps:
    """Serves the catalogue queryables and ``host/op`` (from the host's main loop)."""

    def __init__(self, host: HostProcess) -> None:
        self.host = host
        self.saved_at: dict[tuple[str, int], float] = {}
        self.notes: dict[tuple[str, int], str] = {}
        root = host.cfg.library_dir
        for name in host.library.names():
            for e in host.library.versions(name):
                path = None if root is None else root / f"{name}.v{e.version}.json"
                try:
                    t = path.stat().st_mtime if path is not None else time.time()
                except OSError:
                    t = 0.0
                self.saved_at[(name, e.version)] = t
        host.library.listeners.append(self._saved)

    def _saved(self, entry: Any) -> None:
        self.saved_at.setdefault((entry.name, entry.version), time.time())

    def handle(self, name: str, query: zenoh.Query) -> None:
        """Answer one query on ``host/<name>`` with exactly one TrainReply."""
        f = self.host.cfg.fleet
        key = host_key(f, name)
        if name == "vocabulary":
            reply = TrainReply.success(vocabulary(self.host))
        elif name == "library_index":
            reply = TrainReply.success(
                {"behaviors": library_index(self.host, self.saved_at, self.notes)}
            )
        else:
            payload = b"" if query.payload is None else query.payload.to_bytes()
            req = decode_or_count(HostRequest, payload, self.host.rejects, key)
            if req is None:
                reply = TrainReply.failure(f"bad request: {self.host.rejects.last_error}")
            else:
                reply = self.op(req)
        query.reply(key, reply.to_wire())

    def op(self, req: HostRequest) -> TrainReply:
        """Run one host op; a refused one is counted (``host_op``, ``refused``)."""
        try:
            need, may = _ARGS[req.op]
            got = set(req.args)
            if need - got:
                raise TrainOpError(f"missing argument(s) {sorted(need - got)}")
            if got - need - may:
                raise TrainOpError(f"unknown argument(s) {sorted(got - need - may)}")
            return TrainReply.success(getattr(self, f"_{req.op}")(**req.args))
        except (TrainOpError, EngineError, ValueError, KeyError, TypeError) as exc:
            error = f"{req.op}: {exc}"
            self.host.rejects.count("host_op", "refused", error)
            return TrainReply.failure(error)
        except OSError as exc:  # a full disk or an unwritable library folder: nothing saved
            error = f"{req.op}: cannot write the library at {exc.filename}: {exc.strerror or exc}"
            self.host.rejects.count("host_op", "storage", error)
            log.error("host op %s", error)
            return TrainReply.failure(error)

    # -- ops -----------------------------------------------------------------------------------
    def _entry(self, name: Any, version: Any = None) -> Any:
        if not isinstance(name, str) or not ID_RE.fullmatch(name):
            raise TrainOpError(f"name: {name!r} is not a behavior name")
        if version is not None and (type(version) is not int or version < 1):
            raise TrainOpError(f"version: {version!r} is not a version number (>= 1)")
        e = self.host.library.entry(name, version)
        if e is None:
            vs = [x.version for x in self.host.library.versions(name)]
            if not vs:
                raise TrainOpError(f"the library has no behavior {name!r}")
            raise TrainOpError(f"{name} has no version {version} (versions: {vs})")
        return e

    def _behavior(self, name: Any, version: Any = None) -> dict[str, Any]:
        e = self._entry(name, version)
        return {
            "name": e.name,
            "kind": e.kind,
            "version": e.version,
            "sha256": e.sha256,
            "doc": copy.deepcopy(dict(e.doc)),  # never the stored document itself
        }

    def _rollback(self, name: Any, version: Any) -> dict[str, Any]:
        if version is None:
            raise TrainOpError("version: give the version to roll back to")
        e = self._entry(name, version)
        newest = self.host.library.entry(e.name)
        assert newest is not None
        if newest.sha256 == e.sha256:
            raise TrainOpError(
                f"v{version} of {e.name} is already what the newest v"
                f"{newest.version} holds: nothing to roll back"
            )
        # saved again as the newest version; the host loop publishes it to every agent
        new = self.host.library.put(copy.deepcopy(dict(e.doc)), kind=e.kind)
        self.notes[(new.name, new.version)] = f"rollback to v{version}"
        return {"name": new.name, "version": new.version, "from": version}

    def _set_behavior(self, controller: Any, behavior: Any, bindings: Any = None) -> dict[str, Any]:
        host = self.host
        rt = host.hs.runtime
        if not isinstance(controller, str) or rt is None or controller not in rt.row_of:
            known = [] if rt is None else sorted(rt.row_of)
            raise TrainOpError(
                f"controller {controller!r} is not in the hierarchy (known: {known})"
            )
        owner = host.training.owner(controller)
        if owner is not None:
            raise TrainOpError(
                f"{controller} is being trained by session {owner!r} (stop it first)"
            )
        if not isinstance(behavior, str) or not ID_RE.fullmatch(behavior):
            raise TrainOpError(f"behavior: {behavior!r} is not a behavior name")
        raw = {} if bindings is None else bindings
        if not isinstance(raw, Mapping) or len(raw) > 16:
            raise TrainOpError("bindings must be a map of at most 16 param -> target")
        binds = {str(k): TargetRef.from_dict(v, f"bindings.{k}") for k, v in raw.items()}
        ctype, row = rt.row_of[controller]
        runner = rt.controller_runners[ctype]
        hfa = runner.behavior_hfa(behavior)  # unknown names: RegistryError listing the known
        if hfa.agent_type not in ("*", ctype):
            raise TrainOpError(f"{behavior} is for {hfa.agent_type}, {controller} is a {ctype}")
        check_draft(hfa, binds, runner.registry, runner.library)
        runner.command([row], behavior, binds)
        pinned = ctype == rt.root_type
        if pinned:  # the top controller keeps it across rescales
            host.hs.root_behavior = behavior
            host.hs.root_bindings = binds
        host.flush_commands()
        return {"controller": controller, "behavior": behavior, "pinned": pinned}

    def _put_joint(self, doc: Any) -> dict[str, Any]:
        j = JointBehavior.from_dict(doc)
        spec = self.host.cfg.spec
        c = spec.controllers.get(j.controller_type)
        if c is None:
            raise TrainOpError(
                f"controller type {j.controller_type!r} is not in the hierarchy "
                f"(types: {sorted(spec.controllers)})"
            )
        lib = self.host.library
        for g in j.groups:
            if g.group >= len(c.groups):
                raise TrainOpError(
                    f"{j.controller_type} has {len(c.groups)} groups, no group {g.group}"
                )
            gs = c.groups[g.group]
            if gs.kind == "agent":
                known = (
                    self.host.agent_registry.has_behavior(g.behavior)
                    or lib.get_hfa(g.behavior) is not None
                )
            else:
                e = lib.entry(g.behavior)
                known = e is not None and e.kind in ("hfa", "joint")
            if not known:
                raise TrainOpError(f"group {g.group} ({gs.of}): unknown behavior {g.behavior!r}")
            unknown = [
                t.name
                for _, t in g.bind
                if t.kind == "ground" and t.name not in self.host.agent_registry.target_names()
            ]
            if gs.kind == "agent" and unknown:
                raise TrainOpError(f"group {g.group}: unknown ground target(s) {unknown}")
        e = lib.entry(j.name)
        if e is not None and e.kind != "joint":
            raise TrainOpError(f"{j.name} is an {e.kind} in the library, not a joint behavior")
        new = lib.put(j.to_dict(), kind="joint")
        return {"name": new.name, "version": new.version, "sha256": new.sha256}

    def _sessions(self) -> dict[str, Any]:
        return {"sessions": self.host.training.summary()}
