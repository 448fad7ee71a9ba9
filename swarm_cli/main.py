"""Entry point of the ``swarm`` command: one parser, one subcommand per module.

Each module listed in :data:`SUBCOMMANDS` exposes ``register(subparsers)``, which adds its
subcommand(s) and sets ``func`` (a callable ``(args) -> int``) as the parser default.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# Command -> the module that registers it (``register(subparsers) -> None``). Only the module
# of the command being run is imported, so a robot's ``swarm agent`` does not load the
# simulator, the statistics or the plotting stack.
SUBCOMMANDS: dict[str, str] = {
    "demo": "swarm_cli.demo_cli",
    "router": "swarm_cli.router_cmd",
    "scale": "swarm_cli.scale_cmd",
    "sim": "swarm_cli.sim_cmd",
    "agent": "swarm_cli.agent_cmd",
    "host": "swarm_cli.host_cmd",
    "up": "swarm_cli.up",
    "certs": "swarm_cli.certs",
    "experiment": "swarm_cli.experiment",
    "train": "swarm_cli.train_cli",
    "record": "swarm_cli.record",
    "replay": "swarm_cli.record",
    "demos": "swarm_cli.demos",
    "console": "swarm_cli.console",
    "trainer": "swarm_cli.trainer",
    "plugins": "swarm_cli.plugins_cmd",
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """Build the top-level parser: every subcommand, or only the one ``argv`` names."""
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="hitab-swarm: teach robot fleets coordinated behaviors by demonstration.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  swarm demo forage --episodes 20 --seed 0",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv or [] if not a.startswith("-")), None)
    modules = [SUBCOMMANDS[wanted]] if wanted in SUBCOMMANDS else list(SUBCOMMANDS.values())
    for dotted in dict.fromkeys(modules):
        importlib.import_module(dotted).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; returns the process exit status."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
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
