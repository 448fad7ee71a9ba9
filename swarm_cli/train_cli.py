"""``swarm train mining``: regenerate the mining behavior library from the scripted trainers.

The trainers play the trainer through the training API, bottom-up: the baseline's individual
behaviors and the archers' AttackMined, then the hierarchy's individual behaviors, joint
behaviors and controllers. The result is deterministic for a seed: the same documents, the
same content hashes.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["behavior_table", "register", "run", "train_mining"]


def register(sub: Any) -> None:
    """Add ``swarm train``."""
    p = sub.add_parser(
        "train",
        help="regenerate a behavior library from the scripted trainers",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  swarm train mining --out deploy/library/mining --seed 0",
    )
    tsub = p.add_subparsers(dest="scenario", metavar="SCENARIO", required=True)
    m = tsub.add_parser(
        "mining",
        help="the mining scenario: baseline, archers and the controller hierarchy",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  swarm train mining --out deploy/library/mining --seed 0\n"
        "  swarm train mining --check --seeds 9001,9002,9003   # agreement with the trainers",
    )
    m.add_argument(
        "--out", default="deploy/library/mining", help="library folder (replaced; read by --check)"
    )
    m.add_argument(
        "--check",
        action="store_true",
        help="train nothing: replay every trainer beside its learned behavior in fresh scenes, "
        "print the agreement per behavior, exit 1 if any is below 95%%",
    )
    m.add_argument(
        "--seeds",
        type=_seed_list,
        help="scene seeds of --check (comma-separated; default 9001,9002,9003)",
    )
    m.add_argument("--seed", type=int, default=0, help="seed of every training scene")
    m.add_argument(
        "--only", choices=("baseline", "hierarchy"), help="train one part (default: both)"
    )
    m.set_defaults(func=run)


def _seed_list(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError as e:
        msg = f"--seeds: expected integers like 1,2,3, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from e
    if not seeds or any(x < 0 for x in seeds):
        raise argparse.ArgumentTypeError(f"--seeds: expected non-negative integers, got {text!r}")
    return seeds


def check(out: Path, seeds: tuple[int, ...] | None) -> int:
    """``swarm train mining --check``: 0 when every behavior agrees >= 95% with its trainer."""
    from controller_host.controllers import controller_library
    from swarm_cli.trainers.check import (
        CHECK_SEEDS,
        THRESHOLD,
        agreement_table,
        check_lessons,
        mining_lessons,
    )

    if not out.is_dir():
        print(f"swarm train: no library at {out} (train it first)", file=sys.stderr)
        return 1
    lib = controller_library(out)
    try:
        rows = check_lessons(mining_lessons(lib), lib, seeds=seeds or CHECK_SEEDS)
    except LookupError as e:
        print(f"swarm train: {e}", file=sys.stderr)
        return 1
    print(agreement_table(rows), end="")
    bad = [a.name for a in rows if a.agree < THRESHOLD]
    if bad:
        print(f"below {100 * THRESHOLD:.0f}%: {', '.join(bad)}")
        return 1
    print(f"every behavior agrees with its trainer on >= {100 * THRESHOLD:.0f}% of ticks")
    return 0


def train_mining(out: Path, *, seed: int, only: str | None = None, log: Any = print) -> Any:
    """Train into a fresh library at ``out``; returns (library, reports)."""
    from controller_host.controllers import controller_library
    from swarm_cli.trainers.baseline import train_baseline
    from swarm_cli.trainers.hierarchy import train_hierarchy

    if out.exists():
        shutil.rmtree(out)
    lib = controller_library(out)
    reports = []
    if only in (None, "baseline"):
        reports += train_baseline(lib, seed=seed)
    if only in (None, "hierarchy"):
        reports += train_hierarchy(lib, seed=seed, log=log)
    (out / "BEHAVIORS.md").write_text(behavior_table(lib, reports), encoding="utf-8")
    return lib, reports


def behavior_table(lib: Any, reports: list[Any]) -> str:
    """A markdown table of every behavior: kind, states, features, targets, samples."""
    from swarm_agent.hfa import HFA

    corr = {r.name: r.corrections for r in reports}
    lines = [
        "| behavior | runs on | states | features | targets | samples | corrections |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in lib.entries():
        if e.kind == "joint":
            groups = "; ".join(
                f"group {g['group']} -> {g['behavior']}" for g in e.doc.get("groups", [])
            )
            lines.append(f"| {e.name} | {e.doc['controller_type']} (joint) | {groups} | | | | |")
            continue
        h = HFA.from_dict(e.doc)
        targets = sorted(
            {str(t) for s in h.states for _, t in s.bind}
            | {str(t) for f in h.features for _, t in f.bind}
        )
        feats = ", ".join(f"{f.label}={f.name}" for f in h.features)
        states = ", ".join(
            s.name + (f"({s.behavior})" if s.behavior and s.name != s.behavior else "")
            for s in h.states
        )
        lines.append(
            f"| {h.name} | {h.agent_type} | {states} | {feats} | {'; '.join(targets)} "
            f"| {len(h.samples)} | {corr.get(h.name, '')} |"
        )
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """``swarm train mining``."""
    t0 = time.perf_counter()
    out = Path(args.out)
    if args.check:
        return check(out, args.seeds)
    try:
        lib, reports = train_mining(out, seed=args.seed, only=args.only)
    except (OSError, ValueError) as e:
        print(f"swarm train: {e}", file=sys.stderr)
        return 1
    total = sum(r.samples for r in reports)
    print(
        f"trained {len(reports)} behaviors from {total} samples into {out} "
        f"({len(lib.names())} library entries, {time.perf_counter() - t0:.0f} s); "
        f"see {out / 'BEHAVIORS.md'}"
    )
    return 0
