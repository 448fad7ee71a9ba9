"""``swarm demos check``: every kept demonstration as a regression test.

Refits each behavior of a library from its samples (the result must equal the stored models)
and replays each episode kept beside it through the learned behavior, reporting per behavior
the share of the trainer's decisions it reproduces. Exit status 1 if a refit differs or an
agreement is below ``--min-agreement``. See docs/recording.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

__all__ = ["register", "run_check"]

EPILOG = """\
examples:
  swarm demos check deploy/library/mining
  swarm demos check runs/lib --behavior MineOre --min-agreement 0.9 --json
"""


def register(subparsers: Any) -> None:
    """Add ``demos`` with its ``check`` subcommand."""
    d = subparsers.add_parser(
        "demos",
        help="demonstrations as regression tests (refit and episode agreement)",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG,
    )
    sub = d.add_subparsers(dest="demos_command", metavar="DEMOSCOMMAND")
    d.set_defaults(func=lambda args: (d.print_help(), 2)[1])
    c = sub.add_parser(
        "check",
        help="refit every behavior and replay its episodes; exit 1 on a regression",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG,
    )
    c.add_argument("library", help="library folder (<name>.v<version>.json files)")
    c.add_argument("--behavior", default=None, help="check only this behavior")
    c.add_argument(
        "--min-agreement", type=float, default=0.95, help="lowest agreement that passes (0..1)"
    )
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=run_check)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def run_check(args: argparse.Namespace) -> int:
    """``swarm demos check``."""
    from pathlib import Path

    from swarm_agent.demos import check_library
    from swarm_agent.episodes import EpisodeError

    if not 0.0 <= args.min_agreement <= 1.0:
        print("swarm demos check: --min-agreement must be in [0, 1]", file=sys.stderr)
        return 2
    if not Path(args.library).is_dir():
        print(f"swarm demos check: {args.library} is not a library folder", file=sys.stderr)
        return 2
    try:
        reports = check_library(
            args.library, behavior=args.behavior, min_agreement=args.min_agreement
        )
    except (LookupError, EpisodeError) as exc:
        print(f"swarm demos check: {exc}", file=sys.stderr)
        return 2
    ok = all(r.passed for r in reports)
    if args.json:
        print(json.dumps({"passed": ok, "min_agreement": args.min_agreement,
                          "behaviors": [r.to_dict() for r in reports]}))  # fmt: skip
        return 0 if ok else 1
    head = f"{'behavior':<22} {'v':>3} {'samples':>7} {'refit':>6} {'episodes':>8} "
    head += f"{'switch':>14} {'stay':>16} {'agreement':>9}  result"
    print(head)
    for r in reports:
        a = r.agreement
        sw = f"{a.switches_ok:.1f}/{a.switches} {_pct(a.switch_share)}" if a.switches else "-"
        st = f"{a.stays_ok:.1f}/{a.stays} {_pct(a.stay_share)}" if a.stays else "-"
        print(f"{r.behavior:<22} {r.version:>3} {r.refit.samples:>7} "
              f"{'same' if r.refit.ok else 'DIFF':>6} {a.episodes:>8} {sw:>14} {st:>16} "
              f"{_pct(a.agreement):>9}  {'ok' if r.passed else 'FAIL'}")  # fmt: skip
        if not r.refit.ok:
            print(f"  refit: {r.refit.detail}")
        for s in a.skipped:
            print(f"  skipped episode {s}")
        if not r.passed and a.misses:
            m = a.misses[0]
            print(f"  first miss: {m['kind']} in {m['state']} wanted {m['want']} (p {m['p']}), "
                  f"got {m['got']} at x={m['x']}")  # fmt: skip
    n_bad = sum(not r.passed for r in reports)
    print(f"{len(reports)} behaviors, {n_bad} failing (min agreement {args.min_agreement:g})")
    return 0 if ok else 1
