"""``swarm scale``: scale a hierarchy spec to a fleet and show the controllers and placements."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from controller_host.scaler import ControllerNode, ScaledHierarchy, UnknownAgentType, assign, scale
from controller_host.spec import load_spec

__all__ = ["parse_agents", "register", "render_tree", "run"]

_EPILOG = """\
examples:
  swarm scale deploy/hierarchies/mining.toml \\
      --agents infantry=16 shield=10 excavator=2 spotter=14
  swarm scale deploy/hierarchies/forage.toml --agents forager=3 scout=2 --json

Agent ids are generated as TYPE-0, TYPE-1, ... Exit status 2 when the spec is invalid, a type is
unknown or the minimums cannot be met (one line on stderr says which group lacks which type)."""


def register(sub: Any) -> None:
    """Add ``swarm scale``."""
    p = sub.add_parser(
        "scale",
        help="scale a hierarchy spec to the available agents (the paper's Algorithm 1)",
        description="Scale a TOML hierarchy spec to the given agent counts and print the result.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
    )
    p.add_argument("spec", metavar="SPEC", help="hierarchy spec (TOML)")
    p.add_argument(
        "--agents",
        nargs="+",
        required=True,
        metavar="TYPE=N",
        help="available agents per type; types not given count as 0",
    )
    p.add_argument("--json", action="store_true", help="print {root, allocated, unallocated}")
    p.set_defaults(func=run)


def parse_agents(items: list[str]) -> dict[str, int]:
    """``["infantry=8", ...]`` -> ``{"infantry": 8}``; raises ValueError naming the bad item."""
    out: dict[str, int] = {}
    for item in items:
        name, sep, num = item.partition("=")
        if not sep or not name or not num.isascii() or not num.isdigit():
            raise ValueError(
                f"--agents: expected TYPE=N with N a non-negative integer, got {item!r}"
            )
        if name in out:
            raise ValueError(f"--agents: {name!r} given twice")
        out[name] = int(num)
    return out


def run(args: argparse.Namespace) -> int:
    """Scale, assign generated ids, print; returns the exit status."""
    try:
        spec = load_spec(args.spec)
        counts = parse_agents(args.agents)
        for t in counts:
            if t not in spec.agent_types:
                raise UnknownAgentType(
                    f"--agents: unknown agent type {t!r} (the spec uses: "
                    f"{', '.join(spec.agent_types)})"
                )
        scaled = scale(spec, counts)
    except ValueError as exc:  # SpecError, UnknownAgentType, InsufficientAgents, bad --agents
        print(f"swarm scale: {exc}", file=sys.stderr)
        return 2
    ids = {t: [f"{t}-{i}" for i in range(counts.get(t, 0))] for t in spec.agent_types}
    placed = assign(scaled, ids)
    if args.json:
        json.dump(placed.to_dict(), sys.stdout, separators=(",", ":"))
        sys.stdout.write("\n")
    else:
        sys.stdout.write(render_tree(placed))
    return 0


def render_tree(h: ScaledHierarchy) -> str:
    """A readable indented tree with counts, then controller and agent totals."""
    lines: list[str] = []

    def node(n: ControllerNode, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{n.id}")
        for g in n.groups:
            bounds = f"{g.min}/{g.pref}/{g.max}"
            if g.kind == "agent":
                members = " ".join(g.members)
                lines.append(f"{pad}  [{g.index}] {g.of} x{g.size} ({bounds}): {members}")
            else:
                lines.append(f"{pad}  [{g.index}] {g.of} x{g.size} ({bounds})")
                for kid in g.members:
                    node(kid, depth + 2)

    node(h.root, 0)
    ctrl = ", ".join(f"{t} {n}" for t, n in h.controller_counts().items())
    lines.append(f"controllers: {ctrl}")
    lines.append("allocated:   " + ", ".join(f"{t} {n}" for t, n in h.allocated.items()))
    lines.append("unallocated: " + ", ".join(f"{t} {n}" for t, n in h.unallocated.items()))
    return "\n".join(lines) + "\n"
