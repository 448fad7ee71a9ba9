"""``swarm demo``: teach a behavior by scripted demonstration, then let it run on its own."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

__all__ = ["register", "run_forage", "run_team"]


def register(sub: Any) -> None:
    """Add ``swarm demo forage``."""
    p = sub.add_parser(
        "demo",
        help="demonstrations: train a behavior by scripted demonstration and run it",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  swarm demo forage --episodes 20 --seed 0",
    )
    dsub = p.add_subparsers(dest="demo", metavar="DEMO", required=True)
    f = dsub.add_parser(
        "forage",
        help="train GoTo and Forage from a scripted trainer, then evaluate the learned HFA",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  swarm demo forage --episodes 20 --seed 0 --json",
    )
    f.add_argument("--episodes", type=int, default=20, help="seeded evaluation episodes")
    f.add_argument("--seed", type=int, default=0, help="seed of the demonstration")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.add_argument("--save", metavar="DIR", help="save the trained library to DIR")
    f.set_defaults(func=run_forage)
    t = dsub.add_parser(
        "team",
        help="scouts + foragers under a learned controller (joint behaviors, group features)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  swarm demo team --episodes 20 --seed 0",
    )
    t.add_argument("--episodes", type=int, default=20, help="seeded evaluation episodes")
    t.add_argument("--seed", type=int, default=0, help="seed of the demonstration")
    t.add_argument("--json", action="store_true", help="print one JSON object")
    t.set_defaults(func=run_team)


def run_forage(args: argparse.Namespace) -> int:
    """Train by demonstration, evaluate, print the samples taken and the scores."""
    from sim_bridge.forage_demo import TASK_DELIVERIES, TASK_FORAGERS, TASK_TICKS, demonstrate
    from sim_bridge.forage_demo import evaluate as evaluate_lib
    from swarm_agent.library import Library
    from swarm_agent.training import samples_per_state

    if args.episodes < 1:
        print("swarm demo forage: --episodes must be at least 1")
        return 2
    t0 = time.perf_counter()
    logs: list[str] = []
    lib = demonstrate(args.seed, log=logs.append)
    learned, demo = evaluate_lib(lib, args.episodes)
    samples = {n: samples_per_state(lib.get_hfa(n)) for n in ("GoTo", "Forage")}  # type: ignore[arg-type]
    if args.save:
        out = Library(args.save)
        for e in lib.entries():
            out.put(lib.get_hfa(e.name))  # type: ignore[arg-type]
    result = {
        "task": f"{TASK_FORAGERS} foragers deliver {TASK_DELIVERIES} food in {TASK_TICKS} ticks",
        "samples": samples,
        "learned_successes": sum(r.success for r in learned),
        "demonstrator_successes": sum(r.success for r in demo),
        "episodes": args.episodes,
        "learned_mean_ticks": sum(r.ticks for r in learned) / len(learned),
        "demonstrator_mean_ticks": sum(r.ticks for r in demo) / len(demo),
        "seconds": round(time.perf_counter() - t0, 2),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print("Scripted trainer demonstrates (through the training API only):")
    for line in logs:
        print(f"  {line}")
    print(f"Task: {result['task']}; {args.episodes} seeded episodes.")
    print(f"  {'episode':>7} {'learned':>16} {'demonstrator':>16}")
    for a, b in zip(learned, demo):
        la = f"{a.delivered} in {a.ticks}" + ("" if a.success else " (fail)")
        lb = f"{b.delivered} in {b.ticks}" + ("" if b.success else " (fail)")
        print(f"  {a.seed:>7} {la:>16} {lb:>16}")
    print(
        f"Score: learned HFA {result['learned_successes']}/{args.episodes} episodes completed "
        f"(mean {result['learned_mean_ticks']:.0f} ticks), demonstrator "
        f"{result['demonstrator_successes']}/{args.episodes} "
        f"(mean {result['demonstrator_mean_ticks']:.0f} ticks)."
    )
    if args.save:
        print(f"Library saved to {args.save}")
    return 0


def run_team(args: argparse.Namespace) -> int:
    """Train the forage team bottom-up (agents, then the controller) and compare."""
    from swarm_cli.forage_team import TASK_DELIVERIES, TASK_TICKS, run_team_demo

    if args.episodes < 1:
        print("swarm demo team: --episodes must be at least 1")
        return 2
    logs: list[str] = []
    t0 = time.perf_counter()
    rep = run_team_demo(args.seed, args.episodes, log=logs.append)
    result = {
        "task": f"4 foragers + 1 scout deliver {TASK_DELIVERIES} food in {TASK_TICKS} ticks",
        "samples": rep.samples,
        "learned_successes": sum(e.success for e in rep.learned),
        "demonstrator_successes": sum(e.success for e in rep.demonstrator),
        "learned_mean_ticks": sum(e.ticks for e in rep.learned) / len(rep.learned),
        "demonstrator_mean_ticks": sum(e.ticks for e in rep.demonstrator) / len(rep.demonstrator),
        "episodes": args.episodes,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    for line in logs:
        print(f"  {line}")
    print(
        f"{result['task']}: learned controller {result['learned_successes']}/{args.episodes} "
        f"(mean {result['learned_mean_ticks']:.0f} ticks), demonstrator "
        f"{result['demonstrator_successes']}/{args.episodes} "
        f"(mean {result['demonstrator_mean_ticks']:.0f} ticks)"
    )
    return 0
