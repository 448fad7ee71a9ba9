"""``swarm trainer``: teach and manage a live fleet from a shell, over Zenoh (no console).

Every subcommand is one :class:`~controller_host.trainer_client.TrainerClient` call; ``--json``
prints the host's answer as JSON (for scripts), otherwise a short human summary. A refused op
prints the host's reason and exits 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "run"]

_CONNECT = "--fleet small --connect tcp/127.0.0.1:7447"
_BIND_HELP = (
    "bind a parameter slot: PARAM=TARGET, TARGET in the short form "
    "('ClosestAgent(type=excavator)', 'Home', 'self') or a target-ref JSON map (repeatable)"
)

#: name -> (help, example arguments, takes --sid)
_COMMANDS: dict[str, tuple[str, str, bool]] = {
    "vocab": ("what drafts are built from (behaviors, features, targets, HFAs, joint)", "", False),
    "library": ("every library behavior with its versions", "", False),
    "sessions": ("open training sessions", "", False),
    "start": (
        "open a session on a robot or controller",
        "--agent infantry-0 --behavior approach.json --bind 'target=ClosestAgent(type=excavator)'",
        False,
    ),
    "switch": ("switch the target to a state (records HiTAB's sample pair)", "go", True),
    "keep": ('"keep doing this": a default sample in the current state', "", True),
    "undo": ("remove the last recorded group (the state comes back too)", "", True),
    "fit": ("learn the transitions from the samples", "", True),
    "save": ("fit and save a new library version (published to every agent)", "", True),
    "release": ("the draft runs on its own", "", True),
    "take-over": ("drive again, from the state the target is in", "", True),
    "status": ("the session, every sample's feature values by label", "", True),
    "stop": ("close the session: the target goes back to its controller", "", True),
    "rollback": ("make an earlier version the newest again", "Approach 1", False),
    "set-behavior": ("choose what a controller runs", "Squad@0 SquadSearch", False),
    "put-joint": ("create a joint behavior from a JSON document", "squad_hold.json", False),
}


def register(subparsers: Any) -> None:
    """Add ``swarm trainer`` and its subcommands."""
    from swarm_cli.zenoh_args import add_zenoh_args

    p = subparsers.add_parser(
        "trainer",
        help="teach a live fleet over Zenoh: sessions, samples, library versions",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
        f"  swarm trainer vocab {_CONNECT}\n"
        f"  swarm trainer start {_CONNECT} --agent infantry-0 --library Approach \\\n"
        "      --bind 'target=ClosestAgent(type=excavator)' --sid les1\n"
        f"  swarm trainer switch {_CONNECT} --sid les1 go\n"
        f"  swarm trainer save {_CONNECT} --sid les1 --json",
    )
    sub = p.add_subparsers(dest="op", metavar="OP", required=True)
    for name, (help_, example, needs_sid) in _COMMANDS.items():
        sid = " --sid les1" if needs_sid else ""
        q = sub.add_parser(
            name,
            help=help_,
            description=help_,
            formatter_class=argparse.RawDescriptionHelpFormatter,
            epilog=f"example:\n  swarm trainer {name} {_CONNECT}{sid} {example}".rstrip(),
        )
        q.add_argument("--fleet", required=True, help="fleet name (the swarm/<fleet>/ namespace)")
        q.add_argument("--timeout", type=float, default=5.0, metavar="SEC", help="answer wait")
        q.add_argument("--json", action="store_true", help="print the host's answer as JSON")
        if needs_sid:
            q.add_argument("--sid", required=True, help="the session id `start` printed")
        _own_args(name, q)
        add_zenoh_args(q, default_mode="client", config_flag="--zenoh-config")
        q.set_defaults(func=run)


def _own_args(name: str, q: argparse.ArgumentParser) -> None:
    if name == "start":
        who = q.add_mutually_exclusive_group(required=True)
        who.add_argument("--agent", help="robot id to train")
        who.add_argument("--controller", help="controller id to train (e.g. Squad@0)")
        what = q.add_mutually_exclusive_group()
        what.add_argument("--behavior", metavar="FILE", help="a draft: an HFA JSON file (- stdin)")
        what.add_argument("--library", metavar="NAME", help="correct this library behavior")
        q.add_argument(
            "--bind", action="append", default=[], metavar="PARAM=TARGET", help=_BIND_HELP
        )
        q.add_argument("--sid", help="session id (default: a fresh one, printed)")
    elif name == "switch":
        q.add_argument("state", help="state name")
    elif name == "rollback":
        q.add_argument("name", help="behavior name")
        q.add_argument("version", type=int, help="the version to make the newest again")
    elif name == "set-behavior":
        q.add_argument("controller", help="controller id (e.g. Squad@0)")
        q.add_argument("behavior", help="library HFA or joint behavior")
        q.add_argument(
            "--bind", action="append", default=[], metavar="PARAM=TARGET", help=_BIND_HELP
        )
    elif name == "put-joint":
        q.add_argument("file", help="joint behavior JSON document (- for stdin)")


def _read_json(path: str) -> Any:
    text = sys.stdin.read() if path == "-" else Path(path).read_text("utf-8")
    return json.loads(text)


def _bindings(items: list[str]) -> dict[str, Any]:
    from swarm_agent.targets import TargetRef

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--bind {item!r}: expected PARAM=TARGET")
        k, v = item.split("=", 1)
        v = v.strip()
        ref = TargetRef.from_dict(json.loads(v) if v.startswith("{") else v, f"--bind {k}")
        out[k.strip()] = ref.to_dict()
    return out


def _call(args: argparse.Namespace, tc: Any) -> Any:
    op = args.op
    if op == "vocab":
        return tc.vocabulary()
    if op == "library":
        return tc.library()
    if op == "sessions":
        return tc.sessions()
    if op == "start":
        behavior = _read_json(args.behavior) if args.behavior else None
        lesson = tc.start(
            agent=args.agent,
            controller=args.controller,
            behavior=behavior,
            library=args.library,
            bindings=_bindings(args.bind) or None,
            sid=args.sid,
        )
        return {
            "sid": lesson.sid,
            "target": lesson.target,
            "target_kind": lesson.target_kind,
            "behavior": lesson.behavior,
            "states": lesson.states,
            "features": lesson.features,
        }
    if op == "rollback":
        return tc.rollback(args.name, args.version)
    if op == "set-behavior":
        return tc.set_behavior(args.controller, args.behavior, _bindings(args.bind) or None)
    if op == "put-joint":
        return tc.put_joint(_read_json(args.file))
    if op == "switch":
        return tc.train_op(args.sid, "switch", state=args.state)
    return tc.train_op(args.sid, op.replace("-", "_"))


def _human(op: str, data: Any) -> str:
    if op == "vocab":
        lines = []
        for part in ("behaviors", "features", "targets", "hfas", "joint"):
            names = [x["name"] for x in data.get(part, ())]
            lines.append(f"{part} ({len(names)}): {', '.join(names)}")
        for ctype, c in data.get("controllers", {}).items():
            gs = ", ".join(f"{g['of']} {g['min']}..{g['max']}" for g in c["groups"])
            lines.append(f"controller {ctype}: {gs}")
        return "\n".join(lines)
    if op == "library":
        return "\n".join(
            f"{b['name']:<24} {b['kind']:<6} v{b['latest']}  versions "
            + ", ".join(f"v{v['version']}({v['samples']} samples)" for v in b["versions"])
            for b in data
        )
    if op == "sessions":
        if not data:
            return "no open sessions"
        return "\n".join(
            f"{x['sid']:<14} {x['target_kind']:<10} {x['target']:<16} {x['behavior']:<20} "
            f"{x['state']:<12} {x['samples']} samples{' released' if x['released'] else ''}"
            for x in data
        )
    if op == "status":
        head = (
            f"{data['sid']} {data['target']} {data['behavior']} state={data['state']} "
            f"released={data['released']} now={data['values']}"
        )
        rows = [
            f"  {s['state']} -> {s['next']}{' (default)' if s['default'] else ''} {s['x']}"
            for s in data["samples"]
        ]
        return "\n".join([head, *rows])
    if isinstance(data, dict):
        return " ".join(f"{k}={v}" for k, v in data.items())
    return str(data)


def run(args: argparse.Namespace) -> int:
    """Run one ``swarm trainer`` subcommand; 0 ok, 1 refused by the host, 2 bad input."""
    import zenoh

    from controller_host.trainer_client import TrainerClient, TrainerError
    from swarm_agent.errors import EngineError
    from swarm_agent.wire.session import open_session
    from swarm_cli.zenoh_args import options_from_args

    try:
        with open_session(options_from_args(args)) as session:
            tc = TrainerClient(session, args.fleet, timeout=args.timeout)
            data = _call(args, tc)
    except TrainerError as exc:
        print(f"swarm trainer {args.op}: {exc}", file=sys.stderr)
        return 1
    except (OSError, ValueError, EngineError) as exc:
        print(f"swarm trainer {args.op}: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:
        print(f"swarm trainer {args.op}: zenoh: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(data, indent=1, sort_keys=True) if args.json else _human(args.op, data))
    return 0
