"""Entry point of the ``swarm`` command: one parser, one subcommand per module.

Each module listed in :data:`SUBCOMMANDS` exposes ``register(subparsers)``, which adds its
subcommand(s) and sets ``func`` (a callable ``(args) -> int``) as the parser default.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# Dotted module paths; each has ``register(subparsers) -> None``.
SUBCOMMANDS: list[str] = [
    "swarm_cli.demo_cli",
    "controller_host.router",
    "controller_host.scale_cli",
    "sim_bridge.sim_cli",
    "swarm_agent.agent_process",
    "controller_host.host",
    "swarm_cli.up",
    "swarm_cli.experiment",
]


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="hitab-swarm: teach robot fleets coordinated behaviors by demonstration.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  swarm demo forage --episodes 20 --seed 1",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for dotted in SUBCOMMANDS:
        importlib.import_module(dotted).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
