"""``swarm sim``: the simulator's command line (run, render, serve), learned behaviors wired in.

The library functions are :func:`sim_bridge.simulate.simulate` (scripted batch runs),
:func:`sim_bridge.serve.serve` (the networked world) and the recorders / renderers of
``sim_bridge.mining``; this module parses the flags and calls them. Running library behaviors
(``hierarchy``, ``baseline`` or any library HFA) needs the controller hierarchy, so that runner
lives here too, not in ``sim_bridge``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from sim_bridge import simulate
from sim_bridge.mining.policies import POLICIES, UnknownPolicyError, resolve_policy
from swarm_cli.zenoh_args import add_zenoh_args, options_from_args

__all__ = ["library_run", "register", "run", "run_render", "run_serve"]

_SIM_DESCRIPTION = """swarm sim: run the mining world in batch mode, serve it, draw recordings.

swarm sim run steps a world with a behavior (scripted or learned) for the mining teams and
the scripted AttackMined for the archers, then prints the score. swarm sim render draws a
recording made with --record. swarm sim serve exposes the world as networked robot hardware.
"""

_RUN_EPILOG = """example:
  swarm sim run --map small --teams 1 --behavior random --steps 2000 --seed 1 --json
  swarm sim run --map large --teams 4 --steps 500 --record run.npz --record-every 10
"""
_RENDER_EPILOG = """example:
  swarm sim render run.npz --out frame.png --step 400 --vision
  swarm sim render run.npz --gif run.gif
  swarm sim render fleet.mcap --out frame.png   # a 'swarm record --world W' recording
"""


_SERVE_EPILOG = """\
examples:
  swarm router --listen tcp/127.0.0.1:7447 &
  swarm sim serve --world w1 --map small --teams 1 --clock realtime --rate 10 \\
      --mode client --connect tcp/127.0.0.1:7447
  swarm agent --fleet f1 --count 21 --hardware sim:w1 --mode client --connect tcp/127.0.0.1:7447

  # lockstep, deterministic: wait for all robots, 300 ticks, write the trajectory
  swarm sim serve --world w1 --clock lockstep --wait-robots -1 --steps 300 --trace run.npz
