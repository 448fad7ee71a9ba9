"""``swarm plugins``: the installed domains and drivers (entry points of ``hitab_swarm.domains``
and ``hitab_swarm.drivers``, see :mod:`swarm_agent.plugins`).

Each domain is loaded to show its robot types and vocabulary; a plugin that cannot be loaded is
listed with its error (and the exit status is 1), so a broken third-party package is named, not
hidden.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from swarm_agent.plugins import (
    DOMAIN_GROUP,
    DRIVER_GROUP,
    PluginError,
    installed,
    load_domain,
    load_driver_factory,
)

__all__ = ["plugin_table", "register", "run"]


def plugin_table() -> dict[str, list[dict[str, Any]]]:
    """Every installed plugin with what it declares (or its load error)."""
    domains: list[dict[str, Any]] = []
    for name, info in installed(DOMAIN_GROUP).items():
        row: dict[str, Any] = {"name": name, "entry_point": info.value, "dist": info.dist}
        try:
            row.update(load_domain(name).describe())
        except PluginError as exc:
            row["error"] = str(exc)
        domains.append(row)
    drivers: list[dict[str, Any]] = []
    for name, info in installed(DRIVER_GROUP).items():
        row = {"name": name, "entry_point": info.value, "dist": info.dist}
        try:
            doc = (load_driver_factory(name).__doc__ or "").strip().split("\n")[0]
            row["doc"] = doc
        except PluginError as exc:
            row["error"] = str(exc)
        drivers.append(row)
    return {"domains": domains, "drivers": drivers}


def register(subparsers: Any) -> None:
    """Add ``swarm plugins``."""
    p = subparsers.add_parser(
        "plugins",
        help="list the installed domains and drivers (entry-point plugins)",
        description="swarm plugins: the installed domains and drivers (entry points of the "
        "hitab_swarm.domains and hitab_swarm.drivers groups).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  swarm plugins\n  swarm plugins --json",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``swarm plugins``: 0, or 1 when a plugin cannot be loaded."""
    table = plugin_table()
    broken = any("error" in r for rows in table.values() for r in rows)
    if args.json:
        print(json.dumps(table, sort_keys=True))
        return 1 if broken else 0
    print(f"domains ({DOMAIN_GROUP}):")
    for d in table["domains"]:
        where = f"{d['entry_point']} [{d['dist']}]"
        if "error" in d:
            print(f"  {d['name']:<12} {where}\n      ERROR {d['error']}")
            continue
        print(f"  {d['name']:<12} {where}  runs on: {d['context']}")
        if d["doc"]:
            print(f"      {d['doc']}")
        print(f"      robot types: {', '.join(d['agent_types']) or '-'}")
        print(f"      actions: {', '.join(d['actions'])}")
        cols = ", ".join(f"{c['name']} ({c['kind']})" for c in d.get("columns", ()))
        print(f"      frame columns: {cols or '-'}")
        print(f"      behaviors ({len(d['behaviors'])}): {', '.join(d['behaviors'])}")
        print(f"      features ({len(d['features'])}): {', '.join(d['features'])}")
        print(f"      targets ({len(d['targets'])}): {', '.join(d['targets'])}")
    print(f"drivers ({DRIVER_GROUP}):")
    for d in table["drivers"]:
        where = f"{d['entry_point']} [{d['dist']}]"
        line = f"ERROR {d['error']}" if "error" in d else d.get("doc", "")
        print(f"  {d['name']:<12} {where}\n      {line}")
    return 1 if broken else 0
