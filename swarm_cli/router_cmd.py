"""``swarm router``: the command line of :mod:`controller_host.router` (a zenoh-python session
in router mode, the stand-in for ``zenohd``); also ``python -m swarm_cli.router_cmd``."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

from controller_host.router import DEFAULT_LISTEN, router_options, run_router

__all__ = ["main", "register", "run"]

EPILOG = """\
examples:
  swarm router                                      # tcp/127.0.0.1:7447, no multicast
  swarm router --listen tcp/0.0.0.0:7447 --adminspace
  swarm router --config deploy/zenoh/router.json5
  swarm router --config deploy/zenoh/router-tls-acl.json5   # TLS + mTLS + access control
"""


def register(subparsers: Any) -> None:
    """Add the ``router`` subcommand."""
    p = subparsers.add_parser(
        "router",
        help="run a Zenoh router (Python session in router mode)",
        description="swarm router: a zenoh-python session in router mode (stands in for zenohd).",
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


def run(args: argparse.Namespace) -> int:
    """Run the router until SIGINT/SIGTERM; returns 0 after a clean close."""
    opts = router_options(
        tuple(args.listen),
        config_file=args.config,
        adminspace=args.adminspace,
        scouting_multicast=args.multicast_scouting,
    )
    return run_router(opts)


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (``python -m swarm_cli.router_cmd``), same flags as ``swarm router``."""
    parser = argparse.ArgumentParser(prog="swarm")
    register(parser.add_subparsers(dest="command", required=True))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv if argv[:1] == ["router"] else ["router", *argv])
    logging.basicConfig(level=logging.WARNING)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
