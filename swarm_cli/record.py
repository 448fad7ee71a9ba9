"""``swarm record`` and ``swarm replay``: a fleet's traffic to MCAP and back.

``swarm record`` subscribes to ``swarm/<fleet>/**`` (and ``sim/<world>/**``) and to the fleet's
liveliness tokens and writes every message, checked by the strict decoders, to an MCAP file
that Foxglove opens (one channel per key, a JSON Schema per message type). ``swarm replay``
republishes a recording with its timing onto another fleet name. See docs/recording.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
from pathlib import Path
from typing import Any

import zenoh

from swarm_agent.wire.session import install_signal_handlers, open_session
from swarm_cli.zenoh_args import add_zenoh_args, options_from_args

__all__ = ["register", "run_record", "run_replay"]

_RECORD_EPILOG = """\
examples:
  swarm record --fleet small --world small --connect tcp/127.0.0.1:7447 --mode client -o run.mcap
  swarm record --fleet f1 --connect tcp/127.0.0.1:7447 --mode client -o runs/f1.mcap \\
      --max-size 200 --rotate 5 --duration 600
  swarm record --fleet mining --world w1 --skip sensors -o light.mcap --mode client \\
      --connect tcp/127.0.0.1:7447    # without per-robot perception: ~10x smaller
"""
_REPLAY_EPILOG = """\
examples:
  swarm replay run.mcap --fleet small-replay --connect tcp/127.0.0.1:7447 --mode client
  swarm replay runs/ --rate 4 --fleet f1-replay --world w1-replay --mode client \\
      --connect tcp/127.0.0.1:7447
