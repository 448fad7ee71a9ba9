"""``swarm sim``: run the mining world in batch mode, and draw recordings.

``swarm sim run`` steps a world with a behavior (scripted or, later, learned) for the mining
teams and the scripted AttackMined for the archers, then prints the score.
``swarm sim render`` draws a recording made with ``--record``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

from sim_bridge.mining.constants import MiningConfig
from sim_bridge.mining.policies import (
    POLICIES,
    AttackMined,
    BatchRunner,
    UnknownPolicyError,
    resolve_policy,
)
from sim_bridge.mining.world import MiningWorld
from swarm_agent.rng import run_seeds

__all__ = ["ALLOCATIONS", "register", "run", "run_render", "run_world", "simulate"]

# Table 1 of the paper, per team: h = controller hierarchy, b = baseline.
ALLOCATIONS: dict[str, dict[str, int]] = {
    "hierarchy": {"infantry": 8, "shield": 5, "excavator": 1, "spotter": 7},
    "baseline": {"infantry": 8, "shield": 5, "excavator": 1, "seeker": 5, "spotter": 2},
}
MAPS = {"small": MiningConfig.small, "large": MiningConfig.large}

_RUN_EPILOG = """example:
  swarm sim run --map small --teams 1 --behavior random --steps 2000 --seed 1 --json
  swarm sim run --map large --teams 4 --steps 500 --record run.npz --record-every 10
"""
_RENDER_EPILOG = """example:
  swarm sim render run.npz --out frame.png --step 400 --vision
  swarm sim render run.npz --gif run.gif
  swarm sim render fleet.mcap --out frame.png   # a 'swarm record --world W' recording
"""


def register(subparsers: Any) -> None:
    """Add ``sim`` with subcommands ``run`` and ``render``."""
    sim = subparsers.add_parser(
        "sim",
        help="batch-run and draw the simulated mining world",
        description=__doc__,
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
    p.add_argument("--map", choices=sorted(MAPS), default="small", help="580 or 1080 map")
    p.add_argument("--teams", type=int, choices=(1, 2, 4), default=1, help="mining teams")
    p.add_argument(
        "--allocation",
        choices=sorted(ALLOCATIONS),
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

    from sim_bridge.serve import register_serve  # here: serve imports this module

    register_serve(sub)


def simulate(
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
    """Run one batch simulation and return its result (what ``--json`` prints)."""
    factory = resolve_policy(behavior)
    config = MAPS[map_name]()
    world = MiningWorld(config, [ALLOCATIONS[allocation]] * teams, seed)
    seeds = run_seeds(seed)
    runner = BatchRunner(world, factory(config, seeds.policy), AttackMined(config, seeds.archers))
    return run_world(
        world,
        runner.step,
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


def run_world(
    world: MiningWorld,
    step: Callable[[], None],
    *,
    steps: int,
    record: str | None,
    record_every: int,
    meta: dict[str, Any],
) -> dict[str, Any]:
    """Step ``world`` (through ``step``) ``steps`` times, recording if asked; the result map."""
    recorder = None
    if record:
        from sim_bridge.mining.record import Recorder

        recorder = Recorder(world, record_every)
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
        if recorder is not None:
            recorder.capture(world)
    elapsed = time.perf_counter() - t0
    if recorder is not None and record:
        recorder.save(record)
    return {
        **world.score(),
        "steps": steps,
        **meta,
        "agents": world.n_mining,
        "archers": world.n - world.n_mining,
        "steps_per_s": steps / elapsed if elapsed > 0 else float("inf"),
        "record": record,
    }


#: Runs behaviors from the trained library (``hierarchy``, ``baseline``, any library HFA).
#: The composition root installs it (``swarm_cli.sim_cmd``): running controllers needs the
#: host's package, which this one may not import. Same keywords as :func:`simulate`.
LIBRARY_RUNNER: Callable[..., dict[str, Any]] | None = None

#: Loads a networked recording (``swarm record``'s .mcap) as a Recording; installed by the
#: composition root like LIBRARY_RUNNER (the MCAP reader lives outside this package).
MCAP_LOADER: Callable[[str], Any] | None = None


def run(args: argparse.Namespace) -> int:
    """``swarm sim run``."""
    if args.steps < 0 or args.record_every < 1:
        print("error: --steps must be >= 0 and --record-every >= 1", file=sys.stderr)
        return 2
    runner: Callable[..., dict[str, Any]] = simulate
    try:
        resolve_policy(args.behavior)
    except UnknownPolicyError as e:
        if LIBRARY_RUNNER is None:
            print(f"error: {e}", file=sys.stderr)
            return 2
        runner = LIBRARY_RUNNER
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
    return {k for k, v in ALLOCATIONS[res["allocation"]].items() if v}


def run_render(args: argparse.Namespace) -> int:
    """``swarm sim render``."""
    if not args.out and not args.gif:
        print("error: give --out FRAME.png and/or --gif OUT.gif", file=sys.stderr)
        return 2
    from sim_bridge.mining.record import RecordingError, load_recording
    from sim_bridge.mining.render import save_gif, save_png

    try:
        if args.file.endswith(".mcap"):
            if MCAP_LOADER is None:
                raise RecordingError(f"{args.file}: no MCAP reader installed (pip install mcap)")
            rec = MCAP_LOADER(args.file)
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
