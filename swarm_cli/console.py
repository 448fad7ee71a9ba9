"""``swarm console``: the trainer's web console of a live fleet (watch, teach, library).

A web server that is a Zenoh client of the fleet and serves one page: the world map, the scaled
hierarchy, a robots table, fleet statistics, the teach and library panels. The page uses only
the HTTP + WebSocket API of docs/console.md, so ``curl`` can do the same. Loopback by default;
on any other address a token is required (generated and printed when ``--token`` is not given).

Prints ``CONSOLE_READY url=<url>`` once it listens (the URL carries the token, if any).
"""

from __future__ import annotations

import argparse
import ipaddress
import secrets
import socket
import sys
from dataclasses import dataclass, field
from typing import Any

from swarm_agent.wire.keys import KeyFormatError, validate_name
from swarm_agent.wire.session import ZenohOptions

__all__ = ["ConsoleConfig", "parse_http", "register", "run", "serve"]

EPILOG = """\
examples:
  swarm console --fleet small --world small --connect tcp/127.0.0.1:7447
  # reachable from the LAN: a token is generated and printed
  swarm console --fleet small --world small --connect tcp/127.0.0.1:7447 --http 0.0.0.0:8080
  # under the TLS + ACL profile, with the trainer's credentials (deploy/zenoh/README.md)
  swarm console --fleet small --connect tls/127.0.0.1:7447 \\
      --zenoh-config deploy/zenoh/client-tls.json5 --token "$(cat console.token)"
"""


@dataclass(frozen=True, slots=True, kw_only=True)
class ConsoleConfig:
    """Everything ``swarm console`` needs."""

    fleet: str
    world: str = ""
    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None
    push_rate: float = 10.0
    stats_period: float = 1.0
    trainer_timeout: float = 5.0
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def __post_init__(self) -> None:
        validate_name(self.fleet)
        if self.world:
            validate_name(self.world, "world name")
        if not (0 <= self.port <= 65535):
            raise ValueError(f"port {self.port} is not in 0..65535")
        if self.token is None and not is_loopback(self.host):
            raise ValueError(f"{self.host} is not a loopback address: a token is required")


def is_loopback(host: str) -> bool:
    """Whether ``host`` names only this machine (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_http(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8080`` for IPv6) -> (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--http {text!r} must be HOST:PORT, e.g. 127.0.0.1:8080")
    return host.strip("[]"), int(port)


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def serve(cfg: ConsoleConfig, *, ready: Any = None) -> int:
    """Run the console until SIGINT/SIGTERM; ``ready(url)`` is called once it listens."""
    import uvicorn
    import zenoh

    from controller_host.console.link import FleetLink
    from controller_host.console.model import FleetModel
    from controller_host.console.server import ServerConfig, build_app
    from swarm_agent.wire.session import open_session

    scfg = ServerConfig(token=cfg.token, push_rate=cfg.push_rate, host=cfg.host, port=cfg.port)
    try:
        sock = _bind(cfg.host, cfg.port)
    except OSError as exc:
        print(f"swarm console: cannot listen on {cfg.host}:{cfg.port}: {exc}", file=sys.stderr)
        return 1
    port = sock.getsockname()[1]
    shown = f"[{cfg.host}]" if ":" in cfg.host else cfg.host
    url = f"http://{shown}:{port}/" + (f"?token={cfg.token}" if cfg.token else "")
    try:
        with open_session(cfg.zenoh) as session:
            model = FleetModel(cfg.fleet, cfg.world)
            link = FleetLink(
                session,
                model,
                stats_period=cfg.stats_period,
                trainer_timeout=cfg.trainer_timeout,
            )
            link.start()
            try:
                app = build_app(model, link, scfg)
                server = uvicorn.Server(
                    uvicorn.Config(app, log_level="warning", ws="websockets-sansio", lifespan="off")
                )
                print(
                    f"CONSOLE_READY url={url} fleet={cfg.fleet} world={cfg.world or '-'}",
                    flush=True,
                )
                if ready is not None:
                    ready(url)
                server.run(sockets=[sock])
            finally:
                link.close()
                sock.close()
    except zenoh.ZError as exc:
        print(f"swarm console: zenoh: {exc}", file=sys.stderr)
        return 1
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``console`` subcommand."""
    from swarm_cli.zenoh_args import add_zenoh_args

    p = subparsers.add_parser(
        "console",
        help="web console of a live fleet: watch, teach by demonstration, manage the library",
        description=__doc__.split("\n\n")[0],
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--fleet", required=True, help="fleet name (the swarm/<fleet>/ namespace)")
    p.add_argument("--world", default="", help="sim world name for the map (sim/<world>/)")
    p.add_argument(
        "--http",
        default="127.0.0.1:8080",
        metavar="HOST:PORT",
        help="address to serve on (default 127.0.0.1:8080; port 0: any free one)",
    )
    p.add_argument(
        "--token",
        default=None,
        help="require this token (default: none on loopback, generated otherwise)",
    )
    p.add_argument(
        "--push-rate",
        type=float,
        default=10.0,
        metavar="HZ",
        help="WebSocket updates per second (default 10)",
    )
    p.add_argument(
        "--trainer-timeout",
        type=float,
        default=5.0,
        metavar="SEC",
        help="how long a training or library query may take",
    )
    add_zenoh_args(p, default_mode="client", config_flag="--zenoh-config")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``swarm console``."""
    from swarm_cli.zenoh_args import options_from_args

    try:
        host, port = parse_http(args.http)
        token = args.token
        if token is None and not is_loopback(host):
            token = secrets.token_urlsafe(18)
            print(f"console token (not loopback, every request needs it): {token}", flush=True)
        cfg = ConsoleConfig(
            fleet=args.fleet,
            world=args.world,
            host=host,
            port=port,
            token=token,
            push_rate=args.push_rate,
            trainer_timeout=args.trainer_timeout,
            zenoh=options_from_args(args),
        )
        from controller_host.console.server import ServerConfig

        ServerConfig(token=token, push_rate=args.push_rate, host=host, port=port)
    except (ValueError, KeyFormatError) as exc:
        print(f"swarm console: {exc}", file=sys.stderr)
        return 2
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        print(
            f"swarm console: {exc}; install the extra: pip install 'hitab-swarm[console]'",
            file=sys.stderr,
        )
        return 2
    return serve(cfg)