"""


def register(subparsers: Any) -> None:
    """Add ``record`` and ``replay``."""
    p = subparsers.add_parser(
        "record",
        help="record a fleet's (and its world's) traffic to an MCAP file",
        description=__doc__.split("\n\n")[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_RECORD_EPILOG,
    )
    p.add_argument("--fleet", required=True, help="fleet name: the swarm/<fleet> namespace")
    p.add_argument("--world", default=None, help="world name: also record sim/<world>/**")
    p.add_argument("-o", "--out", required=True, metavar="FILE.mcap", help="output file")
    p.add_argument(
        "--max-size",
        type=float,
        default=0.0,
        metavar="MIB",
        help="size of one file in MiB (stop there, or rotate with --rotate)",
    )
    p.add_argument(
        "--rotate",
        type=int,
        default=None,
        metavar="KEEP",
        help="at --max-size start FILE.001.mcap, ...; keep the newest KEEP files (0: all)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="SEC",
        help="stop after SEC seconds (default: until Ctrl-C / SIGTERM)",
    )
    p.add_argument(
        "--flush",
        type=float,
        default=1.0,
        metavar="SEC",
        help="close a chunk at least this often (what a crash can lose)",
    )
    p.add_argument(
        "--progress",
        type=float,
        default=2.0,
        metavar="SEC",
        help="progress line interval (0: none)",
    )
    p.add_argument(
        "--skip",
        default="",
        metavar="KINDS",
        help="comma-separated key kinds not to record, e.g. sensors,actuate",
    )
    p.add_argument(
        "--stats-every",
        type=float,
        default=5.0,
        metavar="SEC",
        help="query the host's stats this often (a replay serves them; 0: never)",
    )
    p.add_argument(
        "--no-catch-up",
        action="store_true",
        help="do not query hierarchy, library, controllers and sim info at start",
    )
    add_zenoh_args(p, config_flag="--zenoh-config")
    p.set_defaults(func=run_record)

    r = subparsers.add_parser(
        "replay",
        help="republish a recording (original timing or faster) under another fleet name",
        description=__doc__.split("\n\n")[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_REPLAY_EPILOG,
    )
    r.add_argument("files", nargs="+", help="recording(s): .mcap files or a folder of parts")
    r.add_argument("--fleet", required=True, help="fleet name to publish under")
    r.add_argument(
        "--world", default=None, help="world name to publish under (default: as recorded)"
    )
    r.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast)")
    r.add_argument(
        "--same-fleet",
        action="store_true",
        help="allow --fleet to be the recorded fleet (commands a live fleet!)",
    )
    r.add_argument(
        "--linger",
        type=float,
        default=0.0,
        metavar="SEC",
        help="keep tokens and queryables up SEC s after the last message",
    )
    add_zenoh_args(r, config_flag="--zenoh-config")
    r.set_defaults(func=run_replay)


def run_record(args: argparse.Namespace) -> int:
    """``swarm record``."""
    from swarm_record.recorder import RecordConfig, Recorder

    if args.max_size < 0 or not math.isfinite(args.max_size) or args.flush <= 0:
        print("swarm record: --max-size must be >= 0 and --flush > 0", file=sys.stderr)
        return 2
    if args.rotate is not None and (args.rotate < 0 or args.max_size <= 0):
        print("swarm record: --rotate needs --max-size and KEEP >= 0", file=sys.stderr)
        return 2
    cfg = RecordConfig(
        fleet=args.fleet,
        world=args.world,
        out=Path(args.out),
        max_bytes=int(args.max_size * 2**20),
        rotate=args.rotate is not None,
        keep=args.rotate or 0,
        flush_s=args.flush,
        catch_up=not args.no_catch_up,
        stats_every=args.stats_every,
        skip=frozenset(k.strip() for k in args.skip.split(",") if k.strip()),
    )
    stop = threading.Event()
    restore = install_signal_handlers(stop)
    try:
        with open_session(options_from_args(args)) as session:
            try:
                rec = Recorder(session, cfg)
            except (OSError, ValueError) as exc:  # a bad name (KeyFormatError), --skip, -o
                print(f"swarm record: {exc}", file=sys.stderr)
                return 2
            try:
                rec.start()
                print(
                    f"RECORD_READY fleet={cfg.fleet} world={cfg.world or '-'} out={cfg.out}",
                    flush=True,
                )

                def show(line: str) -> None:
                    print(f"recording {cfg.out}: {line}", file=sys.stderr, flush=True)

                rec.run(
                    stop,
                    duration=args.duration,
                    progress=show if args.progress > 0 else None,
                    every=args.progress or 1.0,
                )
            finally:
                result = rec.close()
                print(f"RECORD_DONE {json.dumps(result, sort_keys=True)}", flush=True)
            if result["error"]:
                print(f"swarm record: {result['error']}", file=sys.stderr)
                return 1
    except zenoh.ZError as exc:
        print(f"swarm record: zenoh: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # disk full, file gone: what was written up to here stays readable
        print(f"swarm record: cannot write {cfg.out}: {exc}", file=sys.stderr)
        return 1
    finally:
        restore()
    return 0


def run_replay(args: argparse.Namespace) -> int:
    """``swarm replay``."""
    from mcap.exceptions import McapError

    from swarm_agent.wire.keys import KeyFormatError
    from swarm_record.mcap_io import read_recording, recording_parts
    from swarm_record.replay import ReplayConfig, Replayer, ReplayError

    try:
        files = [read_recording(p) for p in recording_parts(args.files)]
    except (OSError, McapError) as exc:
        print(f"swarm replay: {exc}", file=sys.stderr)
        return 2
    if not files:
        print("swarm replay: no .mcap files given", file=sys.stderr)
        return 2
    for f in files:
        if not f.complete:
            print(
                f"swarm replay: {f.path} was cut off ({f.problem}); replaying what it holds",
                file=sys.stderr,
            )
    cfg = ReplayConfig(
        fleet=args.fleet, world=args.world, rate=args.rate, same_fleet=args.same_fleet
    )
    stop = threading.Event()
    restore = install_signal_handlers(stop)
    try:
        with open_session(options_from_args(args)) as session:
            try:
                rp = Replayer(session, files, cfg)
            except (ReplayError, KeyFormatError) as exc:
                print(f"swarm replay: {exc}", file=sys.stderr)
                return 2
            try:
                print(
                    f"REPLAY_READY {len(rp.messages)} messages of fleet {rp.src_fleet} "
                    f"-> {cfg.fleet}",
                    flush=True,
                )
                result = rp.run(stop)
                print(f"REPLAY_DONE {json.dumps(result, sort_keys=True)}", flush=True)
                rp.linger(stop, args.linger)  # still answering catch-up queries
            finally:
                rp.close()
    except zenoh.ZError as exc:
        print(f"swarm replay: zenoh: {exc}", file=sys.stderr)
        return 1
    finally:
        restore()
    return 0
