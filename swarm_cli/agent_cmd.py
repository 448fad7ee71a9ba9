"""``swarm agent``: the command line of the robot process (:mod:`swarm_agent.agent_process`).

Parses the flags into an :class:`~swarm_agent.agent_process.AgentConfig` and runs it. Also the
light standalone entry ``python -m swarm_cli.agent_cmd`` (same flags), which imports the agent
only, not every subcommand's modules.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from typing import Any

from swarm_agent.plugins import DEFAULT_DOMAIN
from swarm_cli.zenoh_args import add_zenoh_args, options_from_args

__all__ = ["config_from_args", "driver_args", "main", "register", "run"]

EPILOG = """\
examples:
  # 21 simulated robots in one process, through a router
  swarm agent --fleet f1 --count 21 --hardware sim:w1 --mode client --connect tcp/127.0.0.1:7447
  # one named robot, lockstep, 2 s watchdog
  swarm agent --fleet f1 --id excavator-0 --hardware sim:w1 --clock lockstep --watchdog 2
  # a robot without a simulator (kinematic loopback driver), running Wander on its own
  swarm agent --fleet f1 --type infantry --id bot1 --driver loopback --behavior Wander --rate 10
  # another domain's robots on its own driver (installed plugins: swarm plugins)
  swarm agent --fleet f1 --domain my_robot --driver point_robot --count 2
"""


def register(subparsers: Any) -> None:
    """Add the ``agent`` subcommand."""
    p = subparsers.add_parser(
        "agent",
        help="run the robot process for 1..N robots (sim or a driver)",
        description="swarm agent: the robot process. One RobotRuntime over the 1..N robots it "
        "hosts.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG,
    )
    p.add_argument("--fleet", default="f1", help="fleet name: the swarm/<fleet> namespace")
    p.add_argument(
        "--domain", default=DEFAULT_DOMAIN, metavar="NAME",
        help=f"domain plugin: what the robots are (default {DEFAULT_DOMAIN}; see swarm plugins)",
    )  # fmt: skip
    p.add_argument("--id", action="append", default=[], help="robot id to host (repeatable)")
    p.add_argument("--type", default=None, help="robot type (filter for sim:, type for drivers)")
    p.add_argument("--count", type=int, default=0, help="host this many robots (sim: first N)")
    p.add_argument("--id-prefix", default="", help="only robots whose id starts with this")
    p.add_argument("--skip", type=int, default=0, help="skip the first K matching robots")
    hw = p.add_mutually_exclusive_group(required=True)
    hw.add_argument(
        "--driver", metavar="NAME[:TARGET]",
        help="driver plugin, e.g. loopback or sim:<world> (see swarm plugins)",
    )  # fmt: skip
    hw.add_argument(
        "--hardware", metavar="SPEC",
        help="sim:<world>, an installed driver NAME[:TARGET], or package.module:Class",
    )  # fmt: skip
    p.add_argument(
        "--driver-arg", action="append", default=[], metavar="KEY=VALUE", help="driver option"
    )
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--rate", type=float, default=10.0, help="ticks/s for unclocked drivers")
    p.add_argument("--watchdog", type=float, default=2.0, help="host silence before safe (0: off)")
    p.add_argument("--lockstep-timeout", type=float, default=5.0, metavar="SEC")
    p.add_argument(
        "--role-timeout",
        type=float,
        default=5.0,
        metavar="SEC",
        help="lockstep: how long the first tick waits for the robots' roles",
    )
    p.add_argument(
        "--seq-skew", type=float, default=10.0, metavar="SEC",
        help="how far (s) a command's seq, the host's clock in us, may be ahead of this "
        "robot's clock; further is refused as forged (0: no check)",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="run seed")
    p.add_argument("--behavior", default=None, help="run this behavior from the start (no host)")
    add_zenoh_args(p, config_flag="--zenoh-config")
    p.set_defaults(func=run)


def driver_args(items: Sequence[str]) -> dict[str, str]:
    """``KEY=VALUE`` items -> a map (ValueError naming a malformed item)."""
    out = {}
    for item in items:
        k, sep, v = item.partition("=")
        if not sep or not k:
            raise ValueError(f"--driver-arg {item!r}: expected KEY=VALUE")
        out[k] = v
    return out


def config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~swarm_agent.agent_process.AgentConfig` of parsed flags (ValueError)."""
    from swarm_agent.agent_process import AgentConfig

    return AgentConfig(
        driver=args.driver or args.hardware,
        fleet=args.fleet,
        domain=args.domain,
        robot_ids=tuple(args.id),
        agent_type=args.type,
        count=args.count,
        id_prefix=args.id_prefix,
        skip=args.skip,
        driver_args=driver_args(args.driver_arg),
        lockstep=args.clock == "lockstep",
        rate=args.rate,
        watchdog=args.watchdog,
        lockstep_timeout=args.lockstep_timeout,
        role_timeout=args.role_timeout,
        seq_skew=args.seq_skew,
        seed=args.seed,
        behavior=args.behavior,
        zenoh=options_from_args(args),
    )


def run(args: argparse.Namespace) -> int:
    """``swarm agent``."""
    from swarm_agent.agent_process import run_agent

    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_agent(cfg)


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (``python -m swarm_cli.agent_cmd``), same flags as ``swarm agent``."""
    parser = argparse.ArgumentParser(prog="swarm")
    register(parser.add_subparsers(dest="command", required=True))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv if argv[:1] == ["agent"] else ["agent", *argv])
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
