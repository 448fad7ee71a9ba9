"""``swarm router``: a zenoh-python session in router mode (the stand-in for ``zenohd``).

No ``zenohd`` binary ships with the PyPI wheel; a Python session with ``mode: "router"`` routes,
serves the admin space and enforces TLS, mTLS, user/password and access control (see
docs/protocol.md, "Security profile"). It prints one ready line::

    ROUTER_READY zid=<zid> endpoints=<comma-separated locators>

then runs until SIGINT or SIGTERM, closes its session and exits 0.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading

import zenoh

from swarm_agent.wire.session import ZenohOptions, install_signal_handlers, open_session

__all__ = ["DEFAULT_LISTEN", "locators", "main", "register", "run"]

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"

EPILOG = """\
examples:
  swarm router                                      # tcp/127.0.0.1:7447, no multicast
  swarm router --listen tcp/0.0.0.0:7447 --adminspace
  swarm router --config deploy/zenoh/router.json5
  swarm router --config deploy/zenoh/router-tls-acl.json5   # TLS + mTLS + access control
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``router`` subcommand."""
    p = subparsers.add_parser(
        "router",
        help="run a Zenoh router (Python session in router mode)",
        description=__doc__.split("\n\n")[0],
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN} "
        "unless --config sets listen/endpoints)",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="zenoh JSON5 config (passed through untouched; --listen overrides)",
    )
    p.add_argument(
        "--adminspace",
        action="store_true",
        help="serve the read-only admin space @/<zid>/** (also settable in the file)",
    )
    p.add_argument(
        "--multicast-scouting",
        action="store_true",
        default=None,
        help="enable UDP multicast scouting (off by default)",
    )
    p.set_defaults(func=run)


def _options(args: argparse.Namespace) -> ZenohOptions:
    listen = tuple(args.listen)
    if not listen and args.config is None:
        listen = (DEFAULT_LISTEN,)
    overrides: tuple[tuple[str, str], ...] = ()
    if args.adminspace:
        admin = '{"enabled": true, "permissions": {"read": true, "write": false}}'
        overrides = (("adminspace", admin),)
    return ZenohOptions(
        mode="router",
        listen=listen,
        config_file=args.config,
        scouting_multicast=args.multicast_scouting,
        overrides=overrides,
    )


def locators(session: zenoh.Session, conf: zenoh.Config) -> list[str]:
    """The router's actual locators (admin space, resolves port 0) or its configured ones."""
    try:
        for reply in session.get(f"@/{session.zid()}/router", timeout=1.0):
            ok = reply.ok
            if ok is not None:
                found = json.loads(ok.payload.to_string()).get("locators")
                if found:
                    return [str(x) for x in found]
    except Exception as exc:  # admin space off or unreadable: fall back to the config
        log.debug("admin space query failed: %r", exc)
    try:
        configured = conf.get_json("listen/endpoints")
        if isinstance(configured, str):  # zenoh-python returns the JSON text
            configured = json.loads(configured)
    except Exception:
        return []
    if isinstance(configured, dict):  # per-mode form {"router": [...], ...}
        configured = configured.get("router", [])
    return [str(x) for x in configured or []]


def run(args: argparse.Namespace) -> int:
    """Run the router until SIGINT/SIGTERM; returns 0 after a clean close."""
    opts = _options(args)
    try:
        conf = opts.to_config()
    except Exception as exc:  # zenoh raises ZError on a bad file
        print(f"swarm router: bad config: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    restore = install_signal_handlers(stop)
    try:
        with open_session(conf) as session:
            endpoints = locators(session, conf)
            print(f"ROUTER_READY zid={session.zid()} endpoints={','.join(endpoints)}", flush=True)
            while not stop.wait(0.25):  # short waits keep the main thread responsive
                pass
            log.info("router %s stopping", session.zid())
    except zenoh.ZError as exc:
        print(f"swarm router: cannot open session: {exc}", file=sys.stderr)
        return 1
    finally:
        restore()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (``python -m controller_host.router``), same flags as ``swarm router``."""
    parser = argparse.ArgumentParser(prog="swarm")
    register(parser.add_subparsers(dest="command", required=True))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv if argv[:1] == ["router"] else ["router", *argv])
    logging.basicConfig(level=logging.WARNING)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
