"""``swarm host``: the command line of the controller host (:mod:`controller_host.host`).

Parses the flags into a :class:`~controller_host.host.HostConfig` (through
:func:`~controller_host.host.build_config`) and runs it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from swarm_agent.plugins import DEFAULT_DOMAIN
from swarm_cli.zenoh_args import add_zenoh_args, options_from_args

__all__ = ["add_host_args", "config_from_args", "register", "run"]

EPILOG = """\
examples:
  swarm host --fleet mining --hierarchy deploy/hierarchies/mining.toml --library runs/lib \\
      --seed-library demo --mode client --connect tcp/127.0.0.1:7447
  swarm host --fleet f --hierarchy h.toml --library lib --root-behavior SquadControl \\
      --clock lockstep --lockstep-timeout 2
"""


def add_host_args(p: argparse.ArgumentParser) -> None:
    """The ``swarm host`` flags (shared with ``swarm up``'s command lines)."""
    p.add_argument("--fleet", required=True, help="fleet name (the swarm/<fleet>/ namespace)")
    p.add_argument(
        "--domain", default=DEFAULT_DOMAIN, metavar="NAME",
        help=f"the robots' domain plugin (default {DEFAULT_DOMAIN}; see swarm plugins)",
    )  # fmt: skip
    p.add_argument(
        "--hierarchy", required=True, metavar="SPEC", help="hierarchy spec (.toml, or .json)"
    )
    p.add_argument("--library", metavar="DIR", help="behavior library folder (created if absent)")
    p.add_argument(
        "--seed-library",
        choices=("none", "demo"),
        default="none",
        help="fill an empty --library with the demo behaviors (controller_host.demo_library)",
    )
    p.add_argument(
        "--root-behavior",
        default=None,
        metavar="NAME",
        help="behavior of the top controller (default: the demo's for this hierarchy, if the "
        "library has it)",
    )
    p.add_argument("--rate", type=float, default=10.0, help="controller ticks per second")
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--debounce", type=float, default=0.5, metavar="SEC", help="roster quiet time")
    p.add_argument("--lockstep-timeout", type=float, default=1.0, metavar="SEC")
    p.add_argument(
        "--wait-agents", type=int, default=0, metavar="N",
        help="lockstep: hold the first tick until the roster holds N agents (0: do not wait; "
        "swarm up passes the fleet's robot count)",
    )  # fmt: skip
    p.add_argument(
        "--heartbeat", type=float, default=1.0, metavar="SEC", help="role re-publication period"
    )
    p.add_argument("--command-ttl", type=float, default=None, metavar="SEC", help="Command.ttl")
    p.add_argument("--seed", type=int, default=0, help="controllers' random seed")
    p.add_argument(
        "--max-training-sessions", type=int, default=8, metavar="N",
        help="training sessions open at once (a start past it is refused)",
    )  # fmt: skip
    p.add_argument(
        "--training-idle-timeout", type=float, default=600.0, metavar="SEC",
        help="stop a training session after this long without an op (its robot goes back to "
        "its controller: a trainer that went away does not leave it in the draft)",
    )  # fmt: skip
    p.add_argument(
        "--formation-grace", type=float, default=5.0, metavar="SEC",
        help="seconds after start before an unformable hierarchy is a warning (agents connect)",
    )  # fmt: skip
    p.add_argument(
        "--stale-after", type=float, default=1.0, metavar="SEC",
        help="drop an agent whose states stopped this long while others' keep coming (0: off)",
    )  # fmt: skip
    p.add_argument(
        "--max-pending", type=int, default=1024, metavar="N",
        help="liveliness tokens kept while they wait for their agent's first state",
    )  # fmt: skip
    p.add_argument(
        "--world", default=None, metavar="NAME",
        help="a world (sim/<NAME>/snapshot) whose snapshots live training episodes keep",
    )  # fmt: skip
    add_zenoh_args(p, config_flag="--zenoh-config")


def config_from_args(args: argparse.Namespace) -> Any:
    """Validate the flags into a :class:`~controller_host.host.HostConfig` (seeding the library
    if asked); OSError / ValueError naming the problem."""
    from controller_host.host import build_config

    return build_config(
        fleet=args.fleet,
        hierarchy=args.hierarchy,
        library=args.library,
        seed_library=args.seed_library,
        root_behavior=args.root_behavior,
        rate=args.rate,
        clock=args.clock,
        debounce=args.debounce,
        lockstep_timeout=args.lockstep_timeout,
        wait_agents=args.wait_agents,
        heartbeat=args.heartbeat,
        seed=args.seed,
        command_ttl=args.command_ttl,
        journal_dir=None,
        max_training_sessions=args.max_training_sessions,
        training_idle_timeout=args.training_idle_timeout,
        formation_grace=args.formation_grace,
        stale_after=args.stale_after,
        max_pending=args.max_pending,
        world=args.world,
        domain=args.domain,
    )


def register(subparsers: Any) -> None:
    """Add the ``host`` subcommand."""
    p = subparsers.add_parser(
        "host",
        help="run the controller host (roster, scaler, controllers, library, training)",
        description="swarm host: the controller host of a fleet, over Zenoh.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_host_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``swarm host``: run until SIGINT/SIGTERM; exit 0 after a clean close."""
    from controller_host.host import run_host

    try:
        cfg = config_from_args(args)
    except (OSError, ValueError) as exc:
        print(f"swarm host: {exc}", file=sys.stderr)
        return 2
    return run_host(cfg, options_from_args(args))