"""



def library_run(
    *,
    map_name: str,
    teams: int,
    allocation: str,
    behavior: str,
    steps: int,
    seed: int,
    record: str | None = None,
    record_every: int = 10,
) -> dict[str, Any]:
    """One batch run of a library behavior; the result has ``simulate``'s keys plus
    ``occupancy`` (per role, the share of ticks in each behavior path; see
    :mod:`swarm_cli.occupancy`)."""
    from swarm_cli.mining_batch import build, load_library
    from swarm_cli.occupancy import Occupancy

    lib = load_library()
    known = {"hierarchy", "baseline", *lib.names()}
    if behavior not in known:
        raise LookupError(
            f"unknown behavior {behavior!r} (scripted: {', '.join(sorted(POLICIES))}; "
            f"learned: hierarchy, baseline, or a library HFA such as {sorted(lib.names())[:6]})"
        )
    batch = build(map_name=map_name, teams=teams, behavior=behavior, seed=seed, library=lib)
    allocation = "baseline" if behavior == "baseline" else "hierarchy"
    occ = Occupancy(batch)

    def step() -> None:
        batch.step()
        occ.tick()

    res = simulate.run_world(
        batch.world,
        step,
        steps=steps,
        record=record,
        record_every=record_every,
        meta={
            "seed": seed,
            "map": map_name,
            "teams": teams,
            "allocation": allocation,
            "behavior": behavior,
        },
    )
    return {**res, "occupancy": occ.shares()}


def _load_mcap(path: str) -> Any:
    from sim_bridge.mining.record import RecordingError

    try:
        from swarm_record.world_view import recording_from_mcap
    except ImportError as exc:  # the optional 'record' extra is not installed
        raise RecordingError(f"{path}: reading MCAP needs the 'record' extra ({exc})") from None
    return recording_from_mcap(path)


def register(subparsers: Any) -> None:
    """Add ``sim`` with subcommands ``run``, ``render`` and ``serve``; ``run`` knows library
    behaviors too and ``render`` reads MCAP recordings."""
    sim = subparsers.add_parser(
        "sim",
        help="batch-run and draw the simulated mining world",
        description=_SIM_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_RUN_EPILOG + "\n" + _RENDER_EPILOG,
    )
    sub = sim.add_subparsers(dest="sim_command", metavar="SIMCOMMAND")
    sim.set_defaults(func=lambda args: (sim.print_help(), 2)[1])

    p = sub.add_parser(
        "run",
        help="step a mining world with a behavior and print the score",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_RUN_EPILOG,
    )
    p.add_argument("--map", choices=sorted(simulate.MAPS), default="small", help="580 or 1080 map")
    p.add_argument("--teams", type=int, choices=(1, 2, 4), default=1, help="mining teams")
    p.add_argument(
        "--allocation",
        choices=sorted(simulate.ALLOCATIONS),
        default="hierarchy",
        help="Table 1 agents per team (default hierarchy)",
    )
    p.add_argument(
        "--behavior",
        default="random",
        help=f"mining-team behavior (scripted: {', '.join(sorted(POLICIES))})",
    )
    p.add_argument("--steps", type=int, default=1000, help="ticks to run")
    p.add_argument("--seed", type=int, default=0, help="world and policy seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--record", metavar="FILE", help="write a trajectory .npz")
    p.add_argument("--record-every", type=int, default=10, metavar="K", help="record interval")
    p.set_defaults(func=run)

    r = sub.add_parser(
        "render",
        help="draw a recorded world (PNG frame or GIF)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_RENDER_EPILOG,
    )
    r.add_argument("file", help="recording: 'swarm sim run --record' .npz or 'swarm record' .mcap")
    r.add_argument("--out", metavar="FRAME.png", help="write one frame as PNG")
    r.add_argument("--step", type=int, metavar="K", help="tick to draw (default: last)")
    r.add_argument("--vision", action="store_true", help="draw vision circles")
    r.add_argument("--gif", metavar="OUT.gif", help="write every frame as an animation")
    r.set_defaults(func=run_render)

    _register_serve(sub)


def _register_serve(sim_subparsers: Any) -> None:
    """Add ``serve`` under the ``swarm sim`` subparsers."""
    p = sim_subparsers.add_parser(
        "serve",
        help="run the mining world as networked robot hardware (Zenoh)",
        description="swarm sim serve: the mining world exposed on the network as robot hardware.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_SERVE_EPILOG,
    )
    p.add_argument("--world", default="w1", help="world name: the sim/<world> namespace")
    p.add_argument("--map", choices=("small", "large"), default="small", help="580 or 1080 map")
    p.add_argument("--teams", type=int, default=1, help="mining teams (>= 1)")
    p.add_argument(
        "--allocation", choices=("hierarchy", "baseline"), default="hierarchy", help="Table 1"
    )
    p.add_argument("--seed", type=int, default=0, help="world seed (archers' seed derives)")
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--rate", type=float, default=10.0, help="ticks per second (and Clock dt)")
    p.add_argument(
        "--lockstep-timeout", type=float, default=5.0, metavar="SEC", help="per-tick wait"
    )
    p.add_argument(
        "--wait-robots",
        type=int,
        default=0,
        metavar="N",
        help="lockstep: hold tick 0 until N robots answered (-1: all)",
    )
    p.add_argument("--start-timeout", type=float, default=60.0, metavar="SEC")
    p.add_argument(
        "--snapshot-every", type=int, default=0, metavar="K", help="publish a Snapshot (0: off)"
    )
    p.add_argument("--steps", type=int, default=0, help="stop after this many ticks (0: never)")
    p.add_argument("--trace", metavar="FILE.npz", help="write positions per tick at exit")
    add_zenoh_args(p, config_flag="--zenoh-config")
    p.set_defaults(func=run_serve)


def run(args: argparse.Namespace) -> int:
    """``swarm sim run``."""
    if args.steps < 0 or args.record_every < 1:
        print("error: --steps must be >= 0 and --record-every >= 1", file=sys.stderr)
        return 2
    runner: Callable[..., dict[str, Any]] = simulate.simulate
    try:
        resolve_policy(args.behavior)
    except UnknownPolicyError:
        runner = library_run  # learned behaviors: hierarchy, baseline, any library HFA
    try:
        res = runner(
            map_name=args.map,
            teams=args.teams,
            allocation=args.allocation,
            behavior=args.behavior,
            steps=args.steps,
            seed=args.seed,
            record=args.record,
            record_every=args.record_every,
        )
    except (LookupError, FileNotFoundError, ValueError) as e:  # unknown behavior, no library
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
        return 0
    print(
        f"map {res['map']}  teams {res['teams']} ({res['allocation']})  "
        f"behavior {res['behavior']}  steps {res['steps']}  seed {res['seed']}"
    )
    per_team = "  ".join(f"{x:.1f}" for x in res["ore_per_team"])
    print(f"ore total {res['ore']:.1f}   per team: {per_team}")
    losses = "  ".join(f"{k} {v}" for k, v in res["losses"].items() if k in _present(res))
    print(f"losses: {losses}   archer deaths {res['archer_deaths']}")
    print(f"{res['steps_per_s']:.0f} steps/s")
    if res["record"]:
        print(f"recorded to {res['record']}")
    return 0


def _present(res: dict[str, Any]) -> set[str]:
    return {k for k, v in simulate.ALLOCATIONS[res["allocation"]].items() if v}


def run_render(args: argparse.Namespace) -> int:
    """``swarm sim render``."""
    if not args.out and not args.gif:
        print("error: give --out FRAME.png and/or --gif OUT.gif", file=sys.stderr)
        return 2
    from sim_bridge.mining.record import RecordingError, load_recording
    from sim_bridge.mining.render import save_gif, save_png

    try:
        if args.file.endswith(".mcap"):
            rec = _load_mcap(args.file)
        else:
            rec = load_recording(args.file)
    except RecordingError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.out:
        tick = save_png(rec, args.out, tick=args.step, vision=args.vision)
        print(f"wrote {args.out} (tick {tick})")
    if args.gif:
        frames = save_gif(rec, args.gif, vision=args.vision)
        print(f"wrote {args.gif} ({frames} frames)")
    return 0


def run_serve(args: argparse.Namespace) -> int:
    """``swarm sim serve``."""
    from sim_bridge.serve import ServeConfig, serve

    try:
        cfg = ServeConfig(
            world=args.world,
            map=args.map,
            teams=args.teams,
            allocation=args.allocation,
            seed=args.seed,
            lockstep=args.clock == "lockstep",
            rate=args.rate,
            lockstep_timeout=args.lockstep_timeout,
            wait_robots=args.wait_robots,
            start_timeout=args.start_timeout,
            snapshot_every=args.snapshot_every,
            steps=args.steps,
            trace=args.trace,
            zenoh=options_from_args(args),
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return serve(cfg)
