"""``swarm router``: a zenoh-python session in router mode (the stand-in for ``zenohd``).

No ``zenohd`` binary ships with the PyPI wheel; a Python session with ``mode: "router"`` routes,
serves the admin space and enforces TLS, mTLS, user/password and access control (see
docs/protocol.md, "Security profile"). It prints one ready line::

    ROUTER_READY zid=<zid> endpoints=<comma-separated locators>

then runs until SIGINT or SIGTERM, closes its session and exits 0. The command line is
:mod:`swarm_cli.router_cmd`.
"""

from __future__ import annotations

import json
import logging
import sys
import threading

import zenoh

from swarm_agent.wire.session import ZenohOptions, install_signal_handlers, open_session

__all__ = ["DEFAULT_LISTEN", "locators", "router_options", "run_router"]

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"

def router_options(
    listen: tuple[str, ...] = (),
    *,
    config_file: str | None = None,
    adminspace: bool = False,
    scouting_multicast: bool | None = None,
) -> ZenohOptions:
    """The router's session options: ``listen`` (default :data:`DEFAULT_LISTEN` unless the
    config file sets the endpoints), the read-only admin space if asked."""
    if not listen and config_file is None:
        listen = (DEFAULT_LISTEN,)
    overrides: tuple[tuple[str, str], ...] = ()
    if adminspace:
        admin = '{"enabled": true, "permissions": {"read": true, "write": false}}'
        overrides = (("adminspace", admin),)
    return ZenohOptions(
        mode="router",
        listen=tuple(listen),
        config_file=config_file,
        scouting_multicast=scouting_multicast,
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


def run_router(opts: ZenohOptions, stop: threading.Event | None = None) -> int:
    """Run the router until ``stop`` (default: SIGINT/SIGTERM); 0 after a clean close, 1 if
    the session cannot open, 2 for a bad config."""
    try:
        conf = opts.to_config()
    except Exception as exc:  # zenoh raises ZError on a bad file
        print(f"swarm router: bad config: {exc}", file=sys.stderr)
        return 2
    if stop is None:
        stop = threading.Event()
        restore = install_signal_handlers(stop)
    else:
        restore = lambda: None  # noqa: E731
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
