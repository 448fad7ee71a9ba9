"""Zenoh session flags shared by the commands: ``--mode/--connect/--listen/--zenoh-config/...``
parsed into a :class:`~swarm_agent.wire.session.ZenohOptions` (the library type)."""

from __future__ import annotations

import argparse

from swarm_agent.wire.session import MODES, ZenohOptions

__all__ = ["add_zenoh_args", "options_from_args"]


def add_zenoh_args(
    parser: argparse.ArgumentParser,
    *,
    default_mode: str | None = None,
    config_flag: str = "--config",
) -> None:
    """Add ``--mode/--connect/--listen/--config/--multicast-scouting/--shared-memory``.

    ``config_flag`` renames ``--config`` (e.g. ``--zenoh-config``) for commands whose own
    ``--config`` means something else; the value always lands in ``args.zenoh_config``.
    """
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=MODES, default=default_mode, help="session mode")
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable)",
    )
    g.add_argument(
        config_flag,
        dest="zenoh_config",
        default=None,
        metavar="FILE",
        help="zenoh JSON5 config file (passed through; flags override it)",
    )
    g.add_argument(
        "--multicast-scouting",
        action="store_true",
        default=None,
        help="enable UDP multicast scouting (off by default)",
    )
    g.add_argument(
        "--shared-memory",
        action="store_true",
        default=None,
        help="enable zenoh shared-memory transport between local processes (off by default)",
    )


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    """The :class:`ZenohOptions` described by :func:`add_zenoh_args` flags."""
    return ZenohOptions(
        mode=args.mode,
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        config_file=args.zenoh_config,
        scouting_multicast=args.multicast_scouting,
        shared_memory=args.shared_memory,
    )
