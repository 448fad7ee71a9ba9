"""``swarm sim``: the simulator's commands, with learned behaviors wired in.

``sim_bridge.sim_cli`` owns the parser (run, render, serve); this module installs the runner
for library behaviors (``hierarchy``, ``baseline`` or any library HFA), which needs the
controller hierarchy and so cannot live in ``sim_bridge``.
"""

from __future__ import annotations

from typing import Any

from sim_bridge import sim_cli

__all__ = ["library_run", "register"]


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
            f"unknown behavior {behavior!r} (scripted: {', '.join(sorted(sim_cli.POLICIES))}; "
            f"learned: hierarchy, baseline, or a library HFA such as {sorted(lib.names())[:6]})"
        )
    batch = build(map_name=map_name, teams=teams, behavior=behavior, seed=seed, library=lib)
    allocation = "baseline" if behavior == "baseline" else "hierarchy"
    occ = Occupancy(batch)

    def step() -> None:
        batch.step()
        occ.tick()

    res = sim_cli.run_world(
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


def register(sub: Any) -> None:
    """Add ``swarm sim`` with library behaviors available to ``run`` and MCAP to ``render``."""
    sim_cli.LIBRARY_RUNNER = library_run
    sim_cli.MCAP_LOADER = _load_mcap
    sim_cli.register(sub)
